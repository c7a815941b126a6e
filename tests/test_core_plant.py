"""The plant (1)-(4), its integrator, the computed torque and the disturbance."""
import math
import random
import re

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
        """Kinematics (1) and dynamics (4): (x', y', theta', v', omega')."""
        v_dot, omega_dot = plant.accelerations(x[3], x[4], *tau, *f, *p)
        return (x[3] * np.cos(x[2]), x[3] * np.sin(x[2]), x[4], v_dot, omega_dot)

    ref = solve_ivp(rhs, (0.0, 1.0), x0, method="DOP853", rtol=1e-13, atol=1e-14).y[:, -1]
    assert np.max(np.abs(np.array(state) - ref)) < 1e-8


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


# -- the counter-based disturbance (DISTURBANCE_SPEC, issue 7 part 3) -------------

#: SplitMix64 seeded with 0: its first three next() outputs, as published with
#: the generator (Vigna's splitmix64.c; also the test vector of many ports).
SPLITMIX64_SEED0 = (0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F)


def test_mix64_is_splitmix64s_output_for_seed_0():
    """SplitMix64's next() is mix64(state += gamma): mix64(k * gamma) for k = 1, 2, 3."""
    assert tuple(plant.mix64(k * plant.GOLDEN_GAMMA) for k in (1, 2, 3)) == SPLITMIX64_SEED0


def _uniform_numpy(seed, k, j):
    """u(k, j) of the spec with numpy's wrapping uint64 arithmetic, an independent
    implementation of the modulo-2**64 operations (as C's uint64_t does them)."""
    def mix(z):
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))
    with np.errstate(over="ignore"):
        key = mix(np.array(seed, dtype=np.int64).astype(np.uint64))
        w = mix(key + (np.uint64(4) * k.astype(np.uint64) + np.uint64(j + 1))
                * np.uint64(0x9E3779B97F4A7C15))
    return ((w >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0 ** -53


@pytest.mark.parametrize("seed", [0, 1, 2, -1, -(2**31), 2**31 - 1, 123456789])
def test_uniforms_match_a_uint64_implementation(seed):
    k = np.arange(0, 5000, dtype=np.int64) * 7919          # spread over large indices too
    key = plant.disturbance_key(seed)
    for j in range(4):
        ref = _uniform_numpy(seed, k, j)
        got = np.array([plant.uniform(key, int(kk), j) for kk in k])
        assert np.array_equal(got, ref)
        assert np.all((got > 0.0) & (got <= 1.0))


def test_sample_is_box_muller_of_the_uniforms_clipped():
    seed, f_max, sigma = 9, (0.5, 0.3), (0.25, 0.2)
    key = plant.disturbance_key(seed)
    for k in (0, 1, 17, 10**6, 2**40):
        u = [plant.uniform(key, k, j) for j in range(4)]
        g = [math.sqrt(-2 * math.log(u[0])) * math.cos(2 * math.pi * u[1]),
             math.sqrt(-2 * math.log(u[2])) * math.cos(2 * math.pi * u[3])]
        expect = tuple(min(max(s * gi, -fm), fm) for s, gi, fm in zip(sigma, g, f_max))
        assert plant.disturbance_sample(seed, k, f_max, sigma) == expect


def test_disturbance_bounded_and_roughly_normal():
    f = np.array([plant.disturbance_sample(7, k, (0.5, 0.3), (0.25, 0.15)) for k in range(20000)])
    assert np.all(np.abs(f[:, 0]) <= 0.5) and np.all(np.abs(f[:, 1]) <= 0.3)
    # clipped at 2 sigma: about 4.6 % of samples sit on the bound
    on_bound = np.mean(np.abs(f[:, 0]) == 0.5)
    assert 0.03 < on_bound < 0.065
    assert abs(np.mean(f[:, 0])) < 0.01 and abs(np.mean(f[:, 1])) < 0.01
    inner = f[np.abs(f[:, 0]) < 0.5, 0]
    assert 0.2 < np.std(inner) < 0.25
    # consecutive samples uncorrelated, the two components too
    assert abs(np.corrcoef(f[:-1, 0], f[1:, 0])[0, 1]) < 0.03
    assert abs(np.corrcoef(f[:, 0], f[:, 1])[0, 1]) < 0.03


def test_disturbance_is_a_pure_function_of_seed_and_k():
    args = ((0.5, 0.5), (0.25, 0.25))
    ks = list(range(200))
    forward = [plant.disturbance_sample(3, k, *args) for k in ks]
    backward = [plant.disturbance_sample(3, k, *args) for k in reversed(ks)][::-1]
    assert forward == backward                            # no hidden state, any order
    assert forward != [plant.disturbance_sample(4, k, *args) for k in ks]
    assert len(set(forward)) == len(forward)


def test_zero_bound_is_exactly_zero_and_leaves_the_other_component():
    on = [plant.disturbance_sample(5, k, (0.5, 0.5), (0.25, 0.25)) for k in range(50)]
    off = [plant.disturbance_sample(5, k, (0.0, 0.5), (0.25, 0.25)) for k in range(50)]
    assert all(a == 0.0 and math.copysign(1, a) == 1 for a, _ in off)
    assert [b for _, b in off] == [b for _, b in on]
    assert plant.disturbance_sample(5, 3, (0.0, 0.0), (0.25, 0.25)) == (0.0, 0.0)


@pytest.mark.parametrize("t,h_d,k", [(0.0, 1e-3, 0), (0.0035, 1e-3, 3), (0.003, 1e-3, 3),
                                     (0.1 + 0.2, 0.1, 3), (2.9999999999e-3, 1e-3, 3),
                                     (2.99e-3, 1e-3, 2), (12345 * 1e-3, 1e-3, 12345)])
def test_sample_index(t, h_d, k):
    assert plant.sample_index(t, h_d) == k


@pytest.mark.parametrize("t,h,h_d,expect", [
    (0.0, 1e-3, 1e-3, [(0, 1e-3)]),
    (0.0, 8e-3, 1e-3, [(k, 1e-3) for k in range(8)]),
    (0.0005, 2e-3, 1e-3, [(0, 5e-4), (1, 1e-3), (2, 5e-4)]),
    (0.0, 0.5e-3, 1e-3, [(0, 0.5e-3)]),
    (0.0005, 0.5e-3, 1e-3, [(0, 0.5e-3)]),
    (0.001, 0.0025, 2e-3, [(0, 1e-3), (1, 1.5e-3)]),
    # boundaries within 1e-6 h_d of either end are not split points
    (1e-3 - 1e-13, 1e-3, 1e-3, [(1, 1e-3)]),
    (1e-3 - 5e-10, 1e-3, 1e-3, [(1, 1e-3)]),
    (1e-3 - 2e-9, 1e-3, 1e-3, [(0, 2e-9), (1, 1e-3 - 2e-9)]),
    (0.0, 2e-3 + 1e-13, 1e-3, [(0, 1e-3), (1, 1e-3 + 1e-13)]),
    (0.0, 2e-3 - 1e-13, 1e-3, [(0, 1e-3), (1, 1e-3 - 1e-13)]),
])
def test_sample_pieces(t, h, h_d, expect):
    got = plant.sample_pieces(t, h, h_d)
    assert [k for k, _ in got] == [k for k, _ in expect]
    assert [dt for _, dt in got] == pytest.approx([dt for _, dt in expect], abs=1e-15)
    assert sum(dt for _, dt in got) == pytest.approx(h, abs=1e-15)


@pytest.mark.parametrize("h", [1e-3, 2e-3, 4e-3, 8e-3])
def test_a_clock_that_adds_h_to_itself_feels_the_same_samples(h):
    """ecos and fmpy's simulate_ssp step from t += h (drift 3.4e-12 s over 20 s at 1 ms):
    every step is split into the same samples as on the exact grid k h."""
    t, n = 0.0, round(20.0 / h)
    for k in range(n):
        got = [j for j, _ in plant.sample_pieces(t, h, 1e-3)]
        assert got == [j for j, _ in plant.sample_pieces(k * h, h, 1e-3)], (k, t)
        t += h


def _drift(h, stop=2.0, h_d=1e-3, seed=1):
    """Zero torque from rest: the states and the disturbance in effect at every t_k."""
    state, rows, forces = (0.0, 0.0, 0.0, 0.0, 0.0), [], []
    n = int(round(stop / h))
    for k in range(n):
        state, f = plant.advance(state, k * h, h, 1e-3, h_d, 0.0, 0.0, 0.0, 0.0, seed,
                                 (0.5, 0.5), (0.25, 0.25), *PIONEER)
        rows.append(state)
        forces.append(f)
    return np.array(rows), np.array(forces)


def test_the_robot_feels_the_same_disturbance_for_any_communication_step():
    """1, 2, 4, 8 ms and zero torque: the same trajectory at the common points (8 ms)."""
    base, fbase = _drift(1e-3)
    assert np.hypot(*base[-1, :2]) > 1e-3                 # the disturbance moves the robot
    for h in (2e-3, 4e-3, 8e-3):
        rows, forces = _drift(h)
        stride = int(round(h / 1e-3))
        assert np.max(np.abs(rows - base[stride - 1::stride])) < 1e-11, h
        # the disturbance of each step's last piece is the 1 ms run's over that ms
        assert np.array_equal(forces, fbase[stride - 1::stride]), h


def test_a_step_straddling_samples_is_the_piecewise_integration():
    p = PIONEER
    s0 = (0.1, 0.2, 0.3, 0.4, 0.5)
    args = (1, (0.5, 0.4), (0.25, 0.2))
    got, f = plant.advance(s0, 0.0005, 0.002, 1e-3, 1e-3, 0.3, 0.2, 0.01, -0.02, *args, *p)
    s = s0
    for k, dt in ((0, 0.0005), (1, 0.001), (2, 0.0005)):
        f1, f2 = plant.disturbance_sample(1, k, *args[1:])
        s = plant.integrate(s, dt, 1e-3, 0.3, 0.2, f1 + 0.01, f2 - 0.02, *p)
    assert got == pytest.approx(s, abs=1e-15)
    assert f == (f1 + 0.01, f2 - 0.02)


@pytest.mark.parametrize("h", [0.0, -1e-3, math.nan, math.inf, -math.inf])
def test_advance_refuses_a_step_that_is_not_positive_and_finite(h):
    with pytest.raises(plant.StepError, match=r"communication step size = .* must be finite and > 0"):
        plant.advance((0,) * 5, 0.0, h, 1e-3, 1e-3, 0, 0, 0, 0, 1, (.5, .5), (.25, .25), *PIONEER)


@pytest.mark.parametrize("h,h_max,h_d,ok", [
    (100.0, 1e-3, 1e-3, True), (100.001, 1e-3, 1e-3, False), (1e300, 1e-3, 1e-3, False),
    (10.0, 1e-3, 1e-5, False), (10.0, 1e-5, 1e-3, False), (1.0, 1e-5, 1e-5, True)])
def test_one_step_does_bounded_work(h, h_max, h_d, ok):
    """Issue 9 item 5: a huge step is refused before any sub-step, naming h."""
    if ok:
        plant.check_step(h, h_max, h_d)
    else:
        message = f"communication step size = {h!r} s needs more than {plant.MAX_SUBSTEPS} RK4"
        with pytest.raises(plant.StepError, match=re.escape(message)):
            plant.check_step(h, h_max, h_d)
