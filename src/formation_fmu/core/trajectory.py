"""Leader trajectories with exact velocities and accelerations.

Every closed-form profile is a curve p(t) in a local frame that starts at the
origin; it is then turned and moved so that it starts at the pose
(x0, y0, theta0).  From p', p'', p''' the unicycle quantities follow exactly::

    v = |p'|,  theta = atan2(y', x'),  omega = (x' y'' - y' x'') / v^2
    v' = (x' x'' + y' y'') / v
    omega' = (x' y''' - y' x''') / v^2 - 2 omega v' / v

Profiles (the ``profile`` integer of the LeaderTrajectory FMU):

====  ===========  =====================================================
code  name         curve in the local frame
====  ===========  =====================================================
0     line         (v_ref t, 0): the paper's case, v_ref = 1 m/s
1     circle       radius R (> 0 turns left, < 0 right) at speed v_ref
2     sinusoid     (v_ref t, A sin(2 pi v_ref t / wavelength))
3     eight        (a sin(W t), (a/2) sin(2 W t)),  W = 2 pi / period
4     input        integrates v_in, omega_in given as inputs
====  ===========  =====================================================
"""
import math
from functools import lru_cache

PROFILES = {"line": 0, "circle": 1, "sinusoid": 2, "eight": 3, "input": 4}


def _curve(profile, t, v_ref, radius, amplitude, wavelength, size, period):
    """Local-frame derivatives (x', y', x'', y'', x''', y''') and position."""
    if profile == 2:
        k = 2.0 * math.pi / wavelength * v_ref
        s, c = math.sin(k * t), math.cos(k * t)
        return (v_ref * t, amplitude * s,
                v_ref, amplitude * k * c, 0.0, -amplitude * k * k * s,
                0.0, -amplitude * k * k * k * c)
    if profile == 3:
        W = 2.0 * math.pi / period
        s1, c1 = math.sin(W * t), math.cos(W * t)
        s2, c2 = math.sin(2 * W * t), math.cos(2 * W * t)
        a = size
        return (a * s1, 0.5 * a * s2,
                a * W * c1, a * W * c2,
                -a * W * W * s1, -2.0 * a * W * W * s2,
                -a * W ** 3 * c1, -4.0 * a * W ** 3 * c2)
    raise ValueError(f"profile = {profile!r} has no closed-form curve")


@lru_cache(maxsize=64)
def _initial_heading(profile, v_ref, radius, amplitude, wavelength, size, period):
    """Heading of the local curve at t = 0 (constant for a run: cached)."""
    dx0, dy0 = _curve(profile, 0.0, v_ref, radius, amplitude, wavelength, size, period)[2:4]
    return math.atan2(dy0, dx0)


def leader_state(profile, t, x0, y0, theta0, v_ref=1.0, radius=5.0, amplitude=1.0,
                 wavelength=10.0, size=5.0, period=30.0, theta_prev=None):
    """Leader pose, velocities and accelerations at time *t* (since the start).

    Parameters
    ----------
    profile : int
        0 line, 1 circle, 2 sinusoid, 3 eight (see the module docstring).
    t : float
        Time since the start of the trajectory [s].
    x0, y0, theta0 : float
        Initial pose [m, m, rad].
    theta_prev : float or None
        Previous heading: the returned heading is the one nearest to it
        (continuous heading along curves that turn through +-pi).

    Returns
    -------
    (x, y, theta, v, omega, v_dot, omega_dot)

    Examples
    --------
    >>> leader_state(0, 2.0, 0.0, 0.0, 0.0)
    (2.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    """
    if profile == 0:
        c, s = math.cos(theta0), math.sin(theta0)
        d = v_ref * t
        return (x0 + d * c, y0 + d * s, theta0, v_ref, 0.0, 0.0, 0.0)
    if profile == 1:
        w = v_ref / radius
        th = w * t
        lx, ly = radius * math.sin(th), radius * (1.0 - math.cos(th))
        c, s = math.cos(theta0), math.sin(theta0)
        return (x0 + c * lx - s * ly, y0 + s * lx + c * ly, theta0 + th,
                v_ref, w, 0.0, 0.0)
    px, py, dx, dy, ddx, ddy, d3x, d3y = _curve(profile, t, v_ref, radius, amplitude,
                                                wavelength, size, period)
    # the local curve's initial heading is turned onto theta0
    rot = theta0 - _initial_heading(profile, v_ref, radius, amplitude, wavelength, size, period)
    c, s = math.cos(rot), math.sin(rot)
    vv = dx * dx + dy * dy
    v = math.sqrt(vv)
    cross = dx * ddy - dy * ddx
    omega = cross / vv
    v_dot = (dx * ddx + dy * ddy) / v
    omega_dot = (dx * d3y - dy * d3x) / vv - 2.0 * omega * v_dot / v
    th = math.atan2(dy, dx) + rot
    if theta_prev is not None:
        th = theta_prev + math.atan2(math.sin(th - theta_prev), math.cos(th - theta_prev))
    return (x0 + c * px - s * py, y0 + s * px + c * py, th, v, omega, v_dot, omega_dot)


def unicycle_step(x, y, theta, v, omega, h):
    """Exact pose after *h* seconds at constant (v, omega) (an arc or a segment)."""
    dth = omega * h
    if abs(dth) > 1e-9:
        th1 = theta + dth
        rad = v / omega
        return (x + rad * (math.sin(th1) - math.sin(theta)),
                y - rad * (math.cos(th1) - math.cos(theta)), th1)
    # second-order expansion of the arc for tiny turns
    mid = theta + 0.5 * dth
    return x + v * h * math.cos(mid), y + v * h * math.sin(mid), theta + dth
