"""Names and values given by the user: ``"component.variable"`` names, parameter values, time grids."""

from ..core.params import ParameterError, check_finite, check_integer
from ..timegrid import GRID_TOLERANCE, steps  # noqa: F401  (GRID_TOLERANCE: cosim's name)
from .errors import SetupError
from .instances import kind_of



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
    """Number of steps of size *h* from *start* to *stop*; SetupError unless the grid is
    usable (:func:`formation_fmu.timegrid.steps`, the one rule).

    Examples
    --------
    >>> grid(0.0, 20.0, 1e-3)
    20000
    """
    try:
        return steps(start, stop, h, what)
    except ValueError as exc:
        raise SetupError(str(exc)) from None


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
