"""Errors shared by several layers (the bottom of the package: imports nothing of it).

Each layer keeps its own errors where only it raises them
(:class:`formation_fmu.ssp.SSPError`, :class:`formation_fmu.cosim.FMUError`, ...);
this module holds the ones a lower layer raises on behalf of a higher one.
"""


class BuildError(RuntimeError):
    """The FMU could not be built or does not validate, or its sources were not found."""


def os_problem(exc):
    """An OSError in one line naming the file: ``'PATH: reason'`` (no errno, no traceback).

    Examples
    --------
    >>> os_problem(PermissionError(13, "Permission denied", "out/results.csv"))
    'out/results.csv: Permission denied'
    >>> os_problem(OSError(18, "Invalid cross-device link", "a.part", None, "b.fmu"))
    'a.part -> b.fmu: Invalid cross-device link'
    """
    reason = exc.strerror or str(exc)
    if exc.filename is None:
        return reason
    where = str(exc.filename)
    if exc.filename2 is not None:
        where += f" -> {exc.filename2}"
    return f"{where}: {reason}"
