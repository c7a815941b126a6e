"""Ctrl-C during a run: a flag checked between steps instead of a KeyboardInterrupt inside an FMU.

The FMUs run Python in this interpreter: a KeyboardInterrupt raised while one
of them executes would surface as fmi2Fatal from that FMU.  With
:class:`SigintFlag` installed, SIGINT only sets ``raised``; the runner looks at
it at the next chunk boundary (or communication point, in real-time or hooked
runs), outside every FMI call, and raises KeyboardInterrupt there.  A second
Ctrl-C goes to the previous handler (a hung FMU can still be interrupted).
"""
import signal
import threading


class SigintFlag:
    """SIGINT as a flag while installed (a context manager); ``raised`` tells whether it came.

    Outside the main thread signals cannot be handled: nothing is installed
    and ``raised`` stays False.
    """

    def __init__(self):
        self.raised = False
        self._previous = None

    def __enter__(self):
        if threading.current_thread() is not threading.main_thread():
            return self
        previous = signal.getsignal(signal.SIGINT)

        def on_sigint(signum, frame):
            if self.raised and callable(previous):
                previous(signum, frame)
            self.raised = True

        signal.signal(signal.SIGINT, on_sigint)
        self._previous = previous
        return self

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None
        return False

    def check(self):
        """Raise KeyboardInterrupt if Ctrl-C came (call it between FMI calls only)."""
        if self.raised:
            raise KeyboardInterrupt
