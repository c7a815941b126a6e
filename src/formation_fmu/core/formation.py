"""Formation geometry (5)-(9), sliding surface (10), (14) and the control law.

Notation follows the paper.  The follower f is steered so that its virtual
follower R_h, a distance ``D_f = rho_d cos(phi_d)`` ahead of it, tracks the
virtual leader R_v, a distance ``D_l = rho_d sin(phi_d)`` to the right of the
leader l.

The surface (14), multiplied out (the ``(1 - alpha D_f)`` terms cancel)::

    s1 = cos(th_h) s_x + sin(th_h) s_y + sin(th_h) T s_th
    s2 = alpha ( -sin(th_h) s_x + cos(th_h) s_y + cos(th_h) T s_th )
    T  = tanh(y_e s_th),   alpha = tanh(v_l / kappa1)

S depends on the follower's velocities, so its derivative is affine in the
follower's accelerations z' = [v_f', omega_f']::

    dS/dt = G z' + h
    G = [[1, sin(th_h) q], [0, alpha (D_f + cos(th_h) q)]],  q = T + y_e s_th (1 - T^2)

and ``h`` (everything else) contains the leader's accelerations.  The control
law solves ``G z'* = -h - L S - P sgn(S)``; the computed torque
``tau = H z'* + F`` then gives ``dS/dt = -L S - P sgn(S)`` exactly on the nominal,
disturbance-free model.  See docs/control-law.md for the derivation and every
difference from the printed (16)-(18).
"""
import math
from collections import namedtuple

from .plant import computed_torque

#: Everything the law computes at one instant: errors (9), sliding variables
#: (10), surface (14), and the affine form dS/dt = G z' + h.
SurfaceTerms = namedtuple(
    "SurfaceTerms",
    "x_e y_e theta_e s_x s_y s_theta alpha T s1 s2 g12 g22 h1 h2")

#: Output of :func:`control`.
ControlOutput = namedtuple(
    "ControlOutput",
    "tau_l tau_r v_dot_star omega_dot_star s1 s2 x_e y_e theta_e det_G regularized")


def offsets(rho_d, phi_d):
    """``(D_f, D_l) = rho_d (cos phi_d, sin phi_d)`` [m]."""
    return rho_d * math.cos(phi_d), rho_d * math.sin(phi_d)


def virtual_follower(x_f, y_f, theta_f, v_f, omega_f, D_f):
    """Pose (5) and velocity (6) of the virtual follower R_h.

    Returns
    -------
    (x_h, y_h, theta_h, x_h', y_h', theta_h')
    """
    c, s = math.cos(theta_f), math.sin(theta_f)
    return (x_f + D_f * c, y_f + D_f * s, theta_f,
            c * v_f - D_f * s * omega_f, s * v_f + D_f * c * omega_f, omega_f)


def virtual_leader(x_l, y_l, theta_l, v_l, omega_l, D_l):
    """Pose (7) and velocity (8) of the virtual leader R_v.

    Returns
    -------
    (x_v, y_v, theta_v, x_v', y_v', theta_v')
    """
    c, s = math.cos(theta_l), math.sin(theta_l)
    return (x_l + D_l * s, y_l - D_l * c, theta_l,
            c * (v_l + D_l * omega_l), s * (v_l + D_l * omega_l), omega_l)


def wrap_angle(a, m=math):
    """Angle wrapped to (-pi, pi] [rad].

    *m* gives ``sin``, ``cos``, ``atan2`` (and ``hypot`` below): :mod:`math` for a number;
    :data:`formation_fmu.analysis.metrics.ELEMENTWISE` for arrays, element by element.
    """
    return m.atan2(m.sin(a), m.cos(a))


def formation_measures(x_l, y_l, theta_l, x_f, y_f, m=math):
    """Distance rho [m] and angle phi [rad] of the leader seen from the follower.

    ``rho = |p_l - p_f|`` and ``phi`` is the angle of ``p_l - p_f`` in the
    leader's frame, so that rho = rho_d and phi = phi_d when R_h = R_v and the
    headings agree.  *m*: as for :func:`wrap_angle` (arrays of poses with ``ELEMENTWISE``).

    Examples
    --------
    >>> rho, phi = formation_measures(0.0, 0.0, 0.0, -math.sqrt(2), -math.sqrt(2))
    >>> round(rho, 12), round(phi, 12) == round(math.pi / 4, 12)
    (2.0, True)
    """
    dx, dy = x_l - x_f, y_l - y_f
    c, s = m.cos(theta_l), m.sin(theta_l)
    return m.hypot(dx, dy), m.atan2(-s * dx + c * dy, c * dx + s * dy)


def surface_terms(x_l, y_l, theta_l, v_l, omega_l, v_dot_l, omega_dot_l,
                  x_f, y_f, theta_f, v_f, omega_f, D_f, D_l, k1, k2, k3, kappa1):
    """Errors (9), sliding variables (10), surface (14) and dS/dt = G z' + h.

    Parameters
    ----------
    x_l, y_l, theta_l, v_l, omega_l, v_dot_l, omega_dot_l : float
        Leader pose [m, m, rad], velocities [m/s, rad/s], accelerations [m/s2, rad/s2].
    x_f, y_f, theta_f, v_f, omega_f : float
        Follower pose and velocities.
    D_f, D_l : float
        Offsets of the virtual follower and leader [m] (see :func:`offsets`).
    k1, k2, k3 : float
        Gains of (10) [1/s].
    kappa1 : float
        Scale of alpha = tanh(v_l / kappa1) [m/s].

    Returns
    -------
    SurfaceTerms
        ``g12, g22`` are the non-trivial entries of G (``g11 = 1, g21 = 0``);
        ``h1, h2`` the part of dS/dt that does not depend on the follower's
        accelerations.
    """
    cos, sin, tanh = math.cos, math.sin, math.tanh
    c, s = cos(theta_f), sin(theta_f)
    cl, sl = cos(theta_l), sin(theta_l)
    # virtual follower (5), (6) and its acceleration without the z' part
    x_h, y_h, th_h, xh_d, yh_d, thh_d = virtual_follower(x_f, y_f, theta_f, v_f, omega_f, D_f)
    ww = omega_f * omega_f
    xh_dd0 = -s * omega_f * v_f - D_f * c * ww
    yh_dd0 = c * omega_f * v_f - D_f * s * ww
    # virtual leader (7), (8) and its acceleration
    x_v, y_v, th_v, xv_d, yv_d, thv_d = virtual_leader(x_l, y_l, theta_l, v_l, omega_l, D_l)
    vv = v_l + D_l * omega_l
    av = v_dot_l + D_l * omega_dot_l
    xv_dd = -sl * omega_l * vv + cl * av
    yv_dd = cl * omega_l * vv + sl * av
    # errors (9) and their derivatives
    x_e, y_e = x_h - x_v, y_h - y_v
    th_e = wrap_angle(th_h - th_v)
    xe_d, ye_d, the_d = xh_d - xv_d, yh_d - yv_d, thh_d - thv_d
    # sliding variables (10) and their derivatives (z' part excluded)
    s_x = xe_d + k1 * x_e
    s_y = ye_d + k2 * y_e
    s_t = the_d + k3 * th_e
    sx_d0 = xh_dd0 - xv_dd + k1 * xe_d
    sy_d0 = yh_dd0 - yv_dd + k2 * ye_d
    st_d0 = -omega_dot_l + k3 * the_d
    # alpha and T
    alpha = tanh(v_l / kappa1)
    alpha_d = (1.0 - alpha * alpha) * v_dot_l / kappa1
    u = y_e * s_t
    T = tanh(u)
    sech2 = 1.0 - T * T
    T_d0 = sech2 * (ye_d * s_t + y_e * st_d0)
    # surface (14), multiplied out
    Ts = T * s_t
    s1 = c * s_x + s * s_y + s * Ts
    w = -s * s_x + c * s_y + c * Ts
    s2 = alpha * w
    # dS/dt with z' = 0
    h1 = (-s * omega_f * s_x + c * sx_d0 + c * omega_f * s_y + s * sy_d0
          + c * omega_f * Ts + s * (T_d0 * s_t + T * st_d0))
    w_d0 = (-c * omega_f * s_x - s * sx_d0 - s * omega_f * s_y + c * sy_d0
            - s * omega_f * Ts + c * (T_d0 * s_t + T * st_d0))
    h2 = alpha_d * w + alpha * w_d0
    # G, the z' coefficients
    q = T + u * sech2
    return SurfaceTerms(x_e, y_e, th_e, s_x, s_y, s_t, alpha, T, s1, s2,
                        s * q, alpha * (D_f + c * q), h1, h2)


def switching(s, epsilon):
    """sgn(s) for ``epsilon == 0``, else the saturation sat(s / epsilon)."""
    if epsilon > 0.0:
        z = s / epsilon
        return 1.0 if z > 1.0 else (-1.0 if z < -1.0 else z)
    return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)


def reaching_law(s1, s2, l1, l2, p1, p2, epsilon):
    """``-L S - P sgn(S)``: the desired dS/dt."""
    return (-l1 * s1 - p1 * switching(s1, epsilon),
            -l2 * s2 - p2 * switching(s2, epsilon))


def solve_g(g12, g22, rhs1, rhs2, g_min):
    """Solve ``[[1, g12], [0, g22]] z = rhs``, regularized where |g22| < g_min.

    For ``|g22| >= g_min`` the solution is exact.  Below, ``1/g22`` is replaced by
    ``g22 / g_min**2``: continuous at the switch, bounded by ``1/g_min`` and zero
    where G is singular (leader stopped, alpha = 0).

    Returns
    -------
    (z1, z2, regularized)
    """
    if abs(g22) >= g_min:
        z2 = rhs2 / g22
        reg = False
    else:
        z2 = rhs2 * g22 / (g_min * g_min)
        reg = True
    return rhs1 - g12 * z2, z2, reg


def control(x_l, y_l, theta_l, v_l, omega_l, v_dot_l, omega_dot_l,
            x_f, y_f, theta_f, v_f, omega_f,
            rho_d, phi_d, gains, robot, g_min=1e-3, tau_max=math.inf):
    """The formation control law: sliding mode plus computed torque.

    Parameters
    ----------
    x_l ... omega_dot_l : float
        Leader pose, velocities and accelerations (SI).
    x_f ... omega_f : float
        Follower pose and velocities (SI).
    rho_d : float
        Desired distance [m].
    phi_d : float
        Desired angle [rad].
    gains : Gains
        ``k1 k2 k3 l1 l2 p1 p2 kappa1 epsilon``.
    robot : RobotParams
        Nominal ``m I r b d`` used by the computed torque.
    g_min : float
        Threshold below which det G is regularized (see :func:`solve_g`).
    tau_max : float
        Torque bound [N.m]; each torque is clipped to ``[-tau_max, tau_max]``.

    Returns
    -------
    ControlOutput

    Examples
    --------
    On formation, leader on a straight line: S = 0 and the torques only hold speed.

    >>> from formation_fmu.core.params import PAPER_GAINS, PIONEER
    >>> D_f, D_l = offsets(2.0, math.pi / 4)
    >>> out = control(0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0,
    ...               -D_f, -D_l, 0.0, 1.0, 0.0, 2.0, math.pi / 4, PAPER_GAINS, PIONEER)
    >>> abs(out.s1) < 1e-12 and abs(out.s2) < 1e-12 and abs(out.tau_l) < 1e-12
    True
    """
    D_f, D_l = offsets(rho_d, phi_d)
    g = gains
    st = surface_terms(x_l, y_l, theta_l, v_l, omega_l, v_dot_l, omega_dot_l,
                       x_f, y_f, theta_f, v_f, omega_f, D_f, D_l,
                       g.k1, g.k2, g.k3, g.kappa1)
    r1, r2 = reaching_law(st.s1, st.s2, g.l1, g.l2, g.p1, g.p2, g.epsilon)
    zd1, zd2, reg = solve_g(st.g12, st.g22, r1 - st.h1, r2 - st.h2, g_min)
    tau_l, tau_r = computed_torque(zd1, zd2, v_f, omega_f, *robot)
    if tau_l > tau_max:
        tau_l = tau_max
    elif tau_l < -tau_max:
        tau_l = -tau_max
    if tau_r > tau_max:
        tau_r = tau_max
    elif tau_r < -tau_max:
        tau_r = -tau_max
    return ControlOutput(tau_l, tau_r, zd1, zd2, st.s1, st.s2,
                         st.x_e, st.y_e, st.theta_e, st.g22, reg)
