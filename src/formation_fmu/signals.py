"""The signals that stop a run cleanly (SIGINT, SIGTERM), their exit codes, SIGTERM as an exception.

Inside the runner's stepping loop both are flags
(:class:`formation_fmu.cosim.interrupt.StopFlag`).  Outside it, Ctrl-C raises
:class:`KeyboardInterrupt` as in any Python program; :func:`raising` makes
SIGTERM do the same (:class:`Stop`, a KeyboardInterrupt that knows its
signal), so that the command line handles both in one place: what exists is
kept, no traceback, exit code ``128 + signum`` (130, 143).
"""
import signal
import threading
from contextlib import contextmanager

#: The signals that stop a run cleanly.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def exit_code(signum):
    """The shell's exit code for a process stopped by *signum* (130 for SIGINT, 143 for SIGTERM)."""
    return 128 + int(signum)


def signal_name(signum):
    """``"SIGINT"``, ``"SIGTERM"``, ..."""
    return signal.Signals(signum).name


def by_signal(signum):
    """How messages name a stop signal: ``""`` for Ctrl-C (SIGINT), else ``" by SIGTERM"``."""
    return "" if signum == signal.SIGINT else f" by {signal_name(signum)}"


class Stop(KeyboardInterrupt):
    """A stop signal other than SIGINT, raised where Ctrl-C raises KeyboardInterrupt."""

    def __init__(self, signum):
        super().__init__(signal_name(signum))
        self.signum = int(signum)


def signum_of(exc):
    """The signal behind a KeyboardInterrupt: its ``signum`` (a :class:`Stop`), else SIGINT."""
    return getattr(exc, "signum", signal.SIGINT)


@contextmanager
def raising():
    """While in the block, SIGTERM raises :class:`Stop` (unless it is ignored; main thread only)."""
    if threading.current_thread() is not threading.main_thread() \
            or signal.getsignal(signal.SIGTERM) is signal.SIG_IGN:
        yield
        return

    def on_sigterm(signum, frame):
        raise Stop(signum)
    previous = signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)
