"""What the Python FMUs and the native (C) FMUs do alike, each test run on both kinds.

docs/native.md: the native FMUs behave as the Python FMUs, with the same messages; the
tests here hold both to one text where the behaviour is shared.  What only one kind has
stays in tests/test_fmus.py (the core functions, pythonfmu's JSON state, the wrapper) and
tests/test_native.py (sources, exports, the serialized format, status codes the Python
FMUs do not give); the numbers of the two are compared in tests/test_native_equivalence.py.
"""
import math

import numpy as np
import pytest
from fmpy import extract, simulate_fmu
from fmpy.fmi1 import FMICallException

from formation_fmu.build.python_fmus import EXTRA_MODELS, MODELS, validate_fmu_file
from formation_fmu.cosim.errors import ERROR
from formation_fmu.cosim.host import Slave

DISCARD = 2
_count = iter(range(10**6))


#: The shipped models and those a system builds when it needs them (the TransportDelay).
ALL_MODELS = MODELS + EXTRA_MODELS


@pytest.fixture(params=("python", "native"))
def built(request):
    """Model name -> FMU path, for the Python FMUs and then the native ones."""
    fmus = request.getfixturevalue("fmus" if request.param == "python" else "native_fmus")
    return {**fmus, "TransportDelay": request.getfixturevalue("delay_fmus")[request.param]}


def slave(built, model, **parameters):
    """A fresh, initialized instance with a unique name."""
    s = Slave(built[model], f"{model}_{next(_count)}")
    s.initialize(parameters=parameters)
    return s


@pytest.mark.parametrize("model", ALL_MODELS)
def test_fmpy_validate_reports_no_problems(built, model):
    assert validate_fmu_file(built[model]) == []


def simulated(built, model, tmp_path, **kwargs):
    """fmpy.simulate_fmu on the FMU extracted to *tmp_path* (kept to the session's end).

    Not on the .fmu itself: simulate_fmu then deletes its extraction when it returns, and
    a pythonfmu wrapper library first loaded from there stays loaded (fmpy's dlclose does
    not unload it) and fails every later Python FMU's fmi2Instantiate in the process.
    """
    return simulate_fmu(extract(str(built[model]), str(tmp_path / model)), **kwargs)


@pytest.mark.parametrize("model", ALL_MODELS)
def test_fmpy_simulate_fmu_runs_each_model_as_built(built, model, tmp_path):
    res = simulated(built, model, tmp_path, stop_time=1.0)
    assert res["time"][-1] == pytest.approx(1.0)
    assert all(np.isfinite(res[n]).all() for n in res.dtype.names)


def test_fmpy_simulate_fmu_drives_the_plant_straight_without_torque(built, tmp_path):
    res = simulated(built, "RobotPlant", tmp_path, stop_time=1.0,
                    start_values={"f_m1": 0.0, "f_m2": 0.0, "v0": 1.0})
    # no torque, no disturbance, d omega^2 = 0: constant speed on a straight line
    assert res["x"][-1] == pytest.approx(1.0, abs=1e-9)


def test_two_instances_keep_independent_state(built):
    a = slave(built, "RobotPlant", seed=1)
    b = slave(built, "RobotPlant", seed=2, x0=5.0)
    solo = slave(built, "RobotPlant", seed=1)
    for k in range(200):
        for s, tl, tr in ((a, 0.4, 0.1), (solo, 0.4, 0.1), (b, -0.3, 0.3)):
            s.set(tau_l=tl, tau_r=tr)
            s.fmu.doStep(k * 1e-3, 1e-3)
    assert a.get("x", "y", "theta", "v", "omega") == solo.get("x", "y", "theta", "v", "omega")
    assert b.get("x") != a.get("x")
    for s in (a, b, solo):
        s.close()


# ---------------------------------------------------------------- FMU state
INPUTS = {
    "RobotPlant": dict(tau_l=0.3, tau_r=0.5, f1_ext=0.01),
    "FormationController": dict(x_l=0.1, v_l=1.0, x_f=-1.0, y_f=-1.0, v_f=0.5, omega_f=0.1),
    "LeaderTrajectory": dict(v_in=0.4, omega_in=0.2),
    "TransportDelay": dict(tau_l_in=0.7, tau_r_in=-0.2),
}
PARAMS = {"RobotPlant": {}, "FormationController": {}, "LeaderTrajectory": {"profile": 4},
          "TransportDelay": {"steps": 7, "tau_l0": 0.25}}


def run(s, model, k0, n):
    """n steps from step k0 with inputs that change every step; the outputs after each."""
    rows = []
    outs = s.names("output")
    for k in range(k0, k0 + n):
        s.set(**{name: value * (1 + 0.01 * k) for name, value in INPUTS[model].items()})
        s.fmu.doStep(k * 1e-3, 1e-3)
        rows.append(s.get(*outs))
    return rows


@pytest.mark.parametrize("model", ALL_MODELS)
def test_save_step_restore_step_is_bit_identical(built, model):
    s = slave(built, model, **PARAMS[model])
    run(s, model, 0, 100)
    state = s.fmu.getFMUstate()
    first = run(s, model, 100, 50)
    s.fmu.setFMUstate(state)
    assert run(s, model, 100, 50) == first
    s.fmu.freeFMUstate(state)
    s.close()


@pytest.mark.parametrize("model", ALL_MODELS)
def test_serialized_state_restores_into_another_instance(built, model):
    s = slave(built, model, **PARAMS[model])
    run(s, model, 0, 100)
    data = s.fmu.serializeFMUstate(s.fmu.getFMUstate())
    first = run(s, model, 100, 50)
    other = slave(built, model, **PARAMS[model])
    other.fmu.setFMUstate(other.fmu.deSerializeFMUstate(data))
    assert run(other, model, 100, 50) == first
    for x in (s, other):
        x.close()


@pytest.mark.parametrize("model,params,want", [
    ("RobotPlant", {"x0": 1.5, "theta0": 0.3, "v0": 0.2}, {"x": 1.5, "theta": 0.3, "v": 0.2}),
    ("LeaderTrajectory", {"x0": -2.0, "y0": 4.0, "v_ref": 0.7}, {"x": -2.0, "y": 4.0, "v": 0.7}),
    ("FormationController", {"rho_d": 3.0}, {"tau_l": 0.0, "tau_r": 0.0}),
    ("TransportDelay", {"steps": 3, "tau_l0": 0.5, "tau_r0": -1.5}, {"tau_l": 0.5, "tau_r": -1.5}),
])
def test_outputs_read_in_initialization_mode_are_the_initial_outputs(built, model, params, want):
    """FMI 2.0 hosts (fmpy's container) may read outputs between enter- and exitInitializationMode."""
    s = Slave(built[model], f"init_{next(_count)}")
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    s.set(**params)
    assert s.get(*want) == list(want.values())
    s.fmu.exitInitializationMode()
    assert s.get(*want) == list(want.values())
    s.close()


# ---------------------------------------------------------------- bad input
@pytest.mark.parametrize("name,value,words", [
    ("rho_d", -1.0, "rho_d = -1.0 must be > 0"),
    ("phi_d", math.nan, "phi_d = nan is not a finite number"),
    ("k1", 2.0, "k1 is a fixed parameter and cannot be set after initialization (value 2.0)"),
    ("tau_l", 1.0, "tau_l is an output and cannot be set (value 1.0)"),
])
def test_a_refused_set_is_an_error_naming_variable_and_value(built, name, value, words):
    """The message first (the Python FMUs' wrapper library logs the exception after it)."""
    s = slave(built, "FormationController")
    s.set(rho_d=3.0)                                     # a valid change is accepted
    assert s.get("rho_d") == 3.0
    with pytest.raises(FMICallException) as err:
        s.set(**{name: value})
    assert err.value.status == ERROR
    assert s.texts("error")[0] == f"{s.fmu.instanceName}: {words}"
    assert s.get("rho_d") == 3.0
    s.fmu.freeInstance()


@pytest.mark.parametrize("model,name", [("RobotPlant", "tau_l"), ("RobotPlant", "f2_ext"),
                                        ("FormationController", "x_l"),
                                        ("FormationController", "omega_f"),
                                        ("LeaderTrajectory", "v_in"),
                                        ("TransportDelay", "tau_r_in")])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_input_discards_the_step_with_a_message(built, model, name, value):
    s = slave(built, model, **PARAMS[model])
    s.fmu.doStep(0.0, 1e-3)
    before = s.get(*s.names("output"))
    s.set(**{name: value})
    with pytest.raises(FMICallException) as err:
        s.fmu.doStep(1e-3, 1e-3)
    assert err.value.status == DISCARD
    assert s.texts("error") == [f"{s.fmu.instanceName}: input {name} = {value!r} at t = 0.001 s "
                                "is not finite; step discarded"]
    assert s.get(*s.names("output")) == before
    s.close()


def test_leader_ignores_inputs_outside_input_mode(built):
    s = slave(built, "LeaderTrajectory", profile=0)
    s.set(v_in=math.nan)
    s.fmu.doStep(0.0, 1e-3)                                 # no exception: v_in unused
    assert s.get("x") == pytest.approx(1e-3)
    s.close()


def test_singular_G_warns_once_and_keeps_torques_bounded(built):
    s = slave(built, "FormationController", tau_max=5.0)
    s.set(x_l=0.0, v_l=0.0, x_f=-1.0, y_f=-1.0, v_f=0.3, omega_f=0.2)   # leader stopped
    for k in range(20):
        s.fmu.doStep(k * 1e-3, 1e-3)
        tl, tr = s.get("tau_l", "tau_r")
        assert math.isfinite(tl) and math.isfinite(tr) and abs(tl) <= 5 and abs(tr) <= 5
    warnings = s.texts("warning")
    assert len(warnings) == 1 and "det G = 0.0 m below g_min = 0.001 m at t = 0.0 s" in warnings[0]
    assert "v_l = 0.0 m/s" in warnings[0]
    s.close()


def test_errors_and_warnings_reach_the_logger_with_logging_off(built):
    """loggingOn = fmi2False: every error and warning still reaches the host's logger (the
    Python FMUs' since native/pythonfmu-export fix 7; upstream sent none), its text as
    the text, not as a printf format (a '%' in the instance name stays: fmpy's logger
    proxy formats what it is given)."""
    name = f"quiet_{next(_count)}_at_100%%"
    s = Slave(built["RobotPlant"], name, logging_on=False)
    s.fmu.setupExperiment(startTime=0.0)
    s.set(m=-1.0)
    s.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        s.fmu.exitInitializationMode()
    assert [t for t in s.texts("error") if t.startswith(f"{name}: ") and "m = -1.0 must be > 0" in t], \
        s.messages
    s.fmu.freeInstance()
    s = Slave(built["FormationController"], f"quiet_{next(_count)}", logging_on=False)
    s.initialize(parameters=dict(tau_max=5.0))
    s.set(x_l=0.0, v_l=0.0, x_f=-1.0, y_f=-1.0, v_f=0.3, omega_f=0.2)   # leader stopped
    s.fmu.doStep(0.0, 1e-3)
    assert len(s.texts("warning")) == 1 and "det G = 0.0 m below" in s.texts("warning")[0]
    s.set(x_l=math.nan)
    with pytest.raises(FMICallException) as err:
        s.fmu.doStep(1e-3, 1e-3)
    assert err.value.status == DISCARD
    assert "input x_l = nan" in " ".join(s.texts("error"))
    s.close()


@pytest.mark.parametrize("t0", [math.nan, math.inf, -math.inf])
def test_a_start_time_that_is_not_finite_is_refused(built, t0):
    """fmi2SetupExperiment: fmi2Error with a message, the start time unchanged (0)."""
    s = Slave(built["LeaderTrajectory"], f"start_{next(_count)}")
    with pytest.raises(FMICallException) as err:
        s.fmu.setupExperiment(startTime=t0)
    assert err.value.status == ERROR
    assert f"fmi2SetupExperiment: start time = {t0!r} s is not finite" in s.texts("error")[0]
    s.fmu.enterInitializationMode()
    s.fmu.exitInitializationMode()
    assert s.get("x") == 0.0
    s.fmu.doStep(0.0, 1e-3)
    assert s.get("x") == pytest.approx(1e-3)               # from t = 0 at v_ref = 1 m/s
    s.close()


@pytest.mark.parametrize("t", [1e16, -1e16, 1e300])
def test_the_plant_discards_a_step_beyond_the_disturbance_sample_range(built, t):
    """|t / h_d| >= 9e15: no disturbance sample is defined there (core.plant.SAMPLE_RANGE)."""
    s = slave(built, "RobotPlant")
    before = s.get(*s.names("output"))
    with pytest.raises(FMICallException) as err:
        s.fmu.doStep(t, 1e-3)
    assert err.value.status == DISCARD
    assert (f"t = {t!r} s is beyond the disturbance's sample range (|t / h_d| >= 9e15)"
            in " ".join(s.texts("error")))
    assert s.get(*s.names("output")) == before
    s.fmu.freeInstance()
