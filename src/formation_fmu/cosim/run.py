"""One run of a planned :class:`~formation_fmu.cosim.Simulation`: the FMI life cycle around the stepping loop.

Life cycle (FMI 2.0 section 4.2.4)
----------------------------------
1. instantiate every component (``loggingOn``: FMU messages are collected);
2. set its parameters and start values (``Component.parameters``, then the
   ``parameters`` overrides of :func:`~formation_fmu.cosim.simulate`);
3. ``setupExperiment(start, stop)``, ``enterInitializationMode``,
   ``exitInitializationMode``;
4. pass the initial outputs on: read every output, set every connected input,
   as many passes as the direct feedthrough of the FMUs (ModelStructure
   ``dependencies``) requires; record the row at ``t0``;
5. step chunk by chunk with the algorithm's stepper
   (:mod:`formation_fmu.cosim.algorithms`); between chunks, hand the chunk's
   rows to the sinks (CSV, .npy, memory: :mod:`formation_fmu.cosim.output`),
   look at Ctrl-C, move the progress bar (SIGINT and SIGTERM are flags
   meanwhile, :mod:`formation_fmu.cosim.interrupt`);
6. ``terminate`` and ``freeInstance`` every instance, also after a failure,
   as far as the standard allows; hand over the last rows, close the files;
   build the summary.  A :class:`formation_fmu.cosim.reuse.Reuse` run keeps
   the instances after a run that ended well (``terminate`` only), and the
   next run starts them with ``fmi2Reset`` instead of step 1.
"""
import ctypes
import time as _time
from collections import defaultdict

from .hook import HookError, hook_name
from ..signals import signum_of
from .compiled import make_stepper
from .errors import STATUS, WARNING, FMUError, Interrupted, OutputError
from .exchange import Exchange
from .instances import CTYPE, SET
from .interrupt import StopFlag
from .output import CHUNK_ROWS, Output, Rows, progress_bar
from .pacing import Hil
from .rowfile import RowFile
from .arguments import unwritable
from .sinks import CsvSink, MemorySink, NpySink
from .summary import RunResult, RunSummary


class Run:
    """The state of one run: instances' messages, buffers, rows, the current time.

    *keep*: the rows are kept in memory too (the result's ``data``); else only
    the files *csv_path* and *npy_path* get them.  *columns*: extra columns of
    every row, filled when the rows are handed to the sinks
    (:mod:`formation_fmu.cosim.output`).
    """

    def __init__(self, sim, csv_path, progress, real_time=None, on_step=None, loop="auto",
                 npy_path=None, keep=True, columns=None):
        self.sim = sim
        self.loop = loop            # auto, python or compiled (cosim.compiled.resolve_loop)
        self.notices = []
        self.csv_path, self.npy_path, self.keep = csv_path, npy_path, keep
        self.progress = progress
        self.real_time, self.hook = real_time, on_step
        # the hook may override any input: unconnected ones get slots too
        self.in_slot, self.in_counts = (sim.input_slots(unconnected=True) if on_step else
                                        (sim.in_slot, sim.in_counts))
        self.messages = defaultdict(list)      # instance -> [(status, text)]
        self.t = sim.start
        self.steps_done = 0
        self.rows = Rows(sim)
        self.columns = columns
        self.names = self.rows.names + (list(columns.names) if columns is not None else [])
        self.memory = MemorySink(self.names) if keep else None
        self.output = None
        self.exchange = None
        self.hil = None
        self.interrupt = StopFlag()
        self.completed = False          # every step done (the instances may be parked)

    # FMU log messages: one process-wide logger (fmpy's proxy is global), see cosim.loader
    def _callbacks(self):
        from .instances import fmi2_callbacks
        from .loader import message_log
        for inst in self.sim.instances:
            self.messages[inst.name] = message_log(inst.name)
        return fmi2_callbacks()

    def fail(self, inst, function, status):
        """The FMUError of *status* from *function* of *inst* at the current time (marks it failed)."""
        inst.failed(status)
        msgs = [text for st, text in self.messages[inst.name] if st >= WARNING]
        return FMUError(inst.name, inst.function_name(function), STATUS[status], self.t, msgs)

    def _check(self, inst, function, status):
        if status > WARNING:
            raise self.fail(inst, function, status)

    # -- set up ----------------------------------------------------------------------
    def _initialize(self, callbacks):
        sim = self.sim
        for inst in sim.instances:
            if inst.reset():            # parked by the run before (cosim.reuse): fmi2Reset
                continue
            if not inst.instantiate(callbacks):
                msgs = [text for st, text in self.messages[inst.name] if st >= WARNING]
                raise FMUError(inst.name, inst.function_name("fmi2Instantiate"),
                               "error (no instance)", self.t, msgs)
        for inst in sim.instances:
            by_kind = defaultdict(list)
            for kind, vr, value in sim.param_values[inst.name]:
                by_kind[kind].append((vr, value))
            for kind, pairs in by_kind.items():
                n = len(pairs)
                vrs = (ctypes.c_uint * n)(*[p[0] for p in pairs])
                if kind == "String":
                    vals = (ctypes.c_char_p * n)(*[p[1].encode("utf-8") for p in pairs])
                    fname = "fmi2SetString"
                else:
                    vals = (CTYPE[kind] * n)(*[p[1] for p in pairs])
                    fname = SET[kind]
                self._check(inst, fname, inst.fn[fname](inst.c, vrs, n, vals))
            self._check(inst, "fmi2SetupExperiment",
                        inst.fn["fmi2SetupExperiment"](inst.c, 0, 0.0, sim.start, 1, sim.stop))
            self._check(inst, "fmi2EnterInitializationMode",
                        inst.fn["fmi2EnterInitializationMode"](inst.c))
        for inst in sim.instances:
            self._check(inst, "fmi2ExitInitializationMode",
                        inst.fn["fmi2ExitInitializationMode"](inst.c))
            inst.state = "initialized"

    # -- the loop ------------------------------------------------------------------------
    def execute(self):
        """Run; return a :class:`RunResult` or raise FMUError, HookError, OutputError or Interrupted."""
        sim = self.sim
        t_wall0 = _time.perf_counter()
        callbacks = self._callbacks()
        failure = None
        bar = None
        step_wall = 0.0
        with self.interrupt:
            try:
                self.output = self._open()
                self._initialize(callbacks)
                self.exchange = Exchange(sim, self.in_slot, self.in_counts, self.fail)
                self.rows.attach(self.exchange.out)
                # held unconnected inputs (a hook) start from the FMUs' values, not zero
                self.exchange.transfer([self.exchange.held_gets])
                self.exchange.exchange()
                self.rows.record(sim.start)
                bar = progress_bar(self.progress, sim.n, sim.system.name)
                t_step0 = _time.perf_counter()
                if self.real_time is not None or self.hook is not None:
                    self.hil = Hil(self)
                    if self.hil.pacer is not None:
                        self.hil.pacer.start()
                    self.hil.point(sim.start, 0, False)
                    if self.hook is not None:
                        self.exchange.transfer(self.exchange.sets)
                stepper, notice = make_stepper(self, self.loop)
                if notice is not None:
                    self.notices.append(notice)
                try:
                    self._step(stepper, bar)
                    self.completed = True
                finally:
                    step_wall = _time.perf_counter() - t_step0
            except (FMUError, HookError, OutputError) as exc:
                failure = exc
            except KeyboardInterrupt as exc:
                # between FMI calls: every instance is in a state where terminate is allowed
                failure = Interrupted(self.t, self.interrupt.signum or signum_of(exc))
            finally:
                # still under the flag: a signal now does not cut the shutdown short
                self._close(bar)
            if failure is None and self.output is not None and self.output.error is not None:
                failure = self.output.error         # the last rows or the closing failed
            if failure is None and self.interrupt.raised:     # came after the last check
                failure = Interrupted(self.t, self.interrupt.signum)
            result = self.memory.result() if self.memory is not None else None
            summary = self._summary(failure, _time.perf_counter() - t_wall0, step_wall)
        if failure is not None:
            failure.result = result
            failure.summary = summary
            raise failure
        path = self.npy_path if self.npy_path is not None else self.csv_path
        return RunResult(result, summary, RowFile(path) if path is not None else None)

    def _open(self):
        """The sinks: the files asked for (opened here: OSError if they cannot be) and memory."""
        names = self.names
        sinks = [self.memory] if self.memory is not None else []
        for arg, path, sink in (("csv_path", self.csv_path, CsvSink),
                                ("npy_path", self.npy_path, NpySink)):
            if path is not None:
                try:
                    sinks.append(sink(path, names))
                except OSError as exc:        # a folder or device it cannot write (/dev/full)
                    for s in sinks:
                        s.close()
                    raise unwritable(arg, path, exc) from None
        return Output(self.rows, sinks, self.columns)

    def _close(self, bar):
        """Progress bar closed, the hook's view disabled, every FMU freed, the last rows written."""
        if bar is not None:
            bar.close()
        if self.hil is not None:
            self.hil.close(self.t)
        park = self.sim.keep_instances and self.completed and not self.interrupt.raised
        for inst in reversed(self.sim.instances):
            if not (park and inst.park()):      # kept for the next run (cosim.reuse), or freed
                inst.shutdown()
        if self.output is not None:
            try:
                self.output.flush()
            except OutputError:
                pass                    # kept in output.error
            self.output.close()

    def _step(self, stepper, bar):
        """Every step, chunk by chunk; between chunks: the rows to the sinks, Ctrl-C, progress bar.

        A chunk is :data:`CHUNK_ROWS` recorded rows (``CHUNK_ROWS * every``
        steps): the row buffer holds one chunk and the first row.
        """
        n = self.sim.n
        chunk = max(CHUNK_ROWS * self.sim.every, 1)
        output = self.output
        for k0 in range(0, n, chunk):
            k1 = min(k0 + chunk, n)
            stepper.run_chunk(k0, k1)
            output.flush()
            self.interrupt.check()
            if bar is not None:
                bar.update(k1 - bar.n)

    def _summary(self, failure, wall_time, step_wall):
        sim = self.sim
        summary = RunSummary(
            system=sim.system.name, algorithm=sim.algorithm, start_time=sim.start,
            stop_time=sim.stop, step_size=sim.h, steps=sim.n, steps_done=self.steps_done,
            rows=self.rows.recorded, components=len(sim.instances),
            wall_time=wall_time, step_wall_time=step_wall,
            loops=sim.loops, notices=list(sim.notices) + self.notices, warnings=self._warnings(),
            order=list(sim.order) if sim.algorithm == "gauss-seidel" else
            [i.name for i in sim.instances],
            csv_path=str(self.csv_path) if self.csv_path is not None else None,
            npy_path=str(self.npy_path) if self.npy_path is not None else None,
            failure=str(failure) if failure else None)
        if self.hook is not None:
            summary.hook = hook_name(self.hook)
        pacer = self.hil.pacer if self.hil is not None else None
        if pacer is not None:
            summary.real_time = pacer.factor
            summary.steps_late, summary.max_lateness = pacer.late, pacer.max_lateness
            summary.paced_wall_time = pacer.wall_time if pacer.wall0 is not None else None
        return summary

    def _warnings(self):
        out = []
        for name, msgs in self.messages.items():
            for st, text in msgs:
                if st == WARNING and text not in out:
                    out.append(text if text.startswith(name) else f"{name}: {text}")
        return out
