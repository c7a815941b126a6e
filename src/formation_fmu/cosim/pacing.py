"""Real-time pacing (the one place it is written) and the ``on_step`` hook inside a run.

``real_time=FACTOR`` (:func:`formation_fmu.cosim.simulate`): each
communication point ``t_k`` is reached no earlier than its wall-clock target
``w_0 + (t_k - t_0) / FACTOR`` (1.0: wall clock, 2.0: twice as fast), ``w_0``
being the wall time at which stepping starts.  The runner sleeps
(:func:`time.sleep`) until shortly before the target and spins on
:func:`time.perf_counter` for the last :data:`SPIN` seconds; it sleeps in
slices of :data:`SLICE` and looks at the run's Ctrl-C and SIGTERM flag between
them, so that a slow paced run stops within one slice.  A communication point
computed after its target is *late*; it is counted, its lateness kept, and the
runner goes on at once: later targets do not move (the run catches up when it
can).  See :class:`Pacer`; the robot link paces with it too.

:class:`Hil` is made only for a run with ``real_time`` or ``on_step``: the
:class:`Pacer`, the hook's :class:`formation_fmu.cosim.hook.Step`
view of the exchange buffers, the tunable-parameter setters, and what happens
at every communication point (:meth:`Hil.point`).  While a paced run waits
for a target it writes pending rows to the files in small batches (:meth:`Hil.idle`).
When the run ends the hook's view is closed (:meth:`Hil.close`): a ``Step``
kept past the run cannot reach a freed FMU.
"""
import ctypes
import math
import threading
import time

from .hook import HookError, Step, hook_name
from .errors import WARNING, FMUError
from .instances import CTYPE, SET, TYPES, kind_of

#: [s] of wall time before a target spent spinning on perf_counter instead of sleeping.
SPIN = 2e-4
#: [s] the longest single sleep of a wait: a stop (Ctrl-C, SIGTERM) is seen within this.
SLICE = 0.05
#: [s] the longest paced run accepted: the longest wait the platform's clocks can express.
MAX_PACED_WALL = threading.TIMEOUT_MAX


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


#: Rows written at once while a real-time run waits for a target.
IDLE_ROWS = 5


class Hil:
    """The pacer and the hook's view for one run, after its exchange buffers exist.

    Parameters
    ----------
    run : formation_fmu.cosim.run.Run
    """

    def __init__(self, run):
        self.run = run
        self.hook = run.hook
        self.pacer = self.view = None
        sim, ex = run.sim, run.exchange
        if run.real_time is not None:
            # extra columns are complete at a chunk's end only: no rows written while waiting
            idle = run.output.files and run.output.columns is None
            self.pacer = Pacer(run.real_time, sim.start, idle=self.idle if idle else None,
                               stop=lambda: run.interrupt.raised)
            self._batch_cost = 1e-3
        if self.hook is not None:
            ex.transfer([ex.held_gets])
            read = {f"{c}.{v}": (ex.out[k], i) for (c, v), (k, i) in sim.slot.items()}
            write = {}
            for (c, v), (k, j) in run.in_slot.items():
                targets = [(ex.inp[k], j)]
                if (c, v) in ex.held:
                    targets.append((ex.out[k], ex.held[(c, v)]))
                write[f"{c}.{v}"] = (k, targets)
            tune = {f"{inst.name}.{v.name}": (kind_of(v), self._tuner(inst, v))
                    for inst in sim.instances for v in inst.unit.md.modelVariables
                    if v.causality == "parameter" and v.variability == "tunable"
                    and kind_of(v) in TYPES}
            where = {inst.name: (inst.unit.path.name, {v.name: (v.causality, v.variability)
                                                       for v in inst.unit.md.modelVariables})
                     for inst in sim.instances}
            self.view = Step(read, write, tune, where)
            self.view.pacer = self.pacer
        self.reapply = self.view._reapply if self.view is not None else None

    def _tuner(self, inst, var):
        """A setter of one tunable parameter: one preallocated fmi2Set... call, status checked."""
        kind = kind_of(var)
        fname = SET[kind]
        fn, c = inst.fn[fname], inst.c
        vr, val = (ctypes.c_uint * 1)(var.valueReference), (CTYPE[kind] * 1)()
        fail = self.run.fail

        def setter(value):
            val[0] = value
            st = fn(c, vr, 1, val)
            if st > WARNING:
                raise fail(inst, fname, st)
        return setter

    def point(self, t, k, last):
        """At communication point *t* (after step *k*): wait for its target, call the hook."""
        self.run.interrupt.check()
        if self.pacer is not None and k:
            self.pacer.wait(t)          # cut short by Ctrl-C or SIGTERM
            self.run.interrupt.check()
        if self.hook is not None:
            self.view._arm(t, k, last)
            try:
                self.hook(self.view)
            except FMUError:          # from Step.tune: the FMU's own failure, as in a step
                raise
            except Exception as exc:
                raise HookError(hook_name(self.hook), t, exc) from exc

    def close(self, t):
        """The run ended at *t*: the hook's view refuses every later call (its FMUs are freed)."""
        if self.view is not None:
            self.view._close(t)

    def idle(self, deadline):
        """Write pending rows to the files in small batches while there is time before *deadline*."""
        clock = time.perf_counter
        output, rows = self.run.output, self.run.rows
        self._batch_cost *= 0.99         # forget an old slow batch slowly
        while rows.pending:
            t = clock()
            if t + 1.5 * self._batch_cost > deadline:
                break
            output.flush(IDLE_ROWS, settle=True)
            cost = clock() - t
            if cost > self._batch_cost:
                self._batch_cost = cost
