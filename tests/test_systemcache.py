"""An .ssp archive's System from the disk cache (formation_fmu.ssp.systemcache, issue 21): what a
later process takes instead of parsing the archive's XML is what the reader gives, for that
archive only, and only after a reading without a problem."""
import dataclasses
import os
import pickle
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from formation_fmu import diskcache, zipsafe
from formation_fmu.ssp import SSPError, systemcache
from formation_fmu.ssp.reader import read_system

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    monkeypatch.setenv("FORMATION_CACHE_DIR", str(folder))
    return folder


def _entries(folder):
    return sorted(p.name for p in folder.glob(f"{systemcache.KIND}-*.pickle"))


def _seen(system):
    """Everything the runner takes from a System, the extraction's folder named WD."""
    wd = system.workdir.name
    data = dataclasses.asdict(dataclasses.replace(system, workdir=None))
    return repr(data).replace(wd, "WD")


def _parse_only(monkeypatch):
    """Make systemcache.load find nothing: the reader parses (as without the cache)."""
    monkeypatch.setattr(systemcache, "load", lambda *a: None)


def test_a_second_reading_is_the_first_from_the_cache(paper_native_ssp, tmp_path, cache,
                                                      monkeypatch):
    ssp = Path(shutil.copy(paper_native_ssp, tmp_path / "paper-native.ssp"))
    first = read_system(ssp)
    assert len(_entries(cache)) == 1
    again = read_system(ssp)
    assert again.workdir is not first.workdir        # extracted again, into its own folder
    assert _seen(again) == _seen(first)
    for c in again.components.values():
        assert c.fmu.is_file() and Path(again.workdir.name) in c.fmu.parents
    # formation run's reading (an FMU search, which an archive does not use): the same entry
    assert _seen(read_system(ssp, fmu_search=(tmp_path / "fmus",))) == _seen(first)
    assert len(_entries(cache)) == 1
    # read by another name: the messages name that one
    other = Path(shutil.copy(ssp, tmp_path / "other.ssp"))
    named = read_system(other)
    assert named.components["follower1"].fmu_display == f"{other}!/resources/RobotPlant.fmu"
    with monkeypatch.context() as m:
        _parse_only(m)
        assert _seen(read_system(other)) == _seen(named)


def test_a_later_process_parses_no_xml_and_gets_the_same_system(paper_native_ssp, tmp_path):
    """Two fresh processes on one cache folder: the second imports no lxml, and both give the
    same System (the extraction's folder aside)."""
    code = ("import dataclasses, sys; from formation_fmu.ssp.reader import read_system; "
            "s = read_system(sys.argv[1]); wd = s.workdir.name; "
            "print('lxml' in sys.modules); "
            "print(repr(dataclasses.asdict(dataclasses.replace(s, workdir=None))).replace(wd, 'WD'))")

    def run():
        out = subprocess.run([sys.executable, "-c", code, str(paper_native_ssp)],
                             env=dict(os.environ, FORMATION_CACHE_DIR=str(tmp_path / "c")),
                             capture_output=True, text=True, timeout=300, cwd=ROOT)
        assert out.returncode == 0, out.stderr
        lxml, system = out.stdout.splitlines()
        return lxml, system
    first, second = run(), run()
    assert first[0] == "True" and second[0] == "False"
    assert second[1] == first[1]


def test_an_archive_with_a_byte_changed_is_read_again(paper_native_ssp, tmp_path, cache,
                                                      monkeypatch):
    ssp = Path(shutil.copy(paper_native_ssp, tmp_path / "a.ssp"))
    read_system(ssp)
    changed = tmp_path / "b.ssp"
    with zipfile.ZipFile(ssp) as src, zipfile.ZipFile(changed, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "SystemStructure.ssd":
                data = data.replace(b'stopTime="20.0"', b'stopTime="7.0"')
                assert b'stopTime="7.0"' in data
            dst.writestr(info, data)
    got = read_system(changed)
    assert got.experiment.stop_time == 7.0
    assert len(_entries(cache)) == 2
    with monkeypatch.context() as m:
        _parse_only(m)
        assert _seen(read_system(changed)) == _seen(got)


def test_a_failed_reading_is_not_kept(paper_native_ssp, tmp_path, cache):
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(paper_native_ssp) as src, zipfile.ZipFile(bad, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "SystemStructure.ssd":
                data = data.replace(b'Connector name="x0"', b'Connector name="x_nope"', 1)
            dst.writestr(info, data)
    for _ in range(2):                              # the second reading fails the same way
        with pytest.raises(SSPError, match="x_nope"):
            read_system(bad)
    assert _entries(cache) == []


def test_the_fmus_checked_or_not_are_two_entries(paper_native_ssp, tmp_path, cache):
    ssp = Path(shutil.copy(paper_native_ssp, tmp_path / "p.ssp"))
    checked = read_system(ssp)
    unchecked = read_system(ssp, check_fmus=False)
    assert len(_entries(cache)) == 2
    assert checked.components["follower1"].model == "RobotPlant"
    assert _seen(read_system(ssp, check_fmus=False)) == _seen(unchecked)
    assert _seen(read_system(ssp)) == _seen(checked)


@pytest.mark.parametrize("rel", ["../../etc/passwd", "/etc/passwd"])
def test_an_entry_naming_a_file_outside_the_archive_is_not_used(paper_native_ssp, tmp_path,
                                                                cache, rel):
    ssp = Path(shutil.copy(paper_native_ssp, tmp_path / "p.ssp"))
    first = read_system(ssp)
    (entry,) = cache.glob(f"{systemcache.KIND}-*.pickle")
    data = entry.read_bytes()
    assert data.startswith(diskcache._MAGIC)
    header, payload = pickle.loads(data[len(diskcache._MAGIC):])
    payload["components"] = [(c[0], c[1], rel, *c[3:]) for c in payload["components"]]
    entry.write_bytes(diskcache._MAGIC + pickle.dumps((header, payload)))
    again = read_system(ssp)                        # read from the archive instead
    assert _seen(again) == _seen(first)
    assert all(Path(again.workdir.name) in c.fmu.parents for c in again.components.values())


def test_a_folder_or_an_ssd_is_not_kept(tmp_path, cache, paper_native_ssp):
    folder = tmp_path / "sys"
    with zipfile.ZipFile(paper_native_ssp) as z:
        z.extractall(folder)
    read_system(folder)
    read_system(folder / "SystemStructure.ssd")
    assert _entries(cache) == []


def test_the_archive_budget_holds_for_a_system_from_the_cache(paper_ssp, tmp_path, cache,
                                                              monkeypatch):
    """The FMUs of a System from the cache take their sizes of the archive's budget as the
    reader's check of them does: under a smaller limit the reading fails as a first one does
    (3 FMUs of 0.6 MiB in an archive of 2.1 MiB, 3 MiB in all: tests/test_hardening_archives.py)."""
    ssp = Path(shutil.copy(paper_ssp, tmp_path / "paper.ssp"))
    read_system(ssp)
    assert len(_entries(cache)) == 1
    monkeypatch.setattr(zipsafe, "MAX_BYTES", 3 * 2**20)
    with pytest.raises(SSPError) as from_cache:
        read_system(ssp)
    with monkeypatch.context() as m:
        _parse_only(m)
        with pytest.raises(SSPError) as parsed:
            read_system(ssp)
    assert "with the archive it is in" in str(from_cache.value)
    assert str(from_cache.value) == str(parsed.value)
