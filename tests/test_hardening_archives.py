"""Hardening, archives (issue 9): zip bombs and unsafe entries in .fmu and .ssp files.

Every archive is checked before anything of it is read or extracted
(:mod:`formation_fmu.zipsafe`): the runner, ``formation validate`` and the
SSP reader refuse it with a message naming the entry.  The bombs are real:
their deflate streams expand to the size they declare, made cheaply from one
compressed MiB of zeros repeated (each piece ends in a full flush, so pieces
can follow each other).
"""
import re
import shutil
import struct
import zipfile
import zlib

import pytest

from formation_fmu import zipsafe
from formation_fmu.cli import main

MiB = 2**20
#: zlib.crc32 of 2**31 zero bytes (computed once with zlib, 2.5 s).
CRC_2GIB_ZEROS = 1304293916


def _zeros_deflated(size):
    """A raw deflate stream of *size* zero bytes (size a multiple of 1 MiB)."""
    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    piece = c.compress(bytes(MiB)) + c.flush(zlib.Z_FULL_FLUSH)
    return piece * (size // MiB) + b"\x03\x00"       # + an empty final block


def _crc_zeros(size):
    if size == 2**31:
        return CRC_2GIB_ZEROS
    crc = 0
    for _ in range(size // MiB):
        crc = zlib.crc32(bytes(MiB), crc)
    return crc


def write_zip(path, entries):
    """Write a zip by hand: *entries* ``[(name, data)]`` or ``[(name, ("zeros", size))]``.

    Plain data is deflated; ``("zeros", size)`` is a bomb entry of *size* zero
    bytes; ``("declared", size)`` is a stored entry that declares *size*
    bytes and holds none (a forged central directory).
    """
    local, central, offset = [], [], 0
    for name, data in entries:
        raw = name.encode()
        if isinstance(data, tuple):
            kind, size = data
            if kind == "zeros":
                method, comp, crc = 8, _zeros_deflated(size), _crc_zeros(size)
            else:
                method, comp, crc = 0, b"", 0
        else:
            c = zlib.compressobj(9, zlib.DEFLATED, -15)
            method, comp, crc, size = 8, c.compress(data) + c.flush(), zlib.crc32(data), len(data)
        csize = len(comp) if method == 8 or not isinstance(data, tuple) else size
        head = struct.pack("<4sHHHHHIIIHH", b"PK\x03\x04", 20, 0, method, 0, 0x21,
                           crc, csize, size, len(raw), 0)
        local.append(head + raw + comp)
        central.append(struct.pack("<4sHHHHHHIIIHHHHHII", b"PK\x01\x02", 0x314, 20, 0, method,
                                   0, 0x21, crc, csize, size, len(raw), 0, 0, 0, 0,
                                   0o644 << 16, offset) + raw)
        offset += len(local[-1])
    cd = b"".join(central)
    end = struct.pack("<4sHHHHIIH", b"PK\x05\x06", 0, 0, len(entries), len(entries), len(cd),
                      offset, 0)
    path.write_bytes(b"".join(local) + cd + end)
    return path


@pytest.fixture(scope="module")
def model_description(fmus):
    with zipfile.ZipFile(fmus["RobotPlant"]) as z:
        return z.read("modelDescription.xml")


def test_the_bomb_is_real(tmp_path):
    p = write_zip(tmp_path / "b.zip", [("a.txt", b"hello"), ("zeros", ("zeros", 8 * MiB))])
    with zipfile.ZipFile(p) as z:
        assert z.read("a.txt") == b"hello"
        assert z.read("zeros") == bytes(8 * MiB)      # the CRC fits too
        assert z.getinfo("zeros").compress_size < 16 * 1024


#: name -> (entries besides modelDescription.xml, regular expression of the message, {fmu})
FMU_BOMBS = {
    "2 GiB entry": ([("binaries/linux64/RobotPlant.so", ("zeros", 2**31))],
                    r"{fmu}!/binaries/linux64/RobotPlant.so: 2147483648 bytes uncompressed "
                    r"\(more than 1073741824\); refusing to extract"),
    "ratio": ([("resources/table.bin", ("zeros", 64 * MiB))],
              r"{fmu}!/resources/table.bin: 67108864 bytes compressed to [0-9]+ \(ratio "
              r"[0-9]{{3,4}}, more than 200\): a zip bomb\? refusing to extract"),
    "declared": ([("resources/a.bin", ("declared", 600 * MiB)),
                  ("resources/b.bin", ("declared", 600 * MiB))],
                 r"{fmu}: would extract to 12583[0-9]{{5}} bytes \(more than 1073741824; "
                 r"largest entry 'resources/a.bin', 629145600 bytes\)"),
    "entries": ([(f"resources/{i}.txt", b"") for i in range(10_001)],
                r"{fmu}: 10002 entries \(more than 10000\)"),
    "zip slip": ([("../outside.txt", b"x")],
                 r"{fmu}: entry '\.\./outside.txt' would escape the extraction folder"),
    "twice": ([("resources/a.txt", b"x"), ("resources/a.txt", b"y")],
              r"{fmu}: entry 'resources/a.txt' appears twice \(an ambiguous archive\)"),
}


@pytest.fixture(params=FMU_BOMBS)
def bomb_fmu(request, model_description, tmp_path):
    entries, message = FMU_BOMBS[request.param]
    fmu = write_zip(tmp_path / "RobotPlant.fmu",
                    [("modelDescription.xml", model_description)] + entries)
    return fmu, message.format(fmu=re.escape(str(fmu)))


def test_validate_reports_a_bomb_fmu(bomb_fmu, capsys):
    fmu, message = bomb_fmu
    assert main(["validate", str(fmu)]) == 1
    out = capsys.readouterr().out
    assert f"{fmu}: 1 problem(s)" in out and re.search(message, out)


def test_the_runner_refuses_a_bomb_fmu(bomb_fmu):
    from formation_fmu.cosim.errors import SetupError
    from formation_fmu.cosim.instances import Unit
    fmu, message = bomb_fmu
    with pytest.raises(SetupError) as err:
        Unit(fmu)
    assert re.search(message, str(err.value))


def test_the_shared_extraction_refuses_a_bomb_fmu(bomb_fmu, tmp_path):
    from formation_fmu.cosim.host import extracted
    fmu, message = bomb_fmu
    with pytest.raises(zipsafe.ArchiveError) as err:
        extracted(fmu)
    assert re.search(message, str(err.value))
    assert not (tmp_path / "outside.txt").exists()


def test_a_budget_bounds_nested_archives_together(model_description, tmp_path):
    fmu = write_zip(tmp_path / "A.fmu", [("modelDescription.xml", model_description),
                                         ("resources/a.bin", ("declared", 600 * MiB))])
    budget = zipsafe.Budget()
    budget.take(500 * MiB, "outer.ssp")
    with pytest.raises(zipsafe.ArchiveError, match=r"A\.fmu: extracting it would bring the "
                       r"total to 1153[0-9]* bytes with the archive it is in"):
        zipsafe.check_file(fmu, budget=budget)
    assert zipsafe.check_file(fmu) > 600 * MiB        # alone it is within the bounds


def test_small_entries_may_compress_well(tmp_path):
    p = write_zip(tmp_path / "ok.fmu", [("modelDescription.xml", b" " * MiB)])
    with zipfile.ZipFile(p) as z:
        assert z.getinfo("modelDescription.xml").compress_size * 200 < MiB
    assert zipsafe.check_file(p) == MiB


# -- the .ssp and the FMUs inside it ----------------------------------------------------------
def repack(src, dst, change):
    """Copy the archive *src* to *dst*; *change*: ``{entry: bytes, or None to leave it out}``."""
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zo:
        for info in zi.infolist():
            if info.filename in change:
                if change[info.filename] is not None:
                    zo.writestr(info.filename, change[info.filename])
            else:
                zo.writestr(info.filename, zi.read(info))
        for name, data in change.items():
            if data is not None and name not in zi.namelist():
                zo.writestr(name, data)
    return dst


def _ssd(ssp):
    with zipfile.ZipFile(ssp) as z:
        return z.read("SystemStructure.ssd").decode()


def _validate_and_run(ssp, tmp_path, capsys):
    """``formation validate`` and ``formation run`` of *ssp*: (validate's output, run's stderr)."""
    assert main(["validate", str(ssp)]) == 1
    out = capsys.readouterr().out
    assert main(["run", str(ssp), "--no-progress", "--stop-time", "0.002",
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert "/formation_ssp_" not in out + err          # no temporary extraction folder
    return out, err


def test_a_bomb_in_the_ssp_is_refused_before_extraction(paper_ssp, tmp_path, capsys):
    ssp = tmp_path / "bomb.ssp"
    with zipfile.ZipFile(paper_ssp) as z:
        entries = [(i.filename, z.read(i)) for i in z.infolist()]
    write_zip(ssp, entries + [("resources/big.bin", ("zeros", 2**31))])
    assert ssp.stat().st_size < 5 * MiB
    out, err = _validate_and_run(ssp, tmp_path, capsys)
    message = (f"{ssp}!/resources/big.bin: 2147483648 bytes uncompressed (more than "
               "1073741824); refusing to extract")
    assert message in out and message in err


def test_a_bomb_fmu_nested_in_the_ssp_is_refused(paper_ssp, model_description, tmp_path,
                                                 capsys):
    inner = write_zip(tmp_path / "RobotPlant.fmu", [
        ("modelDescription.xml", model_description),
        ("binaries/linux64/RobotPlant.so", ("zeros", 64 * MiB))])
    ssp = repack(paper_ssp, tmp_path / "nested.ssp",
                 {"resources/RobotPlant.fmu": inner.read_bytes()})
    out, err = _validate_and_run(ssp, tmp_path, capsys)
    where = f"{ssp}!/resources/RobotPlant.fmu!/binaries/linux64/RobotPlant.so: 67108864 bytes"
    assert where in out and where in err and "a zip bomb?" in err


def test_nested_fmus_share_the_archive_budget(paper_ssp, model_description, tmp_path,
                                              monkeypatch):
    from formation_fmu.ssp import SSPError, read_system
    # 3 FMUs of 0.6 MiB each in an archive of 2.1 MiB: within 3 MiB alone, not together
    monkeypatch.setattr(zipsafe, "MAX_BYTES", 3 * MiB)
    with pytest.raises(SSPError) as err:
        read_system(paper_ssp)
    assert "with the archive it is in" in str(err.value)
    assert f"{paper_ssp}!/resources/" in str(err.value)


@pytest.mark.parametrize("source", ["{fmu}", "file://{fmu}", "file:{fmu}"])
def test_a_component_source_outside_the_archive_is_refused(paper_ssp, fmus, tmp_path, capsys,
                                                           source):
    source = source.format(fmu=fmus["LeaderTrajectory"])
    ssd = _ssd(paper_ssp).replace('source="resources/LeaderTrajectory.fmu"',
                                  f'source="{source}"')
    ssp = repack(paper_ssp, tmp_path / "outside.ssp", {"SystemStructure.ssd": ssd.encode()})
    out, err = _validate_and_run(ssp, tmp_path, capsys)
    message = f"Component 'leader': source {source!r} points outside the archive"
    assert message in out and message in err


def test_an_ssp_without_its_fmu_is_refused(paper_ssp, fmus, tmp_path, capsys, monkeypatch):
    # build/fmus of the working directory holds the FMU: an archive must not use it
    (tmp_path / "build" / "fmus").mkdir(parents=True)
    shutil.copy(fmus["LeaderTrajectory"], tmp_path / "build" / "fmus")
    monkeypatch.chdir(tmp_path)
    ssp = repack(paper_ssp, tmp_path / "lacking.ssp", {"resources/LeaderTrajectory.fmu": None})
    out, err = _validate_and_run(ssp, tmp_path, capsys)
    message = (f"Component 'leader': FMU 'resources/LeaderTrajectory.fmu' is not in the archive "
               f"({ssp}!/resources/LeaderTrajectory.fmu)")
    assert message in out and message in err


def test_messages_name_the_fmu_inside_the_archive(paper_ssp, fmus, tmp_path, capsys):
    # an FMU without its binary: the reader accepts it, the runner cannot load it
    broken = tmp_path / "RobotPlant.fmu"
    with zipfile.ZipFile(fmus["RobotPlant"]) as zi, zipfile.ZipFile(broken, "w") as zo:
        for info in zi.infolist():
            if not info.filename.startswith("binaries/"):
                zo.writestr(info, zi.read(info))
    ssp = repack(paper_ssp, tmp_path / "nobinary.ssp",
                 {"resources/RobotPlant.fmu": broken.read_bytes()})
    assert main(["run", str(ssp), "--no-progress", "--stop-time", "0.002",
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{ssp}!/resources/RobotPlant.fmu: cannot load the FMU's binary" in err
    assert "/formation_ssp_" not in err


def test_messages_about_a_corrupt_nested_fmu_name_it_inside_the_archive(paper_ssp, fmus,
                                                                       tmp_path, capsys):
    data = fmus["RobotPlant"].read_bytes()
    ssp = repack(paper_ssp, tmp_path / "corrupt.ssp",
                 {"resources/RobotPlant.fmu": data[:len(data) // 2]})
    out, err = _validate_and_run(ssp, tmp_path, capsys)
    message = f"{ssp}!/resources/RobotPlant.fmu: not a zip archive"
    assert message in out and message in err


def test_a_folder_without_its_fmus_says_which_it_uses(fmus, tmp_path, capsys, monkeypatch):
    from pathlib import Path
    (tmp_path / "build" / "fmus").mkdir(parents=True)
    for p in fmus.values():
        shutil.copy(p, tmp_path / "build" / "fmus")
    shutil.copytree(Path(__file__).resolve().parents[1] / "ssp", tmp_path / "ssp")
    monkeypatch.chdir(tmp_path)
    notes = [f"note: FMU 'resources/{m}.fmu' is not in ssp; using build/fmus/{m}.fmu"
             for m in ("LeaderTrajectory", "RobotPlant", "FormationController")]
    assert main(["validate", "ssp"]) == 0
    assert capsys.readouterr().out.splitlines() == notes + ["ssp: no problems"]
    assert main(["run", "ssp", "--no-progress", "--stop-time", "0.002", "--out", "out"]) == 0
    assert capsys.readouterr().out.splitlines()[:3] == notes


# -- what the external-tool adapters hand to libcosim and ecos (they extract without bounds) --
def test_the_external_adapters_check_the_archive_and_its_fmus(paper_ssp, model_description,
                                                              tmp_path):
    from formation_fmu.external.common import ExternalToolError, summary
    assert summary(paper_ssp).step_size == 0.001
    with zipfile.ZipFile(paper_ssp) as z:
        entries = [(i.filename, z.read(i)) for i in z.infolist()]
    bomb = write_zip(tmp_path / "bomb.ssp", entries + [("resources/big.bin", ("zeros", 2**31))])
    with pytest.raises(ExternalToolError, match=re.escape(f"{bomb}!/resources/big.bin: "
                                                          "2147483648 bytes uncompressed")):
        summary(bomb)
    inner = write_zip(tmp_path / "RobotPlant.fmu", [
        ("modelDescription.xml", model_description),
        ("binaries/linux64/RobotPlant.so", ("zeros", 64 * MiB))])
    nested = repack(paper_ssp, tmp_path / "nested.ssp",
                    {"resources/RobotPlant.fmu": inner.read_bytes()})
    with pytest.raises(ExternalToolError, match=re.escape(
            f"{nested}!/resources/RobotPlant.fmu!/binaries/linux64/RobotPlant.so: ")):
        summary(nested)


def test_the_external_adapters_keep_binding_sources_in_the_folder(tmp_path):
    from pathlib import Path

    from formation_fmu.external.common import ExternalToolError, summary
    d = tmp_path / "ssp"
    shutil.copytree(Path(__file__).resolve().parents[1] / "ssp", d)
    shutil.copy(d / "leader.ssv", tmp_path / "outside.ssv")
    ssd = d / "SystemStructure.ssd"
    ssd.write_text(ssd.read_text().replace('source="leader.ssv"', 'source="../outside.ssv"'))
    with pytest.raises(ExternalToolError, match=r"'\.\./outside\.ssv' points outside the folder"):
        summary(d)


def test_a_zip_with_its_first_byte_cut_is_a_corrupt_archive_not_an_oserror(tmp_path):
    # found by tests/test_hardening_fuzz.py: the header offset points before the file
    good = write_zip(tmp_path / "good.zip", [("a.txt", b"hello" * 100)])
    bad = tmp_path / "bad.zip"
    bad.write_bytes(good.read_bytes()[1:])
    with pytest.raises(zipsafe.ArchiveError, match=re.escape(f"{bad}!/a.txt: corrupt entry")):
        zipsafe.extract(bad, tmp_path / "out")
    with pytest.raises(zipsafe.ArchiveError, match=re.escape(f"{bad}!/a.txt: corrupt entry")):
        zipsafe.read(bad, "a.txt")
