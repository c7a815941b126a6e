"""``formation export-container``: the paper's system as one FMI 2.0 co-simulation FMU.

The container's master (fmpy's Rust container library) is Jacobi like the
runner.  Its one exchange before the first step happens inside
exitInitializationMode, before the components leave initialization mode; the
components answer fmi2GetReal there with their initial outputs
(formation_fmu.core.fmi), so the container passes the initial outputs as the
runner does and computes the runner's sequence: run by ``fmpy simulate`` with
an output interval of one communication step, its rows are the runner's.
(fmpy's own SSP master does not read the initial outputs:
tests/test_fmpy_ssp.py.)
"""
import math
import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_csv, read_model_description

from formation_fmu.build.container import export_container, plan
from formation_fmu.cosim import simulate
from formation_fmu.scenarios.shipped import PAPER
from formation_fmu.ssp import read_system
from formation_fmu.ssp.archive import build_ssp


@pytest.fixture(scope="module")
def paper_ssp(fmu_dir, tmp_path_factory):
    return build_ssp(PAPER, tmp_path_factory.mktemp("ssp"), fmu_dir)


@pytest.fixture(scope="module")
def container(paper_ssp, tmp_path_factory):
    return export_container(paper_ssp, tmp_path_factory.mktemp("container") / "FormationSystem.fmu")


def fmpy_simulate(fmu, out, *args):
    """``fmpy simulate`` on the command line; the result as fmpy reads its CSV."""
    proc = subprocess.run([sys.executable, "-m", "fmpy.cli", "simulate", str(fmu),
                           "--output-file", str(out), *args], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return read_csv(out)


def max_differences(ours, runner):
    """Field -> max |container - runner| over every row, for every field of the runner.

    Both runs must have the same rows and the container every field of the runner.
    """
    assert len(ours) == len(runner)
    missing = set(runner.dtype.names) - set(ours.dtype.names)
    assert not missing, f"the container has no output {sorted(missing)}"
    return {n: float(np.max(np.abs(ours[n] - runner[n]))) for n in runner.dtype.names}


@pytest.mark.slow
def test_fmpy_validate_finds_no_problem(container):
    proc = subprocess.run([sys.executable, "-m", "fmpy.cli", "validate", str(container)],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr


@pytest.mark.slow
def test_interface_exposes_errors_poses_and_the_papers_parameters(container, paper_ssp):
    md = read_model_description(str(container))
    by = {v.name: v for v in md.modelVariables}
    outputs = {v.name for v in md.modelVariables if v.causality == "output"}
    for c in ("controller1", "controller2"):
        assert {f"{c}.{n}" for n in ("rho", "phi", "x_e", "y_e", "theta_e", "tau_l")} <= outputs
    for f in ("follower1", "follower2", "leader"):
        assert {f"{f}.{n}" for n in ("x", "y", "theta", "v", "omega")} <= outputs
    assert [u.variable.name for u in md.outputs] == [v.name for v in md.modelVariables
                                                     if v.causality == "output"]
    assert all(u.dependencies == [] for u in md.outputs)
    system = read_system(paper_ssp)
    params = plan(system)["parameters"]
    assert len(params) > 40
    for comp, name, value in params:
        v = by[f"{comp}.{name}"]
        assert v.causality == "parameter"
        assert type(value)(v.start) == value, (comp, name, v.start, value)
    assert by["controller2.phi_d"].start == repr(-math.pi / 4)
    assert {v.name for v in md.modelVariables if v.causality == "input"} == {
        "leader.v_in", "leader.omega_in", "follower1.f1_ext", "follower1.f2_ext",
        "follower2.f1_ext", "follower2.f2_ext"}
    assert md.defaultExperiment.stopTime == "20.0" and md.defaultExperiment.stepSize == "0.001"


@pytest.mark.slow
def test_short_run_equals_the_runner_exactly(container, paper_ssp, tmp_path):
    """50 ms: every output of every component, every row, bit for bit.

    Row 1 is where a master that did not pass the initial outputs would differ:
    the controllers' first sample (tests/test_fmpy_ssp.py).
    """
    ours = fmpy_simulate(container, tmp_path / "out.csv", "--stop-time", "0.05",
                         "--output-interval", "0.001")
    runner = simulate(paper_ssp, stop_time=0.05, echo=None)
    assert len(runner) == 51 and len(runner.dtype.names) == 50
    assert max_differences(ours, runner) == dict.fromkeys(runner.dtype.names, 0.0)
    # the first sample saw the initial outputs: follower1 starts 0.5 m from the leader
    assert ours["controller1.rho"][1] == 0.5
    assert ours["controller1.tau_l"][1] != 0.0


@pytest.mark.slow
def test_matches_the_runner_over_the_paper_run(container, paper_ssp, tmp_path):
    """20 s, disturbances on, output interval 1 ms: within 1e-9 of the runner (measured 0.0)."""
    ours = fmpy_simulate(container, tmp_path / "out.csv", "--output-interval", "0.001")
    runner = simulate(paper_ssp, echo=None)
    assert len(runner) == 20001 and ours["time"][-1] == 20.0
    assert np.max(np.abs(runner["follower1.f1"])) > 0.1    # the disturbance acts
    diff = max_differences(ours, runner)
    worst = max(diff, key=diff.get)
    assert diff[worst] <= 1e-9, (worst, diff[worst])


@pytest.mark.slow
def test_start_values_reach_the_components(container, paper_ssp, tmp_path):
    """Changed start values act as the runner's parameter overrides, initial exchange included."""
    changed = {"follower2.x0": 3.0, "controller1.rho_d": 1.5}
    args = [str(a) for kv in changed.items() for a in kv]
    ours = fmpy_simulate(container, tmp_path / "out.csv", "--stop-time", "0.01",
                         "--output-interval", "0.001", "--start-values", *args)
    assert ours["follower2.x"][0] == 3.0 and ours["follower1.x"][0] == 0.0
    runner = simulate(paper_ssp, stop_time=0.01, parameters=changed, echo=None)
    assert max_differences(ours, runner) == dict.fromkeys(runner.dtype.names, 0.0)
    default = simulate(paper_ssp, stop_time=0.01, echo=None)
    assert ours["controller1.tau_l"][1] != default["controller1.tau_l"][1]


@pytest.mark.slow
def test_command_line(paper_ssp, tmp_path):
    out = tmp_path / "C.fmu"
    proc = subprocess.run([sys.executable, "-m", "formation_fmu.cli", "export-container",
                           str(paper_ssp), "--out", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0 and f"wrote {out}" in proc.stdout, proc.stderr
    assert out.is_file()
    proc = subprocess.run([sys.executable, "-m", "formation_fmu.cli", "export-container",
                           str(tmp_path / "missing.ssp"), "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "missing.ssp" in proc.stderr and "Traceback" not in proc.stderr
