"""The model-description cache on disk (issue 21): keyed by the file's bytes, ignored when bad,
bounded, the user's own; what it serves is what a first reading gives.

Each test has its own cache folder (``FORMATION_CACHE_DIR``) and clears the in-process
caches of set-up, so that what a later process would do (read the disk, not the file)
happens in the test.
"""
import hashlib
import os
import pickle
import shutil
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import pytest

from formation_fmu import diskcache, zipsafe
from formation_fmu.cosim import instances
from formation_fmu.cosim.errors import SetupError
from formation_fmu.cosim.instances import Unit
from formation_fmu.ssp import fmu_files, safexml, source
from formation_fmu.ssp.reader import read_system

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh cache folder; the in-process caches emptied; fmpy's reader counted."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("FORMATION_CACHE_DIR", str(folder))
    calls = []
    real = fmpy.read_model_description

    def counted(*args, **kwargs):
        calls.append(args[0])
        return real(*args, **kwargs)
    monkeypatch.setattr(fmpy, "read_model_description", counted)

    def new_process():
        """Forget what this process read (as a new process would)."""
        monkeypatch.setattr(instances, "_READ", {})
        monkeypatch.setattr(fmu_files, "_CHECKED", {})
        monkeypatch.setattr(safexml, "_SAFE", set())
        monkeypatch.setattr(safexml, "_VALID", set())
    new_process()
    return folder, calls, new_process


def _summary(md):
    return (md.guid, md.fmiVersion, md.coSimulation.modelIdentifier,
            [(v.name, v.valueReference, v.causality, v.variability, v.type, v.start, v.initial)
             for v in md.modelVariables])


def test_a_second_process_reads_the_disk_not_the_file(fmus, tmp_path, cache):
    folder, calls, new_process = cache
    fmu = Path(shutil.copy(fmus["RobotPlant"], tmp_path / "RobotPlant.fmu"))
    first = Unit(fmu)
    assert len(calls) == 1
    key = zipsafe.digest(fmu)
    assert (folder / f"unit-{key}.pickle").is_file()
    assert stat.S_IMODE(os.stat(folder).st_mode) == 0o700
    new_process()
    again = Unit(fmu)
    assert len(calls) == 1                       # not read again
    assert again.md is not first.md
    assert _summary(again.md) == _summary(first.md)
    assert again.feedthrough == first.feedthrough
    assert again.variables.keys() == first.variables.keys()


def test_a_changed_byte_is_read_again(fmus, tmp_path, cache):
    folder, calls, new_process = cache
    fmu = Path(shutil.copy(fmus["LeaderTrajectory"], tmp_path / "LeaderTrajectory.fmu"))
    Unit(fmu)
    with zipfile.ZipFile(fmu) as z:
        members = [(i, z.read(i)) for i in z.infolist()]
    with zipfile.ZipFile(fmu, "w") as z:        # same path, FMI 1.0 declared: refused
        for info, data in members:
            if info.filename == "modelDescription.xml":
                data = data.replace(b'fmiVersion="2.0"', b'fmiVersion="1.0"', 1)
            z.writestr(info, data)
    new_process()
    with pytest.raises(SetupError, match="Failed to validate modelDescription.xml"):
        Unit(fmu)
    assert len(calls) == 2
    assert len(list(folder.glob("unit-*.pickle"))) == 1      # failures are not kept


@pytest.mark.parametrize("bad", ["garbage", "truncated", "foreign global", "other version"])
def test_a_corrupt_entry_is_ignored_and_replaced(fmus, tmp_path, cache, bad):
    folder, calls, new_process = cache
    fmu = Path(shutil.copy(fmus["RobotPlant"], tmp_path / "RobotPlant.fmu"))
    first = Unit(fmu)
    entry = folder / f"unit-{zipsafe.digest(fmu)}.pickle"
    good = entry.read_bytes()
    marker = tmp_path / "executed"
    if bad == "garbage":
        entry.write_bytes(b"\x00" * 100)
    elif bad == "truncated":
        entry.write_bytes(good[:len(good) // 2])
    elif bad == "foreign global":               # a pickle that would run a command
        class Evil:
            def __reduce__(self):
                return (os.system, (f"touch {marker}",))
        entry.write_bytes(diskcache._MAGIC + pickle.dumps(((None,), Evil())))
    else:
        header, payload = pickle.loads(good[len(diskcache._MAGIC):])
        entry.write_bytes(diskcache._MAGIC + pickle.dumps(((header[0] + 1,) + header[1:],
                                                           payload)))
    new_process()
    again = Unit(fmu)
    assert not marker.exists()
    assert len(calls) == 2                       # read from the file again
    assert _summary(again.md) == _summary(first.md)
    new_process()
    Unit(fmu)                                    # the entry was written anew
    assert len(calls) == 2


def test_the_reader_uses_the_disk_and_charges_the_budget(paper_native_ssp, tmp_path, cache):
    folder, calls, new_process = cache
    ssp = Path(shutil.copy(paper_native_ssp, tmp_path / "paper-native.ssp"))
    first = read_system(ssp)
    n = len(calls)
    assert n >= 3                                 # the reader's and the runner's
    assert {p.name.split("-")[0] for p in folder.iterdir()} >= {"reader", "xml"}
    new_process()
    again = read_system(ssp)
    assert len(calls) == n

    def seen(system):
        return ({n: (c.source, c.connectors, c.parameters, c.model, c.fmu_display, c.fmu_digest)
                 for n, c in system.components.items()}, system.connections, system.experiment)
    assert seen(again) == seen(first)
    assert len(seen(first)[0]) == 5
    charged = []
    for _ in range(2):                           # from the file, then from the disk
        new_process()
        if charged:
            assert (folder / f"reader-{first.components['follower1'].fmu_digest}.pickle").is_file()
        src = source.open_source(ssp)
        try:
            before = src.budget.used
            md, _ = fmu_files.model_description(src.base / "resources" / "RobotPlant.fmu",
                                                "robot", lambda *a: pytest.fail(str(a)), {}, src)
            charged.append(src.budget.used - before)
        finally:
            src.archive.cleanup()
    assert charged[0] == charged[1] > 0


def test_the_folder_is_bounded(tmp_path, monkeypatch):
    monkeypatch.setenv("FORMATION_CACHE_DIR", str(tmp_path / "c"))
    monkeypatch.setattr(diskcache, "MAX_ENTRIES", 3)
    keys = [hashlib.sha256(bytes([i])).hexdigest() for i in range(5)]
    for i, k in enumerate(keys):
        diskcache.store("xml", k, True)
        os.utime(tmp_path / "c" / f"xml-{k}.pickle", ns=(10**18 + i, 10**18 + i))
    diskcache.load("xml", keys[2])               # used: now the most recent
    diskcache.store("xml", keys[0], True)        # 4 entries: the least recently used goes
    left = sorted(p.name[4:-7] for p in (tmp_path / "c").glob("*.pickle"))
    assert len(left) == 3 and keys[2] in left and keys[0] in left and keys[1] not in left
    assert diskcache.load("xml", keys[1]) is None
    diskcache.store("xml", "0" * 64, b"x" * (diskcache.MAX_ENTRY_BYTES + 1))
    assert diskcache.load("xml", "0" * 64) is None   # too large: not written


def test_a_folder_others_may_write_is_not_used(tmp_path, monkeypatch):
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    monkeypatch.setenv("FORMATION_CACHE_DIR", str(shared))
    assert diskcache.folder() is None
    diskcache.store("xml", "a" * 64, True)
    assert list(shared.iterdir()) == []
    link = tmp_path / "link"
    real = tmp_path / "real"
    real.mkdir(mode=0o700)
    link.symlink_to(real)
    monkeypatch.setenv("FORMATION_CACHE_DIR", str(link))
    assert diskcache.folder() is None
    for off in ("off", ""):
        monkeypatch.setenv("FORMATION_CACHE_DIR", off)
        assert diskcache.folder() is None


@pytest.mark.skipif(os.geteuid() != 0, reason="chown to another user needs root")
def test_an_entry_of_another_user_is_ignored(tmp_path, monkeypatch):
    monkeypatch.setenv("FORMATION_CACHE_DIR", str(tmp_path / "c"))
    diskcache.store("xml", "b" * 64, True)
    assert diskcache.load("xml", "b" * 64) is True
    os.chown(tmp_path / "c" / f"xml-{'b' * 64}.pickle", 65534, 65534)
    assert diskcache.load("xml", "b" * 64) is None


def test_runs_of_two_processes_equal_a_run_without_the_cache(paper_native_ssp, tmp_path):
    """The rows of a process that read everything from the disk cache, of the one that
    filled it and of one without any cache: bit for bit the same."""
    code = ("import hashlib, sys; from formation_fmu.cosim import simulate; "
            "r = simulate(sys.argv[1], stop_time=0.5); "
            "print(hashlib.sha256(r.data.tobytes()).hexdigest())")

    def run(cache_dir):
        env = dict(os.environ, FORMATION_CACHE_DIR=str(cache_dir))
        out = subprocess.run([sys.executable, "-c", code, str(paper_native_ssp)], env=env,
                             capture_output=True, text=True, timeout=300, cwd=ROOT)
        assert out.returncode == 0, out.stderr
        return out.stdout.split()[-1]
    filled, served, none = run(tmp_path / "c"), run(tmp_path / "c"), run("off")
    assert len(list((tmp_path / "c").glob("unit-*.pickle"))) == 3
    assert filled == served == none
