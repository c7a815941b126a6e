"""Formation geometry (5)-(9), the sliding surface (14) and the control law, against sympy."""
import math
import random

import numpy as np
import pytest
import sympy as sp

from formation_fmu.core import formation as fm
from formation_fmu.core.params import PAPER_GAINS, PIONEER

# ---------------------------------------------------------------- symbolic model
t = sp.Symbol("t")
xl, yl, thl, vl, wl, al, bl = sp.symbols("x_l y_l theta_l v_l omega_l a_l b_l", real=True)
xf, yf, thf, vf, wf, af, bf = sp.symbols("x_f y_f theta_f v_f omega_f a_f b_f", real=True)
Df, Dl, k1, k2, k3, kappa = sp.symbols("D_f D_l k1 k2 k3 kappa1", real=True)
STATE = (xl, yl, thl, vl, wl, xf, yf, thf, vf, wf)
# time derivatives of the state: kinematics (1) and the accelerations
RATES = (vl * sp.cos(thl), vl * sp.sin(thl), wl, al, bl,
         vf * sp.cos(thf), vf * sp.sin(thf), wf, af, bf)


def printed_surface():
    """S of (14) exactly as printed: M1 times the bracket, with (5)-(10) substituted."""
    xh, yh = xf + Df * sp.cos(thf), yf + Df * sp.sin(thf)              # (5)
    xv, yv = xl + Dl * sp.sin(thl), yl - Dl * sp.cos(thl)              # (7)
    xe, ye, the = xh - xv, yh - yv, thf - thl                           # (9)

    def ddt(expr):
        return sum(sp.diff(expr, s) * r for s, r in zip(STATE, RATES))

    sx, sy, sth = ddt(xe) + k1 * xe, ddt(ye) + k2 * ye, ddt(the) + k3 * the   # (10)
    alpha = sp.tanh(vl / kappa)
    M1 = sp.Matrix([[sp.cos(thf), sp.sin(thf), 0],
                    [-alpha * sp.sin(thf), alpha * sp.cos(thf), 1 - alpha * Df]])
    bracket = sp.Matrix([sx + (1 - alpha * Df) * sp.sin(thf) * sth,
                         sy - (1 - alpha * Df) * sp.cos(thf) * sth + sp.tanh(ye * sth) * sth,
                         alpha * sth])
    S = M1 * bracket
    dS = [sum(sp.diff(S[i], s) * r for s, r in zip(STATE, RATES)) for i in range(2)]
    return S, dS, (xe, ye, the)


ARGS = (xl, yl, thl, vl, wl, al, bl, xf, yf, thf, vf, wf, af, bf, Df, Dl, k1, k2, k3, kappa)
_S, _dS, _E = printed_surface()
S_num = sp.lambdify(ARGS, list(_S), "math")
dS_num = sp.lambdify(ARGS, _dS, "math")
E_num = sp.lambdify(ARGS, list(_E), "math")


def random_case(rng):
    thl_ = rng.uniform(-3, 3)
    return dict(
        x_l=rng.uniform(-5, 5), y_l=rng.uniform(-5, 5), theta_l=thl_,
        v_l=rng.uniform(-1.5, 1.5), omega_l=rng.uniform(-1, 1),
        v_dot_l=rng.uniform(-1, 1), omega_dot_l=rng.uniform(-1, 1),
        x_f=rng.uniform(-5, 5), y_f=rng.uniform(-5, 5),
        theta_f=thl_ + rng.uniform(-2.5, 2.5),      # |theta_e| < pi: no wrap
        v_f=rng.uniform(-1.5, 1.5), omega_f=rng.uniform(-1, 1),
        D_f=rng.uniform(-2.5, 2.5), D_l=rng.uniform(-2.5, 2.5),
        k1=rng.uniform(0.1, 3), k2=rng.uniform(0.1, 3), k3=rng.uniform(0.001, 2),
        kappa1=rng.uniform(0.05, 2))


CASES = [random_case(random.Random(i)) for i in range(200)]


def _sym_args(c, a_f, b_f):
    return (c["x_l"], c["y_l"], c["theta_l"], c["v_l"], c["omega_l"], c["v_dot_l"],
            c["omega_dot_l"], c["x_f"], c["y_f"], c["theta_f"], c["v_f"], c["omega_f"], a_f, b_f,
            c["D_f"], c["D_l"], c["k1"], c["k2"], c["k3"], c["kappa1"])


def test_multiplied_out_surface_equals_printed_eq_14():
    for c in CASES:
        st = fm.surface_terms(**c)
        assert (st.s1, st.s2) == pytest.approx(S_num(*_sym_args(c, 0, 0)), rel=1e-10, abs=1e-10)
        assert (st.x_e, st.y_e, st.theta_e) == pytest.approx(E_num(*_sym_args(c, 0, 0)), abs=1e-12)


def test_dS_dt_is_G_times_follower_acceleration_plus_h():
    """The implemented dS/dt = G z' + h equals sympy's time derivative of (14)."""
    rng = random.Random(99)
    for c in CASES:
        st = fm.surface_terms(**c)
        a_f, b_f = rng.uniform(-2, 2), rng.uniform(-2, 2)
        impl = (a_f + st.g12 * b_f + st.h1, st.g22 * b_f + st.h2)
        ref = dS_num(*_sym_args(c, a_f, b_f))
        assert impl == pytest.approx(ref, rel=1e-9, abs=1e-9)


def test_G_is_not_the_identity_assumed_by_the_printed_16_18():
    """Why (16)-(18) cannot be used as printed: dS/dt depends on z' through G != I."""
    c = CASES[0]
    st = fm.surface_terms(**c)
    assert abs(st.g22 - 1.0) > 1e-3 or abs(st.g12) > 1e-3


@pytest.mark.parametrize("seed", range(30))
def test_law_gives_the_reaching_law_on_the_nominal_model(seed):
    """With tau from control() on the nominal, undisturbed plant, dS/dt = -L S - P sgn(S)."""
    from formation_fmu.core import plant
    rng = random.Random(1000 + seed)
    c = random_case(rng)
    rho_d, phi_d = 2.0, rng.choice([math.pi / 4, -math.pi / 4, 0.3])
    c["D_f"], c["D_l"] = fm.offsets(rho_d, phi_d)
    g, p = PAPER_GAINS._replace(k1=c["k1"], k2=c["k2"], k3=c["k3"], kappa1=c["kappa1"]), PIONEER
    c["v_l"] = abs(c["v_l"]) + 0.3         # Assumption 1: the leader moves
    out = fm.control(c["x_l"], c["y_l"], c["theta_l"], c["v_l"], c["omega_l"], c["v_dot_l"],
                     c["omega_dot_l"], c["x_f"], c["y_f"], c["theta_f"], c["v_f"], c["omega_f"],
                     rho_d, phi_d, g, p, g_min=1e-6)
    assert not out.regularized
    a_f, b_f = plant.accelerations(c["v_f"], c["omega_f"], out.tau_l, out.tau_r, 0, 0, *p)
    dS = dS_num(*_sym_args(c, a_f, b_f))
    want = fm.reaching_law(out.s1, out.s2, g.l1, g.l2, g.p1, g.p2, g.epsilon)
    assert dS == pytest.approx(want, rel=1e-8, abs=1e-8)


def _velocity_by_finite_difference(point, x, y, th, v, w, D, h=1e-6):
    """d/dt of the virtual point's position, moving the robot along (1) for h seconds."""
    now = point(x, y, th, v, w, D)
    mid = th + 0.5 * h * w
    nxt = point(x + h * v * math.cos(mid), y + h * v * math.sin(mid), th + h * w, 0, 0, D)
    return ((nxt[0] - now[0]) / h, (nxt[1] - now[1]) / h), now[3:5]


@pytest.mark.parametrize("i", range(20))
def test_virtual_follower_and_leader_velocities_are_eqs_6_and_8(i):
    c = CASES[i]
    fd, formula = _velocity_by_finite_difference(
        fm.virtual_follower, c["x_f"], c["y_f"], c["theta_f"], c["v_f"], c["omega_f"], c["D_f"])
    assert fd == pytest.approx(formula, abs=1e-5)
    fd, formula = _velocity_by_finite_difference(
        fm.virtual_leader, c["x_l"], c["y_l"], c["theta_l"], c["v_l"], c["omega_l"], c["D_l"])
    assert fd == pytest.approx(formula, abs=1e-5)


@pytest.mark.parametrize("phi_d", [math.pi / 4, -math.pi / 4, 0.0, 2.0, -2.8])
def test_rho_phi_equal_the_desired_pose_when_R_h_meets_R_v(phi_d):
    rho_d, thl_ = 2.0, 0.7
    D_f, D_l = fm.offsets(rho_d, phi_d)
    xv, yv = fm.virtual_leader(3.0, -1.0, thl_, 1, 0, D_l)[:2]
    # follower with the leader's heading whose virtual follower sits on R_v
    x_f, y_f = xv - D_f * math.cos(thl_), yv - D_f * math.sin(thl_)
    rho, phi = fm.formation_measures(3.0, -1.0, thl_, x_f, y_f)
    assert rho == pytest.approx(rho_d) and phi == pytest.approx(phi_d)


@pytest.mark.parametrize("v_l,phi_d", [(0.0, math.pi / 4), (1e-9, math.pi / 4), (1.0, math.pi / 2),
                                       (0.0, math.pi / 2), (-1e-12, 0.1)])
def test_singular_G_gives_finite_bounded_torques(v_l, phi_d):
    """Leader stopped (alpha = 0) or D_f = 0: no NaN/Inf, torques within tau_max, flagged."""
    rng = random.Random(5)
    for _ in range(50):
        c = random_case(rng)
        out = fm.control(c["x_l"], c["y_l"], c["theta_l"], v_l, 0.0, 0.0, 0.0,
                         c["x_f"], c["y_f"], c["theta_f"], c["v_f"], c["omega_f"],
                         2.0, phi_d, PAPER_GAINS, PIONEER, g_min=1e-3, tau_max=50.0)
        assert all(math.isfinite(v) for v in out[:10])
        assert abs(out.tau_l) <= 50.0 and abs(out.tau_r) <= 50.0
        if abs(out.det_G) < 1e-3:
            assert out.regularized


def test_solve_g_is_exact_above_and_continuous_at_the_threshold():
    z1, z2, reg = fm.solve_g(0.3, 2.0, 1.0, 4.0, 1e-3)
    assert (z1 + 0.3 * z2, 2.0 * z2, reg) == (1.0, 4.0, False)
    above = fm.solve_g(0.0, 1e-3, 0.0, 1.0, 1e-3)[1]
    below = fm.solve_g(0.0, 1e-3 * (1 - 1e-9), 0.0, 1.0, 1e-3)[1]
    assert below == pytest.approx(above, rel=1e-6)
    assert fm.solve_g(0.0, 0.0, 1.0, 1.0, 1e-3)[:2] == (1.0, 0.0)


@pytest.mark.parametrize("s,eps,want", [(0.3, 0.0, 1.0), (-0.3, 0.0, -1.0), (0.0, 0.0, 0.0),
                                        (0.05, 0.1, 0.5), (-0.5, 0.1, -1.0)])
def test_switching_is_sgn_or_boundary_layer(s, eps, want):
    assert fm.switching(s, eps) == want


def test_G_invertible_for_paper_offsets():
    """|q| <= 1.19968, so with |D_f| = 1.414 > 1.2 and alpha > 0, det G never vanishes."""
    u = np.linspace(-10, 10, 200001)
    q = np.tanh(u) + u * (1 - np.tanh(u) ** 2)
    assert np.max(np.abs(q)) == pytest.approx(1.19968, abs=1e-5)
    D_f = fm.offsets(2.0, math.pi / 4)[0]
    assert D_f - np.max(np.abs(q)) > 0.2
