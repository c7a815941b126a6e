"""The main job ``formation run paper`` and the ``formation run`` command line."""
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation_fmu.core.formation import formation_measures
from formation_fmu.analysis.metrics import settling_time

ROOT = Path(__file__).resolve().parents[1]


def _formation(cwd, *args):
    return subprocess.run([sys.executable, "-m", "formation_fmu.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory, fmu_dir):
    """`formation run paper` in a fresh folder whose build/fmus holds the session's FMUs."""
    cwd = tmp_path_factory.mktemp("main_job")
    shutil.copytree(fmu_dir, cwd / "build" / "fmus")
    proc = _formation(cwd, "run", "paper", "--no-progress")
    return cwd, proc


@pytest.mark.slow
def test_main_job_writes_results(paper_run):
    cwd, proc = paper_run
    assert proc.returncode == 0, proc.stderr
    assert "built" in proc.stdout and "paper.ssp" in proc.stdout     # the missing .ssp was built
    out = cwd / "results" / "paper"
    for name in ("results.csv", "fig1_trajectories.png", "fig2_errors.png", "summary.json"):
        assert (out / name).stat().st_size > 0, name
    # the table: one line per follower, its numbers those of summary.json, ending "met"
    # ("NOT met" when the requirement fails; a check for "met" alone passed on that too)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["requirement"]["met"] is True
    lines = proc.stdout.splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("follower "))
    assert lines[head].split()[-1] == "requirement" and lines[head + 1].endswith("(t >= 12 s)")
    keys = ("final_rho_error", "final_phi_error", "rms_rho_error", "rms_phi_error",
            "max_rho_error", "max_phi_error", "settling_time_rho", "settling_time_phi")
    for line, (name, m) in zip(lines[head + 2:], summary["followers"].items()):
        words = line.split()
        assert words[0] == name and words[-1] == "met" and "NOT" not in words, line
        assert m["requirement_met"] is True
        for word, key in zip(words[1:9], keys):      # printed with 3 significant digits
            assert float(word) == pytest.approx(m[key], rel=6e-3, abs=6e-4 if "settling" in key else 0)
    assert lines[head + 2 + len(summary["followers"])] == (
        "wrote results/paper/ (results.csv, summary.json, fig1_trajectories.png, fig2_errors.png)")


def _errors_from_csv(csv):
    """rho_d - rho and phi_d - phi computed here, from the recorded poses."""
    head = csv.read_text().split("\n", 1)[0].split(",")
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    col = {n: data[:, i] for i, n in enumerate(head)}
    out = {}
    for f, phi_d in (("follower1", math.pi / 4), ("follower2", -math.pi / 4)):
        rp = [formation_measures(*a) for a in zip(col["leader.x"], col["leader.y"],
                                                  col["leader.theta"], col[f"{f}.x"], col[f"{f}.y"])]
        rho, phi = np.array(rp).T
        out[f] = (2.0 - rho, np.angle(np.exp(1j * (phi_d - phi))))
    return col["time"], out


@pytest.mark.slow
def test_requirement_and_summary(paper_run):
    """Both followers: |rho_d - rho| <= 0.01 m and |phi_d - phi| <= 0.01 rad for t >= 12 s."""
    cwd, proc = paper_run
    out = cwd / "results" / "paper"
    t, errors = _errors_from_csv(out / "results.csv")
    assert len(t) == 20001 and t[0] == 0.0 and t[-1] == 20.0
    late = t >= 12.0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algorithm"] == "jacobi" and summary["steps"] == 20000
    assert summary["step_size"] == 1e-3 and summary["real_time_factor"] > 0
    assert summary["requirement"]["met"] is True
    for f, (e_rho, e_phi) in errors.items():
        assert np.max(np.abs(e_rho[late])) <= 0.01, f
        assert np.max(np.abs(e_phi[late])) <= 0.01, f
        s = summary["followers"][f]
        assert s["requirement_met"] is True
        assert s["max_rho_error"] == pytest.approx(np.max(np.abs(e_rho[late])), abs=1e-12)
        assert s["max_phi_error"] == pytest.approx(np.max(np.abs(e_phi[late])), abs=1e-12)
        assert s["rms_rho_error"] == pytest.approx(np.sqrt(np.mean(e_rho[late] ** 2)), abs=1e-12)
        assert s["final_rho_error"] == pytest.approx(e_rho[-1], abs=1e-12)
        assert s["final_phi_error"] == pytest.approx(e_phi[-1], abs=1e-12)
        # settling: the error is within 0.01 from the settling time on, not just before
        ts = s["settling_time_rho"]
        assert ts is not None and np.all(np.abs(e_rho[t >= ts]) <= 0.01)
        assert np.abs(e_rho[np.searchsorted(t, ts) - 1]) > 0.01


@pytest.mark.parametrize("error, expected", [
    ([1.0, 0.5, 0.005, 0.002, 0.001], 2.0),
    ([0.001, 0.002, 0.003, 0.004, 0.005], 0.0),
    ([1.0, 0.005, 0.5, 0.005, 0.001], 3.0),      # leaves the band again: the later entry counts
    ([1.0, 0.005, 0.005, 0.005, 0.5], None),     # outside at the end: not settled
])
def test_settling_time(error, expected):
    assert settling_time(np.arange(5.0), np.array(error), 0.01) == expected


# -- command line errors -------------------------------------------------------------------------

def _one_line_error(proc, code, *parts):
    assert proc.returncode == code, (proc.stdout, proc.stderr)
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("formation run: "), proc.stderr
    assert "Traceback" not in proc.stderr
    for p in parts:
        assert p in err[0]


@pytest.mark.parametrize("args, parts", [
    (["nothing.ssp"], ["nothing.ssp"]),
    (["{ssp}", "--step-size", "0.0003", "--stop-time", "0.001"], ["is not an integer"]),
    (["{ssp}", "--outputs", "leader.nope"], ["leader.nope", "has no variable 'nope'"]),
    (["{ssp}", "--output-interval", "0.0015", "--stop-time", "0.01"], ["output_interval"]),
])
def test_cli_user_errors(ssp_folder, tmp_path, args, parts):
    args = [a.format(ssp=ssp_folder) for a in args]
    _one_line_error(_formation(tmp_path, "run", *args, "--no-progress"), 2, *parts)


def test_cli_corrupt_ssp(tmp_path):
    bad = tmp_path / "bad.ssp"
    bad.write_bytes(b"this is not a zip file")
    _one_line_error(_formation(tmp_path, "run", str(bad)), 2, "bad.ssp")


def test_cli_fmu_failure_keeps_rows(ssp_folder, tmp_path):
    """A follower whose SSV gives m = -1 kg: the FMU's range check fails (status error)."""
    d = tmp_path / "sys"
    shutil.copytree(ssp_folder, d)
    ssv = d / "follower1.ssv"
    text = ssv.read_text()
    start = text.index('name="m"')
    i = text.index('value="', start) + len('value="')
    ssv.write_text(text[:i] + "-1.0" + text[text.index('"', i):])
    proc = _formation(tmp_path, "run", str(d), "--stop-time", "0.01", "--out", "o",
                      "--no-progress")
    _one_line_error(proc, 1, "follower1: fmi2ExitInitializationMode returned status error",
                    "m = -1.0", "0 rows kept")
    rows = (tmp_path / "o" / "results.csv").read_text().splitlines()
    assert len(rows) == 1 and rows[0].startswith("time,leader.x,")     # the header only


def test_cli_runs_a_folder(ssp_folder, tmp_path):
    proc = _formation(tmp_path, "run", str(ssp_folder), "--stop-time", "0.1",
                      "--output-interval", "0.01", "--outputs", "leader.x", "follower1.x",
                      "--algorithm", "gauss-seidel", "--out", "res", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    data = np.loadtxt(tmp_path / "res" / "results.csv", delimiter=",", skiprows=1)
    assert data.shape == (11, 3)
    np.testing.assert_allclose(data[:, 1], data[:, 0], atol=1e-12)   # leader.x = v_ref t = t
    assert "gauss-seidel" in proc.stdout and "order: leader" in proc.stdout
