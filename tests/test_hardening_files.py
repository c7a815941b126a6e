"""Hardening, files and disks (issue 9): files that are not what their name says, folders
that cannot be written.  Every case is one line on stderr or one problem, never a traceback."""
import os
import zipfile
from pathlib import Path

import pytest

from formation_fmu.cli import main


@pytest.fixture
def unwritable(tmp_path):
    """A folder in which no file can be created.

    A read-only folder stops everyone but root, who writes anywhere (the tests
    run as root on CI): then /sys, where not even root can create a file.
    """
    if os.geteuid() != 0:
        d = tmp_path / "read-only"
        d.mkdir()
        d.chmod(0o555)
    else:
        d = Path("/sys")
    with pytest.raises(OSError):         # the folder really refuses
        (d / "probe").write_bytes(b"")
    yield d
    if d != Path("/sys"):
        d.chmod(0o755)


# -- item 10: formation validate on a file that is not an FMU ---------------------------------
def _truncated(fmus, tmp_path):
    data = fmus["RobotPlant"].read_bytes()
    p = tmp_path / "truncated.fmu"
    p.write_bytes(data[:len(data) // 2])
    return p


def _bad_crc(fmus, tmp_path):
    p = tmp_path / "badcrc.fmu"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_STORED) as z:
        z.writestr("modelDescription.xml", b"<fmiModelDescription fmiVersion='2.0'/>" * 10)
    data = bytearray(p.read_bytes())
    i = data.find(b"<fmiModel")
    data[i + 5] ^= 0x20                  # one bit of the stored entry: its CRC no longer fits
    p.write_bytes(bytes(data))
    return p


CASES = {
    "junk": (lambda fmus, d: _write(d / "junk.fmu", b"junk\n"), "{path}: not a zip archive"),
    "empty": (lambda fmus, d: _write(d / "empty.fmu", b""), "{path}: not a zip archive"),
    "truncated": (_truncated, "{path}: not a zip archive"),
    "bad CRC": (_bad_crc, "Bad CRC-32 for file 'modelDescription.xml'"),
}


def _write(path, data):
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("case", CASES)
def test_validate_a_file_that_is_no_fmu(case, fmus, tmp_path, capsys):
    make, message = CASES[case]
    path = make(fmus, tmp_path)
    assert main(["validate", str(path)]) == 1
    out = capsys.readouterr().out
    assert f"{path}: 1 problem(s)" in out
    assert message.format(path=path) in out


def test_validate_goes_on_after_a_bad_fmu(fmus, tmp_path, capsys):
    junk = _write(tmp_path / "junk.fmu", b"PK\x03\x04 not really")
    assert main(["validate", str(junk), str(fmus["RobotPlant"])]) == 1
    out = capsys.readouterr().out
    assert f"{junk}: 1 problem(s)" in out and f"{fmus['RobotPlant']}: no problems" in out


# -- item 11: output folders that cannot be written -------------------------------------------
@pytest.mark.parametrize("sub", ["", "new"])
def test_write_ssp_into_an_unwritable_folder(unwritable, sub, capsys):
    target = unwritable / sub if sub else unwritable
    assert main(["write-ssp", str(target)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("formation write-ssp: cannot write the SSP files: ")
    assert str(unwritable) in err and "\n" not in err and "Traceback" not in err


def test_write_ssp_onto_a_file(tmp_path, capsys):
    (tmp_path / "afile").write_text("")
    assert main(["write-ssp", str(tmp_path / "afile" / "ssp")]) == 2
    err = capsys.readouterr().err
    assert f"{tmp_path / 'afile' / 'ssp'}: Not a directory" in err


def test_export_container_into_an_existing_folder(paper_ssp, tmp_path, capsys):
    assert main(["export-container", str(paper_ssp), "--out", str(tmp_path)]) == 2
    assert f"--out {tmp_path} is a folder" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("sub", ["FormationSystem.fmu", "new/FormationSystem.fmu"])
def test_export_container_to_an_unwritable_path(paper_ssp, unwritable, sub, capsys):
    out = unwritable / sub
    assert main(["export-container", str(paper_ssp), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("formation export-container: cannot write the container: ")
    assert str(unwritable) in err and "\n" not in err and ".part" not in err


# -- item 13: names that need quoting in the CSV header -------------------------------------
def test_a_component_named_with_a_comma_gives_a_readable_csv(ssp_folder, tmp_path, capsys):
    import csv
    import shutil
    system = tmp_path / "system"
    shutil.copytree(ssp_folder, system)
    ssd = system / "SystemStructure.ssd"
    ssd.write_text(ssd.read_text().replace('="leader"', '="lead,er"'))
    out = tmp_path / "out"
    assert main(["run", str(system), "--stop-time", "0.005", "--no-progress",
                 "--out", str(out)]) == 0
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0][:3] == ["time", "lead,er.x", "lead,er.y"]
    assert {len(r) for r in rows} == {len(rows[0])} and len(rows) == 1 + 6       # header, t = 0 .. 5 ms


def test_run_into_an_unwritable_folder(paper_ssp, unwritable, capsys):
    out = unwritable / "results"
    assert main(["run", str(paper_ssp), "--stop-time", "0.002", "--no-progress",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"formation run: {out}") and "[Errno" not in err and "\n" not in err
