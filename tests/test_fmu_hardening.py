"""Issue 9, the FMUs: bad step sizes, unbounded steps, bad FMU states, and a fuzz section.

Class level: the model classes of fmu_sources/ instantiated directly (what the
pythonfmu wrapper calls), so a refused call can be checked to leave the
instance exactly as it was.  FMU level: the built FMUs through fmpy.

* item 5: a doStep whose step needs more than ``plant.MAX_SUBSTEPS`` RK4
  sub-steps or disturbance samples is refused, naming the step size;
* item 15: a communication step that is zero, negative or not finite (and a
  current time that is not finite) is refused by every FMU (fmi2Error);
* item 16: a state that is not one of the model's states is refused by
  setFMUstate (and a byte string that is not one by deSerializeFMUstate),
  the instance keeping its previous state;
* fuzz (hypothesis): random finite and non-finite inputs, parameters, step
  sizes and states: never a crash; either OK with finite outputs, or not OK
  with a message naming the variable (or, for a restored state, its time if that is
  beyond the disturbance's sample range).
"""
import copy
import importlib.util
import json
import math
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formation_fmu.core import plant
from formation_fmu.core.fmi import StateError, StepArgumentError
from formation_fmu.core.params import ParameterError
from formation_fmu.cosim.host import Slave

ROOT = Path(__file__).resolve().parents[1]
MODELS = ("RobotPlant", "FormationController", "LeaderTrajectory")
_count = iter(range(10**6))


def _load(model):
    spec = importlib.util.spec_from_file_location(
        f"_hardening_{model}", ROOT / "fmu_sources" / model / f"{model}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return getattr(module, model)


CLASSES = {m: _load(m) for m in MODELS}
OUTPUTS = {m: tuple(v.name for v in CLASSES[m].VARIABLES if v.kind == "output") for m in MODELS}
INPUTS = {m: tuple(v.name for v in CLASSES[m].VARIABLES if v.kind == "input") for m in MODELS}
PARAMETERS = {m: {v.name: v for v in CLASSES[m].VARIABLES if v.kind in ("parameter", "tunable")}
              for m in MODELS}


def instance(model, **parameters):
    """An initialized instance of the model class (no FMU, no wrapper)."""
    s = CLASSES[model](instance_name=f"{model}_{next(_count)}")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    for name, value in parameters.items():
        setattr(s, name, value)
    s.exit_initialization_mode()
    return s


def errors(s):
    """The error messages the instance logged so far."""
    return [m.msg for m in s.log_queue if int(m.status) == 3]


def snapshot(s):
    """Everything of the instance a host can observe or restore, as plain data."""
    return json.dumps(s._get_fmu_state())


def outputs(s):
    return [getattr(s, n) for n in OUTPUTS[type(s).__name__]]


# -- item 15: step sizes that are not finite and > 0 ---------------------------------

BAD_STEPS = [0.0, -1e-3, -1.0, math.nan, math.inf, -math.inf]


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("h", BAD_STEPS)
def test_a_bad_step_size_is_refused_and_changes_nothing(model, h):
    s = instance(model)
    assert s.do_step(0.0, 1e-3)
    before = snapshot(s)
    with pytest.raises(StepArgumentError):
        s.do_step(1e-3, h)
    assert snapshot(s) == before
    assert f"communication step size = {h!r} s must be finite and > 0" in errors(s)[-1]
    assert s.do_step(1e-3, 1e-3)                      # and it goes on normally


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("t", [math.nan, math.inf, -math.inf])
def test_a_non_finite_time_is_refused(model, t):
    s = instance(model)
    before = snapshot(s)
    with pytest.raises(StepArgumentError):
        s.do_step(t, 1e-3)
    assert snapshot(s) == before
    assert f"current communication point = {t!r} s is not finite" in errors(s)[-1]


@pytest.mark.parametrize("model", MODELS)
def test_a_negative_step_through_fmpy_is_an_error_with_a_message(fmus, model):
    s = Slave(fmus[model], f"neg_{model}_{next(_count)}")
    s.initialize()
    s.fmu.doStep(0.0, 1e-3)
    before = s.get(*OUTPUTS[model])
    with pytest.raises(FMICallException) as err:
        s.fmu.doStep(1e-3, -1e-3)
    assert err.value.status == 3                      # fmi2Error: a bad argument (as native)
    assert "communication step size = -0.001 s must be finite and > 0" in " ".join(s.texts("error"))
    assert s.get(*OUTPUTS[model]) == before
    s.fmu.doStep(1e-3, 1e-3)                          # the instance is intact
    s.close()


# -- item 5: one doStep does bounded work --------------------------------------------

@pytest.mark.parametrize("h", [1000.0, 1e300])
def test_a_huge_step_is_refused_before_any_sub_step(h):
    s = instance("RobotPlant")
    s.tau_l, s.tau_r = 0.3, 0.2
    before = snapshot(s)
    assert s.do_step(0.0, h) is False
    assert snapshot(s) == before
    assert (f"communication step size = {h!r} s needs more than {plant.MAX_SUBSTEPS} RK4 "
            "sub-steps or disturbance samples") in errors(s)[-1]


def test_the_bound_follows_h_max_and_h_d():
    """The bound is h / min(h_max, h_d) <= MAX_SUBSTEPS: 2 s at 10 us sub-steps is refused."""
    s = instance("RobotPlant", h_max=1e-5)
    assert s.do_step(0.0, 2.0) is False
    assert "(h / min(h_max, h_d) = 200000); take steps of at most 1.0" in errors(s)[-1]
    ok = instance("RobotPlant", h_max=1e-2, h_d=1e-2)
    assert ok.do_step(0.0, 10.0)                       # 1000 samples: accepted


# -- item 16: FMU states ---------------------------------------------------------------

def _robot_state():
    s = instance("RobotPlant")
    s.tau_l, s.tau_r = 0.3, 0.2
    for k in range(5):
        s.do_step(k * 1e-3, 1e-3)
    return json.loads(snapshot(s))


def _index(model, name):
    return [v.name for v in CLASSES[model].VARIABLES].index(name)


def _edit(path, value):
    """A function that sets state[path...] = value on a copy."""
    def edit(state):
        state = copy.deepcopy(state)
        target = state
        for key in path[:-1]:
            target = target[key]
        if value is _DELETE:
            del target[path[-1]]
        else:
            target[path[-1]] = value
        return state
    return edit


_DELETE = object()
_X = _index("RobotPlant", "x")
_M = _index("RobotPlant", "m")
_SEED = _index("RobotPlant", "seed")
_TAU = _index("RobotPlant", "tau_l")

BAD_STATES = [
    ("values are strings", lambda st: {**st, "values": [str(v) for v in st["values"]]},
     "state value of m = '10.0' is not a number"),
    ("one value a string", _edit(("values", _X), "1.0"), "state value of x = '1.0' is not a number"),
    ("a bool", _edit(("values", _X), True), "state value of x = True is not a number"),
    ("too few values", lambda st: {**st, "values": st["values"][:-1]}, "entries; this model has"),
    ("values not a list", _edit(("values",), {"x": 1.0}), "state 'values' = {'x': 1.0} is not a list"),
    ("an output NaN", _edit(("values", _X), math.nan), "state value x = nan is not a finite number"),
    ("a parameter out of range", _edit(("values", _M), -1.0), "state value m = -1.0 must be > 0"),
    ("an Integer as a float", _edit(("values", _SEED), 1.5), "state value of seed = 1.5 is not a 32-bit integer"),
    ("an Integer out of range", _edit(("values", _SEED), 2**40), "state value of seed = 1099511627776 is not a 32-bit"),
    ("time NaN", _edit(("time",), math.nan), "state 'time' = nan is not a finite number"),
    ("time a string", _edit(("time",), "0.005"), "state 'time' = '0.005' is not a finite number"),
    ("initialized a string", _edit(("initialized",), "yes"), "state 'initialized' = 'yes' is not a boolean"),
    ("warned not strings", _edit(("warned",), [1]), "state 'warned' = [1] is not a list of strings"),
    ("a key missing", _edit(("extra",), _DELETE), "missing: extra"),
    ("an unknown key", _edit(("rng",), [1, 2]), "unknown: rng"),
    ("integrator state strings", _edit(("extra", "state"), ["0"] * 5), "must be {\"state\": [x, y, theta, v, omega]}"),
    ("integrator state short", _edit(("extra", "state"), [0.0] * 4), "five finite numbers"),
    ("integrator state NaN", _edit(("extra", "state", 0), math.nan), "five finite numbers"),
    ("extra missing when initialized", _edit(("extra",), None), "state 'extra' is null in an initialized state"),
    ("not an object", lambda st: [1, 2, 3], "the FMU state is a list"),
]


@pytest.mark.parametrize("what,edit,message", BAD_STATES, ids=[c[0] for c in BAD_STATES])
def test_a_bad_state_is_refused_and_the_instance_keeps_its_state(what, edit, message):
    good = _robot_state()
    s = instance("RobotPlant")
    s.tau_l = 0.1
    s.do_step(0.0, 1e-3)
    before, outs = snapshot(s), outputs(s)
    with pytest.raises(StateError) as err:
        s._set_fmu_state(edit(good))
    assert message in str(err.value)
    assert message in errors(s)[-1] and "the instance keeps its state" in errors(s)[-1]
    assert snapshot(s) == before
    assert all(isinstance(v, float) for v in s.get_real(list(s._real))) and outputs(s) == outs
    assert s.do_step(1e-3, 1e-3) and all(math.isfinite(v) for v in outputs(s))


def test_a_non_finite_input_in_a_state_is_accepted_and_refused_at_the_step():
    """Inputs may be NaN in a state (a host saved after setting one); doStep refuses them."""
    state = _edit(("values", _TAU), math.nan)(_robot_state())
    s = instance("RobotPlant")
    s._set_fmu_state(state)
    assert s.do_step(5e-3, 1e-3) is False and "input tau_l = nan" in errors(s)[-1]


def test_a_state_beyond_the_sample_range_is_restored_and_its_step_refused_naming_the_time():
    """A time the plant can reach but not step from (t / h_d >= 9e15) is a state of its own.

    The step ending there is taken, so getFMUstate gives that time and setFMUstate takes
    it back; the next doStep is refused naming the time, as it is in the instance saved.
    """
    t0 = 9e12 - 0.5                                    # t0 / h_d just below 9e15
    s = CLASSES["RobotPlant"](instance_name=f"RobotPlant_{next(_count)}")
    s.setup_experiment(t0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s.do_step(t0, 1.0) and s.time == 9e12 + 0.5
    saved = json.loads(snapshot(s))
    r = instance("RobotPlant")
    r._set_fmu_state(saved)
    assert snapshot(r) == snapshot(s)
    message = ("t = 9000000000000.5 s is beyond the disturbance's sample range "
               "(|t / h_d| >= 9e15)")
    for x in (s, r):
        before = snapshot(x)
        assert x.do_step(x.time, 1e-3) is False and message in errors(x)[-1]
        assert snapshot(x) == before


@pytest.mark.parametrize("model,key,value,message", [
    ("LeaderTrajectory", ("extra", "t0"), "0", 'must be {"t0": a finite number}'),
    ("LeaderTrajectory", ("values", _index("LeaderTrajectory", "profile")), 7,
     "state value of profile = 7 must be 0 to 4"),
    ("FormationController", ("extra",), {"gains": 1}, "state 'extra' = {'gains': 1} must be null"),
    ("FormationController", ("values", _index("FormationController", "k1")), 0.0,
     "state value k1 = 0.0 must be > 0"),
])
def test_the_other_models_check_their_states(model, key, value, message):
    s = instance(model)
    s.do_step(0.0, 1e-3)
    good = json.loads(snapshot(s))
    before = snapshot(s)
    with pytest.raises(StateError) as err:
        s._set_fmu_state(_edit(key, value)(good))
    assert message in str(err.value)
    assert snapshot(s) == before


def test_a_restored_controller_uses_the_restored_gains():
    """Restoring into an instance with other parameters: the law uses the state's gains."""
    a, b = instance("FormationController"), instance("FormationController", k1=5.0, p1=3.0)
    inputs = dict(x_l=0.1, v_l=1.0, x_f=-1.0, y_f=-1.0, v_f=0.5, omega_f=0.1)
    for s in (a, b):
        for name, value in inputs.items():
            setattr(s, name, value)
    b._set_fmu_state(json.loads(snapshot(a)))
    a.do_step(0.0, 1e-3)
    b.do_step(0.0, 1e-3)
    assert outputs(b) == outputs(a)


@pytest.mark.parametrize("data,message", [
    (b"not json", "not a serialized FMU state (not JSON"),
    (b"\xff\xfe", "not a serialized FMU state"),
    (b"[1, 2]", "the FMU state is a list"),
    (b'{"values": []}', "missing: time, initialized, warned, extra"),
])
def test_deserialize_refuses_what_is_not_a_state(data, message):
    with pytest.raises(StateError) as err:
        CLASSES["RobotPlant"]._fmu_state_from_bytes(data)
    assert message in str(err.value)


# Through the FMU: a refused setFMUstate or deSerializeFMUstate is a Python exception,
# fmi2Error with the wrapper library the build uses (native/pythonfmu-export; it was
# fmi2Fatal with pythonfmu 0.7.0's, on which no further call is allowed, so this runs
# in a child process).
STATE_CHILD = textwrap.dedent("""
    import json, os, sys
    from fmpy.fmi1 import FMICallException
    from formation_fmu.cosim.host import Slave, remove_extractions

    fmu, cases = sys.argv[1], json.loads(sys.argv[2])
    out = {}
    for i, case in enumerate(cases):
        s = Slave(fmu, f"state{i}")
        s.initialize()
        s.set(tau_l=0.3, tau_r=0.2)
        for k in range(5):
            s.fmu.doStep(k * 1e-3, 1e-3)
        before = s.get("x", "y", "theta", "v", "omega")
        data = bytes(s.fmu.serializeFMUstate(s.fmu.getFMUstate()))
        if case["id"] == "strings":          # issue 9 item 16: every value a string
            state = json.loads(data)
            state["values"] = [str(v) for v in state["values"]]
            bad = json.dumps(state).encode()
        else:
            bad = case["bytes"].encode()
        status, after = 0, None
        try:
            s.fmu.setFMUstate(s.fmu.deSerializeFMUstate(bad))
        except FMICallException as exc:
            status = exc.status
        if status in (0, 3):        # OK or fmi2Error: the instance may still be called
            after = s.get("x", "y", "theta", "v", "omega")
        out[case["id"]] = {"status": status, "errors": s.texts("error") + s.texts("fatal"), "before": before,
                           "after": after}
    print(json.dumps(out))
    sys.stdout.flush()
    remove_extractions()
    os._exit(0)
""")


@pytest.fixture(scope="module")
def fmu_state_cases(fmus):
    cases = [{"id": "strings", "values": True}, {"id": "not json", "bytes": "not json"}]
    proc = subprocess.run([sys.executable, "-c", STATE_CHILD, str(fmus["RobotPlant"]),
                           json.dumps(cases)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("case,message", [
    ("strings", "setFMUstate refused: state value of m = '10.0' is not a number"),
    ("not json", "deSerializeFMUstate refused: not a serialized FMU state"),
])
def test_a_bad_serialized_state_is_refused_through_the_fmu(fmu_state_cases, case, message):
    res = fmu_state_cases[case]
    assert res["status"] == 3                         # fmi2Error (the rebuilt wrapper library)
    assert message in " ".join(res["errors"])
    assert res["after"] == res["before"]              # the instance keeps its previous state


# -- fuzz: the FMU inputs, parameters, step sizes and states ---------------------------

ANY_FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                      st.sampled_from([0.0, -0.0, 1e-300, -1e-3, 1e300, math.nan, math.inf]))
SMALL = st.floats(min_value=-5.0, max_value=5.0)
FUZZ = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


def _named(message, names):
    return any(n in message for n in names)


def _check_outcome(s, ok, names):
    """OK with finite outputs, or not OK with a message naming one of *names*."""
    if ok:
        assert all(isinstance(v, float) and math.isfinite(v) for v in outputs(s)), outputs(s)
    else:
        assert errors(s) and _named(errors(s)[-1], names), errors(s)[-1:]


@pytest.mark.parametrize("model", MODELS)
@FUZZ
@given(data=st.data())
def test_fuzz_inputs_and_step_sizes(model, data):
    s = instance(model, **({"profile": 4} if model == "LeaderTrajectory" else {}))
    t = 0.0
    for _ in range(3):
        for name in INPUTS[model]:
            setattr(s, name, data.draw(st.one_of(SMALL, ANY_FLOAT), label=name))
        h = data.draw(st.one_of(st.sampled_from([1e-3, 1e-2, 0.1]), ANY_FLOAT), label="h")
        try:
            ok = s.do_step(t, h)
        except StepArgumentError:                     # fmi2Error, message checked below
            ok = False
        _check_outcome(s, ok, INPUTS[model] + ("communication step size", "state became non-finite"))
        if ok:
            t += h


@pytest.mark.parametrize("model", MODELS)
@FUZZ
@given(data=st.data())
def test_fuzz_parameters(model, data):
    s = CLASSES[model](instance_name=f"fuzz_{next(_count)}")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    chosen = data.draw(st.lists(st.sampled_from(sorted(PARAMETERS[model])), max_size=3,
                                unique=True), label="names")
    for name in chosen:
        v = PARAMETERS[model][name]
        if v.type == "Integer":
            value = data.draw(st.integers(min_value=-2**31, max_value=2**31 - 1), label=name)
        else:
            value = data.draw(ANY_FLOAT, label=name)
        setattr(s, name, value)
    try:
        s.exit_initialization_mode()
    except ParameterError as exc:
        assert any(n in str(exc) for n in chosen), str(exc)
        assert errors(s)
        return
    ok = s.do_step(0.0, 1e-3)
    _check_outcome(s, ok, tuple(chosen) + ("state became non-finite",))


@FUZZ
@given(data=st.data())
def test_fuzz_states(data):
    """Random edits of a valid RobotPlant state: restored and steps finite, or refused unchanged."""
    good = _robot_state()
    state = copy.deepcopy(good)
    junk = st.one_of(ANY_FLOAT, st.text(max_size=3), st.none(), st.booleans(),
                     st.integers(-2**63, 2**63), st.lists(SMALL, max_size=6))
    for _ in range(data.draw(st.integers(1, 3), label="edits")):
        where = data.draw(st.sampled_from(["value", "extra", "time"]), label="where")
        if where == "value":
            state["values"][data.draw(st.integers(0, len(state["values"]) - 1))] = \
                data.draw(junk, label="value")
        elif where == "extra":
            state["extra"]["state"][data.draw(st.integers(0, 4))] = data.draw(junk, label="x")
        else:
            state["time"] = data.draw(junk, label="time")
    if data.draw(st.booleans(), label="replace a key"):        # a whole entry replaced
        key = data.draw(st.sampled_from(["values", "warned", "initialized", "extra"]))
        state[key] = data.draw(junk, label=key)
    s = instance("RobotPlant")
    s.do_step(0.0, 1e-3)
    before = snapshot(s)
    try:
        s._set_fmu_state(state)
    except StateError as exc:
        assert snapshot(s) == before
        assert "state" in str(exc) and errors(s)
        return
    ok = s.do_step(s.time, 1e-3)
    names = INPUTS["RobotPlant"] + ("state became non-finite",)
    if not abs(s.time / s.h_d) < plant.SAMPLE_RANGE:       # no step starts from that time
        names += (f"t = {s.time!r} s is beyond the disturbance's sample range",)
    _check_outcome(s, ok, names)
