"""The Python API's arguments checked by type, each named in its one-line SetupError.

:func:`formation_fmu.cosim.simulate` and :class:`~formation_fmu.cosim.Simulation`
take their arguments from a program, not a file: a list where a dict belongs,
``keep='no'``, a number for a path.  Each is refused here, before anything is
read or run, with ``NAME = VALUE: what is expected`` (a SetupError, exit 2 in a
command), instead of an AttributeError or TypeError from deep inside.  Ranges
(times, steps, the real-time factor) are checked where they are used
(:mod:`formation_fmu.cosim.parameters`, :mod:`formation_fmu.cosim.hook`).
"""
import os

from .errors import SetupError


def _shown(value):
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _name(value):
    return {list: "a list", tuple: "a tuple", dict: "a dict", str: "a string", int: "an integer",
            float: "a number", bool: "a boolean"}.get(type(value), type(value).__name__)


def system_arg(system):
    """SetupError unless *system* is a path (str or os.PathLike); a System is taken before."""
    if not isinstance(system, (str, os.PathLike)):
        raise SetupError(f"system = {_shown(system)}: a System or the path of an .ssp, .ssd "
                         "or folder expected")
    return system


def parameters_arg(parameters):
    """``{}`` for None, else *parameters* if it is a dict keyed by ``component.variable``."""
    if parameters is None:
        return {}
    if not isinstance(parameters, dict):
        raise SetupError(f"parameters = {_shown(parameters)}: a dict of "
                         f"{{'component.variable': value}} expected, got {_name(parameters)}")
    for key in parameters:
        if not isinstance(key, str):
            raise SetupError(f"parameters: the key {_shown(key)} is not a 'component.variable' "
                             "name (a string)")
    return parameters


def outputs_arg(outputs):
    """None, or the ``component.variable`` names of *outputs* (one string or a sequence)."""
    if outputs is None:
        return None
    if isinstance(outputs, str):
        return [outputs]
    if not isinstance(outputs, (list, tuple)):
        raise SetupError(f"outputs = {_shown(outputs)}: a list of 'component.variable' names "
                         "expected")
    for key in outputs:
        if not isinstance(key, str):
            raise SetupError(f"outputs: {_shown(key)} is not a 'component.variable' name "
                             "(a string)")
    return list(outputs)


def algorithm_arg(algorithm, known):
    """*algorithm* if it is one of *known*."""
    if not isinstance(algorithm, str) or algorithm not in known:
        raise SetupError(f"algorithm {_shown(algorithm)} unknown; use one of "
                         f"{', '.join(known)}")
    return algorithm


def path_arg(name, value):
    """None or a path (str or os.PathLike) for the argument *name*."""
    if value is not None and not isinstance(value, (str, os.PathLike)):
        raise SetupError(f"{name} = {_shown(value)}: a path (str or os.PathLike) expected")
    return value


def flag_arg(name, value, none=False):
    """*value* if it is True or False (or None, with *none*)."""
    if value is None and none:
        return value
    if not isinstance(value, bool):
        raise SetupError(f"{name} = {_shown(value)}: True{',' if none else ' or'} False"
                         f"{' or None' if none else ''} expected")
    return value


def echo_arg(echo):
    """*echo* if it is callable or None."""
    if echo is not None and not callable(echo):
        raise SetupError(f"echo = {_shown(echo)}: a callable (e.g. print) or None expected")
    return echo


def unwritable(name, path, exc):
    """The SetupError of an output file *path* (argument *name*) that cannot be written."""
    return SetupError(f"{path}: cannot write it ({name}): {exc.strerror or exc}")
