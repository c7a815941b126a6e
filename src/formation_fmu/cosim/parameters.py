"""Names and values given by the user: ``"component.variable"`` names, parameter values, time grids."""
import math
import numbers

from ..core.params import ParameterError, check_finite, check_integer
from .errors import SetupError
from .instances import kind_of

#: Tolerance on (stop - start) / step_size and output_interval / step_size being integers.
GRID_TOLERANCE = 1e-9
#: The most steps a run may have: ``t_k = start + k h`` needs ``k`` exact as a float.
MAX_STEPS = 2 ** 53
#: A step must span at least this many float spacings near the grid's largest time.
MIN_STEP_ULPS = 4


def split_name(name, components, what):
    """``"comp.var"`` -> ``(comp, var)``; the longest matching component name wins.

    Examples
    --------
    >>> split_name("robot.arm.x", ["robot", "robot.arm"], "output")
    ('robot.arm', 'x')
    """
    best = None
    for c in components:
        if name.startswith(c + ".") and (best is None or len(c) > len(best)):
            best = c
    if best is None:
        raise SetupError(f"{what} {name!r}: no component of that name "
                         f"(components: {', '.join(components)})")
    return best, name[len(best) + 1:]


def grid(start, stop, h, what="stop_time"):
    """Number of steps of size *h* from *start* to *stop*; SetupError unless an integer.

    The grid must also be one the runner can step: at most :data:`MAX_STEPS`
    steps (``t_k = start + k h`` is exact in ``k`` only up to 2**53), and a
    step of at least :data:`MIN_STEP_ULPS` times the spacing of floats near
    the grid's largest time (else the recorded times stop increasing).

    Examples
    --------
    >>> grid(0.0, 20.0, 1e-3)
    20000
    """
    for label, v in (("start_time", start), (what, stop), ("step_size", h)):
        if v is None or isinstance(v, bool) or not isinstance(v, numbers.Real) \
                or not math.isfinite(v):
            raise SetupError(f"{label} = {v!r} is not a finite number")
    start, stop, h = float(start), float(stop), float(h)
    if h <= 0:
        raise SetupError(f"step_size = {h!r} s must be > 0")
    if stop <= start:
        raise SetupError(f"{what} = {stop!r} s must be after start_time = {start!r} s")
    ratio = (stop - start) / h
    if not ratio <= MAX_STEPS:
        raise SetupError(f"({what} - start_time) / step_size = ({stop!r} - {start!r}) / {h!r} = "
                         f"{ratio:.3g} steps, more than the {MAX_STEPS:.3g} (2**53) a run can "
                         "count exactly")
    resolution = MIN_STEP_ULPS * math.ulp(max(abs(start), abs(stop)))
    if h < resolution:
        raise SetupError(f"step_size = {h!r} s is below the resolution of the times near "
                         f"t = {max(abs(start), abs(stop)):g} s ({MIN_STEP_ULPS} float spacings "
                         f"= {resolution:.3g} s): the recorded times would not increase")
    n = round(ratio)
    if n < 1 or abs(ratio - n) > GRID_TOLERANCE * ratio:
        raise SetupError(f"({what} - start_time) / step_size = ({stop!r} - {start!r}) / {h!r} = "
                         f"{ratio!r} is not an integer (tolerance {GRID_TOLERANCE:g} relative)")
    return n


def parameter_value(where, inst, name, value):
    """Check one parameter or start value of *inst*; return ``(kind, vr, converted value)``.

    *where* starts the message of the SetupError raised for an unknown
    variable, one that cannot be set, or a value of the wrong type.
    """
    where = f"{where}: {inst.name}.{name}"
    var = inst.unit.variables.get(name)
    if var is None:
        raise SetupError(f"{where} = {value!r}: {inst.name} ({inst.unit.path.name}) has no "
                         f"variable {name!r}")
    if var.causality not in ("parameter", "input") and not (
            var.causality == "local" and var.initial in ("exact", "approx")):
        raise SetupError(f"{where} = {value!r}: a {var.causality} cannot be set")
    kind = kind_of(var) if var.type != "String" else "String"
    try:
        conv = _convert(kind, value)
    except (TypeError, ValueError, OverflowError):
        raise SetupError(f"{where} = {value!r}: not a valid {var.type} value") from None
    check = {"Integer": check_integer,      # a larger one would wrap in the FMU
             "Real": check_finite}.get(kind)
    if check is not None:
        try:
            check(where, conv)
        except ParameterError as exc:
            raise SetupError(str(exc)) from None
    return kind, var.valueReference, conv


def _convert(kind, value):
    """*value* as the Python value of an FMI *kind*; ValueError (or TypeError) if it is none."""
    if kind == "Real":
        if isinstance(value, bool):
            raise ValueError
        return float(value)
    if kind == "Integer":
        if isinstance(value, bool):
            raise ValueError
        if isinstance(value, int):
            return value                    # exactly: float() rounds above 2**53
        if float(value) != int(float(value)):
            raise ValueError
        return int(float(value))
    if kind == "Boolean":
        if isinstance(value, str):
            if value.lower() not in ("true", "false", "1", "0"):
                raise ValueError
            return value.lower() in ("true", "1")
        if value in (0, 1):
            return bool(value)
        raise ValueError
    return str(value)
