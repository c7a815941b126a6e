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

The disturbance is a function of time (issue 7, /work/DISTURBANCE_SPEC.md):
piecewise constant on the plant's sample period ``h_d``, sample ``k`` holding
over ``[k h_d, (k+1) h_d)``, its value a pure function of ``(seed, k)`` drawn
by a counter-based generator (SplitMix64's finalizer, :func:`mix64`) that the
C port reproduces bit for bit.  A doStep is split at the sample boundaries
inside it (:func:`sample_pieces`), so the robot feels the same signal for
every communication step.

Every function works on Python floats and ints; none needs numpy.
"""
import math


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
    """Advance *state* by *h* with fixed RK4 sub-steps no longer than *h_max*.

    Torques and disturbance are held over the whole of *h* (see :func:`advance`
    for a step that follows the sampled disturbance).
    """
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



# -- the disturbance: a function of (seed, sample index) ----------------------

#: 2**64 - 1: every integer operation of the generator is taken modulo 2**64.
MASK64 = 0xFFFFFFFFFFFFFFFF
#: SplitMix64's increment (the odd integer closest to 2**64 / golden ratio).
GOLDEN_GAMMA = 0x9E3779B97F4A7C15
#: Default sample period of the disturbance [s] (the RobotPlant's ``h_d``).
DEFAULT_H_D = 1e-3
#: Tolerance, relative to ``h_d``, of a time on a sample boundary (1 ns at 1 ms): larger
#: than the drift of a master clock that adds h to itself (3.4e-12 s over 20 s at 1 ms,
#: ecos and fmpy's simulate_ssp), so such a master's plant sees the runner's samples.
BOUNDARY_TOL = 1e-6
#: Bound on the work of one doStep: a step with ``h / min(h_max, h_d)`` above
#: this is refused (:func:`check_step`), so one doStep does at most
#: ``2 * MAX_SUBSTEPS + 1`` RK4 sub-steps and draws at most ``MAX_SUBSTEPS + 2`` samples.
MAX_SUBSTEPS = 100_000
#: Largest |t / h_d| at which a step is taken: beyond 2**53 (9.007e15) the float
#: t / h_d no longer tells one disturbance sample from the next (and t + h may equal t),
#: so the sample in effect is not defined; :func:`advance` refuses such a time.
SAMPLE_RANGE = 9.0e15


class StepError(ValueError):
    """A communication step the plant refuses (not finite, not > 0, or too long), or
    one at a time beyond the disturbance's sample range.

    The message names the step size (or the time) and its value.
    """


def mix64(z):
    """SplitMix64's finalizer: a bijection of the 64-bit integers.

    Parameters
    ----------
    z : int
        Taken modulo 2**64.

    Returns
    -------
    int
        In ``[0, 2**64)``.

    Examples
    --------
    SplitMix64 seeded with 0 returns ``mix64(k * GOLDEN_GAMMA)`` for k = 1, 2, 3:

    >>> [hex(mix64(k * GOLDEN_GAMMA)) for k in (1, 2, 3)]
    ['0xe220a8397b1dcdaf', '0x6e789e6aa1b965f4', '0x6c45d188009454f']
    """
    z &= MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return z ^ (z >> 31)


def disturbance_key(seed):
    """The generator key of a seed: ``mix64(seed mod 2**64)``.

    A negative seed is taken in two's complement, as a C ``uint64_t`` cast does.

    >>> disturbance_key(-1) == mix64(2**64 - 1)
    True
    """
    return mix64(int(seed) & MASK64)


def uniform(key, k, j):
    """The uniform number j (0..3) of sample *k*: ``((w >> 11) + 0.5) * 2**-53``.

    ``w = mix64(key + (4 k + j + 1) * GOLDEN_GAMMA)``.  The result lies in
    ``(0, 1]``: it is exact except for the largest values of ``w >> 11``
    (above 2**52), where the double addition rounds to even, as in C; it is
    never 0, so its logarithm is finite.

    >>> 0.0 < uniform(disturbance_key(1), 0, 0) <= 1.0
    True
    """
    w = mix64(key + (((4 * k + j + 1) * GOLDEN_GAMMA) & MASK64))
    return ((w >> 11) + 0.5) * 1.1102230246251565e-16          # 2**-53


def _component(key, k, i, f_max, sigma):
    if f_max == 0.0:
        return 0.0
    g = math.sqrt(-2.0 * math.log(uniform(key, k, 2 * i))) * \
        math.cos(6.283185307179586 * uniform(key, k, 2 * i + 1))
    f = sigma * g
    return f_max if f > f_max else (-f_max if f < -f_max else f)


def disturbance_sample(seed, k, f_max, sigma):
    """The disturbance (f1, f2) of sample *k*: a pure function of (seed, k).

    Component i is ``g_i = sqrt(-2 log u(k, 2i)) cos(2 pi u(k, 2i+1))``
    (Box-Muller, standard normal) times ``sigma_i``, clipped to
    ``|f_i| <= f_mi``; exactly 0.0 when ``f_mi == 0``.

    Parameters
    ----------
    seed : int
        The RobotPlant's ``seed`` parameter.
    k : int
        Sample index (>= 0), see :func:`sample_index`.
    f_max, sigma : pair of float
        Bounds ``(f_m1, f_m2)`` and standard deviations ``(sigma1, sigma2)``
        [m/s2, rad/s2].

    Returns
    -------
    (f1, f2) : tuple of float
        [m/s2], [rad/s2].

    Examples
    --------
    >>> f = disturbance_sample(1, 7, (0.5, 0.5), (0.25, 0.25))
    >>> f == disturbance_sample(1, 7, (0.5, 0.5), (0.25, 0.25)), all(abs(x) <= 0.5 for x in f)
    (True, True)
    >>> f != disturbance_sample(1, 8, (0.5, 0.5), (0.25, 0.25))
    True
    >>> disturbance_sample(1, 7, (0.0, 0.5), (0.25, 0.25))[0]
    0.0
    """
    key = disturbance_key(seed)
    return (_component(key, k, 0, f_max[0], sigma[0]),
            _component(key, k, 1, f_max[1], sigma[1]))


def sample_index(t, h_d):
    """Index k of the disturbance sample in effect at time *t*: ``floor(t / h_d + 1e-6)``.

    The tolerance puts a time a rounding error below a boundary into the next
    sample.

    >>> sample_index(0.0, 1e-3), sample_index(0.003, 1e-3), sample_index(0.0035, 1e-3)
    (0, 3, 3)
    """
    return int(math.floor(t / h_d + BOUNDARY_TOL))


def check_step(h, h_max, h_d):
    """Refuse a communication step the plant cannot take.

    Raises
    ------
    StepError
        *h* not finite or not > 0, or ``h / min(h_max, h_d) > MAX_SUBSTEPS``
        (the message names the step size and the bound).

    Examples
    --------
    >>> check_step(1e-3, 1e-3, 1e-3)
    >>> try:
    ...     check_step(-1e-3, 1e-3, 1e-3)
    ... except StepError as exc:
    ...     print(exc)
    communication step size = -0.001 s must be finite and > 0
    """
    if not (math.isfinite(h) and h > 0.0):
        raise StepError(f"communication step size = {h!r} s must be finite and > 0")
    finest = min(h_max, h_d)
    if h / finest > MAX_SUBSTEPS:
        raise StepError(
            f"communication step size = {h!r} s needs more than {MAX_SUBSTEPS} RK4 sub-steps "
            f"or disturbance samples (h / min(h_max, h_d) = {h / finest:.6g}); "
            f"take steps of at most {MAX_SUBSTEPS * finest!r} s")


def sample_pieces(t, h, h_d):
    """Split the step ``[t, t + h]`` at the sample boundaries ``k h_d`` strictly inside it.

    A boundary within ``1e-6 h_d`` of ``t`` or ``t + h`` is not a split point.

    Parameters
    ----------
    t, h, h_d : float
        Start and length of the step, sample period [s] (h, h_d > 0).

    Returns
    -------
    list of (int, float)
        ``(k, dt)`` per piece, in time order: the sample index holding over
        the piece and its length [s].  The first piece starts at *t*, piece
        ``i > 0`` at ``k_i h_d``; the last ends at ``t + h``.  A step that is
        one piece has ``dt = h`` exactly; otherwise the lengths are the
        differences ``(k+1) h_d - t``, ``(k+1) h_d - k h_d``, ..., ``(t + h) - k h_d``.

    Examples
    --------
    >>> [(k, round(dt, 12)) for k, dt in sample_pieces(0.0005, 0.002, 1e-3)]
    [(0, 0.0005), (1, 0.001), (2, 0.0005)]
    >>> sample_pieces(0.001, 0.001, 1e-3)
    [(1, 0.001)]
    """
    k = sample_index(t, h_d)
    end = t + h
    last = end - BOUNDARY_TOL * h_d
    pieces = []
    a = t
    while True:
        boundary = (k + 1) * h_d
        if boundary >= last:
            pieces.append((k, end - a if pieces else h))
            return pieces
        pieces.append((k, boundary - a))
        a = boundary
        k += 1


def advance(state, t, h, h_max, h_d, tau_l, tau_r, f1_ext, f2_ext, seed, f_max, sigma,
            m, I, r, b, d):
    """One doStep of the plant: ``[t, t + h]`` under the sampled disturbance.

    The step is split by :func:`sample_pieces`; on each piece the torques, the
    piece's :func:`disturbance_sample` plus ``(f1_ext, f2_ext)`` are held and
    the piece is integrated by :func:`integrate` (equal RK4 sub-steps no
    longer than *h_max*).

    Parameters
    ----------
    state : tuple of 5 floats
        ``(x, y, theta, v, omega)`` at *t*.
    t, h : float
        Start time and communication step [s].
    h_max, h_d : float
        Longest RK4 sub-step and disturbance sample period [s].
    tau_l, tau_r : float
        Torques [N.m].
    f1_ext, f2_ext : float
        External disturbance added to the sampled one [m/s2, rad/s2].
    seed : int
    f_max, sigma : pair of float
        See :func:`disturbance_sample`.
    m, I, r, b, d : float
        Robot parameters.

    Returns
    -------
    state : tuple of 5 floats
        At ``t + h``.
    (f1, f2) : tuple of float
        The disturbance in effect at the end of the step (sampled + external).

    Raises
    ------
    StepError
        See :func:`check_step`; also a time *t* with ``|t / h_d| >= SAMPLE_RANGE``.

    Examples
    --------
    Two steps of 1 ms or one of 2 ms: the same disturbance, the same motion.

    >>> p = (10.0, 0.34, 0.095, 0.165, 0.05)
    >>> a = advance((0, 0, 0, 0, 0), 0.0, 2e-3, 1e-3, 1e-3, 0, 0, 0, 0, 1, (.5, .5), (.25, .25), *p)
    >>> b = advance((0, 0, 0, 0, 0), 0.0, 1e-3, 1e-3, 1e-3, 0, 0, 0, 0, 1, (.5, .5), (.25, .25), *p)
    >>> b = advance(b[0], 1e-3, 1e-3, 1e-3, 1e-3, 0, 0, 0, 0, 1, (.5, .5), (.25, .25), *p)
    >>> a == b
    True
    """
    check_step(h, h_max, h_d)
    if not abs(t / h_d) < SAMPLE_RANGE:
        raise StepError(f"t = {t!r} s is beyond the disturbance's sample range "
                        "(|t / h_d| >= 9e15)")
    f1 = f2 = 0.0
    for k, dt in sample_pieces(t, h, h_d):
        fr1, fr2 = disturbance_sample(seed, k, f_max, sigma)
        f1, f2 = fr1 + f1_ext, fr2 + f2_ext
        state = integrate(state, dt, h_max, tau_l, tau_r, f1, f2, m, I, r, b, d)
    return state, (f1, f2)
