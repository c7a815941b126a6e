"""The runner's entry points: :class:`Simulation` (a system planned, ready to run) and :func:`simulate`.

Planning reads the FMU files (model descriptions, no instance yet) and checks
everything a run needs before any FMU is instantiated: the time grid, the
parameters, the connections (known variables, causality, type, one source per
input), the recorded outputs; then it lays out the exchange buffers (one
*slot* per variable) and derives the stepping order, the loops and the
initial propagation passes (:mod:`formation_fmu.cosim.graph`).
"""
from pathlib import Path

from .hook import HookError
from ..ssp.model import System
from .arguments import (algorithm_arg, echo_arg, flag_arg, outputs_arg, parameters_arg,
                        path_arg, system_arg)
from .compiled import resolve_loop
from .errors import FMUError, Interrupted, OutputError, SetupError
from .instances import TYPES, Instance, Unit, kind_of
from .graph import feedthrough_passes, stepping_order
from .parameters import grid, parameter_value, split_name
from .run import Run

ALGORITHMS = ("jacobi", "gauss-seidel")


def _read(path):
    """Read a system from a path with the project's SSP reader (raises SSPError)."""
    from ..ssp.reader import read_system
    return read_system(path)


def recorded_variables(instances, names, outputs):
    """``(recorded, read)``: the recorded ``(component, variable)`` in column order, and
    what each instance reads every step (all outputs, plus recorded non-outputs)."""
    by_name = {inst.name: inst for inst in instances}
    read = {inst.name: [v.name for v in inst.unit.md.modelVariables
                        if v.causality == "output" and kind_of(v) in TYPES]
            for inst in instances}
    if outputs is None:
        return [(n, v) for n in names for v in read[n]], read
    if isinstance(outputs, str):
        outputs = [outputs]
    recorded = []
    for key in outputs:
        c, v = split_name(key, names, "output")
        var = by_name[c].unit.variables.get(v)
        if var is None:
            raise SetupError(f"output {key!r}: {c} ({by_name[c].unit.path.name}) has no "
                             f"variable {v!r}")
        if kind_of(var) not in TYPES:
            raise SetupError(f"output {key!r} is of type {var.type}; the runner records "
                             "Real, Integer and Boolean variables")
        if v not in read[c]:
            read[c].append(v)
        if (c, v) not in recorded:
            recorded.append((c, v))
    return recorded, read


class Simulation:
    """A system with its options checked, ready to :meth:`run`.

    Parameters: see :func:`simulate`.  The FMU files are read (model
    descriptions) here; the FMUs are instantiated by :meth:`run`.

    Attributes
    ----------
    system : System
    algorithm : str
    start, stop, h : float
        Start and stop time, step size [s].
    n, every : int
        Number of steps; a row is recorded every *every* steps (and at the end).
    instances : list of Instance
        In SSD order.
    src_of : dict
        ``{(component, input): (component, output)}``.
    recorded : list of (str, str)
        The recorded ``(component, variable)``, in column order.
    read : dict
        ``{component: [variable]}`` read after every step.
    slot, in_slot : dict
        ``{(component, variable): (type, index)}`` into the output (input) buffers.
    order, loops, passes, notices
        Gauss-Seidel order, loops, initial propagation passes, notices for the summary.
    """

    #: Keep the instances after a run that ended well (set by :class:`.reuse.Reuse`).
    keep_instances = False

    def __init__(self, system, start_time=None, stop_time=None, step_size=None,
                 algorithm="jacobi", outputs=None, output_interval=None, parameters=None):
        outputs, parameters = outputs_arg(outputs), parameters_arg(parameters)
        self.algorithm = algorithm_arg(algorithm, ALGORITHMS)
        if not isinstance(system, System):
            system = _read(system_arg(system))
        self.system = system
        exp = system.experiment
        self.start = start_time if start_time is not None else (exp.start_time or 0.0)
        self.stop = stop_time if stop_time is not None else exp.stop_time
        self.h = step_size if step_size is not None else exp.step_size
        if self.stop is None:
            raise SetupError(f"{self._where()}: no stop time (no DefaultExperiment stopTime); "
                             "give stop_time")
        if self.h is None:
            raise SetupError(f"{self._where()}: no step size (no step size annotation); "
                             "give step_size")
        self.n = grid(self.start, self.stop, self.h)
        if output_interval is None:
            self.every = 1
        else:
            self.every = grid(0.0, output_interval, self.h, "output_interval")
        if not system.components:
            raise SetupError(f"{self._where()}: the system has no components")
        names = list(system.components)
        self._instances(names)
        self._parameters(names, parameters or {})
        self._connections()
        self.recorded, self.read = recorded_variables(self.instances, names, outputs)
        self._slots()
        self._loops(names)

    def _where(self):
        return str(self.system.path) if self.system.path else f"system {self.system.name!r}"

    # -- planning (no FMU instantiated) -------------------------------------------------
    def _instances(self, names):
        """One Instance per component; one Unit per FMU file."""
        units = {}
        self.instances = []
        for name in names:
            comp = self.system.components[name]
            key = Path(comp.fmu).resolve()
            if key not in units:
                units[key] = Unit(comp.fmu, comp.fmu_display, comp.fmu_digest)
            self.instances.append(Instance(name, units[key]))
        self._by_name = {inst.name: inst for inst in self.instances}

    def bind(self, parameters):
        """The next run's parameter values: the system's bindings, then *parameters*
        (``{"component.variable": value}``), each checked (SetupError)."""
        self._parameters(list(self.system.components), parameters)

    def _parameters(self, names, overrides):
        """Bindings, then overrides; each checked against its FMU variable."""
        self.params = {name: dict(self.system.components[name].parameters) for name in names}
        for key, value in overrides.items():
            c, v = split_name(key, names, "parameter")
            self.params[c][v] = value
        self.param_values = {}
        for inst in self.instances:
            self.param_values[inst.name] = [parameter_value(self._where(), inst, var, value)
                                            for var, value in self.params[inst.name].items()]

    def _connections(self):
        """``src_of``: every connection checked (variables, causality, type, one source)."""
        by_name = self._by_name
        src_of = {}
        for con in self.system.connections:
            where = (f"{self._where()}: connection {con.start_element}.{con.start_connector} -> "
                     f"{con.end_element}.{con.end_connector}")
            ends = []
            for elem, conn, want in ((con.start_element, con.start_connector, "output"),
                                     (con.end_element, con.end_connector, "input")):
                if elem not in by_name:
                    raise SetupError(f"{where}: unknown component {elem!r}")
                var = by_name[elem].unit.variables.get(conn)
                if var is None:
                    raise SetupError(f"{where}: {elem} ({by_name[elem].unit.path.name}) has no "
                                     f"variable {conn!r}")
                if var.causality != want:
                    raise SetupError(f"{where}: {elem}.{conn} is an {var.causality}, "
                                     f"not an {want}")
                if kind_of(var) not in TYPES:
                    raise SetupError(f"{where}: {elem}.{conn} is of type {var.type}; "
                                     "the runner connects Real, Integer and Boolean variables")
                ends.append(var)
            if kind_of(ends[0]) != kind_of(ends[1]):
                raise SetupError(f"{where}: type mismatch, {ends[0].type} -> {ends[1].type}")
            dst = (con.end_element, con.end_connector)
            if dst in src_of:
                raise SetupError(f"{where}: input {dst[0]}.{dst[1]} is already connected to "
                                 f"{src_of[dst][0]}.{src_of[dst][1]}")
            src_of[dst] = (con.start_element, con.start_connector)
        self.src_of = src_of

    def _slots(self):
        """Buffer layout: one buffer per type, instance slices in SSD order."""
        self.slot = {}          # (comp, var) -> (kind, index into the kind's buffer)
        counts = dict.fromkeys(TYPES, 0)
        for inst in self.instances:
            for v in self.read[inst.name]:
                k = kind_of(inst.unit.variables[v])
                self.slot[(inst.name, v)] = (k, counts[k])
                counts[k] += 1
        # (comp, input) -> (kind, index into the kind's input buffer)
        self.in_slot, in_counts = self.input_slots()
        self.counts, self.in_counts = counts, in_counts

    def _loops(self, names):
        """Stepping order, loops, initial propagation passes; algebraic loops checked."""
        edges = [(s[0], d[0]) for d, s in self.src_of.items()]
        self.order, self.loops = stepping_order(names, edges)
        self.notices = []
        self.passes, algebraic = feedthrough_passes(
            self.src_of, {inst.name: inst.unit.feedthrough for inst in self.instances},
            len(self.instances))
        for comps, path in algebraic:
            text = (f"algebraic loop between {', '.join(comps)} (direct feedthrough along "
                    f"{' -> '.join(path)})")
            if self.algorithm == "gauss-seidel":
                raise SetupError(f"{self._where()}: {text}; a fixed-step Gauss-Seidel master "
                                 "cannot solve it")
            self.notices.append(f"{text}: Jacobi delays it by one step; initial outputs after "
                                f"{self.passes} propagation passes may be inconsistent")

    def input_slots(self, unconnected=False):
        """Slots of the inputs the runner sets: ``({(comp, input): (kind, index)}, counts)``.

        Every connected input; with *unconnected*, every other Real, Integer or
        Boolean input too (the ``on_step`` hook may override any input).  The
        slots of one instance and type are contiguous, instances in SSD order.
        """
        slots, counts = {}, dict.fromkeys(TYPES, 0)
        for inst in self.instances:
            names = [v for (c, v) in self.src_of if c == inst.name]
            if unconnected:
                names += [v.name for v in inst.unit.md.modelVariables
                          if v.causality == "input" and kind_of(v) in TYPES
                          and (inst.name, v.name) not in self.src_of]
            for v in names:
                k = kind_of(inst.unit.variables[v])
                slots[(inst.name, v)] = (k, counts[k])
                counts[k] += 1
        return slots, counts

    def value(self, component, name):
        """The value *component*'s variable *name* starts the run with.

        The ``parameters`` override, else the system's binding, else the FMU's
        declared start value (as fmpy reads it: a string); None if it has none.
        """
        if name in self.params[component]:
            return self.params[component][name]
        var = self._by_name[component].unit.variables.get(name)
        return None if var is None else var.start

    # -- running ---------------------------------------------------------------------
    def run(self, csv_path=None, progress=None, real_time=None, on_step=None, loop=None,
            npy_path=None, keep=True, columns=None):
        """Instantiate, initialize, step and free every FMU; return a :class:`RunResult`.

        Parameters
        ----------
        csv_path, progress, real_time, on_step, loop, npy_path, keep
            See :func:`simulate`.  With ``keep=False`` the result's ``rows``
            reads the output file back block by block, and its ``data`` reads
            the whole file back when first used.
        columns : object, optional
            Extra columns of every row (``names``, ``open(capacity)``,
            ``fill(block, row)``: :mod:`formation_fmu.cosim.output`), e.g.
            the robot link's; they go to every sink after the recorded
            variables.

        Raises
        ------
        SetupError
            a bad *real_time*, *on_step* or *loop*, or ``keep=False`` with no
            output file (nothing was run).
        FMUError
            an FMU failed; ``.result`` holds the rows computed before.
        OutputError
            an output file could not be written (full disk, file size limit);
            it holds ``.kept`` complete rows, ``.result`` every row computed.
        formation_fmu.cosim.hook.HookError
            *on_step* raised; ``.result`` holds the rows computed before.
        Interrupted
            Ctrl-C or SIGTERM (``.signum``); ``.result`` holds the rows computed before.
        """
        if real_time is not None or on_step is not None:
            from .pacing import check_paced_span, check_real_time
            try:
                real_time = check_real_time(real_time)
                if real_time is not None:
                    check_paced_span(real_time, self.start, self.stop)
            except ValueError as exc:
                raise SetupError(str(exc)) from None
            if on_step is not None and not callable(on_step):
                raise SetupError(f"on_step = {on_step!r} is not callable")
        loop = resolve_loop(loop)
        csv_path, npy_path = path_arg("csv_path", csv_path), path_arg("npy_path", npy_path)
        flag_arg("progress", progress, none=True)
        check_kept(flag_arg("keep", keep), csv_path, npy_path)
        return Run(self, csv_path, progress, real_time, on_step, loop, npy_path=npy_path,
                   keep=keep, columns=columns).execute()


def check_kept(keep, csv_path, npy_path):
    """SetupError unless the rows go somewhere: kept in memory or written to a file."""
    if not keep and csv_path is None and npy_path is None:
        raise SetupError("keep=False keeps the rows nowhere: give csv_path or npy_path")


def simulate(system, start_time=None, stop_time=None, step_size=None, algorithm="jacobi",
             outputs=None, output_interval=None, csv_path=None, progress=None, parameters=None,
             echo=None, real_time=None, on_step=None, loop=None, npy_path=None, keep=True):
    """Run an SSP system of FMI 2.0 co-simulation FMUs with a fixed-step master.

    Parameters
    ----------
    system : System or path
        A :class:`formation_fmu.ssp.model.System`, or a .ssp, .ssd or folder
        read with :func:`formation_fmu.ssp.reader.read_system` (which raises
        :class:`formation_fmu.ssp.SSPError` for a bad file).
    start_time, stop_time, step_size : float, optional
        [s]; default: the system's DefaultExperiment and step size annotation.
        ``(stop_time - start_time) / step_size`` must be an integer.
    algorithm : {"jacobi", "gauss-seidel"}
        Coupling scheme (see the module documentation).
    outputs : list of str, optional
        ``"component.variable"`` to record; default every output of every component.
    output_interval : float, optional
        Record every ``output_interval`` seconds (a multiple of the step size);
        default every step.  The last row is always the stop time.
    csv_path : path, optional
        Write the rows to this CSV file as the run goes (every float exact).
    npy_path : path, optional
        Write the rows to this .npy file as the run goes: a structured
        float64 array, one field per column, valid after every chunk
        (``numpy.load(npy_path, mmap_mode="r")``; :mod:`formation_fmu.cosim.sinks`).
    keep : bool
        Keep every row in memory too (default), for the returned array.  A
        long run keeps its memory bounded with ``keep=False`` and an output
        file: the rows are then read back from that file (``npy_path`` if
        given, else ``csv_path``) -- whole, by the returned array, or block by
        block through ``Simulation.run(...).rows``.
    progress : bool, optional
        Progress bar on stderr; default: when stderr is a terminal.
    parameters : dict, optional
        ``{"component.variable": value}`` set before initialization, over the
        system's parameter bindings.
    echo : callable or None
        Called with the run summary's text at the end (e.g. ``print``); default None:
        silent, as a library is unless asked.
    real_time : float, optional
        Real-time factor (1.0 = wall clock, 2.0 = twice as fast): each
        communication point is reached no earlier than its wall-clock target;
        late points are counted in the summary (see :mod:`formation_fmu.cosim.hook`).
        Default: as fast as possible.  The paced run may last at most
        :data:`formation_fmu.cosim.pacing.MAX_PACED_WALL` of wall clock (292 years).
    on_step : callable, optional
        ``on_step(step)`` with a :class:`formation_fmu.cosim.hook.Step` at the start
        time and after every communication step: ``step.time``,
        ``step.get("comp.var")`` (outputs), ``step.set("comp.var", value)``
        (override an input for the next step).  The Step is valid only while
        the hook runs: after the run every call on it raises
        :class:`formation_fmu.cosim.hook.RunEndedError`.

    Returns
    -------
    numpy.ndarray
        Structured array, field ``time`` [s] and one float field per recorded
        ``"component.variable"``.

    Raises
    ------
    SetupError
        bad system or options (nothing was run).
    FMUError
        an FMU failed; ``.result`` holds the rows computed before.
    formation_fmu.cosim.hook.HookError
        *on_step* raised (its exception is the ``__cause__``); ``.result``
        holds the rows computed before; every FMU was terminated and freed.
    Interrupted
        Ctrl-C or SIGTERM (``.signum``, ``.exit_code`` 130 or 143); ``.result``
        holds the rows computed before; every FMU was terminated and freed,
        the CSV flushed.
    """
    echo_arg(echo)
    sim = Simulation(system, start_time, stop_time, step_size, algorithm, outputs,
                     output_interval, parameters)
    try:
        res = sim.run(csv_path=csv_path, progress=progress, real_time=real_time,
                      on_step=on_step, loop=loop, npy_path=npy_path, keep=keep)
    except (FMUError, HookError, Interrupted, OutputError) as exc:
        if echo is not None:
            echo(exc.summary.format())
        raise
    if echo is not None:
        echo(res.summary.format())
    return res.data
