"""Differential-drive robot: kinematics (1), dynamics (3)-(4), computed torque (15).

State ``(x, y, theta, v, omega)``: pose of the axle midpoint [m, m, rad] and the
velocities z = [v, omega] [m/s, rad/s].  Inputs ``tau = [tau_l, tau_r]`` [N.m],
the paper's order (left, right).  With the centre of mass a distance ``d`` ahead
of the axle, mass ``m``, inertia ``I`` about the axle midpoint, wheel radius ``r``
and half axle length ``b``::

    J^T B = (1/r) [[1, 1], [-b, b]]
    H     = (J^T B)^-1 diag(m, I)
    F     = (J^T B)^-1 [-m d omega^2, m d v omega]^T

so that H z' + F + H f = tau, i.e.::

    v'     = (tau_l + tau_r) / (m r) + d omega^2          - f1
    omega' = (b (tau_r - tau_l) / r - m d v omega) / I   - f2

``f = [f1, f2]`` is the disturbance of (4) [m/s2, rad/s2], ``tau_d = H f``.

Every function works on Python floats; none needs numpy.
"""
import math
import random


def accelerations(v, omega, tau_l, tau_r, f1, f2, m, I, r, b, d):
    """Accelerations z' = H^-1 (tau - F) - f of the dynamic model (4).

    Parameters
    ----------
    v, omega : float
        Linear [m/s] and angular [rad/s] velocity.
    tau_l, tau_r : float
        Wheel torques [N.m].
    f1, f2 : float
        Disturbance [m/s2], [rad/s2].
    m, I, r, b, d : float
        Robot parameters (see :data:`formation_fmu.core.params.RobotParams`).

    Returns
    -------
    (v_dot, omega_dot) : tuple of float
        [m/s2], [rad/s2].

    Examples
    --------
    >>> accelerations(0.0, 0.0, 0.475, 0.475, 0.0, 0.0, 10.0, 0.34, 0.095, 0.165, 0.0)
    (1.0, 0.0)
    """
    v_dot = (tau_l + tau_r) / (m * r) + d * omega * omega - f1
    omega_dot = (b * (tau_r - tau_l) / r - m * d * v * omega) / I - f2
    return v_dot, omega_dot


def update(t, x, u, params):
    """Right-hand side of the plant in python-control's ``update(t, x, u, params)`` form.

    Parameters
    ----------
    t : float
        Time [s] (unused: the plant is time invariant).
    x : sequence of 5 floats
        ``(x, y, theta, v, omega)``.
    u : sequence of 4 floats
        ``(tau_l, tau_r, f1, f2)``.
    params : RobotParams or dict
        ``m, I, r, b, d``.

    Returns
    -------
    tuple of 5 floats
        ``(x', y', theta', v', omega')``.
    """
    if isinstance(params, dict):
        m, I, r, b, d = (params[k] for k in ("m", "I", "r", "b", "d"))
    else:
        m, I, r, b, d = params
    theta, v, omega = x[2], x[3], x[4]
    v_dot, omega_dot = accelerations(v, omega, u[0], u[1], u[2], u[3], m, I, r, b, d)
    return (v * math.cos(theta), v * math.sin(theta), omega, v_dot, omega_dot)


def rk4_step(state, h, tau_l, tau_r, f1, f2, m, I, r, b, d):
    """One classical Runge-Kutta step of length *h* with torques and disturbance held.

    Parameters
    ----------
    state : tuple of 5 floats
        ``(x, y, theta, v, omega)``.
    h : float
        Step [s].

    Returns
    -------
    tuple of 5 floats
        The state after *h*.
    """
    cos, sin = math.cos, math.sin
    x, y, th, v, w = state
    # The torque part of the acceleration is constant over the step.
    a0 = (tau_l + tau_r) / (m * r) - f1
    b0 = (b * (tau_r - tau_l) / r) / I - f2
    mdI = m * d / I

    k1x, k1y, k1t = v * cos(th), v * sin(th), w
    k1v, k1w = a0 + d * w * w, b0 - mdI * v * w
    hh = 0.5 * h
    th2, v2, w2 = th + hh * k1t, v + hh * k1v, w + hh * k1w
    k2x, k2y, k2t = v2 * cos(th2), v2 * sin(th2), w2
    k2v, k2w = a0 + d * w2 * w2, b0 - mdI * v2 * w2
    th3, v3, w3 = th + hh * k2t, v + hh * k2v, w + hh * k2w
    k3x, k3y, k3t = v3 * cos(th3), v3 * sin(th3), w3
    k3v, k3w = a0 + d * w3 * w3, b0 - mdI * v3 * w3
    th4, v4, w4 = th + h * k3t, v + h * k3v, w + h * k3w
    k4x, k4y, k4t = v4 * cos(th4), v4 * sin(th4), w4
    k4v, k4w = a0 + d * w4 * w4, b0 - mdI * v4 * w4
    h6 = h / 6.0
    return (x + h6 * (k1x + 2.0 * (k2x + k3x) + k4x),
            y + h6 * (k1y + 2.0 * (k2y + k3y) + k4y),
            th + h6 * (k1t + 2.0 * (k2t + k3t) + k4t),
            v + h6 * (k1v + 2.0 * (k2v + k3v) + k4v),
            w + h6 * (k1w + 2.0 * (k2w + k3w) + k4w))


def substeps(h, h_max):
    """Number of equal RK4 sub-steps so that each is no longer than *h_max*.

    >>> substeps(1e-3, 1e-3), substeps(0.01, 1e-3), substeps(0.0015, 1e-3)
    (1, 10, 2)
    """
    n = int(math.ceil(h / h_max * (1.0 - 1e-12)))
    return n if n > 1 else 1


def integrate(state, h, h_max, tau_l, tau_r, f1, f2, m, I, r, b, d):
    """Advance *state* by *h* with fixed RK4 sub-steps no longer than *h_max*."""
    n = substeps(h, h_max)
    dt = h / n
    for _ in range(n):
        state = rk4_step(state, dt, tau_l, tau_r, f1, f2, m, I, r, b, d)
    return state


def computed_torque(v_dot, omega_dot, v, omega, m, I, r, b, d):
    """Torques tau = H z'* + F that give the accelerations z'* on the nominal model.

    Inverse of :func:`accelerations` for f = 0.

    Returns
    -------
    (tau_l, tau_r) : tuple of float
        [N.m].

    Examples
    --------
    >>> tl, tr = computed_torque(1.0, 0.5, 0.3, 0.2, 10.0, 0.34, 0.095, 0.165, 0.05)
    >>> [round(a, 12) for a in accelerations(0.3, 0.2, tl, tr, 0, 0, 10.0, 0.34, 0.095, 0.165, 0.05)]
    [1.0, 0.5]
    """
    common = m * (v_dot - d * omega * omega)          # (1/r)(tau_l + tau_r)
    diff = I * omega_dot + m * d * v * omega          # (b/r)(tau_r - tau_l)
    half = 0.5 * r
    return half * (common - diff / b), half * (common + diff / b)


def wheel_speeds(v, omega, r, b):
    """Left and right wheel angular speeds [rad/s] for rolling without slip."""
    return (v - b * omega) / r, (v + b * omega) / r


class Disturbance:
    """Seeded, bounded, normally distributed disturbance f = [f1, f2] of (4).

    Each call of :meth:`sample` draws ``f_i ~ N(0, sigma_i)`` clipped to
    ``|f_i| <= f_mi``.  A component with ``f_mi = 0`` is off and draws nothing,
    so the sequence of the other component does not depend on it.

    The generator is :class:`random.Random` (Mersenne Twister): its state is a
    list of ints, so it can be saved in an FMU state and serialized as JSON.

    Examples
    --------
    >>> dist = Disturbance(seed=1, f_max=(0.5, 0.5), sigma=(0.25, 0.25))
    >>> f = dist.sample()
    >>> all(abs(fi) <= 0.5 for fi in f)
    True
    >>> Disturbance(seed=1, f_max=(0.5, 0.5), sigma=(0.25, 0.25)).sample() == f
    True
    """

    __slots__ = ("rng", "f_max", "sigma")

    def __init__(self, seed, f_max, sigma):
        self.rng = random.Random(int(seed))
        self.f_max = (float(f_max[0]), float(f_max[1]))
        self.sigma = (float(sigma[0]), float(sigma[1]))

    def sample(self):
        """Draw one (f1, f2) pair."""
        out = [0.0, 0.0]
        gauss = self.rng.gauss
        for i in (0, 1):
            fm = self.f_max[i]
            if fm > 0.0:
                f = gauss(0.0, self.sigma[i])
                out[i] = fm if f > fm else (-fm if f < -fm else f)
        return out[0], out[1]

    def getstate(self):
        """The generator state as JSON-friendly lists."""
        version, internal, gauss_next = self.rng.getstate()
        return [version, list(internal), gauss_next]

    def setstate(self, state):
        """Restore a state produced by :meth:`getstate`."""
        version, internal, gauss_next = state
        self.rng.setstate((version, tuple(internal), gauss_next))
