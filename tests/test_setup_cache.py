"""The lean start (issue 12): what set-up caches by content, and that changed bytes are checked again.

Set-up keeps, for the process and keyed by the SHA-256 of the bytes, an .ssp's
extracted files (:mod:`formation_fmu.ssp.source`), each .fmu's checked model
description (:mod:`formation_fmu.ssp.fmu_files`, :class:`formation_fmu.cosim.instances.Unit`)
and each .ssd/.ssv file found valid against its schema
(:func:`formation_fmu.ssp.safexml.conforms`).  These tests change a file in place
(same path, other bytes) after it was read and check that the change is seen and
reported as on a first reading; and that unchanged bytes are really served from
the cache (counted calls), so the tests of change have something to catch.
"""
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from formation_fmu import zipsafe
from formation_fmu.cosim import Simulation
from formation_fmu.cosim.errors import SetupError
from formation_fmu.cosim.instances import Unit
from formation_fmu.ssp import SSPError, safexml, source
from formation_fmu.ssp import fmu_files as ssp_fmus
from formation_fmu.ssp.reader import read_system, validate_system


def rewrite_zip(path, change):
    """Rewrite the zip *path* in place, each member's bytes through ``change(name, data)``."""
    with zipfile.ZipFile(path) as z:
        members = [(i, z.read(i)) for i in z.infolist()]
    with zipfile.ZipFile(path, "w") as z:
        for info, data in members:
            z.writestr(info, change(info.filename, data))


def replace_in(member, old, new):
    def change(name, data):
        if name != member:
            return data
        assert old in data, (member, old)
        return data.replace(old, new, 1)
    return change


@pytest.fixture(autouse=True)
def no_disk_cache(monkeypatch):
    """These tests are of the in-process caches: the one on disk is off
    (tests/test_diskcache.py has its own)."""
    monkeypatch.setenv("FORMATION_CACHE_DIR", "off")


@pytest.fixture
def ssp(paper_ssp, tmp_path):
    """A private copy of paper.ssp (the tests change it in place)."""
    return Path(shutil.copy(paper_ssp, tmp_path / "paper.ssp"))


@pytest.fixture
def count(monkeypatch):
    """``count(module, name)``: wrap a function so that its calls are counted in the dict returned."""
    calls = {}

    def wrap(module, name):
        f = getattr(module, name)
        calls[name] = 0

        def counted(*args, **kwargs):
            calls[name] += 1
            return f(*args, **kwargs)
        monkeypatch.setattr(module, name, counted)
        return calls
    return wrap


def test_unchanged_ssp_is_extracted_once_changed_one_again(ssp, count):
    calls = count(source, "safe_extract")
    first = read_system(ssp)
    assert calls["safe_extract"] <= 1          # 0: an earlier test read the same bytes
    again = read_system(ssp)
    assert calls["safe_extract"] <= 1
    assert again.workdir.name != first.workdir.name       # a folder of its own
    assert again.connections == first.connections
    for name, comp in again.components.items():          # the same files, the same values
        assert comp.parameters == first.components[name].parameters
        assert Path(comp.fmu).read_bytes() == Path(first.components[name].fmu).read_bytes()
    rewrite_zip(ssp, replace_in("follower1.ssv", b'value="10.0" unit="kg"',
                                b'value="11.0" unit="kg"'))
    calls["safe_extract"] = 0
    changed = read_system(ssp)
    assert calls["safe_extract"] == 1
    assert (first.components["follower1"].parameters["m"],
            changed.components["follower1"].parameters["m"]) == (10.0, 11.0)


@pytest.mark.parametrize("member, old, new, message", [
    ("SystemStructure.ssd", b'endConnector="tau_r"', b'endConnector="tau_x"',
     r"unknown connector follower1\.tau_x"),
    ("SystemStructure.ssd", b"<ssd:Connections>", b"<ssd:Connections bogus=\"1\">",
     r"not valid SSP 1\.0 \(SystemStructureDescription\.xsd\).*bogus"),
    ("SystemStructure.ssd", b"?>\n<ssd:", b'?>\n<!DOCTYPE x [<!ENTITY a "b">]>\n<ssd:',
     r"SystemStructure\.ssd:2: DTD/entity declarations are not allowed"),
    ("leader.ssv", b"?>\n<ssv:", b'?>\n<!DOCTYPE x [<!ENTITY a "b">]>\n<ssv:',
     r"leader\.ssv:2: DTD/entity declarations are not allowed"),
    ("leader.ssv", b"<ssv:Parameters>", b"<ssv:Parameters bogus=\"1\">",
     r"leader\.ssv:\d+: not valid SSP 1\.0 \(SystemStructureParameterValues\.xsd\).*bogus"),
])
def test_a_changed_ssp_is_checked_again(ssp, member, old, new, message):
    read_system(ssp)                             # now cached: extraction, schemas, FMUs
    assert validate_system(ssp) == []
    rewrite_zip(ssp, replace_in(member, old, new))
    with pytest.raises(SSPError, match=message):
        read_system(ssp)
    problems = validate_system(ssp)
    assert len(problems) == 1 and re.search(message, problems[0])


def test_unchanged_xml_is_validated_once(ssp_folder, tmp_path, monkeypatch):
    folder = Path(shutil.copytree(ssp_folder, tmp_path / "system"))
    validated = []
    schema = safexml._schema

    class Counting:
        def __init__(self, xsd):
            self.real = schema(xsd)
            self.error_log = self.real.error_log

        def validate(self, tree):
            validated.append(tree)
            ok = self.real.validate(tree)
            self.error_log = self.real.error_log
            return ok
    monkeypatch.setattr(safexml, "_schema", Counting)
    monkeypatch.setattr(safexml, "_VALID", set())
    read_system(folder)
    first = len(validated)
    assert first == 6                            # the .ssd and its five .ssv files
    read_system(folder)
    assert len(validated) == first
    ssv = folder / "leader.ssv"
    ssv.write_bytes(ssv.read_bytes().replace(b"<ssv:Parameters>", b"<ssv:Parameters bogus=\"1\">"))
    with pytest.raises(SSPError, match=r"leader\.ssv:\d+: not valid SSP 1\.0.*bogus"):
        read_system(folder)
    assert len(validated) == first + 1           # only the changed file again
    with pytest.raises(SSPError, match="bogus"):
        read_system(folder)                      # an invalid file is never taken as checked
    assert len(validated) == first + 2


def _fmi1(name, data):
    return data.replace(b'fmiVersion="2.0"', b'fmiVersion="1.0"', 1) \
        if name == "modelDescription.xml" else data


def test_a_changed_fmu_is_checked_again_by_the_runner(fmus, tmp_path, count):
    fmu = Path(shutil.copy(fmus["LeaderTrajectory"], tmp_path / "LeaderTrajectory.fmu"))
    calls = count(zipsafe, "check_file")
    first = Unit(fmu)
    again = Unit(fmu)
    assert again.md is first.md and again.unzipdir == first.unzipdir
    assert calls["check_file"] <= 1
    rewrite_zip(fmu, _fmi1)
    with pytest.raises(SetupError, match=r"LeaderTrajectory\.fmu: not a readable FMU: "
                       r"Failed to validate modelDescription\.xml"):
        Unit(fmu)
    shutil.copy(fmus["LeaderTrajectory"], fmu)
    rewrite_zip(fmu, lambda name, data: data + b"x" if name == "resources/slavemodule.txt"
                else data)
    changed = Unit(fmu)                          # readable again, and extracted afresh
    assert changed.md is not first.md and changed.unzipdir != first.unzipdir
    assert (Path(changed.unzipdir) / "resources" / "slavemodule.txt").read_bytes().endswith(b"x")


def test_a_changed_fmu_is_checked_again_by_the_reader(ssp_folder, tmp_path):
    folder = Path(shutil.copytree(ssp_folder, tmp_path / "system"))
    read_system(folder)
    rewrite_zip(folder / "resources" / "LeaderTrajectory.fmu", _fmi1)
    with pytest.raises(SSPError, match=r"Component 'leader': fmpy cannot read the model "
                       r"description of .*LeaderTrajectory\.fmu"):
        read_system(folder)


def test_a_cached_fmu_is_charged_to_the_archives_budget(ssp):
    used = []
    for _ in range(3):                           # a miss or a hit, then hits: the same charges
        src = source.open_source(ssp)
        try:
            before = src.budget.used
            ssp_fmus.model_description(src.base / "resources" / "RobotPlant.fmu", "robot",
                                       lambda *a: pytest.fail(str(a)), {}, src)
            used.append((before, src.budget.used))
            src.budget.limit = src.budget.used     # full now: one more FMU is refused
            problems = []
            ssp_fmus.model_description(src.base / "resources" / "LeaderTrajectory.fmu",
                                       "leader", lambda m, *a, p=problems: p.append(m), {}, src)
            assert len(problems) == 1 and "extracting it would bring the total" in problems[0]
        finally:
            src.archive.cleanup()
    assert used[0] == used[1] == used[2] and used[0][1] > used[0][0]


@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_cached_function_table_is_fmpys(fmus, native_fmus, kind):
    """FMU2SlaveCached gives every FMI function the ctypes types fmpy's own table gives it,
    and the library's own functions (their addresses), also when it takes them from the
    instance before."""
    import ctypes

    from fmpy.fmi2 import FMU2Slave

    from formation_fmu.cosim.host import FMU2SlaveCached, extracted
    fmu = (fmus if kind == "pythonfmu" else native_fmus)["LeaderTrajectory"]
    args = dict(guid=None, unzipDirectory=extracted(fmu), modelIdentifier="LeaderTrajectory")
    ref = FMU2Slave(instanceName="ref", **args)
    slaves = [FMU2SlaveCached(instanceName=f"s{i}", **args) for i in range(3)]
    assert slaves[2]._functions["fmi2DoStep"] is slaves[1]._functions["fmi2DoStep"]
    for s in slaves:
        assert s._functions.keys() == ref._functions.keys()
        for name, f in ref._functions.items():
            g = s._functions[name]
            assert (g.argtypes, g.restype, g.argnames) == (f.argtypes, f.restype, f.argnames)
            assert ctypes.cast(g, ctypes.c_void_p).value == ctypes.cast(f, ctypes.c_void_p).value
    for s in [ref] + slaves:
        s.freeLibrary()


def test_runs_from_the_caches_equal_a_first_run(ssp, paper_native_ssp):
    """Set up twice in one process (the second from the caches): the same rows, bit for bit."""
    for path in (ssp, paper_native_ssp):
        a, b = (Simulation(read_system(path), stop_time=0.05).run(progress=False)
                for _ in range(2))
        assert a.data.tobytes() == b.data.tobytes()


def test_set_ups_do_not_grow_sys_path(paper_ssp, paper_native_ssp):
    """pythonfmu's wrapper puts its resources folder on sys.path at every instantiation; the
    runner takes the copies out again, so sys.path grows by the FMU folders new to the process
    at most, not by five entries per set-up."""
    import sys
    for path in (paper_ssp, paper_native_ssp):
        Simulation(read_system(path), stop_time=0.002).run(progress=False)
    before = list(sys.path)
    for _ in range(3):
        for path in (paper_ssp, paper_native_ssp):
            Simulation(read_system(path), stop_time=0.002).run(progress=False)
    assert sys.path == before


@pytest.mark.parametrize("model", ["RobotPlant", "FormationController", "LeaderTrajectory"])
def test_the_wrapper_puts_its_folder_on_sys_path_once(fmus, model):
    """The FMUs' wrapper library itself (plain fmpy as the host, none of the runner's
    handling): five instances of one FMU leave its resources folder on sys.path once."""
    import os
    import sys

    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    from formation_fmu.cosim.host import callbacks, extracted
    folder = extracted(fmus[model])
    resources = os.path.join(folder, "resources")
    guid = read_model_description(fmus[model]).guid
    for i in range(5):
        s = FMU2Slave(guid=guid, unzipDirectory=folder, modelIdentifier=model,
                      instanceName=f"{model}{i}")
        s.instantiate(callbacks=callbacks())
        s.freeInstance()
        s.freeLibrary()
    assert sum(os.path.samefile(p, resources) for p in sys.path if os.path.isdir(p)) == 1


# --- OpenBLAS's idle spin (formation_fmu.OPENBLAS_QUIET, docs/performance.md "Whole processes")

_REPORT = ("import hashlib, os, sys; {before}import formation_fmu; "
           "r = formation_fmu.simulate(sys.argv[1], stop_time=0.2); "
           "print(os.environ.get('OPENBLAS_THREAD_TIMEOUT'), hashlib.sha256(r.tobytes()).hexdigest())")


def _report(ssp, set_by_user=None, numpy_first=False):
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_THREAD_TIMEOUT"}
    if set_by_user is not None:
        env["OPENBLAS_THREAD_TIMEOUT"] = set_by_user
    code = _REPORT.format(before="import numpy; " if numpy_first else "")
    out = subprocess.run([sys.executable, "-c", code, str(ssp)], env=env, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_the_package_shortens_openblass_idle_spin_and_nothing_else(paper_native_ssp):
    """Importing the package sets OPENBLAS_THREAD_TIMEOUT=20 where the user set nothing; a
    user's value (28, OpenBLAS's own default) is kept; a program that imported numpy first is
    left alone (its OpenBLAS has read its environment already); the rows are the same bit for
    bit whatever the value."""
    quiet, spin, numpy_first = (_report(paper_native_ssp), _report(paper_native_ssp, "28"),
                                _report(paper_native_ssp, numpy_first=True))
    assert quiet[0] == "20"
    assert spin[0] == "28"
    assert numpy_first[0] == "None"
    assert quiet[1] == spin[1] == numpy_first[1]

