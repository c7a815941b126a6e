"""The formation errors of a whole run (analysis.metrics.formation_errors, on arrays through
ELEMENTWISE) are the core's scalar formulas row by row, bit for bit (issue 21: a sweep run's
metrics at a fraction of their former cost, no result changed)."""
import math

import numpy as np
import pytest

from formation_fmu.analysis.metrics import ELEMENTWISE, Pair, formation_errors, needed_outputs
from formation_fmu.core.formation import formation_measures, wrap_angle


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
def test_errors_of_arrays_are_the_cores_row_by_row(seed):
    data = _poses(5000, seed)
    rng = np.random.default_rng(seed + 10)
    for pair in (Pair("f", "c", "l", 2.0, math.pi / 4),
                 Pair("f", "c", "l", 2.0, -3.0, rho_d_t=rng.uniform(0, 5, 5000),
                      phi_d_t=rng.uniform(-7, 7, 5000))):
        got, want = formation_errors(data, pair), _per_row(data, pair)
        for g, w in zip(got, want):
            assert g.dtype == np.float64 and g.shape == w.shape
            assert np.array_equal(g.view(np.int64), w.view(np.int64))   # bit for bit (and -0.0)


def test_errors_of_a_paper_run_are_the_cores_row_by_row(native_build):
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
