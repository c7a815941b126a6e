"""The runner's own FMI 2.0 loader (formation_fmu.cosim.loader, issue 21): the library fmpy would
load, the functions with fmpy's ctypes types, the FMUs' messages as fmpy's proxy formats them,
the rows of runs through fmpy bit for bit; and a run served by the disk cache imports neither
fmpy nor attrs (that is what the loader is for)."""
import ctypes
import os
import subprocess
import sys
from pathlib import Path

import pytest

from formation_fmu.cosim import Simulation, loader
from formation_fmu.cosim.host import Slave, extracted
from formation_fmu.ssp.reader import read_system

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.skipif(not loader.available(),
                                reason="the own loader needs the compiled extension on Linux/macOS")


def _fmu(fmus, native_fmus, kind, model="LeaderTrajectory"):
    return (fmus if kind == "pythonfmu" else native_fmus)[model]


@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_the_functions_are_fmpys(fmus, native_fmus, kind):
    """Every function the runner calls has fmpy's ctypes types and the address fmpy loads;
    the library is refused for a missing function exactly where fmpy refuses it (the same
    set of functions); a second instance of the loaded library takes the same objects."""
    from fmpy.fmi2 import FMU2Slave
    fmu = _fmu(fmus, native_fmus, kind)
    args = dict(guid="-", unzipDirectory=extracted(fmu), modelIdentifier="LeaderTrajectory")
    ref = FMU2Slave(instanceName="ref", **args)
    libs = [loader.Library(instanceName=f"l{i}", **args) for i in range(2)]
    assert loader.REQUIRED == ref._functions.keys()
    assert libs[1]._functions["fmi2DoStep"] is libs[0]._functions["fmi2DoStep"]
    for lib in libs:
        assert lib._functions.keys() == loader.SIGNATURES.keys()
        for name, g in lib._functions.items():
            f = ref._functions[name]
            assert (g.argtypes, g.restype) == (f.argtypes, f.restype) or name == "fmi2Instantiate"
            assert ctypes.cast(g, ctypes.c_void_p).value == ctypes.cast(f, ctypes.c_void_p).value
        inst = lib._functions["fmi2Instantiate"]
        fmpy_inst = ref._functions["fmi2Instantiate"]
        assert inst.restype == fmpy_inst.restype and len(inst.argtypes) == len(fmpy_inst.argtypes)
        mine, theirs = inst.argtypes[4]._type_, fmpy_inst.argtypes[4]._type_
        assert mine._fields_ == theirs._fields_            # fmi2CallbackFunctions, field by field
        assert ctypes.sizeof(mine) == ctypes.sizeof(theirs)
    for s in [ref] + libs:
        s.freeLibrary()


def test_a_missing_library_is_refused_naming_it(tmp_path):
    (tmp_path / "binaries").mkdir()
    with pytest.raises(Exception, match="Cannot find shared library .*Nothing"):
        loader.Library(guid="-", unzipDirectory=str(tmp_path), modelIdentifier="Nothing",
                       instanceName="x")


@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_the_messages_are_those_of_fmpys_proxy(fmus, native_fmus, kind):
    """A bad step size: the FMU's error message through the own proxy is the text fmpy's
    proxy gives (the same instance name, status and words)."""
    fmu = _fmu(fmus, native_fmus, kind)
    name = f"step_{kind}"          # the message names the instance: one name for both
    ref = Slave(fmu, name)
    ref.initialize()
    assert ref.fmu._functions["fmi2DoStep"](ref.fmu.component, 0.0, -1e-3, 1) == 3
    expected = ref.texts("error")
    ref.close()
    assert any("communication step size = -0.001 s must be finite and > 0" in t for t in expected)

    lib = loader.Library(guid=ref.md.guid, unzipDirectory=extracted(fmu),
                         modelIdentifier="LeaderTrajectory", instanceName=name)
    log = loader.message_log(name)
    lib.instantiate(loader.callbacks(), loggingOn=True)
    fn, c = lib._functions, lib.component
    assert fn["fmi2SetupExperiment"](c, 0, 0.0, 0.0, 0, 0.0) == 0
    assert fn["fmi2EnterInitializationMode"](c) == 0 and fn["fmi2ExitInitializationMode"](c) == 0
    assert fn["fmi2DoStep"](c, 0.0, -1e-3, 1) == 3
    assert [t for st, t in log if st == 3] == expected
    fn["fmi2FreeInstance"](c)
    lib.freeLibrary()


@pytest.mark.parametrize("which", ["paper_ssp", "paper_native_ssp"])
def test_runs_through_the_own_loader_equal_runs_through_fmpy(request, monkeypatch, which):
    """The same system, the FMUs loaded by the own loader and by fmpy: the rows bit for bit."""
    path = request.getfixturevalue(which)
    own = Simulation(read_system(path), stop_time=0.5).run(progress=False)
    monkeypatch.setattr(loader, "available", lambda: False)
    theirs = Simulation(read_system(path), stop_time=0.5).run(progress=False)
    assert own.data.dtype == theirs.data.dtype
    assert own.data.tobytes() == theirs.data.tobytes()


def test_a_run_from_the_disk_cache_imports_neither_fmpy_nor_attrs(paper_native_ssp, tmp_path):
    """A fresh process whose model descriptions come from the disk cache loads no fmpy, attrs
    or defusedxml, and its rows are the cold process's bit for bit (the cold one reads the FMUs
    with fmpy, which validates them)."""
    code = ("import hashlib, sys; import formation_fmu; "
            "r = formation_fmu.simulate(sys.argv[1], stop_time=0.5); "
            "print(hashlib.sha256(r.tobytes()).hexdigest(), "
            "','.join(m for m in ('fmpy', 'attr', 'attrs', 'defusedxml') if m in sys.modules))")

    def run():
        env = dict(os.environ, FORMATION_CACHE_DIR=str(tmp_path / "cache"))
        out = subprocess.run([sys.executable, "-c", code, str(paper_native_ssp)], env=env,
                             capture_output=True, text=True, timeout=300, cwd=ROOT)
        assert out.returncode == 0, out.stderr
        digest, _, modules = out.stdout.strip().partition(" ")
        return digest, modules
    cold, warm = run(), run()
    assert "fmpy" in cold[1]                      # the first process read the FMUs with fmpy
    assert warm[1] == ""
    assert warm[0] == cold[0]


def test_an_extraction_holds_what_a_run_on_this_machine_uses(native_fmus):
    """The model description, this platform's binaries and the resources are extracted; the
    sources, the documentation and the other platforms' binaries are not."""
    import zipfile
    fmu = native_fmus["FormationController"]
    folder = Path(extracted(fmu))
    with zipfile.ZipFile(fmu) as z:
        names = [i.filename for i in z.infolist() if not i.is_dir()]
    assert any(n.startswith("sources/") for n in names)
    assert any(n.startswith("binaries/win64/") for n in names)
    present = {n for n in names if (folder / n).is_file()}
    assert present == {n for n in names if loader.needed(n)}
    assert "modelDescription.xml" in present
    assert any(n.startswith("binaries/linux64/") for n in present) or sys.platform != "linux"
    assert not any(n.startswith(("sources/", "documentation/", "binaries/win64/"))
                   for n in present)


def test_an_entry_not_extracted_is_checked_all_the_same(tmp_path):
    """An entry outside what is extracted that would escape the folder, or is too large,
    refuses the archive as before."""
    import zipfile

    from formation_fmu import zipsafe
    bad = tmp_path / "slip.fmu"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        z.writestr("sources/../../outside.c", "int x;")
    with pytest.raises(zipsafe.ArchiveError, match="zip slip"):
        zipsafe.extract(bad, tmp_path / "out", keep=loader.needed)
    assert not (tmp_path / "outside.c").exists() and not (tmp_path / "out" / "modelDescription.xml").exists()
    big = tmp_path / "big.fmu"
    with zipfile.ZipFile(big, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        z.writestr("documentation/huge.txt", b"\0" * (4 * zipsafe.RATIO_MIN_BYTES))  # ~1000:1
    with pytest.raises(zipsafe.ArchiveError, match="zip bomb"):
        zipsafe.extract(big, tmp_path / "out2", keep=loader.needed)
