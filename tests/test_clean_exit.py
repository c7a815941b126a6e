"""Clean exit: every built FMU's wrapper library under valgrind memcheck, and its references.

One host process (``tests/exit_host.py``, fmpy through ``formation_fmu.cosim.host``)
loads the three FMUs, steps, saves and restores each, makes a call fail
(fmi2Error), frees every instance and exits normally, under memcheck with ``PYTHONMALLOC=malloc``.
An error counts against an FMU when a frame of its stack is in that FMU's
``binaries/linux64/<model>.so``.  CPython's own uninitialised-value reports
(long-integer parsing, its garbage collector), which also show up when the FMU
library called into Python, are suppressed by ``tests/valgrind-python.supp``
when their innermost frame is in the interpreter; invalid reads, writes and
frees are never suppressed.
A second, shorter run with pythonfmu's shipped library in one FMU shows that
the check sees the exit bug (native/pythonfmu-export/README.md).  A C host
(``tests/exit_host.c``, no libpython of its own) does the same for the path
where the FMU library initializes and finalizes Python.  Needs the ``valgrind``
program and gcc (scripts/setup-env.sh installs them); about 20-30 s per run.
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

from formation_fmu.build.python_fmus import MODELS
from formation_fmu.build.wrapper import export_library, fmi2_headers

HOST = Path(__file__).with_name("exit_host.py")
C_HOST = Path(__file__).with_name("exit_host.c")
SUPPRESSIONS = Path(__file__).with_name("valgrind-python.supp")
BAD = {"RobotPlant": ["m", -1.0], "FormationController": ["k1", 0.0],
       "LeaderTrajectory": ["wavelength", 0.0]}
# memcheck error kinds that are a wrong memory access or a wrong free (not leaks)
ACCESS = ("Invalid", "Uninit", "Mismatched", "Overlap", "SyscallParam", "ClientCheck")

pytestmark = pytest.mark.slow


def memcheck(cmd, tmp_path, env=None):
    """Run *cmd* under memcheck; return (process, Counter[(library, kind)], stacks)."""
    valgrind = shutil.which("valgrind")
    if valgrind is None:
        pytest.fail("valgrind is not installed (scripts/setup-env.sh installs it: "
                    "apt-get install valgrind)")
    xml = tmp_path / "memcheck.xml"
    full = [valgrind, "--tool=memcheck", "--error-limit=no", f"--suppressions={SUPPRESSIONS}",
            "--leak-check=full", "--show-leak-kinds=definite", "--xml=yes",
            f"--xml-file={xml}", *cmd]
    proc = subprocess.run(full, capture_output=True, text=True, timeout=900,
                          env=dict(env or os.environ, PYTHONMALLOC="malloc"))
    counts, stacks = collections.Counter(), collections.defaultdict(list)
    for err in ET.parse(xml).getroot().iter("error"):
        frames = [(f.findtext("fn") or "?", f.findtext("obj") or "") for f in err.iter("frame")]
        libs = {Path(obj).name for _, obj in frames if "/binaries/linux64/" in obj}
        for lib in libs:
            counts[lib, err.findtext("kind")] += 1
            stacks[lib].append([fn for fn, _ in frames])
    return proc, counts, stacks


def python_host(fmu_paths, tmp_path, *flags):
    """memcheck of tests/exit_host.py on the FMUs."""
    cases = [{"fmu": str(p), "bad": BAD[Path(p).stem]} for p in fmu_paths]
    return memcheck([sys.executable, str(HOST), json.dumps(cases), *flags], tmp_path)


def assert_clean(counts, stacks, model):
    """No wrong access, no wrong free and no definitely lost block in *model*'s library."""
    mine = {kind: n for (lib, kind), n in counts.items() if lib == f"{model}.so"}
    assert {k: n for k, n in mine.items() if k.startswith(ACCESS)} == {}, stacks[f"{model}.so"]
    assert mine.get("Leak_DefinitelyLost", 0) == 0, stacks[f"{model}.so"]


def host_result(proc):
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def fixed_run(fmus, tmp_path_factory):
    return python_host([fmus[m] for m in MODELS], tmp_path_factory.mktemp("memcheck"))


def test_the_fmus_carry_the_fixed_library(fmus):
    lib = export_library().read_bytes()
    for model, path in fmus.items():
        with zipfile.ZipFile(path) as z:
            assert z.read(f"binaries/linux64/{model}.so") == lib


@pytest.mark.parametrize("model", MODELS)
def test_no_invalid_access_and_no_leak_in_the_fmu_library(fixed_run, model):
    proc, counts, stacks = fixed_run
    host_result(proc)
    assert_clean(counts, stacks, model)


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
    from formation_fmu.build.wrapper import fix_fmu
    fix_fmu(fmu, library=shipped)
    proc, counts, stacks = python_host([fmu], tmp_path, "--no-failing-call")
    # the host's exit status is not asserted: this library may abort at exit
    res = json.loads(proc.stdout.strip().splitlines()[-1])["LeaderTrajectory"]
    invalid = sum(n for (lib, kind), n in counts.items()
                  if lib == "LeaderTrajectory.so" and kind.startswith("Invalid"))
    assert invalid >= 1
    assert any("finalizePythonInterpreter" in s for s in stacks["LeaderTrajectory.so"])
    assert res["lost_refs"] != 0


def test_a_non_python_host_exits_cleanly(fmus, tmp_path):
    """tests/exit_host.c links no libpython: the first FMU library initializes Python and,
    at exit, finalizes it (the worker thread, from the library's destructor)."""
    from formation_fmu.external.ecos import host_environment
    cc = shutil.which("gcc") or shutil.which("cc")
    exe = tmp_path / "exit_host"
    subprocess.run([cc, "-std=gnu99", "-Wall", "-Wextra", "-Werror", "-I",
                    str(fmi2_headers()), str(C_HOST), "-o", str(exe), "-ldl"],
                   check=True, capture_output=True, text=True)
    args = []
    for model in MODELS:
        d = tmp_path / model
        with zipfile.ZipFile(fmus[model]) as z:
            z.extractall(d)
        guid = ET.parse(d / "modelDescription.xml").getroot().get("guid")
        args += [str(d / "binaries" / "linux64" / f"{model}.so"), guid, (d / "resources").as_uri()]
    proc, counts, stacks = memcheck([str(exe), *args], tmp_path, host_environment())
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert [ln.rsplit(": ", 1)[1] for ln in proc.stdout.splitlines() if ".so: " in ln] == ["ok"] * 3
    for model in MODELS:
        assert_clean(counts, stacks, model)
