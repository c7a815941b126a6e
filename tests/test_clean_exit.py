"""Clean exit: every built FMU's wrapper library under valgrind memcheck, and its references.

One host process (``tests/exit_host.py``, fmpy through ``formation_fmu.fmuhost``)
loads the three FMUs, steps, saves and restores each, makes a call fail
(fmi2Error), frees every instance and exits normally, under memcheck with ``PYTHONMALLOC=malloc``.
An error counts against an FMU when a frame of its stack is in that FMU's
``binaries/linux64/<model>.so``.  CPython's own uninitialised-value reports
(long-integer parsing, its garbage collector), which also show up when the FMU
library called into Python, are suppressed by ``tests/valgrind-python.supp``
when their innermost frame is in the interpreter; invalid reads, writes and
frees are never suppressed.
A second, shorter run with pythonfmu's shipped library in one FMU shows that
the check sees the exit bug (native/pythonfmu-export/README.md).  Needs the
``valgrind`` program (scripts/setup-env.sh installs it); about 30 s each.
"""
import collections
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

from formation_fmu.build import MODELS
from formation_fmu.pythonfmu_export import export_library

HOST = Path(__file__).with_name("exit_host.py")
SUPPRESSIONS = Path(__file__).with_name("valgrind-python.supp")
BAD = {"RobotPlant": ["m", -1.0], "FormationController": ["k1", 0.0],
       "LeaderTrajectory": ["wavelength", 0.0]}
# memcheck error kinds that are a wrong memory access or a wrong free (not leaks)
ACCESS = ("Invalid", "Uninit", "Mismatched", "Overlap", "SyscallParam", "ClientCheck")

pytestmark = pytest.mark.slow


def memcheck(fmu_paths, tmp_path, *flags):
    """Run the host under memcheck; return (process, Counter[(library, kind)], stacks)."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.fail("valgrind is not installed (scripts/setup-env.sh installs it: "
                    "apt-get install valgrind)")
    xml = tmp_path / "memcheck.xml"
    cases = [{"fmu": str(p), "bad": BAD[Path(p).stem]} for p in fmu_paths]
    cmd = [valgrind, "--tool=memcheck", "--error-limit=no", f"--suppressions={SUPPRESSIONS}",
           "--leak-check=full",
           "--show-leak-kinds=definite", "--xml=yes", f"--xml-file={xml}",
           sys.executable, str(HOST), json.dumps(cases), *flags]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=900,
                          env=dict(os.environ, PYTHONMALLOC="malloc"))
    counts, stacks = collections.Counter(), collections.defaultdict(list)
    for err in ET.parse(xml).getroot().iter("error"):
        frames = [(f.findtext("fn") or "?", f.findtext("obj") or "") for f in err.iter("frame")]
        libs = {Path(obj).name for _, obj in frames if "/binaries/linux64/" in obj}
        for lib in libs:
            counts[lib, err.findtext("kind")] += 1
            stacks[lib].append([fn for fn, _ in frames])
    return proc, counts, stacks


def host_result(proc):
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def fixed_run(fmus, tmp_path_factory):
    return memcheck([fmus[m] for m in MODELS], tmp_path_factory.mktemp("memcheck"))


def test_the_fmus_carry_the_fixed_library(fmus):
    lib = export_library().read_bytes()
    for model, path in fmus.items():
        with zipfile.ZipFile(path) as z:
            assert z.read(f"binaries/linux64/{model}.so") == lib


@pytest.mark.parametrize("model", MODELS)
def test_no_invalid_access_and_no_leak_in_the_fmu_library(fixed_run, model):
    proc, counts, stacks = fixed_run
    host_result(proc)
    mine = {kind: n for (lib, kind), n in counts.items() if lib == f"{model}.so"}
    assert {k: n for k, n in mine.items() if k.startswith(ACCESS)} == {}, stacks[f"{model}.so"]
    assert mine.get("Leak_DefinitelyLost", 0) == 0, stacks[f"{model}.so"]


@pytest.mark.parametrize("model", MODELS)
def test_instantiate_and_free_keep_the_module_references(fixed_run, model):
    res = host_result(fixed_run[0])[model]
    assert res["restored"]
    assert res["lost_refs"] == 0


@pytest.mark.parametrize("model", MODELS)
def test_a_python_exception_is_fmi2error_with_its_text_and_the_instance_frees(fixed_run, model):
    res = host_result(fixed_run[0])[model]
    name, value = BAD[model]
    assert res["status"] == 3                                  # fmi2Error, not fmi2Fatal
    assert f"{name} = {value!r}" in res["errors"][0]          # what the FMU logged
    assert res["errors"][-1].startswith("Python exception in [exitInitializationMode]")


def test_memcheck_sees_the_shipped_library_exit_bug(fmus, tmp_path):
    """pythonfmu's own library in LeaderTrajectory: memcheck reports the write at exit."""
    import pythonfmu
    shipped = (Path(pythonfmu.__file__).parent / "resources" / "binaries" / "linux64"
               / "libpythonfmu-export.so")
    fmu = tmp_path / "LeaderTrajectory.fmu"
    shutil.copy(fmus["LeaderTrajectory"], fmu)
    from formation_fmu.pythonfmu_export import fix_fmu
    fix_fmu(fmu, library=shipped)
    proc, counts, stacks = memcheck([fmu], tmp_path, "--no-failing-call")
    # the host's exit status is not asserted: this library may abort at exit
    res = json.loads(proc.stdout.strip().splitlines()[-1])["LeaderTrajectory"]
    invalid = sum(n for (lib, kind), n in counts.items()
                  if lib == "LeaderTrajectory.so" and kind.startswith("Invalid"))
    assert invalid >= 1
    assert any("finalizePythonInterpreter" in s for s in stacks["LeaderTrajectory.so"])
    assert res["lost_refs"] != 0
