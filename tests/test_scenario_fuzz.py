"""A hypothesis fuzz test of the scenario reader (issue 20): whatever the text or the data, the
reader returns a checked ScenarioFile or raises its one-line ScenarioFileError naming the file,
never another exception (a traceback for a user).

Three sources of input: any text; TOML built from the format's own keys with values of every
type and extreme (NaN, infinities, integers beyond 64 bits, control characters, deep arrays);
and the shipped files with one key path set to such a value (what ``--vary`` does).
"""
import copy
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formation_fmu.scenarios.reader import ScenarioFileError, builtin, from_data, loads

SETTINGS = settings(max_examples=300, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

KEYS = ["name", "description", "experiment", "leader", "followers", "plant", "controller",
        "disturbance", "schedule", "start_time", "stop_time", "step_size", "algorithm",
        "profile", "x0", "y0", "theta0", "v_ref", "radius", "v_in", "omega_in", "follows",
        "rho_d", "phi_d", "seed", "m", "I", "p1", "epsilon", "f_m1", "h_d", "time", "set",
        "ramp", "follower1.rho_d", "leader.v_in", "follower1.phi_d", "unknown"]

SCALARS = st.one_of(
    st.booleans(), st.none(),
    st.integers(min_value=-2**70, max_value=2**70),
    st.sampled_from([0, 1, -1, 2**31 - 1, 2**31, -2**31 - 1, 2**63, 10**20]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-300, 5e-324, 1e308, -1e308, 0.001, 20.0]),
    st.text(max_size=20),
    st.sampled_from(["line", "circle", "input", "leader", "follower1", "jacobi", "a\x01b",
                     "\ufffe", "x" * 200, ""]),
)


def _values(depth):
    if depth == 0:
        return SCALARS
    inner = _values(depth - 1)
    return st.one_of(SCALARS, st.lists(inner, max_size=4),
                     st.dictionaries(st.sampled_from(KEYS), inner, max_size=6))


VALUES = _values(4)


def _check(call):
    try:
        sf = call()
    except ScenarioFileError as exc:
        message = str(exc)
        assert message and "\n" not in message and len(message) < 2000, message
        return None
    assert sf.scenario.components[0].name == "leader"
    return sf


def _toml_scalar(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + "".join(c if c.isalnum() or c in " ._-" else f"\\u{ord(c):04x}"
                             if ord(c) < 0x10000 else f"\\U{ord(c):08x}" for c in v) + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_scalar(x) for x in v if x is not None) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f'"{k}" = {_toml_scalar(x)}' for k, x in v.items()
                               if x is not None) + "}"
    return '""'


@SETTINGS
@given(st.text(max_size=400))
def test_any_text_is_a_scenario_or_one_line(text):
    _check(lambda: loads(text, "f.toml"))


@SETTINGS
@given(st.dictionaries(st.sampled_from(KEYS), VALUES, max_size=10))
def test_any_data_of_the_formats_keys_is_a_scenario_or_one_line(data):
    data = {k: v for k, v in data.items() if v is not None}
    _check(lambda: from_data(data, "f.toml"))
    text = "\n".join(f'"{k}" = {_toml_scalar(v)}' for k, v in data.items() if v is not None)
    _check(lambda: loads(text, "f.toml"))


PATHS = ["name", "description", "experiment.stop_time", "experiment.step_size",
         "experiment.start_time", "experiment.algorithm", "leader.profile", "leader.v_ref",
         "leader.radius", "leader.v_in", "plant.m", "controller.p1", "controller.epsilon",
         "disturbance.seed", "disturbance.f_m1", "disturbance.h_d", "followers",
         "followers[0]", "followers[0].follows", "followers[0].rho_d", "followers[0].seed",
         "followers[0].name", "followers[1].plant", "followers[1].plant.m",
         "followers[1].controller.kappa1", "followers[0].disturbance", "schedule",
         "schedule[0]", "schedule[0].time", "schedule[0].set", "schedule[0].ramp"]


def _set(data, path, value):
    node = data
    parts = path.replace("]", "").replace("[", ".").split(".")
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        key = int(part) if part.isdigit() else part
        if isinstance(key, int):
            if not isinstance(node, list) or key >= len(node):
                return
        elif not isinstance(node, dict):
            return
        if last:
            node[key] = value
        else:
            if isinstance(key, str) and key not in node:
                node[key] = [{}] if parts[i + 1].isdigit() else {}
            node = node[key]


@SETTINGS
@given(st.sampled_from(["paper", "line_to_wedge", "leader_stop", "wedge6"]),
       st.lists(st.tuples(st.sampled_from(PATHS), VALUES), min_size=1, max_size=3))
def test_a_shipped_file_with_any_value_at_a_key_is_a_scenario_or_one_line(name, edits):
    data = copy.deepcopy(builtin(name).data)
    for path, value in edits:
        if value is not None:
            _set(data, path, value)
    _check(lambda: from_data(data, f"{name}.toml"))


@pytest.mark.parametrize("name", ["paper", "wedge6", "leader_stop"])
def test_the_fuzzing_reaches_valid_scenarios_too(name):
    """The shipped files load, and one edit within range keeps them loading: the fuzz test
    above is not only a test of refusals."""
    data = copy.deepcopy(builtin(name).data)
    _set(data, "controller.p1", 2.0)
    assert _check(lambda: from_data(data, f"{name}.toml")) is not None
