"""``formation export-container``: the paper's system as one FMI 2.0 co-simulation FMU.

The container's master (fmpy's Rust container library) is Jacobi like the
runner, but its one exchange before the first step happens inside
exitInitializationMode, before the components leave initialization mode,
when our components still show their outputs' start values (0).  So:

* the container agrees with fmpy's own SSP master, which also starts every
  connection at 0 (to 1e-9, its rows shifted: fmpy stamps a row with the
  start of the step);
* against the runner, the only difference is the controllers' first sample:
  the torques shown at t1 are the law at all-zero inputs instead of at the
  initial outputs (checked against formation_fmu.core), and everything after
  follows from those torques.
"""
import math
import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_csv, read_model_description

from formation_fmu.container import export_container, plan
from formation_fmu.core import formation
from formation_fmu.core.params import Gains, RobotParams
from formation_fmu.external import differences, run_isolated
from formation_fmu.master import simulate
from formation_fmu.scenario import PAPER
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


def test_fmpy_validate_finds_no_problem(container):
    proc = subprocess.run([sys.executable, "-m", "fmpy.cli", "validate", str(container)],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "No problems found" in proc.stdout, proc.stdout + proc.stderr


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
def test_agrees_with_fmpys_ssp_master_over_the_paper_run(container, paper_ssp, tmp_path):
    """20 s: ``fmpy simulate`` of the container vs fmpy.ssp.simulate_ssp, both zero-started."""
    ours = fmpy_simulate(container, tmp_path / "out.csv", "--output-interval", "0.001")
    theirs = run_isolated("fmpy-ssp", paper_ssp)
    assert len(ours) == 20001 and ours["time"][-1] == 20.0
    n = min(len(theirs), len(ours) - 1)
    assert n == 20000
    for name in theirs.dtype.names[1:]:
        assert np.max(np.abs(ours[name][1:n + 1] - theirs[name][:n])) <= 1e-9, name
    assert np.max(np.abs(ours["time"][1:n + 1] - (theirs["time"][:n] + 1e-3))) <= 1e-9


def test_the_difference_from_the_runner_is_the_first_exchange(container, paper_ssp, fmus, tmp_path):
    """Rows 0 and 1 of the plants and all leader rows agree; the controllers' row 1 differs exactly so."""
    ours = fmpy_simulate(container, tmp_path / "out.csv", "--stop-time", "0.01",
                         "--output-interval", "0.001")
    runner = simulate(paper_ssp, stop_time=0.01, echo=None)
    names = runner.dtype.names[1:]
    assert all(ours[n][0] == runner[n][0] for n in names)              # initial outputs
    leader = [n for n in names if n.startswith("leader.")]
    assert max(differences(ours[["time", *leader]], runner[["time", *leader]]).values()) < 1e-12
    for n in names:
        if n.startswith("follower"):       # zero torques over [t0, t1] in both
            assert ours[n][1] == pytest.approx(runner[n][1], abs=1e-15), n
    # the controller's torques shown at t1: the law at all-zero inputs (container) and at
    # the initial outputs (runner)
    ctl = PAPER.component("controller1").parameters
    md = {v.name: v for v in read_model_description(str(fmus["FormationController"])).modelVariables}
    gains = Gains(*(ctl[k] for k in Gains._fields))
    robot = RobotParams(*(ctl[k] for k in RobotParams._fields))
    extra = dict(g_min=float(md["g_min"].start), tau_max=float(md["tau_max"].start))
    at_zero = formation.control(*[0.0] * 12, ctl["rho_d"], ctl["phi_d"], gains, robot, **extra)
    f1 = PAPER.component("follower1").parameters
    at_init = formation.control(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, f1["x0"], f1["y0"], f1["theta0"],
                                0.0, 0.0, ctl["rho_d"], ctl["phi_d"], gains, robot, **extra)
    assert ours["controller1.tau_l"][1] == pytest.approx(at_zero.tau_l, abs=1e-12)
    assert ours["controller1.tau_r"][1] == pytest.approx(at_zero.tau_r, abs=1e-12)
    assert runner["controller1.tau_l"][1] == pytest.approx(at_init.tau_l, abs=1e-12)
    assert abs(at_zero.tau_l - at_init.tau_l) > 0.1
    assert ours["controller1.rho"][1] == 0.0 and runner["controller1.rho"][1] == 0.5
    # from the second sample on the controller sees the true inputs again
    assert ours["controller1.rho"][2] == pytest.approx(runner["controller1.rho"][2], abs=1e-5)


def test_start_values_reach_the_components(container, tmp_path):
    res = fmpy_simulate(container, tmp_path / "out.csv", "--stop-time", "0.005",
                        "--output-interval", "0.001", "--start-values", "follower2.x0", "3.0")
    assert res["follower2.x"][0] == 3.0 and res["follower1.x"][0] == 0.0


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
