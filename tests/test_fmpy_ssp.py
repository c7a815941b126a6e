"""fmpy's own SSP master (:func:`fmpy.ssp.simulation.simulate_ssp`) on the paper's .ssp.

fmpy 0.3.32 sets every connector to 0.0 and never reads the initial outputs,
so over the first step every connected input is 0; it ignores the SSP's
parameter bindings (the adapter passes them by hand); it stamps a row with the
time at the start of the step.  Its only difference from the runner is then
the controllers' first sample: the torques shown at t1 are the law at all-zero
inputs.  The slow test proves "only": fmpy's rows equal, to 1e-9 over the 20 s
run, the python-control reference model (formation_fmu.external.reference, which equals
the runner: tests/test_reference.py) restarted at t1 with the controllers'
first sample taken at zero inputs.
"""
import numpy as np
import pytest

from formation_fmu.external import reference
from formation_fmu.core import formation
from formation_fmu.core.params import Gains, RobotParams
from formation_fmu.external import fmpy_ssp, run_isolated
from formation_fmu.cosim import simulate
from formation_fmu.scenarios.shipped import PAPER
from formation_fmu.ssp.archive import build_ssp

H = 1e-3


@pytest.fixture(scope="module")
def paper_ssp(fmu_dir, tmp_path_factory):
    return build_ssp(PAPER, tmp_path_factory.mktemp("ssp"), fmu_dir)


def law_at(p, x_l=0.0, y_l=0.0, theta_l=0.0, v_l=0.0, x_f=0.0, y_f=0.0, theta_f=0.0):
    """The controller's ten outputs for the inputs given (the rest 0), by formation_fmu.core."""
    out = formation.control(x_l, y_l, theta_l, v_l, 0.0, 0.0, 0.0, x_f, y_f, theta_f, 0.0, 0.0,
                            p["rho_d"], p["phi_d"], Gains(*(p[k] for k in Gains._fields)),
                            RobotParams(*(p[k] for k in RobotParams._fields)),
                            p["g_min"], p["tau_max"])
    rho, phi = formation.formation_measures(x_l, y_l, theta_l, x_f, y_f)
    values = dict(out._asdict(), rho=rho, phi=phi)
    return {k: values[k] for k in reference.OUTPUTS["FormationController"]}


def zero_first_sample_reference(scenario, stop_time):
    """The reference model with every controller's first sample taken at all-zero inputs.

    One step of :func:`formation_fmu.external.reference.build`'s interconnection from t0
    (the plants hold zero torques, as in every master), then the controllers'
    states (their outputs at t1) replaced by the law at zero inputs, then the
    interconnection from t1 to *stop_time*.

    Returns
    -------
    numpy.ndarray
        Rows t1 .. stop_time, the reference's fields.
    """
    import control
    system, x0, fields, resolved = reference.build(scenario, H)
    t = reference.time_grid(H, stop_time)
    n = len(t) - 1
    x1 = np.array(control.input_output_response(system, t[:2], 0.0, x0,
                                                return_x=True).states[:, 1])
    labels = system.state_labels
    for c in scenario.components:
        if c.model == "FormationController":
            for k, v in law_at(resolved[c.name]).items():
                x1[labels.index(f"{c.name}_{k}")] = v
    resp = control.input_output_response(system, t[1:], 0.0, x1)
    out = np.zeros(n, dtype=[("time", "f8")] + [(f, "f8") for f in fields])
    out["time"] = resp.time
    for i, f in enumerate(fields):
        out[f] = np.atleast_2d(resp.outputs)[i]
    return out


@pytest.mark.slow
def test_first_sample_sees_zero_inputs(paper_ssp):
    """10 ms: the rows shifted, the plants' and the leader's rows the runner's, the controllers' first not."""
    theirs = run_isolated("fmpy-ssp", paper_ssp, stop_time=0.01)
    runner = simulate(paper_ssp, stop_time=0.01, echo=None)
    assert theirs.dtype.names == runner.dtype.names
    # a row is stamped with the step's start time and holds the values after the step
    assert len(theirs) == 10 and theirs["time"][0] == 0.0
    assert np.max(np.abs(theirs["time"] + H - runner["time"][1:])) < 1e-12
    names = runner.dtype.names[1:]
    for n in names:
        if n.startswith(("leader.", "follower")):      # zero torques over [t0, t1] in both
            assert theirs[n][0] == pytest.approx(runner[n][1], abs=1e-15), n
    resolved = reference.build(PAPER, H)[3]
    lead = resolved["leader"]
    for c, f in (("controller1", "follower1"), ("controller2", "follower2")):
        p, pf = resolved[c], resolved[f]
        at_zero = law_at(p)
        at_init = law_at(p, lead["x0"], lead["y0"], lead["theta0"], lead["v_ref"],
                         pf["x0"], pf["y0"], pf["theta0"])
        for k, v in at_zero.items():
            assert theirs[f"{c}.{k}"][0] == pytest.approx(v, abs=1e-12), (c, k)
            assert runner[f"{c}.{k}"][1] == pytest.approx(at_init[k], abs=1e-12), (c, k)
        assert abs(at_zero["tau_l"] - at_init["tau_l"]) > 0.3
        assert theirs[f"{c}.rho"][0] == 0.0 and runner[f"{c}.rho"][1] == pytest.approx(
            np.hypot(pf["x0"] - lead["x0"], pf["y0"] - lead["y0"]), abs=1e-15)
        # from the second sample on the controller sees the true inputs again
        assert theirs[f"{c}.rho"][1] == pytest.approx(runner[f"{c}.rho"][2], abs=1e-5)


@pytest.mark.slow
def test_parameters_are_ignored_unless_passed_by_hand(paper_ssp):
    """Without the hand-made ParameterSet the followers start at the FMUs' defaults (0, 0)."""
    bare = fmpy_ssp.simulate(paper_ssp, stop_time=0.002, with_parameters=False)
    given = fmpy_ssp.simulate(paper_ssp, stop_time=0.002)
    assert abs(bare["follower2.x"][0]) < 1e-6 and abs(bare["follower1.y"][0]) < 1e-6
    assert given["follower2.x"][0] == pytest.approx(1.0, abs=1e-6)
    assert given["follower1.y"][0] == pytest.approx(-0.5, abs=1e-6)


@pytest.mark.slow
def test_only_the_first_sample_differs_over_the_paper_run(paper_ssp, master_clock):
    """20 s: fmpy = the zero-first-sample reference to 1e-9 (measured 8.1e-12); != the runner."""
    theirs = run_isolated("fmpy-ssp", paper_ssp)
    assert len(theirs) == 20000 and theirs["time"][-1] == pytest.approx(20.0 - H, abs=1e-9)
    # fmpy's clock adds h to itself; its plants still feel the runner's disturbance samples
    want = zero_first_sample_reference(PAPER, 20.0)
    assert np.array_equal(theirs["time"], master_clock(len(want), H))
    assert np.max(np.abs(theirs["time"] + H - want["time"])) <= 1e-9
    diff = {n: float(np.max(np.abs(theirs[n] - want[n]))) for n in want.dtype.names[1:]}
    worst = max(diff, key=diff.get)
    assert diff[worst] <= 1e-9, (worst, diff[worst])
    # what the kick costs against the runner (docs/importing.md): poses apart by 1e-4..1e-3 m
    runner = simulate(paper_ssp, echo=None)
    pose = max(float(np.max(np.abs(theirs[n] - runner[n][1:]))) for n in
               ("follower1.x", "follower1.y", "follower2.x", "follower2.y"))
    assert 1e-4 < pose < 1e-3
