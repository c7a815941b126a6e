"""The package's error model (the bottom of the package: imports nothing of it).

Every error the package raises for a user is a :class:`FormationError`: its
``str()`` is one line that names the file, element, variable and value, and
its :attr:`~FormationError.exit_code` is the exit status of the ``formation``
command it ends.  :func:`formation_fmu.cli.main` is the one place that turns
one into ``formation COMMAND: message`` on stderr and that status; the
table of docs/running.md ("The errors") lists every class with its code and
``tests/test_errors.py`` holds the two together.

Each layer keeps its own subclasses where only it raises them
(:class:`formation_fmu.ssp.SSPError`, :class:`formation_fmu.cosim.FMUError`, ...).
``formation_fmu.core`` is the exception: it is bundled into every FMU and
imports the standard library only, so its ``ParameterError`` is a plain
``ValueError`` that the layers calling core turn into an :class:`InputError`.

Exit codes: 0 done, 1 a failure of a run or of the environment (an FMU, a
build, a full disk), 2 bad input, 3 a run whose verdict failed, 130/143 Ctrl-C
and SIGTERM.
"""

#: Exit status for bad input: a file, an option, a value the command refuses.
BAD_INPUT = 2
#: Exit status for a failure that is not the input's: an FMU, a build, the disk.
FAILED = 1


class FormationError(Exception):
    """The base of the package's errors: a one-line message and its command's exit code.

    Parameters
    ----------
    message : str
        One line, shown after ``formation COMMAND: ``.
    exit_code : int, optional
        Overrides the class's :attr:`exit_code` for this error.

    Examples
    --------
    >>> e = InputError("c.toml: followers[0].rho_d = -1.0 must be > 0")
    >>> e.exit_code, e.one_line()
    (2, 'c.toml: followers[0].rho_d = -1.0 must be > 0')
    """

    #: The exit status of a command this error ends.
    exit_code = FAILED

    def __init__(self, *args, exit_code=None):
        super().__init__(*args)
        if exit_code is not None:
            self.exit_code = exit_code

    def one_line(self):
        """The message as the command prints it (one line; subclasses may add context)."""
        return " ".join(str(self).split("\n"))


class InputError(FormationError):
    """Bad input: a file, an option or a value the command refuses (exit 2)."""

    exit_code = BAD_INPUT


class BuildError(FormationError, RuntimeError):
    """The FMU could not be built or does not validate, or its sources were not found (exit 1)."""

    def one_line(self):
        return f"build failed: {self}"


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
