"""The formation errors of a whole run (analysis.metrics.formation_errors, on arrays through
ELEMENTWISE, and through the compiled errors of _errors.c) are the core's scalar formulas row by
row, bit for bit (issue 21: a sweep run's metrics at a fraction of their former cost, no result
changed)."""
import math
import sys
import warnings

import numpy as np
import pytest

from formation_fmu.analysis import metrics
from formation_fmu.analysis.metrics import ELEMENTWISE, Pair, formation_errors, needed_outputs
from formation_fmu.core.formation import formation_measures, wrap_angle

COMPILED = sys.version_info[:2] in metrics.COMPILED_HYPOT_OF


def _errors_module():
    """formation_fmu.analysis._errors (built with the package on the Pythons it ports)."""
    import importlib
    return importlib.import_module("formation_fmu.analysis._errors")


@pytest.fixture(params=["compiled", "elementwise"])
def path(request, monkeypatch):
    """formation_errors through the compiled errors, or through ELEMENTWISE alone."""
    if request.param == "compiled":
        if not COMPILED:
            pytest.skip(f"the compiled errors port the hypot of {metrics.COMPILED_HYPOT_OF}")
        assert metrics._compiled() is not None, "formation_fmu.analysis._errors is not built"
    else:
        monkeypatch.setattr(metrics, "_compiled", lambda: None)
    return request.param


def _per_row(data, pair):
    """The errors as the core gives them, one row at a time (what formation_errors did)."""
    e_rho, e_phi = [], []
    for k in range(len(data)):
        rho, phi = formation_measures(*(float(data[f"{c}.{v}"][k]) for c, v in (
            (pair.leader, "x"), (pair.leader, "y"), (pair.leader, "theta"),
            (pair.follower, "x"), (pair.follower, "y"))))
        rho_d = pair.rho_d if pair.rho_d_t is None else float(pair.rho_d_t[k])
        phi_d = pair.phi_d if pair.phi_d_t is None else float(pair.phi_d_t[k])
        e_rho.append(rho_d - rho)
        e_phi.append(wrap_angle(phi_d - phi))
    return np.array(e_rho), np.array(e_phi)


def _poses(n, seed):
    rng = np.random.default_rng(seed)
    names = ["time", "l.x", "l.y", "l.theta", "f.x", "f.y"]
    data = np.zeros(n, [(name, float) for name in names])
    data["time"] = np.arange(n) * 1e-3
    for name in names[1:]:
        data[name] = rng.normal(0, 10, n) * rng.choice([1e-9, 1.0, 1e6], n)
    data["l.theta"][:8] = [0.0, math.pi, -math.pi, 3 * math.pi, 1e300, -0.0, 2e-310, 7.0]
    data["f.x"][:4] = data["l.x"][:4]                  # rho = 0 and phi = atan2(0, 0)
    data["f.y"][:4] = data["l.y"][:4]
    return data


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_errors_of_arrays_are_the_cores_row_by_row(seed, path):
    data = _poses(5000, seed)
    rng = np.random.default_rng(seed + 10)
    for pair in (Pair("f", "c", "l", 2.0, math.pi / 4),
                 Pair("f", "c", "l", 2.0, -3.0, rho_d_t=rng.uniform(0, 5, 5000),
                      phi_d_t=rng.uniform(-7, 7, 5000))):
        got, want = formation_errors(data, pair), _per_row(data, pair)
        for g, w in zip(got, want):
            assert g.dtype == np.float64 and g.shape == w.shape
            assert np.array_equal(g.view(np.int64), w.view(np.int64))   # bit for bit (and -0.0)


def test_errors_of_a_paper_run_are_the_cores_row_by_row(native_build, path):
    from formation_fmu.pipeline.scenario import ScenarioRuns
    from formation_fmu.scenarios.reader import builtin
    sf = builtin("paper")
    pairs = [Pair(f.name, f.controller, f.follows, f.rho_d, f.phi_d) for f in sf.followers]
    runs = ScenarioRuns()
    try:
        data = runs.run(sf, native_build[0], stop_time=2.0, outputs=needed_outputs(pairs)).data
    finally:
        runs.close()
    for pair in pairs:
        for g, w in zip(formation_errors(data, pair), _per_row(data, pair)):
            assert np.array_equal(g.view(np.int64), w.view(np.int64))


def test_elementwise_is_math_on_each_element():
    x = np.array([[0.5, -1e-300], [2e-310, math.nan]])
    got = ELEMENTWISE.sin(x)
    assert got.shape == (2, 2) and got[0].tolist() == [math.sin(0.5), math.sin(-1e-300)]
    assert got[1, 0] == math.sin(2e-310) and math.isnan(got[1, 1])
    assert ELEMENTWISE.atan2(np.array([1.0, -0.0]), -1.0).tolist() == [math.atan2(1.0, -1.0),
                                                                       math.atan2(-0.0, -1.0)]
    assert ELEMENTWISE.hypot(np.array([3e300]), np.array([4e300])).tolist() == [5e300]
    with pytest.raises(ValueError):                 # as math.sin(inf), the row-by-row errors
        ELEMENTWISE.sin(np.array([math.inf]))


def _bits(x):
    return np.asarray(x, float).view(np.int64)


@pytest.mark.skipif(not COMPILED, reason="the compiled errors port CPython 3.10/3.11's hypot")
def test_compiled_hypot_and_atan2_are_maths():
    """_errors.c's py_hypot and py_atan2 are math.hypot and math.atan2, bit for bit: 10^6 pairs
    over the whole range of doubles (subnormal, tiny, huge, ratios up to 1e17), and the special
    values."""
    E = _errors_module()
    rng = np.random.default_rng(7)
    n = 125_000
    x = rng.normal(0, 1, n) * 10.0 ** rng.integers(-320, 308, n)
    with np.errstate(over="ignore"):                     # some y are infinite: kept
        y = x * rng.choice([1.0, -1.0, 1e-8, 1e8, 1e-17, 1.0 + 2**-52], n)
    y[: n // 2] = rng.normal(0, 1, n // 2) * 10.0 ** rng.integers(-320, 308, n // 2)
    special = [0.0, -0.0, 5e-324, -5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
               math.inf, -math.inf, math.nan, 1.0, -1.0, 3.0, 4.0]
    pairs = list(zip(x.tolist(), y.tolist())) + [(a, b) for a in special for b in special]
    for f, g in ((math.hypot, E.hypot), (math.atan2, E.atan2)):
        want = [f(a, b) for a, b in pairs]
        got = [g(a, b) for a, b in pairs]
        same = (_bits(got) == _bits(want)) | (np.isnan(got) & np.isnan(want))
        assert same.all(), [(pairs[i], got[i], want[i]) for i in np.flatnonzero(~same)[:5]]


@pytest.mark.skipif(not COMPILED, reason="the compiled errors port CPython 3.10/3.11's hypot")
def test_compiled_errors_take_the_rows_they_compute():
    """The compiled errors take a run's rows (so the tests above hold them, not ELEMENTWISE) and
    leave to ELEMENTWISE a run with a value that is not finite or above 1e300 in size."""
    E = _errors_module()
    data = _poses(1000, 3)
    cols = [np.ascontiguousarray(data[n]) for n in ("l.x", "l.y", "l.theta", "f.x", "f.y")]
    e_rho, e_phi = np.empty(1000), np.empty(1000)
    assert E.errors(*cols, 2.0, 0.5, e_rho, e_phi) is True
    want = _per_row(data, Pair("f", "c", "l", 2.0, 0.5))
    assert np.array_equal(_bits(e_rho), _bits(want[0])) and np.array_equal(_bits(e_phi),
                                                                           _bits(want[1]))
    for k, value in ((0, math.inf), (3, math.nan), (1, 1.5e300), (4, -2e300)):
        bad = [c.copy() for c in cols]
        bad[k][500] = value
        assert E.errors(*bad, 2.0, 0.5, e_rho, e_phi) is False
    assert E.errors(*cols, math.nan, 0.5, e_rho, e_phi) is False
    with pytest.raises(ValueError):
        E.errors(*cols[:4], cols[4][:10], 2.0, 0.5, e_rho, e_phi)


def test_errors_beyond_the_compiled_rows_are_as_before(monkeypatch):
    """A run with an infinite heading raises math's ValueError, one with poses near the largest
    double gives ELEMENTWISE's values and numpy's overflow warning: with the compiled errors
    built or not."""
    data = _poses(200, 4)
    pair = Pair("f", "c", "l", 2.0, 0.5)
    data["l.x"][7], data["f.x"][7] = 1.5e308, -1.5e308          # dx overflows: inf
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        got = formation_errors(data, pair)
    monkeypatch.setattr(metrics, "_compiled", lambda: None)
    with warnings.catch_warnings(record=True) as before:
        warnings.simplefilter("always")
        want = formation_errors(data, pair)
    assert [str(w.message) for w in caught] == [str(w.message) for w in before] != []
    for g, w in zip(got, want):
        assert np.array_equal(_bits(g), _bits(w))
    data["l.theta"][3] = math.inf
    monkeypatch.undo()
    with pytest.raises(ValueError, match="math domain error"), np.errstate(over="ignore"):
        formation_errors(data, pair)
