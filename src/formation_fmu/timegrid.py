"""The time grid of a run: ``t_k = start + k h``, its number of steps checked (one rule for
the runner, scenario files and sweeps).

A grid is usable when its times are finite, ``h > 0``, ``stop > start``,
``(stop - start) / h`` is an integer within :data:`GRID_TOLERANCE` (relative), at
most :data:`MAX_STEPS` (``k`` exact as a float) and ``h`` spans at least
:data:`MIN_STEP_ULPS` float spacings near the grid's largest time (else the
recorded times stop increasing).
"""
import math
import numbers

#: Tolerance on (stop - start) / step_size and output_interval / step_size being integers.
GRID_TOLERANCE = 1e-9
#: The most steps a run may have: ``t_k = start + k h`` needs ``k`` exact as a float.
MAX_STEPS = 2 ** 53
#: A step must span at least this many float spacings near the grid's largest time.
MIN_STEP_ULPS = 4


def steps(start, stop, h, what="stop_time"):
    """Number of steps of size *h* from *start* to *stop*; ValueError (one line) unless usable.

    Parameters
    ----------
    start, stop, h : float
        [s] the grid's first and last time and its step.
    what : str
        The name of *stop* in the messages (``stop_time``, ``--stop-time``, ...).

    Examples
    --------
    >>> steps(0.0, 20.0, 1e-3)
    20000
    >>> steps(0.0, 1e300, 1e-3)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: (stop_time - start_time) / step_size = (1e+300 - 0.0) / 0.001 = 1e+303 steps, ...
    """
    for label, v in (("start_time", start), (what, stop), ("step_size", h)):
        if v is None or isinstance(v, bool) or not isinstance(v, numbers.Real) \
                or not math.isfinite(v):
            raise ValueError(f"{label} = {v!r} is not a finite number")
    start, stop, h = float(start), float(stop), float(h)
    if h <= 0:
        raise ValueError(f"step_size = {h!r} s must be > 0")
    if stop <= start:
        raise ValueError(f"{what} = {stop!r} s must be after start_time = {start!r} s")
    ratio = (stop - start) / h
    if not ratio <= MAX_STEPS:
        raise ValueError(f"({what} - start_time) / step_size = ({stop!r} - {start!r}) / {h!r} = "
                         f"{ratio:.3g} steps, more than the {MAX_STEPS:.3g} (2**53) a run can "
                         "count exactly")
    resolution = MIN_STEP_ULPS * math.ulp(max(abs(start), abs(stop)))
    if h < resolution:
        raise ValueError(f"step_size = {h!r} s is below the resolution of the times near "
                         f"t = {max(abs(start), abs(stop)):g} s ({MIN_STEP_ULPS} float spacings "
                         f"= {resolution:.3g} s): the recorded times would not increase")
    n = round(ratio)
    if n < 1 or abs(ratio - n) > GRID_TOLERANCE * ratio:
        raise ValueError(f"({what} - start_time) / step_size = ({stop!r} - {start!r}) / {h!r} = "
                         f"{ratio!r} is not an integer (tolerance {GRID_TOLERANCE:g} relative)")
    return n
