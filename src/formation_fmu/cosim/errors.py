"""The runner's errors and FMI status codes.

A status discard, error, fatal (or pending, which a synchronous master cannot
handle) from any FMI call stops the run with :class:`FMUError`, naming the
instance, the function, the time and the status, with the FMU's own error
messages.  The rows computed before are kept (``FMUError.result``, and the CSV
is flushed).  After the failure no call the standard forbids is made (see
:meth:`formation_fmu.cosim.instances.Instance.shutdown`).
"""
import signal

from ..errors import FormationError, InputError
from ..signals import by_signal, exit_code

STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4


class SetupError(InputError, ValueError):
    """The system or the options are wrong (a user error; nothing was stepped)."""


class RunStopped(FormationError):
    """A run that ended before its stop time; ``result`` and ``summary`` hold what it computed.

    Its :meth:`line` says how many rows were kept.
    """

    result = None
    summary = None

    def one_line(self):
        rows = (self.summary.rows if self.summary is not None else
                len(self.result) if self.result is not None else 0)
        return f"{super().one_line()} ({rows} rows kept)"


class Interrupted(RunStopped, RuntimeError):
    """The run was interrupted (Ctrl-C, SIGTERM).

    Raised after every FMU was terminated and freed and the CSV flushed;
    ``result`` holds the rows computed before, ``summary`` the run summary,
    ``signum`` the signal (``signal.SIGINT`` for Ctrl-C) and ``exit_code``
    the command line's exit code for it (``128 + signum``: 130, 143).
    """

    def __init__(self, time, signum=signal.SIGINT):
        super().__init__(f"interrupted at t = {time!r} s{by_signal(signum)}",
                         exit_code=exit_code(signum))
        self.time = time
        self.signum = int(signum)
        self.result = None
        self.summary = None


class OutputError(FormationError, RuntimeError):
    """Writing the rows to an output file failed: a full disk, a file size limit, an I/O error.

    Raised after every FMU was terminated and freed.  The file holds every
    complete row that reached it (a CSV ends in a complete line, a .npy has a
    header that counts exactly the rows it holds).

    Attributes
    ----------
    path : str
        The output file.
    reason : str
        The system's reason (``No space left on device``, ``File too large``).
    rows : int
        Rows the run had recorded when the write failed.
    kept : int
        Complete rows in the file.
    result, summary
        As for :class:`FMUError`.
    exit_code : int
        1: the environment failed, not the input.
    """

    exit_code = 1

    def __init__(self, path, exc, rows, kept):
        self.path, self.rows, self.kept = str(path), int(rows), int(kept)
        self.reason = exc.strerror or str(exc)
        self.errno = exc.errno
        self.result = None
        self.summary = None
        super().__init__(f"{self.path}: {self.reason} after {self.rows} rows; kept {self.kept} "
                         "complete rows")


class FMUError(RunStopped, RuntimeError):
    """An FMU returned discard, error, fatal or pending.

    Attributes
    ----------
    instance, function, status : str
        The component's name, the FMI function and the status name.
    time : float
        The communication point [s] at which the call was made.
    messages : list of str
        The FMU's log messages with status warning or worse.
    result : numpy.ndarray or None
        The rows computed before the failure (structured, like :func:`simulate`'s).
    """

    def __init__(self, instance, function, status, time, messages=(), result=None):
        self.instance, self.function, self.status, self.time = instance, function, status, time
        self.messages = [" ".join(m.split()) for m in messages]     # one line each
        self.result = result
        self.summary = None
        text = f"{instance}: {function} returned status {status} at t = {time!r} s"
        if self.messages:
            text += ": " + " | ".join(self.messages[-3:])
        super().__init__(text)
