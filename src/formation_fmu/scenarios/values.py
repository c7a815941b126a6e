"""Checking the values of a scenario file, one at a time: types, ranges, the one-line message.

:class:`Checker` holds the file's name; each check returns the value or raises
:class:`ScenarioFileError` naming the file, the key path (``followers[3].phi_d``,
indices from 0) and the value.  A value bound for an FMU variable is checked
with that FMU's own range check (:func:`variables`: the ``V`` table of
``fmu_sources/<Model>/<Model>.py``), so a file is refused for what the FMU
would refuse.
"""
import math
import re
from functools import lru_cache

from ..core.params import INTEGER_MAX, INTEGER_MIN, ParameterError
from ..errors import InputError
from ..inputs import shown

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


class ScenarioFileError(InputError, ValueError):
    """A scenario file that cannot be used: ``FILE: key.path = value: reason``."""


# -- the models' interfaces (from fmu_sources, with the FMUs' own range checks) -------------


@lru_cache(maxsize=None)
def variables(model):
    """``{name: V}`` of the FMU *model*'s variables (``core.fmi.V``: kind, type, start, check)."""
    from ..ssp.writer import source_variables
    return {v.name: v for v in source_variables(model)}


def settable(model, kinds=("parameter", "tunable")):
    """The variables of *model* of these *kinds*."""
    return {n: v for n, v in variables(model).items() if v.kind in kinds}


# -- checking values -----------------------------------------------------------------------


class Checker:
    """The checks of one file's values; every failure is one :class:`ScenarioFileError`
    line: ``FILE: key.path = value: reason``."""

    def __init__(self, file):
        self.file = file

    def fail(self, where, value, reason):
        head = f"{where} = {show(value)}: " if where else ""
        raise ScenarioFileError(f"{shown(self.file)}: {head}{reason}")

    def table(self, value, where, keys, required=()):
        if not isinstance(value, dict):
            self.fail(where, value, f"a table expected, got {type_name(value)}")
        for k in value:
            if k not in keys:
                path = f"{where}.{k}" if where else k
                self.fail(path, value[k], f"unknown key (known here: {', '.join(keys)})")
        for k in required:
            if k not in value:
                self.fail("", None, f"{where + '.' if where else ''}{k}: missing (required)")
        return value

    def number(self, value, where):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, value, f"a number expected, got {type_name(value)}")
        value = float(value)
        if not math.isfinite(value):
            self.fail(where, value, "not a finite number")
        return value

    def integer(self, value, where):
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(where, value, f"an integer expected, got {type_name(value)}")
        if not INTEGER_MIN <= value <= INTEGER_MAX:       # it would wrap in the FMU
            self.fail(where, value, f"outside the FMI 2.0 Integer range [{INTEGER_MIN}, "
                      f"{INTEGER_MAX}] (32 bits)")
        return value

    def string(self, value, where):
        if not isinstance(value, str):
            self.fail(where, value, f"a string expected, got {type_name(value)}")
        return value

    def name(self, value, where):
        self.string(value, where)
        if not _NAME.match(value):
            self.fail(where, value, "a name of letters, digits and '_' expected "
                      "(it names an FMU instance and a file)")
        return value

    def variable(self, var, value, where):
        """*value* for FMU variable *var* (a core.fmi.V): type, finiteness, the FMU's check."""
        if var.type == "Integer":
            v = self.integer(value, where)
        else:
            v = self.number(value, where)
        if var.check is not None:
            try:
                var.check(var.name, v)
            except ParameterError as exc:
                reason = str(exc)
                prefix = f"{var.name} = {v!r} "
                self.fail(where, value, reason[len(prefix):] if reason.startswith(prefix)
                          else reason)
        return v


def type_name(value):
    """*value*'s TOML type in words (``"a table"``)."""
    return {bool: "a boolean", str: "a string", int: "an integer", float: "a number",
            dict: "a table", list: "an array"}.get(type(value), type(value).__name__)


def show(value):
    """*value* as a message shows it: short (a long string or array cut, a table ``{...}``)."""
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, str):
        text = repr(value)
        return text if len(text) <= 60 else text[:56] + "...'"
    if isinstance(value, dict):
        return "{...}"
    if isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        return "[...]"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
