"""The runner on the paper's system: against the reference model, SSP input, Gauss-Seidel order."""

import numpy as np
import pytest

from formation_fmu.external import reference
from formation_fmu.core.formation import formation_measures
from formation_fmu.cosim import Simulation, simulate
from formation_fmu.scenarios.shipped import PAPER
from formation_fmu.ssp.model import Component, Connection, Experiment, System
from formation_fmu.ssp.reader import read_system

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def paper_system(fmus, scenario=PAPER):
    """The scenario as a System built by hand (no SSP file involved)."""
    comps = {c.name: Component(c.name, f"resources/{c.model}.fmu", fmus[c.model],
                               parameters=dict(c.parameters)) for c in scenario.components}
    cons = [Connection(c.start_element, c.start_connector, c.end_element, c.end_connector)
            for c in scenario.connections]
    e = scenario.experiment
    return System(scenario.name, comps, cons, Experiment(e.start_time, e.stop_time, e.step_size))


@pytest.fixture(scope="module")
def ref_1s():
    return reference.simulate(PAPER, stop_time=1.0)


@pytest.mark.parametrize("source", ["hand-built", "ssp folder"])
def test_jacobi_matches_reference(fmus, ssp_folder, ref_1s, source):
    """Every output at every step equals the python-control reference (same mathematics)."""
    system = paper_system(fmus) if source == "hand-built" else read_system(ssp_folder)
    d = simulate(system, stop_time=1.0, echo=None)
    assert d.dtype.names == ref_1s.dtype.names
    np.testing.assert_array_equal(d["time"], ref_1s["time"])
    for name in d.dtype.names[1:]:
        np.testing.assert_allclose(d[name], ref_1s[name], rtol=1e-9, atol=1e-9, err_msg=name)


def test_initial_outputs_are_passed_on(fmus):
    """controller1 sees the Table 1 poses at t0: its rho at t1 is |p_l - p_f1| = 0.5 m."""
    d = simulate(paper_system(fmus), stop_time=0.01, echo=None)
    rho0, phi0 = formation_measures(0.0, 0.0, 0.0, 0.0, -0.5)     # leader, follower1 (Table 1)
    assert d["controller1.rho"][1] == pytest.approx(rho0, abs=1e-12)
    assert d["controller1.phi"][1] == pytest.approx(phi0, abs=1e-12)
    rho0, _ = formation_measures(0.0, 0.0, 0.0, 1.0, 0.5)
    assert d["controller2.rho"][1] == pytest.approx(rho0, abs=1e-12)
    # parameters bound before initialization: the followers start at their Table 1 poses
    assert (d["follower1.x"][0], d["follower1.y"][0]) == (0.0, -0.5)
    assert (d["follower2.x"][0], d["follower2.y"][0]) == (1.0, 0.5)


def test_gauss_seidel_order_and_loops(fmus):
    res = Simulation(paper_system(fmus), stop_time=0.5, algorithm="gauss-seidel").run()
    s = res.summary
    assert s.order == ["leader", "follower1", "controller1", "follower2", "controller2"]
    assert s.loops == [["follower1", "controller1"], ["follower2", "controller2"]]
    d = res.data
    # the controllers step after their follower and the leader: at t1 controller1 has
    # measured the poses at t1 (Jacobi: at t0)
    k = 1
    rho1, _ = formation_measures(d["leader.x"][k], d["leader.y"][k], d["leader.theta"][k],
                                 d["follower1.x"][k], d["follower1.y"][k])
    assert d["controller1.rho"][k] == pytest.approx(rho1, abs=1e-12)


def test_parameter_override(fmus):
    """parameters={"comp.var": v} wins over the system's bindings."""
    d = simulate(paper_system(fmus), stop_time=0.01, echo=None,
                 parameters={"follower2.x0": 3.0, "leader.v_ref": 0.5})
    assert d["follower2.x"][0] == 3.0
    assert d["leader.v"][0] == 0.5


def test_bad_parameter_value_is_an_error_with_message(fmus):
    """The FMU's range check (ParameterError, fmi2Error at exitInitializationMode) names it."""
    from formation_fmu.cosim import FMUError
    with pytest.raises(FMUError, match=r"follower1: fmi2ExitInitializationMode returned status "
                                       r"error at t = 0.0 s: .*m = -1.0"):
        simulate(paper_system(fmus), stop_time=0.01, echo=None,
                 parameters={"follower1.m": -1.0})


_TWO_RUNS = """
import sys
from formation_fmu.cosim import simulate
from formation_fmu.ssp.model import Component, Experiment, System
plant, leader = sys.argv[1:3]
for name, fmu in (("robot", plant), ("leader", leader)):
    simulate(System(name, {name: Component(name, "", fmu)}, [], Experiment(0.0, 0.01, 1e-3)),
             echo=None)
print("ok")
"""


def test_consecutive_runs_in_one_process(fmus):
    """A RobotPlant run first imports the bundled core package without ``trajectory``;
    a later LeaderTrajectory run needs it from the same (still existing) folder."""
    import subprocess
    import sys
    proc = subprocess.run([sys.executable, "-c", _TWO_RUNS, str(fmus["RobotPlant"]),
                           str(fmus["LeaderTrajectory"])], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr
