"""The paper's .ssp in libcosim (libcosimpy): parameters from the SSP, same trajectories as the runner.

libcosim runs in a child process (:func:`formation_fmu.external.run_isolated`),
so a crash in the tool fails one test instead of killing pytest.
"""
import numpy as np
import pytest

from formation_fmu.external import ExternalToolError, differences, libcosim, run_isolated
from formation_fmu.cosim import simulate

TOL = 1e-9


def assert_same_run(tool_result, runner_result, tol=TOL):
    """Same fields and rows, every variable (and the time) within *tol*."""
    bad = {n: d for n, d in differences(tool_result, runner_result).items() if not d <= tol}
    assert not bad, f"differences above {tol}: {bad}"


@pytest.mark.slow
def test_paper_scenario_agrees_with_the_runner(paper_ssp):
    """20 s at 1 ms, disturbances on: every output of every component to 1e-9."""
    ours = simulate(paper_ssp, echo=None)
    theirs = run_isolated("libcosim", paper_ssp)
    assert theirs["time"][-1] == pytest.approx(20.0, abs=1e-12)
    assert_same_run(theirs, ours)


@pytest.mark.slow
def test_short_run_agrees_with_the_runner(paper_ssp):
    ours = simulate(paper_ssp, stop_time=0.2, echo=None)
    theirs = run_isolated("libcosim", paper_ssp, stop_time=0.2)
    assert_same_run(theirs, ours)


@pytest.mark.slow
def test_parameters_are_the_ssps(paper_ssp):
    """Values that only the .ssv files hold (the FMUs' defaults differ) show in libcosim's run."""
    res = run_isolated("libcosim", paper_ssp, stop_time=0.05)
    # initial outputs: the follower poses of the .ssv files (FMU default 0, 0)
    assert (res["follower1.x"][0], res["follower1.y"][0]) == (0.0, -0.5)
    assert (res["follower2.x"][0], res["follower2.y"][0]) == (1.0, 0.5)
    # controller2 holds phi_d = -pi/4 (FMU default +pi/4): follower2 is on the other side,
    # so the measured angles have opposite signs
    assert res["controller1.phi"][1] > 0.0 > res["controller2.phi"][1]


@pytest.mark.slow
def test_initial_outputs_reach_the_inputs_before_the_first_step(paper_ssp):
    """The torques shown at t1 come from the initial outputs (x0, y0 of the .ssv), as in the runner."""
    ours = simulate(paper_ssp, stop_time=0.002, echo=None)
    theirs = run_isolated("libcosim", paper_ssp, stop_time=0.002)
    assert theirs["controller1.tau_l"][0] == 0.0
    assert theirs["controller1.tau_l"][1] != 0.0
    assert theirs["controller1.tau_l"][1] == pytest.approx(ours["controller1.tau_l"][1], abs=1e-12)
    assert theirs["controller1.rho"][1] == pytest.approx(np.hypot(0.0 - 0.0, 0.0 + 0.5), abs=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("kwargs, words", [
    (dict(step_size=1.5e-10), "nanoseconds"),
    (dict(stop_time=0.0105, step_size=1e-3), "whole number of steps"),
    (dict(stop_time=0.01, variables=["nobody.x"]), "nobody.x"),
    (dict(stop_time=0.01, variables=["leader.nothing"]), "nothing"),
])
def test_bad_arguments_are_named(paper_ssp, kwargs, words):
    with pytest.raises(ExternalToolError, match=words):
        libcosim.simulate(paper_ssp, **kwargs)


@pytest.mark.slow
def test_a_failing_fmu_fails_the_call_not_the_caller(paper_ssp, tmp_path):
    """A bad mass fails the FMU's initialization (fmi2Error); libcosim aborts, the child dies, we report it."""
    import zipfile
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(paper_ssp) as zi, zipfile.ZipFile(bad, "w") as zo:
        for item in zi.infolist():
            data = zi.read(item.filename)
            if item.filename == "follower1.ssv":
                data = data.replace(b'<ssv:Real value="10.0" unit="kg"/>',
                                    b'<ssv:Real value="-1.0" unit="kg"/>')
                assert b'"-1.0"' in data
            zo.writestr(item, data)
    with pytest.raises(ExternalToolError, match=r"(?s)libcosim.*m = -1.0 must be > 0"):
        run_isolated("libcosim", bad, stop_time=0.01)
