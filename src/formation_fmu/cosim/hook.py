"""Hardware (or an operator) in the loop: real-time pacing and the step hook of the runner.

:func:`formation_fmu.cosim.simulate` takes two options for this:

``real_time=FACTOR``
    each communication point ``t_k`` is reached no earlier than its wall-clock
    target ``w_0 + (t_k - t_0) / FACTOR`` (1.0: wall clock, 2.0: twice as
    fast), ``w_0`` being the wall time at which stepping starts.  The runner
    sleeps (:func:`time.sleep`) until shortly before the target and spins on
    :func:`time.perf_counter` for the last :data:`SPIN` seconds; it sleeps
    in slices of :data:`SLICE` and looks at the run's Ctrl-C and SIGTERM flag
    between them, so that a slow paced run stops within one slice (see
    :class:`Pacer`).  A
    communication point computed after its target is *late*; it is counted,
    its lateness kept, and the runner goes on at once: later targets do not
    move (the run catches up when it can).  See :class:`Pacer`.
``on_step=callable``
    called with a :class:`Step` at ``t_0`` (after initialization, before the
    first step) and after every communication step, once the row of that point
    is recorded and (in real time) its target reached.  It reads outputs and
    overrides inputs for the next step by ``"component.variable"``.  An
    exception in it stops the run: :class:`HookError`, with the rows computed
    so far and every FMU terminated and freed.

The runner's normal path (neither option) does not use this module.
"""
import math
import threading
import time

from ..core.params import ParameterError, check_integer
from ..errors import FormationError, InputError
from .errors import RunStopped

#: [s] of wall time before a target spent spinning on perf_counter instead of sleeping.
SPIN = 2e-4
#: [s] the longest single sleep of a wait: a stop (Ctrl-C, SIGTERM) is seen within this.
SLICE = 0.05
#: [s] the longest paced run accepted: the longest wait the platform's clocks can express.
MAX_PACED_WALL = threading.TIMEOUT_MAX


class HookError(RunStopped, RuntimeError):
    """The ``on_step`` hook raised an exception; the run stopped.

    Attributes
    ----------
    hook : str
        The hook's name (its ``__qualname__``, else its ``repr``).
    time : float
        The communication point [s] at which it was called.
    result : numpy.ndarray or None
        The rows computed before (structured, like :func:`formation_fmu.simulate`'s).
    summary : formation_fmu.cosim.RunSummary or None
    """

    def __init__(self, hook, time, exc):
        self.hook, self.time = hook, time
        super().__init__(f"on_step hook {hook} raised {type(exc).__name__} at t = {time!r} s: "
                         f"{exc}")


class OverrideError(InputError, ValueError):
    """:meth:`Step.set` was given a name that is not an input, or a bad value."""


class RunEndedError(FormationError, RuntimeError):
    """A :class:`Step` was used after its run ended (its FMUs are freed)."""


def hook_name(hook):
    """How messages name a hook: its ``__qualname__`` (else ``__name__``, else ``repr``)."""
    return getattr(hook, "__qualname__", None) or getattr(hook, "__name__", None) or repr(hook)


def check_real_time(factor):
    """The real-time factor, checked: None, or a finite number > 0.

    Raises
    ------
    ValueError
        naming the value.
    """
    if factor is None:
        return None
    if isinstance(factor, bool) or not isinstance(factor, (int, float)) \
            or not math.isfinite(factor) or factor <= 0:
        raise ValueError(f"real_time (--real-time) = {factor!r}: the real-time factor must be "
                         "a finite number > 0 (1.0 = wall clock, 2.0 = twice as fast)")
    return float(factor)


def check_paced_span(factor, start, stop):
    """Check that a run from *start* to *stop* [s] paced at *factor* fits :data:`MAX_PACED_WALL`.

    Raises
    ------
    ValueError
        naming the factor and the wall time it asks for.
    """
    wall = (stop - start) / factor
    if not wall <= MAX_PACED_WALL:
        raise ValueError(f"real_time (--real-time) = {factor!r}: pacing t = {start:g} .. "
                         f"{stop:g} s at this factor takes {wall:.3g} s of wall clock, more "
                         f"than the {MAX_PACED_WALL:.3g} s a wait can last on this platform "
                         f"(about {MAX_PACED_WALL / 3.15576e7:.0f} years)")


class Pacer:
    """Holds each communication point back to its wall-clock target, counting overruns.

    Parameters
    ----------
    factor : float
        Real-time factor (> 0): simulated seconds per wall-clock second.
    t0 : float
        Simulated start time [s].
    idle : callable, optional
        ``idle(deadline)`` is called while there is time to spare before a
        target (the runner writes CSV rows there); it must return well before
        *deadline* (a perf_counter value).
    stop : callable, optional
        ``stop()`` true ends a wait early (the runner passes its Ctrl-C and
        SIGTERM flag).

    Attributes
    ----------
    late : int
        Communication points computed after their target.
    max_lateness : float
        [s] the largest amount by which one was late (0 when none was).
    """

    def __init__(self, factor, t0, idle=None, stop=None):
        self.factor, self.t0, self.idle = factor, t0, idle
        self.stop = stop
        self.late = 0
        self.max_lateness = 0.0
        self.wall0 = None
        self.wall_end = None

    def start(self):
        """Take the wall-clock reference: ``t0`` is now."""
        self.wall0 = self.wall_end = time.perf_counter()

    def wait(self, t):
        """Return once the wall clock has reached the target of simulated time *t* [s].

        The wait sleeps in slices of at most :data:`SLICE` and looks at
        ``stop`` before each: when it says stop, it returns False at once
        (else True, at the target).
        """
        clock = time.perf_counter
        target = self.wall0 + (t - self.t0) / self.factor
        now = clock()
        if now > target:
            self.late += 1
            if now - target > self.max_lateness:
                self.max_lateness = now - target
        else:
            if self.idle is not None and target - now > 4 * SPIN:
                self.idle(target - 2 * SPIN)
                now = clock()
            delay = target - now - SPIN
            while delay > 0:
                if self.stop is not None and self.stop():
                    self.wall_end = clock()
                    return False
                time.sleep(min(delay, SLICE))
                delay = target - clock() - SPIN
            while clock() < target:
                pass
        self.wall_end = clock()
        return True

    @property
    def wall_time(self):
        """[s] from :meth:`start` to the end of the last :meth:`wait`."""
        return self.wall_end - self.wall0


class Step:
    """What the ``on_step`` hook sees at one communication point.

    Attributes
    ----------
    time : float
        The communication point ``t_k`` [s].
    index : int
        ``k`` (0 at the start time; the number of steps done).
    last : bool
        True at the stop time (inputs set then reach no further step).
    outputs : tuple of str
        Names :meth:`get` can read: every output of every component, and the
        recorded variables.
    inputs : tuple of str
        Names :meth:`set` can override: every input of every component.
    tunables : tuple of str
        Names :meth:`tune` can change: every tunable parameter (such as the
        controllers' ``rho_d`` and ``phi_d``).

    Notes
    -----
    :meth:`set` writes into the runner's preallocated input buffer, which is
    sent to the FMUs right after the hook returns; the override holds for the
    step from ``t_k`` to ``t_(k+1)``.  A connected input takes its
    connection's value again at the next step unless the hook sets it again; an
    unconnected input keeps the value last set (as an FMU keeps any input
    nobody sets).  Values read are those after the step that ended at
    ``t_k``, before any override.

    A Step belongs to its run: once the run has ended (its FMUs are freed),
    :meth:`get`, :meth:`set` and :meth:`tune` raise :class:`RunEndedError`.
    """

    __slots__ = ("time", "index", "last", "_read", "_write", "_tune", "_where", "_pending",
                 "outputs", "inputs", "tunables")

    def __init__(self, read, write, tune, where):
        """*read*: ``{name: (array, index)}``; *write*: ``{name: (kind, [(array, index), ...])}``;
        *tune*: ``{name: (kind, setter)}``; *where*: ``{component: (fmu file name,
        {variable: (causality, variability)})}`` for messages."""
        self._read, self._write, self._tune, self._where = read, write, tune, where
        self._pending = []
        self.outputs = tuple(read)
        self.inputs = tuple(write)
        self.tunables = tuple(tune)
        self.time, self.index, self.last = math.nan, 0, False

    def get(self, name):
        """The value of output (or recorded variable) *name* = ``"component.variable"``.

        Raises
        ------
        OverrideError
            *name* is no output or recorded variable.
        RunEndedError
            the run has ended (as :meth:`set` and :meth:`tune`).
        """
        try:
            buf, i = self._read[name]
        except KeyError:
            raise OverrideError(self._unknown(name, "read", "an output or recorded variable")) \
                from None
        return buf[i].item()

    __getitem__ = get

    def set(self, name, value):
        """Override input *name* = ``"component.variable"`` with *value* for the next step.

        Raises
        ------
        OverrideError
            *name* is no input of the system (unknown component or variable, an
            output, a parameter), or *value* is not a number of the input's type.
        RunEndedError
            the run has ended.
        """
        try:
            kind, targets = self._write[name]
        except KeyError:
            raise OverrideError(self._unknown(name, "override", "an input")) from None
        v = _convert(name, kind, value)
        for buf, i in targets:
            buf[i] = v
        self._pending.append((targets, v))

    __setitem__ = set

    def tune(self, name, value):
        """Set tunable parameter *name* = ``"component.variable"`` to *value* now.

        The FMU takes it at once (one ``fmi2Set...`` call, between two steps) and
        keeps it until it is tuned again, e.g. ``step.tune("controller1.rho_d", 3.0)``
        changes the formation for the rest of the run.

        Raises
        ------
        OverrideError
            *name* is not a tunable parameter, or *value* not a number of its type.
        formation_fmu.cosim.FMUError
            the FMU refused the value (it names the instance and the status).
        RunEndedError
            the run has ended: its FMUs are freed.
        """
        try:
            kind, setter = self._tune[name]
        except KeyError:
            raise OverrideError(self._unknown(name, "tune", "a tunable parameter")) from None
        setter(_convert(name, kind, value))

    def _unknown(self, name, verb, what):
        comp = name.partition(".")[0]
        best = max((c for c in self._where if name.startswith(c + ".")), key=len, default=None)
        if best is None:
            return (f"cannot {verb} {name!r}: no component {comp!r} "
                    f"(components: {', '.join(self._where)})")
        fmu, variables = self._where[best]
        var = name[len(best) + 1:]
        if var not in variables:
            return f"cannot {verb} {name!r}: {best} ({fmu}) has no variable {var!r}"
        causality, variability = variables[var]
        if causality == "parameter" and variability != "tunable":
            causality = f"{variability} parameter"
        article = "an" if causality[0] in "aeiou" else "a"
        return (f"cannot {verb} {name!r}: {best}.{var} is {article} {causality}, not "
                f"{what} of {best} ({fmu})")

    def _arm(self, t, k, last):
        """Make the view that of point *t* (step *k*); forget the last point's overrides."""
        self.time, self.index, self.last = t, k, last
        self._pending.clear()

    def _reapply(self):
        """Write this point's overrides again (after a propagation overwrote the buffer)."""
        for targets, v in self._pending:
            for buf, i in targets:
                buf[i] = v

    def _close(self, t):
        """The run ended at *t* [s]: :meth:`get`, :meth:`set` and :meth:`tune` refuse from now on.

        The setters of :meth:`tune` call into FMU instances that are freed
        after the run (a call would crash the process); the buffers of
        :meth:`get` and :meth:`set` no longer belong to a run.
        """
        self._pending.clear()
        self._read, self._write, self._tune = (_Ended(verb, t) for verb in ("read", "override",
                                                                            "tune"))


class _Ended(dict):
    """The name table of a closed :class:`Step`: every look-up raises :class:`RunEndedError`."""

    def __init__(self, verb, t):
        super().__init__()
        self.verb, self.t = verb, t

    def __getitem__(self, name):
        raise RunEndedError(f"cannot {self.verb} {name!r}: the run ended at t = {self.t!r} s and "
                            "its FMUs were freed; a Step is valid only while the on_step hook "
                            "runs (keep values, not the Step)")


def _convert(name, kind, value):
    """*value* as a float (Real) or an int (Integer, Boolean); OverrideError naming it."""
    try:
        if isinstance(value, (str, bytes)):
            raise TypeError
        if kind == "Real":
            return float(value)
        v = int(value)
        if v != value:
            raise ValueError
    except (TypeError, ValueError, OverflowError):
        raise OverrideError(f"{name} = {value!r}: not a valid {kind} value") from None
    if kind == "Integer":
        try:
            check_integer(name, v)              # a larger one would wrap in the FMU
        except ParameterError as exc:
            raise OverrideError(str(exc)) from None
    return v
