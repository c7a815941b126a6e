"""Ctrl-C and SIGTERM during a run: a flag checked between steps, not an exception inside an FMU.

The FMUs run Python in this interpreter: a KeyboardInterrupt raised while one
of them executes would surface as fmi2Fatal from that FMU, and SIGTERM's
default action ends the process at once (rows not yet written lost, extracted
FMU folders left behind).  With :class:`StopFlag` installed, SIGINT and
SIGTERM only record the signal (``signum``; a paced run's wait looks at it
between short sleeps, :class:`formation_fmu.cosim.hook.Pacer`); the runner looks
at the flag at the next chunk boundary (or communication point, in real-time
or hooked runs), outside every FMI call, and stops there as after Ctrl-C.  A
second signal of the same kind goes to the previous handler (a hung FMU can
still be interrupted; a second SIGTERM with the default action ends the
process).  A signal whose previous disposition is "ignore" stays ignored.
"""
import signal
import threading

from ..signals import SIGNALS


class StopFlag:
    """SIGINT and SIGTERM as a flag while installed (a context manager).

    Attributes
    ----------
    signum : int or None
        The first stop signal that came, None while none did.

    Outside the main thread signals cannot be handled: nothing is installed
    and ``signum`` stays None.
    """

    def __init__(self):
        self.signum = None
        self._previous = {}

    @property
    def raised(self):
        """Whether a stop signal came."""
        return self.signum is not None

    def __enter__(self):
        if threading.current_thread() is not threading.main_thread():
            return self
        for signum in SIGNALS:
            previous = signal.getsignal(signum)
            if previous is signal.SIG_IGN:
                continue
            signal.signal(signum, self._handler(signum, previous))
            self._previous[signum] = previous
        return self

    def _handler(self, signum, previous):
        def on_signal(num, frame):
            if self.signum == num:          # the second one: the previous handler's turn
                if callable(previous):
                    previous(num, frame)
                elif previous in (signal.SIG_DFL, None):
                    signal.signal(num, signal.SIG_DFL)
                    signal.raise_signal(num)
            if self.signum is None:
                self.signum = num
        return on_signal

    def __exit__(self, *exc):
        for signum, previous in self._previous.items():
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()
        return False

    def check(self):
        """Raise KeyboardInterrupt if a stop signal came (call it between FMI calls only)."""
        if self.signum is not None:
            raise KeyboardInterrupt
