"""Real-time pacing and the ``on_step`` hook, as a run sees them (:mod:`formation_fmu.cosim.hook`).

:class:`Hil` is made only for a run with ``real_time`` or ``on_step``: the
:class:`formation_fmu.cosim.hook.Pacer`, the hook's :class:`formation_fmu.cosim.hook.Step`
view of the exchange buffers, the tunable-parameter setters, and what happens
at every communication point (:meth:`Hil.point`).  While a paced run waits
for a target it writes pending rows to the files in small batches (:meth:`Hil.idle`).
When the run ends the hook's view is closed (:meth:`Hil.close`): a ``Step``
kept past the run cannot reach a freed FMU.
"""
import ctypes
import time as _time

from .hook import HookError, Pacer, Step, hook_name
from .errors import WARNING, FMUError
from .instances import CTYPE, SET, TYPES, kind_of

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
        clock = _time.perf_counter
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
