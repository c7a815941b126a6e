"""Defaults and range checks shared by the FMUs, the runner and the tests.

All values are SI.  Robot defaults describe a Pioneer 3-DX-like robot; gains are
the paper's (section 4).
"""
import math
from collections import namedtuple

#: Nominal robot parameters: mass [kg], inertia about the axle midpoint [kg.m2],
#: wheel radius [m], half axle length [m], centre-of-mass offset ahead of the axle [m].
RobotParams = namedtuple("RobotParams", "m I r b d")
PIONEER = RobotParams(m=10.0, I=0.34, r=0.095, b=0.165, d=0.05)

#: Controller gains, names as in the paper.  ``epsilon`` is the boundary-layer
#: width of the switching term (0 means sgn, as printed).
Gains = namedtuple("Gains", "k1 k2 k3 l1 l2 p1 p2 kappa1 epsilon")
PAPER_GAINS = Gains(k1=1.0, k2=1.0, k3=0.002, l1=0.5, l2=0.5, p1=1.0, p2=1.0,
                    kappa1=0.01, epsilon=0.0)

#: Disturbance bound of the paper, f_m1 = f_m2 = 0.5.
PAPER_F_MAX = 0.5


class ParameterError(ValueError):
    """A parameter value outside its admissible range.

    The message names the variable and the value.
    """


def check_finite(name, value):
    """Raise :class:`ParameterError` if *value* is NaN or infinite."""
    if not math.isfinite(value):
        raise ParameterError(f"{name} = {value!r} is not a finite number")


def check_positive(name, value):
    """Raise :class:`ParameterError` unless *value* is finite and > 0."""
    check_finite(name, value)
    if not value > 0.0:
        raise ParameterError(f"{name} = {value!r} must be > 0")


def check_nonnegative(name, value):
    """Raise :class:`ParameterError` unless *value* is finite and >= 0."""
    check_finite(name, value)
    if value < 0.0:
        raise ParameterError(f"{name} = {value!r} must be >= 0")


def check_robot(p, prefix=""):
    """Check a :data:`RobotParams`: m, I, r, b > 0; d finite."""
    for name in ("m", "I", "r", "b"):
        check_positive(prefix + name, getattr(p, name))
    check_finite(prefix + "d", p.d)


def check_gains(g):
    """Check a :data:`Gains`: every gain > 0; p1, p2 and epsilon >= 0 (P = 0: no switching term)."""
    for name in ("k1", "k2", "k3", "l1", "l2", "kappa1"):
        check_positive(name, getattr(g, name))
    for name in ("p1", "p2", "epsilon"):
        check_nonnegative(name, getattr(g, name))


#: The range of an FMI 2.0 Integer (``fmi2Integer`` is a C ``int``: 32 bits).
INTEGER_MIN, INTEGER_MAX = -2**31, 2**31 - 1


def check_integer(name, value):
    """Raise :class:`ParameterError` unless *value* is an int an fmi2Integer holds.

    A larger value would wrap silently on its way into an FMU (``2**32 + 1``
    arrives as 1).

    Examples
    --------
    >>> check_integer("seed", 2**31 - 1)
    >>> check_integer("seed", 2**40 + 3)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    formation_fmu.core.params.ParameterError: seed = 1099511627779 is outside the FMI 2.0 Integer range ... (32 bits)
    """
    if isinstance(value, bool) or not isinstance(value, int):
        raise ParameterError(f"{name} = {value!r} is not an integer")
    if not INTEGER_MIN <= value <= INTEGER_MAX:
        raise ParameterError(f"{name} = {value!r} is outside the FMI 2.0 Integer range "
                             f"[{INTEGER_MIN}, {INTEGER_MAX}] (32 bits)")
