"""Shared fixtures: the FMUs are built once per test session into a temporary folder.

The session ends normally: the FMUs' wrapper library exits cleanly
(native/pythonfmu-export/README.md, tests/test_clean_exit.py).
"""
from pathlib import Path

import numpy as np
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
def native_build(tmp_path_factory):
    """The native FMUs and their .ssp archives, freshly built: ``(fmu folder, ssp folder)``."""
    from formation_fmu.build_native import build_all_native
    out = tmp_path_factory.mktemp("native")
    build_all_native(out / "fmus-native", ssp_dir=out / "ssp", echo=None)
    return out / "fmus-native", out / "ssp"


@pytest.fixture(scope="session")
def native_fmus(native_build):
    """Model name -> path of the freshly built native FMU."""
    return {m: native_build[0] / f"{m}.fmu" for m in MODELS}


@pytest.fixture(scope="session")
def paper_native_ssp(native_build):
    """paper-native.ssp: the paper's SSD and .ssv files with the native FMUs (read only)."""
    return native_build[1] / "paper-native.ssp"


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


def accumulating_clock(n, h=1e-3):
    """The start times of the steps of a master whose clock adds h to itself (ecos, fmpy's
    simulate_ssp)."""
    t, out = 0.0, []
    for _ in range(n):
        out.append(t)
        t += h
    return np.array(out)


def _on_accumulating_clock(result, h=1e-3, first_row=0):
    """A result on the grid k h as the plants report it when stepped on an accumulating clock.

    The disturbance is a function of time (sample period h_d = 1 ms).  A clock
    that adds h to itself (ecos's, fmpy simulate_ssp's) drifts from k h by up
    to 3.4e-12 s over 20 s; in 401 of the paper's 20 000 steps (all after
    t = 7.98 s) it is more than 1e-9 h_d past the sample boundary at the end of
    the step, so the step ends with a piece of about 1e-12 s under the next
    sample and the plants report that sample as f1, f2 (and in v_dot,
    omega_dot); the states change by about 1e-12 only.  So here f1, f2 are the
    sample of each step's last piece on that clock, and v_dot + f1,
    omega_dot + f2 are the result's.  Row ``first_row + k + 1`` holds the
    values after step k.

    Returns
    -------
    (numpy.ndarray, int, numpy.ndarray)
        The edited copy, the number of steps whose reported sample changed,
        the clock (start time of every step).
    """
    from formation_fmu.core import plant
    from formation_fmu.reference import DEFAULTS
    from formation_fmu.scenario import PAPER
    out = result.copy()
    clock = accumulating_clock(len(result) - 1 - first_row, h)
    shifted = set()
    for comp in PAPER.components:
        if comp.model != "RobotPlant":
            continue
        p = DEFAULTS["RobotPlant"] | dict(comp.parameters)
        name = comp.name
        for k, t in enumerate(clock):
            last = plant.sample_pieces(t, h, p["h_d"])[-1][0]
            if last != k:
                f = plant.disturbance_sample(p["seed"], last, (p["f_m1"], p["f_m2"]),
                                             (p["sigma1"], p["sigma2"]))
                for acc, var, fi in (("v_dot", "f1", f[0]), ("omega_dot", "f2", f[1])):
                    row = first_row + k + 1
                    out[f"{name}.{acc}"][row] += out[f"{name}.{var}"][row] - fi
                    out[f"{name}.{var}"][row] = fi
                shifted.add(k)
    return out, len(shifted), clock


@pytest.fixture(scope="session")
def on_accumulating_clock():
    """:func:`_on_accumulating_clock`: a result as an accumulating-clock master sees it."""
    return _on_accumulating_clock

