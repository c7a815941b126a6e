"""``formation validate``: FMUs and SSP systems checked from the command line."""
import shutil
import subprocess
import sys


def formation(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "formation_fmu.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=300)


def test_valid_fmus_and_system_report_no_problems(fmus, paper_ssp, ssp_folder):
    proc = formation("validate", *fmus.values(), paper_ssp, ssp_folder)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.count("no problems") == 5


def test_a_wrong_parameter_name_is_reported_with_file_line_and_name(ssp_folder, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(ssp_folder, bad)
    ssv = bad / "controller1.ssv"
    ssv.write_text(ssv.read_text().replace('name="k1"', 'name="k9"'))
    proc = formation("validate", bad)
    assert proc.returncode == 1
    assert "1 problem(s)" in proc.stdout
    assert "controller1.ssv:" in proc.stdout and "'k9'" in proc.stdout
    assert "Traceback" not in proc.stderr


def test_a_missing_path_exits_2(tmp_path):
    proc = formation("validate", tmp_path / "nope.ssp")
    assert proc.returncode == 2 and "nope.ssp: no such file" in proc.stderr


def test_build_writes_fmus_and_the_archive(tmp_path):
    proc = formation("build", "--out", tmp_path / "b")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in (tmp_path / "b" / "fmus").iterdir()) == [
        "FormationController.fmu", "LeaderTrajectory.fmu", "RobotPlant.fmu"]
    assert (tmp_path / "b" / "ssp" / "paper.ssp").is_file()
