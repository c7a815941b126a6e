"""The plant (1)-(4), its integrator, the computed torque and the disturbance."""
import random

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from formation_fmu.core import plant
from formation_fmu.core.params import PIONEER


def random_robot(rng):
    return (rng.uniform(5, 20), rng.uniform(0.1, 2), rng.uniform(0.03, 0.2),
            rng.uniform(0.1, 0.4), rng.uniform(-0.1, 0.1))


@pytest.mark.parametrize("seed", range(20))
def test_computed_torque_inverts_the_dynamics(seed):
    """tau = H z'* + F applied to (4) with f = 0 gives back z'*."""
    rng = random.Random(seed)
    m, I, r, b, d = random_robot(rng)
    v, w, a, alpha = (rng.uniform(-2, 2) for _ in range(4))
    tl, tr = plant.computed_torque(a, alpha, v, w, m, I, r, b, d)
    got = plant.accelerations(v, w, tl, tr, 0.0, 0.0, m, I, r, b, d)
    assert got == pytest.approx((a, alpha), abs=1e-12)


def test_dynamics_match_the_matrices_of_eq_3():
    """v', omega' equal H^-1 (tau - F) - f with H, F built as matrices from J^T B."""
    m, I, r, b, d = 9.0, 0.7, 0.1, 0.2, 0.08
    v, w, tl, tr, f1, f2 = 0.4, -0.3, 1.2, 0.7, 0.1, -0.2
    JtB = np.array([[1, 1], [-b, b]]) / r
    H = np.linalg.solve(JtB, np.diag([m, I]))
    F = np.linalg.solve(JtB, np.array([-m * d * w * w, m * d * v * w]))
    zdot = np.linalg.solve(H, np.array([tl, tr]) - F) - np.array([f1, f2])
    assert plant.accelerations(v, w, tl, tr, f1, f2, m, I, r, b, d) == pytest.approx(zdot, abs=1e-13)


def test_newton_euler_of_the_centre_of_mass():
    """With the COM a distance d ahead: m (v' - d w^2) = wheel force, I_P w' + m d v w = wheel moment."""
    m, I, r, b, d = PIONEER
    v, w, tl, tr = 0.8, 0.5, 0.3, -0.1
    vd, wd = plant.accelerations(v, w, tl, tr, 0, 0, m, I, r, b, d)
    assert m * (vd - d * w * w) == pytest.approx((tl + tr) / r)
    assert I * wd + m * d * v * w == pytest.approx(b * (tr - tl) / r)


def test_rk4_matches_solve_ivp_over_one_second():
    """Fixed-step RK4 at 1 ms against a tight adaptive reference: within 1e-8 after 1 s."""
    p = PIONEER
    tau = (0.6, 0.9)
    f = (0.1, -0.2)
    x0 = (0.2, -0.3, 0.4, 0.5, -0.6)
    state = plant.integrate(x0, 1.0, 1e-3, *tau, *f, *p)

    def rhs(t, x):
        return plant.update(t, x, (*tau, *f), p)

    ref = solve_ivp(rhs, (0.0, 1.0), x0, method="DOP853", rtol=1e-13, atol=1e-14).y[:, -1]
    assert np.max(np.abs(np.array(state) - ref)) < 1e-8


def test_update_accepts_a_dict_of_params():
    x = (0, 0, 0.1, 1.0, 0.2)
    u = (0.1, 0.2, 0.0, 0.0)
    assert plant.update(0, x, u, PIONEER._asdict()) == plant.update(0, x, u, PIONEER)


@pytest.mark.parametrize("h,h_max,n", [(1e-3, 1e-3, 1), (0.01, 1e-3, 10), (2.5e-3, 1e-3, 3),
                                       (1e-4, 1e-3, 1), (0.02, 0.005, 4)])
def test_substeps_never_exceed_h_max(h, h_max, n):
    assert plant.substeps(h, h_max) == n
    assert h / n <= h_max * (1 + 1e-12)


def test_integrate_is_a_sequence_of_rk4_steps():
    p = PIONEER
    x = (0, 0, 0, 0.3, 0.1)
    a = plant.integrate(x, 0.004, 1e-3, 0.2, 0.1, 0, 0, *p)
    b = x
    for _ in range(4):
        b = plant.rk4_step(b, 0.001, 0.2, 0.1, 0, 0, *p)
    assert a == b


def test_wheel_speeds_roll_without_slip():
    r, b = 0.1, 0.2
    wl, wr = plant.wheel_speeds(1.0, 0.5, r, b)
    assert (wl * r + wr * r) / 2 == pytest.approx(1.0)
    assert (wr * r - wl * r) / (2 * b) == pytest.approx(0.5)


class TestDisturbance:
    def test_bounded_and_roughly_normal(self):
        dist = plant.Disturbance(7, (0.5, 0.3), (0.25, 0.15))
        f = np.array([dist.sample() for _ in range(20000)])
        assert np.all(np.abs(f[:, 0]) <= 0.5) and np.all(np.abs(f[:, 1]) <= 0.3)
        # clipped at 2 sigma: about 4.6 % of samples sit on the bound
        on_bound = np.mean(np.abs(f[:, 0]) == 0.5)
        assert 0.03 < on_bound < 0.065
        assert abs(np.mean(f[:, 0])) < 0.01
        inner = f[np.abs(f[:, 0]) < 0.5, 0]
        assert 0.2 < np.std(inner) < 0.25

    def test_same_seed_same_sequence_other_seed_other_sequence(self):
        a = [plant.Disturbance(3, (0.5, 0.5), (0.25, 0.25)).sample() for _ in range(1)]
        b = [plant.Disturbance(3, (0.5, 0.5), (0.25, 0.25)).sample() for _ in range(1)]
        c = [plant.Disturbance(4, (0.5, 0.5), (0.25, 0.25)).sample() for _ in range(1)]
        assert a == b and a != c

    def test_zero_bound_is_off_and_draws_nothing(self):
        off = plant.Disturbance(5, (0.0, 0.5), (0.25, 0.25))
        only2 = [off.sample() for _ in range(10)]
        assert all(f1 == 0.0 for f1, _ in only2)
        assert plant.Disturbance(5, (0.0, 0.0), (0.25, 0.25)).sample() == (0.0, 0.0)

    def test_state_round_trip_through_json(self):
        import json
        dist = plant.Disturbance(11, (0.5, 0.5), (0.25, 0.25))
        for _ in range(3):
            dist.sample()
        saved = json.loads(json.dumps(dist.getstate()))
        ahead = [dist.sample() for _ in range(5)]
        dist.setstate(saved)
        assert [dist.sample() for _ in range(5)] == ahead
