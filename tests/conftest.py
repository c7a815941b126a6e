"""Shared fixtures: the FMUs are built once per test session into a temporary folder.

End of the session: the test process loads many pythonfmu FMUs and leaves them
loaded (modules and shared libraries stay for the life of a process).  At
interpreter exit the libraries' own destructors then run after Python has been
finalized, and about one session in 25 of test_fmus + test_reference aborted
there with glibc's "corrupted double-linked list", after every test had passed
and been reported (gdb: the abort is in a shared library's fini at _dl_fini).
So, once pytest has finished and reported, the process ends with os._exit and
pytest's own exit status, skipping that teardown.  FORMATION_TEST_NORMAL_EXIT=1
turns this off.
"""
import os
import sys
from pathlib import Path

import pytest

from formation_fmu.build import MODELS, build_all

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """Folder holding freshly built RobotPlant.fmu, FormationController.fmu, LeaderTrajectory.fmu."""
    out = tmp_path_factory.mktemp("fmus")
    build_all(out, echo=None)
    return out


@pytest.fixture(scope="session")
def fmus(fmu_dir):
    """Model name -> path of the freshly built FMU."""
    return {m: fmu_dir / f"{m}.fmu" for m in MODELS}


@pytest.fixture(scope="session")
def paper_ssp(fmu_dir, tmp_path_factory):
    """build/ssp/paper.ssp made from the paper scenario and the freshly built FMUs (read only)."""
    from formation_fmu.scenario import PAPER
    from formation_fmu.ssp.archive import build_ssp
    return build_ssp(PAPER, tmp_path_factory.mktemp("ssp"), fmu_dir)


@pytest.fixture(scope="session")
def ssp_folder(fmus, tmp_path_factory):
    """The committed ssp/ folder with the freshly built FMUs in its resources/ (read only)."""
    import shutil
    d = tmp_path_factory.mktemp("ssp_folder") / "paper"
    shutil.copytree(ROOT / "ssp", d)
    (d / "resources").mkdir()
    for p in fmus.values():
        shutil.copy(p, d / "resources" / p.name)
    return d


def pytest_sessionfinish(session, exitstatus):
    session.config._formation_exitstatus = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config):
    status = getattr(config, "_formation_exitstatus", None)
    if status is None or os.environ.get("FORMATION_TEST_NORMAL_EXIT") == "1":
        return
    from formation_fmu.fmuhost import remove_extractions
    remove_extractions()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
