"""Hardware (or an operator) in the loop: the step hook of the runner.

:func:`formation_fmu.cosim.simulate` takes two options for this: ``real_time``
(pacing, :mod:`formation_fmu.cosim.pacing`) and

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

from ..core.params import ParameterError, check_integer
from ..errors import FormationError, InputError
from .errors import RunStopped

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
    pacer : formation_fmu.cosim.pacing.Pacer or None
        The run's pacing (``real_time``), to be read only: its ``late`` and
        ``max_lateness`` so far (the live view shows them); None when not paced.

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
                 "outputs", "inputs", "tunables", "pacer")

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
        self.pacer = None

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
