"""Fixed-step co-simulation master for SSP 1.0 systems of FMI 2.0 co-simulation FMUs.

Built on fmpy's :class:`fmpy.fmi2.FMU2Slave`: fmpy loads each FMU's shared
library and instantiates it; the stepping loop then calls the raw
``fmi2DoStep``, ``fmi2GetReal`` and ``fmi2SetReal`` functions with value
reference and value arrays allocated once, so that a step costs one ``doStep``,
one ``get`` and one ``set`` call per FMU (per variable type in use) and a
couple of numpy copies for the whole system.

Life cycle of a run (FMI 2.0 section 4.2.4)
-------------------------------------------
1. instantiate every component (``loggingOn``: FMU messages are collected);
2. set its parameters and start values (``Component.parameters``, then the
   ``parameters`` overrides of :func:`simulate`);
3. ``setupExperiment(start, stop)``, ``enterInitializationMode``,
   ``exitInitializationMode``;
4. pass the initial outputs on: read every output, set every connected input,
   as many passes as the direct feedthrough of the FMUs (ModelStructure
   ``dependencies``) requires; record the row at ``t0``;
5. step from ``t_k = start + k h`` (integer step counting, no accumulation;
   the last row is exactly the stop time) with the chosen algorithm;
6. ``terminate`` and ``freeInstance`` every instance.

Algorithms
----------
``jacobi`` (default, as libcosim and ecos)
    step every FMU from ``t_k`` to ``t_k + h``, then read every output and
    set every connected input.  The row at ``t_(k+1)`` holds the outputs after
    the step.
``gauss-seidel``
    step the components one by one; each first takes its inputs from the
    newest outputs.  The order is derived from the connections: strongly
    connected components of the connection graph, the condensation in
    topological order, the SSD order inside a strongly connected component.
    A loop (a strongly connected component of more than one component, or a
    component connected to itself) is reported in the summary; an algebraic
    loop (a cycle of connections in which every output depends directly on
    the loop's input of its component) is an error.

Failures
--------
A status discard, error, fatal (or pending, which a synchronous master cannot
handle) from any FMI call stops the run with :class:`FMUError`, naming the
instance, the function, the time and the status, with the FMU's own error
messages.  The rows computed before are kept (``FMUError.result``, and the CSV
is flushed).  After the failure no call the standard forbids is made:
nothing at all on an instance that returned fatal, only ``freeInstance`` after
error, ``terminate`` and ``freeInstance`` after discard.
"""
import ctypes
import math
import os
import signal
import sys
import threading
import time as _time
from collections import defaultdict
from dataclasses import dataclass, field
from heapq import heappop, heappush
from pathlib import Path
from typing import List, Optional

import numpy as np

from .hil import HookError
from .ssp.model import System

ALGORITHMS = ("jacobi", "gauss-seidel")
STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_OK, _WARNING, _DISCARD, _ERROR, _FATAL = 0, 1, 2, 3, 4
#: Tolerance on (stop - start) / step_size and output_interval / step_size being integers.
GRID_TOLERANCE = 1e-9
#: Rows buffered before they are written to the CSV file and the progress bar moves.
_CHUNK_ROWS = 1000
#: Rows written at once while a real-time run waits for a target.
_IDLE_ROWS = 5


class SetupError(ValueError):
    """The system or the options are wrong (a user error; nothing was stepped)."""


class Interrupted(RuntimeError):
    """The run was interrupted (Ctrl-C).

    Raised after every FMU was terminated and freed and the CSV flushed;
    ``result`` holds the rows computed before, ``summary`` the run summary.
    """

    def __init__(self, time):
        super().__init__(f"interrupted at t = {time!r} s")
        self.time = time
        self.result = None
        self.summary = None


class FMUError(RuntimeError):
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


# --------------------------------------------------------------------------------------------
# graphs


def strongly_connected_components(nodes, successors):
    """Strongly connected components (Tarjan's algorithm, iterative).

    Parameters
    ----------
    nodes : sequence of hashable
        Every node.
    successors : mapping
        ``successors[node]`` is an iterable of nodes (missing key: none).

    Returns
    -------
    list of list
        The components in reverse topological order (a component comes after
        every component it has an edge to); each component's nodes in the order
        of *nodes*.

    Examples
    --------
    >>> strongly_connected_components("abcd", {"a": "b", "b": "ac", "c": "d"})
    [['d'], ['c'], ['a', 'b']]
    """
    rank = {n: i for i, n in enumerate(nodes)}
    index, low, on_stack = {}, {}, set()
    stack, result = [], []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(successors.get(root, ())))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, it = work[-1]
            advanced = False
            for succ in it:
                if succ not in index:
                    index[succ] = low[succ] = counter
                    counter += 1
                    stack.append(succ)
                    on_stack.add(succ)
                    work.append((succ, iter(successors.get(succ, ()))))
                    advanced = True
                    break
                if succ in on_stack:
                    low[node] = min(low[node], index[succ])
            if advanced:
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    n = stack.pop()
                    on_stack.discard(n)
                    comp.append(n)
                    if n == node:
                        break
                result.append(sorted(comp, key=rank.__getitem__))
    return result


def stepping_order(names, edges):
    """Gauss-Seidel order of components and the loops among them.

    Parameters
    ----------
    names : sequence of str
        Components in SSD order.
    edges : iterable of (str, str)
        ``(a, b)``: an output of ``a`` is connected to an input of ``b``.

    Returns
    -------
    order : list of str
        The condensation of the connection graph in topological order, ties
        broken by SSD order; SSD order inside a strongly connected component.
    loops : list of list of str
        Every strongly connected component of more than one component, and
        every component connected to itself, in SSD order.

    Examples
    --------
    >>> stepping_order(["p", "c", "l"], [("l", "c"), ("c", "p"), ("p", "c")])
    (['l', 'p', 'c'], [['p', 'c']])
    """
    succ = defaultdict(list)
    self_loops = set()
    for a, b in edges:
        if a == b:
            self_loops.add(a)
        elif b not in succ[a]:
            succ[a].append(b)
    sccs = strongly_connected_components(list(names), succ)
    rank = {n: i for i, n in enumerate(names)}
    scc_of = {n: i for i, comp in enumerate(sccs) for n in comp}
    indeg = [0] * len(sccs)
    out = defaultdict(set)
    for a, bs in succ.items():
        for b in bs:
            i, j = scc_of[a], scc_of[b]
            if i != j and j not in out[i]:
                out[i].add(j)
                indeg[j] += 1
    heap = [(rank[comp[0]], i) for i, comp in enumerate(sccs) if indeg[i] == 0]
    order = []
    while heap:
        _, i = heappop(heap)
        order.extend(sccs[i])
        for j in out[i]:
            indeg[j] -= 1
            if indeg[j] == 0:
                heappush(heap, (rank[sccs[j][0]], j))
    loops = [comp for comp in sccs if len(comp) > 1 or comp[0] in self_loops]
    loops.sort(key=lambda comp: rank[comp[0]])
    return order, loops


# --------------------------------------------------------------------------------------------
# FMUs


_TYPES = ("Real", "Integer", "Boolean")       # types the master moves between FMUs
_CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}
_NPTYPE = {"Real": np.float64, "Integer": np.int32, "Boolean": np.int32}
_GET = {"Real": "fmi2GetReal", "Integer": "fmi2GetInteger", "Boolean": "fmi2GetBoolean"}
_SET = {"Real": "fmi2SetReal", "Integer": "fmi2SetInteger", "Boolean": "fmi2SetBoolean"}


def _kind(var):
    """The master's type of an fmpy ModelVariable (Enumeration moves as Integer)."""
    return "Integer" if var.type == "Enumeration" else var.type


class _Unit:
    """One FMU file: model description, extracted folder, direct feedthrough."""

    def __init__(self, path):
        from fmpy import read_model_description
        path = Path(path)
        if not path.exists():
            raise SetupError(f"{path}: FMU not found")
        try:
            self.md = read_model_description(str(path))
        except Exception as exc:       # fmpy raises plain Exceptions on bad files
            raise SetupError(f"{path}: not a readable FMU: {exc}") from None
        if self.md.fmiVersion != "2.0" or self.md.coSimulation is None:
            raise SetupError(f"{path}: FMI {self.md.fmiVersion} FMU without FMI 2.0 co-simulation; "
                             "the runner needs FMI 2.0 co-simulation FMUs")
        self.path = path
        self.unzipdir = str(path) if path.is_dir() else _extracted(path)
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.feedthrough = self._dependencies()

    def _dependencies(self):
        """``{output: set of inputs it depends on directly}`` from ModelStructure/Outputs.

        A missing ``dependencies`` attribute means every input (FMI 2.0, 2.2.8).
        """
        from defusedxml import ElementTree as DET
        inputs = {v.name for v in self.md.modelVariables if v.causality == "input"}
        by_index = self.md.modelVariables
        root = DET.parse(os.path.join(self.unzipdir, "modelDescription.xml")).getroot()
        deps = {}
        for u in root.findall("ModelStructure/Outputs/Unknown"):
            name = by_index[int(u.get("index")) - 1].name
            text = u.get("dependencies")
            if text is None:
                deps[name] = set(inputs)
            else:
                deps[name] = {by_index[int(i) - 1].name for i in text.split()} & inputs
        for v in self.md.modelVariables:       # outputs not listed: treat as depending on all
            if v.causality == "output" and v.name not in deps:
                deps[v.name] = set(inputs)
        return deps


def _extracted(path):
    """The folder the .fmu is extracted to, shared for the process (see fmuhost.extracted)."""
    from .fmuhost import extracted
    try:
        return extracted(path)
    except ValueError as exc:
        raise SetupError(str(exc)) from None


class _Instance:
    """One component: fmpy slave, raw FMI functions and the life-cycle state."""

    def __init__(self, name, unit):
        self.name = name
        self.unit = unit
        self.state = "new"      # new, instantiated, initialized, failed-<status>, freed
        self.slave = None
        self.c = None
        self.fn = None

    def instantiate(self, callbacks):
        from fmpy.fmi2 import FMU2Slave
        md = self.unit.md
        try:
            self.slave = FMU2Slave(guid=md.guid, unzipDirectory=self.unit.unzipdir,
                                   modelIdentifier=md.coSimulation.modelIdentifier,
                                   instanceName=self.name)
        except Exception as exc:
            raise SetupError(f"{self.unit.path}: cannot load the FMU's binary for "
                             f"{self.name}: {exc}") from None
        self.fn = self.slave._functions
        try:
            self.slave.instantiate(callbacks=callbacks, loggingOn=True)
        except Exception:
            self.slave.freeLibrary()
            self.slave = None
            return False
        self.c = self.slave.component
        self.state = "instantiated"
        return True

    def failed(self, status):
        self.state = "failed-" + STATUS[status]

    def shutdown(self):
        """terminate and free, as far as the standard allows in the current state."""
        state, self.state = self.state, "freed"
        if state in ("new", "freed", "failed-fatal"):
            return
        if state in ("initialized", "failed-discard"):
            if self.fn["fmi2Terminate"](self.c) >= _FATAL:
                return
        self.fn["fmi2FreeInstance"](self.c)
        self.slave.freeLibrary()


# --------------------------------------------------------------------------------------------
# results


@dataclass
class RunSummary:
    """What a run did.  ``wall_time`` [s] covers loading, initialization, stepping and output.

    A real-time run (``real_time``: the target factor) also holds ``steps_late``
    (communication points computed after their wall-clock target),
    ``max_lateness`` [s] and ``paced_wall_time`` [s] (from the start of stepping
    to the last point); ``hook`` names the ``on_step`` hook, if any.
    """
    system: str
    algorithm: str
    start_time: float
    stop_time: float
    step_size: float
    steps: int
    steps_done: int
    rows: int
    components: int
    wall_time: float
    step_wall_time: float
    loops: List[List[str]] = field(default_factory=list)
    notices: List[str] = field(default_factory=list)
    warnings: List[str] = field(default_factory=list)
    order: List[str] = field(default_factory=list)
    csv_path: Optional[str] = None
    failure: Optional[str] = None
    real_time: Optional[float] = None
    steps_late: int = 0
    max_lateness: float = 0.0
    paced_wall_time: Optional[float] = None
    hook: Optional[str] = None

    @property
    def real_time_factor(self):
        """Simulated time over wall time (> 1: faster than real time)."""
        simulated = self.steps_done * self.step_size
        return simulated / self.wall_time if self.wall_time > 0 else math.inf

    @property
    def achieved_real_time_factor(self):
        """Simulated time over paced wall time (real-time runs; else None)."""
        if self.paced_wall_time is None:
            return None
        simulated = self.steps_done * self.step_size
        return simulated / self.paced_wall_time if self.paced_wall_time > 0 else math.inf

    def format(self):
        """A few lines for the terminal."""
        lines = [
            f"{self.system}: {self.algorithm}, {self.components} FMUs, t = {self.start_time:g} .. "
            f"{self.stop_time:g} s, step {self.step_size:g} s",
            f"  steps {self.steps_done}/{self.steps}, rows {self.rows}, wall time "
            f"{self.wall_time:.3f} s (stepping {self.step_wall_time:.3f} s), "
            f"real-time factor {self.real_time_factor:.1f}",
        ]
        if self.real_time is not None:
            achieved = self.achieved_real_time_factor
            lines.append(
                f"  real time: target factor {self.real_time:g}, achieved "
                f"{'-' if achieved is None else format(achieved, '.4g')}; steps late "
                f"{self.steps_late}/{self.steps_done}, max lateness "
                f"{self.max_lateness * 1e3:.3f} ms")
        if self.hook is not None:
            lines.append(f"  on_step hook: {self.hook}")
        if self.algorithm == "gauss-seidel":
            lines.append("  order: " + ", ".join(self.order))
        for loop in self.loops:
            lines.append("  loop: " + ", ".join(loop))
        lines += ["  notice: " + n for n in self.notices]
        lines += ["  FMU warning: " + w for w in self.warnings]
        if self.csv_path:
            lines.append(f"  CSV: {self.csv_path}")
        if self.failure:
            lines.append(f"  FAILED: {self.failure}")
        return "\n".join(lines)


@dataclass
class RunResult:
    """``data``: structured array (``time`` and one field per recorded variable)."""
    data: np.ndarray
    summary: RunSummary


class _Csv:
    """CSV written as the run goes: header, then chunks of rows, flushed after each."""

    def __init__(self, path, names):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(self.path, "w", newline="")
        self.f.write(",".join(names) + "\n")
        self.written = 0

    def write(self, rows):
        if len(rows):
            self.f.write("\n".join(",".join(map(repr, r)) for r in rows.tolist()) + "\n")
            self.f.flush()
        self.written += len(rows)

    def close(self):
        self.f.close()


# --------------------------------------------------------------------------------------------
# the master


def _split_name(name, components, what):
    """``"comp.var"`` -> ``(comp, var)``; the longest matching component name wins."""
    best = None
    for c in components:
        if name.startswith(c + ".") and (best is None or len(c) > len(best)):
            best = c
    if best is None:
        raise SetupError(f"{what} {name!r}: no component of that name "
                         f"(components: {', '.join(components)})")
    return best, name[len(best) + 1:]


def _grid(start, stop, h, what="stop_time"):
    """Number of steps of size *h* from *start* to *stop*; SetupError unless an integer."""
    for label, v in (("start_time", start), (what, stop), ("step_size", h)):
        if v is None or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SetupError(f"{label} = {v!r} is not a finite number")
    if h <= 0:
        raise SetupError(f"step_size = {h!r} s must be > 0")
    if stop <= start:
        raise SetupError(f"{what} = {stop!r} s must be after start_time = {start!r} s")
    ratio = (stop - start) / h
    n = round(ratio)
    if n < 1 or abs(ratio - n) > GRID_TOLERANCE * ratio:
        raise SetupError(f"({what} - start_time) / step_size = ({stop!r} - {start!r}) / {h!r} = "
                         f"{ratio!r} is not an integer (tolerance {GRID_TOLERANCE:g} relative)")
    return n


class Simulation:
    """A system with its options checked, ready to :meth:`run`.

    Parameters: see :func:`simulate`.  The FMU files are read (model
    descriptions) here; the FMUs are instantiated by :meth:`run`.
    """

    def __init__(self, system, start_time=None, stop_time=None, step_size=None,
                 algorithm="jacobi", outputs=None, output_interval=None, parameters=None):
        if not isinstance(system, System):
            system = _read(system)
        self.system = system
        if algorithm not in ALGORITHMS:
            raise SetupError(f"algorithm {algorithm!r} unknown; use one of {', '.join(ALGORITHMS)}")
        self.algorithm = algorithm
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
        self.n = _grid(self.start, self.stop, self.h)
        if output_interval is None:
            self.every = 1
        else:
            self.every = _grid(0.0, output_interval, self.h, "output_interval")
        if not system.components:
            raise SetupError(f"{self._where()}: the system has no components")
        self._plan(outputs, parameters or {})

    def _where(self):
        return str(self.system.path) if self.system.path else f"system {self.system.name!r}"

    # -- planning (no FMU instantiated) -------------------------------------------------
    def _plan(self, outputs, overrides):
        sysm = self.system
        names = list(sysm.components)
        units = {}
        self.instances = []
        for name in names:
            comp = sysm.components[name]
            key = Path(comp.fmu).resolve()
            if key not in units:
                units[key] = _Unit(comp.fmu)
            self.instances.append(_Instance(name, units[key]))
        by_name = {inst.name: inst for inst in self.instances}

        # parameters: bindings, then overrides
        self.params = {name: dict(sysm.components[name].parameters) for name in names}
        for key, value in overrides.items():
            c, v = _split_name(key, names, "parameter")
            self.params[c][v] = value
        self.param_values = {}
        for inst in self.instances:
            self.param_values[inst.name] = [self._param(inst, var, value)
                                            for var, value in self.params[inst.name].items()]

        # connections
        src_of = {}
        for con in sysm.connections:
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
                if _kind(var) not in _TYPES:
                    raise SetupError(f"{where}: {elem}.{conn} is of type {var.type}; "
                                     "the runner connects Real, Integer and Boolean variables")
                ends.append(var)
            if _kind(ends[0]) != _kind(ends[1]):
                raise SetupError(f"{where}: type mismatch, {ends[0].type} -> {ends[1].type}")
            dst = (con.end_element, con.end_connector)
            if dst in src_of:
                raise SetupError(f"{where}: input {dst[0]}.{dst[1]} is already connected to "
                                 f"{src_of[dst][0]}.{src_of[dst][1]}")
            src_of[dst] = (con.start_element, con.start_connector)
        self.src_of = src_of

        # what each instance reads every step: all outputs, plus recorded non-outputs
        read = {inst.name: [v.name for v in inst.unit.md.modelVariables
                            if v.causality == "output" and _kind(v) in _TYPES]
                for inst in self.instances}
        if outputs is None:
            recorded = [(n, v) for n in names for v in read[n]]
        else:
            if isinstance(outputs, str):
                outputs = [outputs]
            recorded = []
            for key in outputs:
                c, v = _split_name(key, names, "output")
                var = by_name[c].unit.variables.get(v)
                if var is None:
                    raise SetupError(f"output {key!r}: {c} ({by_name[c].unit.path.name}) has no "
                                     f"variable {v!r}")
                if _kind(var) not in _TYPES:
                    raise SetupError(f"output {key!r} is of type {var.type}; the runner records "
                                     "Real, Integer and Boolean variables")
                if v not in read[c]:
                    read[c].append(v)
                if (c, v) not in recorded:
                    recorded.append((c, v))
        self.recorded = recorded
        self.read = read

        # buffers: one per type, instance slices in order
        self.slot = {}          # (comp, var) -> (kind, index into the kind's buffer)
        counts = dict.fromkeys(_TYPES, 0)
        for inst in self.instances:
            for v in read[inst.name]:
                k = _kind(inst.unit.variables[v])
                self.slot[(inst.name, v)] = (k, counts[k])
                counts[k] += 1
        # (comp, input) -> (kind, index into the kind's input buffer)
        self.in_slot, in_counts = self.input_slots()
        self.counts, self.in_counts = counts, in_counts

        # loops and feedthrough
        edges = [(s[0], d[0]) for d, s in src_of.items()]
        self.order, self.loops = stepping_order(names, edges)
        self.notices = []
        self.passes, algebraic = self._feedthrough_passes()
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
        slots, counts = {}, dict.fromkeys(_TYPES, 0)
        for inst in self.instances:
            names = [v for (c, v) in self.src_of if c == inst.name]
            if unconnected:
                names += [v.name for v in inst.unit.md.modelVariables
                          if v.causality == "input" and _kind(v) in _TYPES
                          and (inst.name, v.name) not in self.src_of]
            for v in names:
                k = _kind(inst.unit.variables[v])
                slots[(inst.name, v)] = (k, counts[k])
                counts[k] += 1
        return slots, counts

    def _param(self, inst, name, value):
        """Check one parameter or start value; return (kind, vr, converted value)."""
        where = f"{self._where()}: {inst.name}.{name}"
        var = inst.unit.variables.get(name)
        if var is None:
            raise SetupError(f"{where} = {value!r}: {inst.name} ({inst.unit.path.name}) has no "
                             f"variable {name!r}")
        if var.causality not in ("parameter", "input") and not (
                var.causality == "local" and var.initial in ("exact", "approx")):
            raise SetupError(f"{where} = {value!r}: a {var.causality} cannot be set")
        kind = _kind(var) if var.type != "String" else "String"
        try:
            if kind == "Real":
                if isinstance(value, bool):
                    raise ValueError
                conv = float(value)
            elif kind == "Integer":
                if isinstance(value, bool) or float(value) != int(float(value)):
                    raise ValueError
                conv = int(float(value))
            elif kind == "Boolean":
                if isinstance(value, str):
                    if value.lower() not in ("true", "false", "1", "0"):
                        raise ValueError
                    conv = value.lower() in ("true", "1")
                elif value in (0, 1):
                    conv = bool(value)
                else:
                    raise ValueError
            else:
                conv = str(value)
        except (TypeError, ValueError, OverflowError):
            raise SetupError(f"{where} = {value!r}: not a valid {var.type} value") from None
        return kind, var.valueReference, conv

    def _feedthrough_passes(self):
        """Propagation passes needed at initialization, and the algebraic loops.

        Variable graph: connection edges output -> input and direct-feedthrough
        edges input -> output inside a component.  ``passes`` is one plus the
        longest chain of feedthrough edges; a strongly connected component of
        more than one variable is an algebraic loop.
        """
        succ = defaultdict(list)
        nodes = []
        for (dc, dv), (sc, sv) in self.src_of.items():
            succ[(sc, sv)].append((dc, dv))
            nodes += [(sc, sv), (dc, dv)]
        units = {inst.name: inst.unit for inst in self.instances}
        for inst in self.instances:
            for out, ins in inst.unit.feedthrough.items():
                for i in ins:
                    if (inst.name, i) in self.src_of:
                        succ[(inst.name, i)].append((inst.name, out))
                        nodes.append((inst.name, out))
        nodes = list(dict.fromkeys(nodes))
        sccs = strongly_connected_components(nodes, succ)
        algebraic = []
        for comp in sccs:
            if len(comp) > 1:
                comps = list(dict.fromkeys(c for c, _ in comp))
                algebraic.append((comps, [f"{c}.{v}" for c, v in comp]))
        if algebraic:
            return max(2, len(self.instances)), algebraic
        level = {}
        for comp in reversed(sccs):           # sources first
            (c, v), = comp
            var = units[c].variables[v]
            if var.causality == "output":
                level[(c, v)] = 1 + max((level.get(self.src_of[(c, i)], 0)
                                         for i in units[c].feedthrough.get(v, ())
                                         if (c, i) in self.src_of), default=-1)
        return 1 + max(level.values(), default=0), []

    # -- running ---------------------------------------------------------------------
    def run(self, csv_path=None, progress=None, real_time=None, on_step=None):
        """Instantiate, initialize, step and free every FMU; return a :class:`RunResult`.

        Parameters
        ----------
        csv_path, progress, real_time, on_step
            See :func:`simulate`.

        Raises
        ------
        SetupError
            a bad *real_time* or *on_step* (nothing was run).
        FMUError
            an FMU failed; ``.result`` holds the rows computed before.
        formation_fmu.hil.HookError
            *on_step* raised; ``.result`` holds the rows computed before.
        """
        if real_time is not None or on_step is not None:
            from .hil import check_real_time
            try:
                real_time = check_real_time(real_time)
            except ValueError as exc:
                raise SetupError(str(exc)) from None
            if on_step is not None and not callable(on_step):
                raise SetupError(f"on_step = {on_step!r} is not callable")
        return _Run(self, csv_path, progress, real_time, on_step).execute()


class _Run:
    """The state of one run (buffers, instances, rows)."""

    def __init__(self, sim, csv_path, progress, real_time=None, on_step=None):
        self.sim = sim
        self.csv_path = csv_path
        self.progress = progress
        self.real_time, self.hook = real_time, on_step
        self.pacer = self.view = None
        # the hook may override any input: unconnected ones get slots too
        self.in_slot, self.in_counts = (sim.input_slots(unconnected=True) if on_step else
                                        (sim.in_slot, sim.in_counts))
        self.messages = defaultdict(list)      # instance -> [(status, text)]
        self.t = sim.start
        self.row = 0
        self.steps_done = 0
        names = ["time"] + [f"{c}.{v}" for c, v in sim.recorded]
        self.names = names
        rows = sim.n // sim.every + 1 + (1 if sim.n % sim.every else 0)
        self.data = np.zeros((rows, len(names)))
        self.csv = None
        self.sigint = False

    # FMU log messages: one process-wide logger (fmpy's proxy is global), see fmuhost
    def _callbacks(self):
        from .fmuhost import callbacks, message_log
        for inst in self.sim.instances:
            self.messages[inst.name] = message_log(inst.name)
        return callbacks()

    def _fail(self, inst, function, status):
        inst.failed(status)
        msgs = [text for st, text in self.messages[inst.name] if st >= _WARNING]
        return FMUError(inst.name, function, STATUS[status], self.t, msgs)

    def _check(self, inst, function, status):
        if status > _WARNING:
            raise self._fail(inst, function, status)

    # -- set up ----------------------------------------------------------------------
    def _initialize(self):
        sim = self.sim
        for inst in sim.instances:
            if not inst.instantiate(self.callbacks):
                msgs = [text for st, text in self.messages[inst.name] if st >= _WARNING]
                raise FMUError(inst.name, "fmi2Instantiate", "error (no instance)", self.t, msgs)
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
                    vals = (_CTYPE[kind] * n)(*[p[1] for p in pairs])
                    fname = _SET[kind]
                self._check(inst, fname, inst.fn[fname](inst.c, vrs, n, vals))
            self._check(inst, "fmi2SetupExperiment",
                        inst.fn["fmi2SetupExperiment"](inst.c, 0, 0.0, sim.start, 1, sim.stop))
            self._check(inst, "fmi2EnterInitializationMode",
                        inst.fn["fmi2EnterInitializationMode"](inst.c))
        for inst in sim.instances:
            self._check(inst, "fmi2ExitInitializationMode",
                        inst.fn["fmi2ExitInitializationMode"](inst.c))
            inst.state = "initialized"

    def _buffers(self):
        """Typed buffers and per-instance (function, component, vr, n, values) call tuples."""
        sim = self.sim
        in_slot, in_counts = self.in_slot, self.in_counts
        # an unconnected input (only with a hook) is fed from a slot after the outputs,
        # which holds its value: read from the FMU after initialization, then the hook's
        held, n_held = {}, dict.fromkeys(_TYPES, 0)
        for key, (kind, _) in in_slot.items():
            if key not in sim.src_of:
                held[key] = sim.counts[kind] + n_held[kind]
                n_held[kind] += 1
        self.out = {k: np.zeros(max(sim.counts[k] + n_held[k], 1), _NPTYPE[k]) for k in _TYPES}
        self.inp = {k: np.zeros(max(in_counts[k], 1), _NPTYPE[k]) for k in _TYPES}
        self.gets, self.sets = [], []      # per instance: list of (fn, c, vr, n, ptr, kind)
        self.held_gets = []
        for inst in sim.instances:
            g, s = [], []
            for kind in _TYPES:
                rv = [(inst.unit.variables[v].valueReference, sim.slot[(inst.name, v)][1])
                      for v in sim.read[inst.name] if sim.slot[(inst.name, v)][0] == kind]
                if rv:
                    g.append(self._call(inst, _GET[kind], kind, rv, self.out[kind]))
                iv = [(inst.unit.variables[v].valueReference, in_slot[(c, v)][1])
                      for (c, v) in in_slot if c == inst.name and in_slot[(c, v)][0] == kind]
                if iv:
                    s.append(self._call(inst, _SET[kind], kind, iv, self.inp[kind]))
                hv = [(inst.unit.variables[v].valueReference, j) for (c, v), j in held.items()
                      if c == inst.name and in_slot[(c, v)][0] == kind]
                if hv:
                    self.held_gets.append(self._call(inst, _GET[kind], kind, hv, self.out[kind]))
            self.gets.append(g)
            self.sets.append(s)
        # propagation: input buffer <- output buffer at the sources' slots
        self.src_idx = {}
        for kind in _TYPES:
            idx = np.zeros(in_counts[kind], np.intp)
            for (c, v), (k, j) in in_slot.items():
                if k == kind:
                    idx[j] = held[(c, v)] if (c, v) in held else sim.slot[sim.src_of[(c, v)]][1]
            self.src_idx[kind] = idx
        self.kinds_in = [k for k in _TYPES if in_counts[k]]
        self.held = held
        # recording
        self.rec = {}
        for kind in _TYPES:
            cols = [1 + i for i, key in enumerate(sim.recorded) if sim.slot[key][0] == kind]
            idx = [sim.slot[key][1] for key in sim.recorded if sim.slot[key][0] == kind]
            if cols:
                self.rec[kind] = (np.array(cols, np.intp), np.array(idx, np.intp))
        # fast path: every recorded variable is Real and the Real buffer is exactly the row
        real_idx = self.rec.get("Real", (None, np.array([], np.intp)))[1]
        self.row_is_out = (list(self.rec) in (["Real"], []) and len(real_idx) == sim.counts["Real"]
                           and np.array_equal(real_idx, np.arange(sim.counts["Real"])))

    @staticmethod
    def _call(inst, fname, kind, pairs, buf):
        """One preallocated get/set call: values go straight to/from a slice of *buf*."""
        pairs.sort(key=lambda p: p[1])
        slots = [p[1] for p in pairs]
        assert slots == list(range(slots[0], slots[0] + len(slots)))   # contiguous by build
        n = len(pairs)
        vr = (ctypes.c_uint * n)(*[p[0] for p in pairs])
        ptr = ctypes.cast(buf.ctypes.data + slots[0] * buf.itemsize,
                          ctypes.POINTER(_CTYPE[kind]))
        return (inst.fn[fname], inst.c, vr, n, ptr, inst, fname)

    # -- per step ----------------------------------------------------------------------
    def _transfer(self, per_instance):
        """Make the get (or set) calls of every instance."""
        for calls in per_instance:
            for fn, c, vr, n, ptr, inst, fname in calls:
                st = fn(c, vr, n, ptr)
                if st > _WARNING:
                    raise self._fail(inst, fname, st)

    def _propagate(self):
        for kind in self.kinds_in:
            np.take(self.out[kind], self.src_idx[kind], out=self.inp[kind])

    def _record(self, t):
        r = self.data[self.row]
        r[0] = t
        if self.row_is_out:
            r[1:] = self.out["Real"][:len(r) - 1]
        else:
            for kind, (cols, idx) in self.rec.items():
                r[cols] = self.out[kind][idx]
        self.row += 1

    def _exchange(self, reapply=None):
        """Read every output and set every connected input, as many passes as needed.

        *reapply* (the hook's overrides) is called after each propagation.
        """
        for _ in range(self.sim.passes):
            self._transfer(self.gets)
            self._propagate()
            if reapply is not None:
                reapply()
            self._transfer(self.sets)

    # -- hardware in the loop (formation_fmu.hil) ------------------------------------------
    def _hil_setup(self):
        """The pacer and the hook's view of the buffers, after :meth:`_buffers`."""
        from .hil import Pacer, Step
        sim = self.sim
        if self.real_time is not None:
            self.pacer = Pacer(self.real_time, sim.start,
                               idle=self._csv_idle if self.csv is not None else None)
            self._batch_cost = 1e-3
        if self.hook is not None:
            self._transfer([self.held_gets])
            read = {f"{c}.{v}": (self.out[k], i) for (c, v), (k, i) in sim.slot.items()}
            write = {}
            for (c, v), (k, j) in self.in_slot.items():
                targets = [(self.inp[k], j)]
                if (c, v) in self.held:
                    targets.append((self.out[k], self.held[(c, v)]))
                write[f"{c}.{v}"] = (k, targets)
            tune = {f"{inst.name}.{v.name}": (_kind(v), self._tuner(inst, v))
                    for inst in sim.instances for v in inst.unit.md.modelVariables
                    if v.causality == "parameter" and v.variability == "tunable"
                    and _kind(v) in _TYPES}
            where = {inst.name: (inst.unit.path.name, {v.name: (v.causality, v.variability)
                                                       for v in inst.unit.md.modelVariables})
                     for inst in sim.instances}
            self.view = Step(read, write, tune, where)

    def _tuner(self, inst, var):
        """A setter of one tunable parameter: one preallocated fmi2Set... call, status checked."""
        kind = _kind(var)
        fname = _SET[kind]
        fn, c = inst.fn[fname], inst.c
        vr, val = (ctypes.c_uint * 1)(var.valueReference), (_CTYPE[kind] * 1)()

        def setter(value):
            val[0] = value
            st = fn(c, vr, 1, val)
            if st > _WARNING:
                raise self._fail(inst, fname, st)
        return setter

    def _point(self, t, k, last):
        """At communication point *t* (after step *k*): wait for its target, call the hook."""
        if self.sigint:
            raise KeyboardInterrupt
        if self.pacer is not None and k:
            self.pacer.wait(t)
        if self.hook is not None:
            self.view._arm(t, k, last)
            try:
                self.hook(self.view)
            except FMUError:          # from Step.tune: the FMU's own failure, as in a step
                raise
            except Exception as exc:
                from .hil import HookError, hook_name
                raise HookError(hook_name(self.hook), t, exc) from exc

    def _csv_idle(self, deadline):
        """Write pending CSV rows in small batches while there is time before *deadline*."""
        clock = _time.perf_counter
        csv, data = self.csv, self.data
        self._batch_cost *= 0.99         # forget an old slow batch slowly
        while self.row > csv.written:
            t = clock()
            if t + 1.5 * self._batch_cost > deadline:
                break
            csv.write(data[csv.written:min(self.row, csv.written + _IDLE_ROWS)])
            cost = clock() - t
            if cost > self._batch_cost:
                self._batch_cost = cost

    # -- Ctrl-C ----------------------------------------------------------------------------
    def _catch_sigint(self):
        """Turn Ctrl-C into a flag checked between steps; return the previous handler.

        The FMUs run Python in this interpreter: a KeyboardInterrupt raised while
        one of them executes would surface as fmi2Fatal from that FMU.  The flag
        is seen at the next chunk boundary (or communication point, in real-time
        or hooked runs), outside every FMI call.  A second Ctrl-C goes to the
        previous handler (a hung FMU can still be interrupted).
        """
        if threading.current_thread() is not threading.main_thread():
            return None
        previous = signal.getsignal(signal.SIGINT)

        def on_sigint(signum, frame):
            if self.sigint and callable(previous):
                previous(signum, frame)
            self.sigint = True

        signal.signal(signal.SIGINT, on_sigint)
        return previous

    # -- the loop ------------------------------------------------------------------------
    def execute(self):
        sim = self.sim
        t_wall0 = _time.perf_counter()
        self.callbacks = self._callbacks()
        failure = None
        bar = None
        step_wall = 0.0
        previous = self._catch_sigint()
        try:
            if self.csv_path is not None:
                self.csv = _Csv(self.csv_path, self.names)
            self._initialize()
            self._buffers()
            self._exchange()
            self._record(sim.start)
            bar = self._bar()
            t_step0 = _time.perf_counter()
            if self.real_time is not None or self.hook is not None:
                self._hil_setup()
                if self.pacer is not None:
                    self.pacer.start()
                self._point(sim.start, 0, False)
                if self.hook is not None:
                    self._transfer(self.sets)
            try:
                if sim.algorithm == "jacobi":
                    self._loop_jacobi(bar)
                else:
                    self._loop_gauss_seidel(bar)
            finally:
                step_wall = _time.perf_counter() - t_step0
        except (FMUError, HookError) as exc:
            failure = exc
        except KeyboardInterrupt:
            # between FMI calls: every instance is in a state where terminate is allowed
            failure = Interrupted(self.t)
        finally:
            if previous is not None:
                signal.signal(signal.SIGINT, previous)
            if bar is not None:
                bar.close()
            for inst in reversed(sim.instances):
                inst.shutdown()
            if self.csv is not None:
                self.csv.write(self.data[self.csv.written:self.row])
                self.csv.close()
        data = self.data[:self.row].copy()
        dtype = np.dtype([(n, np.float64) for n in self.names])
        result = data.view(dtype).reshape(-1) if data.size else np.zeros(0, dtype)
        summary = RunSummary(
            system=sim.system.name, algorithm=sim.algorithm, start_time=sim.start,
            stop_time=sim.stop, step_size=sim.h, steps=sim.n, steps_done=self.steps_done,
            rows=self.row, components=len(sim.instances),
            wall_time=_time.perf_counter() - t_wall0, step_wall_time=step_wall,
            loops=sim.loops, notices=list(sim.notices), warnings=self._warnings(),
            order=list(sim.order) if sim.algorithm == "gauss-seidel" else
            [i.name for i in sim.instances],
            csv_path=str(self.csv_path) if self.csv_path is not None else None,
            failure=str(failure) if failure else None)
        if self.hook is not None:
            from .hil import hook_name
            summary.hook = hook_name(self.hook)
        if self.pacer is not None:
            p = self.pacer
            summary.real_time = p.factor
            summary.steps_late, summary.max_lateness = p.late, p.max_lateness
            summary.paced_wall_time = p.wall_time if p.wall0 is not None else None
        if failure is not None:
            failure.result = result
            failure.summary = summary
            raise failure
        return RunResult(result, summary)

    def _warnings(self):
        out = []
        for name, msgs in self.messages.items():
            for st, text in msgs:
                if st == _WARNING and text not in out:
                    out.append(text if text.startswith(name) else f"{name}: {text}")
        return out

    def _bar(self):
        show = self.progress if self.progress is not None else sys.stderr.isatty()
        if not show:
            return None
        from tqdm import tqdm
        return tqdm(total=self.sim.n, unit="step", desc=self.sim.system.name, leave=False,
                    file=sys.stderr, mininterval=0.25)

    def _chunk_done(self, bar, k_end):
        if self.sigint:
            raise KeyboardInterrupt
        if self.csv is not None and self.pacer is None and \
                self.row - self.csv.written >= _CHUNK_ROWS:
            self.csv.write(self.data[self.csv.written:self.row])
        if bar is not None:
            bar.update(k_end - bar.n)

    def _chunks(self):
        n = self.sim.n
        step = max(_CHUNK_ROWS * self.sim.every, 1)
        return ((k0, min(k0 + step, n)) for k0 in range(0, n, step))

    def _loop_jacobi(self, bar):
        sim = self.sim
        t0, h, every, last = sim.start, sim.h, sim.every, sim.n
        dosteps = [(inst.fn["fmi2DoStep"], inst.c, inst) for inst in sim.instances]
        gets = [call for g in self.gets for call in g]
        sets = [call for s in self.sets for call in s]
        simple = sim.passes == 1
        take, out, inp = np.take, self.out, self.inp
        props = [(out[k], self.src_idx[k], inp[k]) for k in self.kinds_in]
        data = self.data
        row_is_out = self.row_is_out
        real = out["Real"]
        ncols = data.shape[1] - 1
        point = self._point if self.pacer is not None or self.hook is not None else None
        reapply = self.view._reapply if self.view is not None else None
        for k0, k1 in self._chunks():
            for k in range(k0, k1):
                t = t0 + k * h
                self.t = t
                for fn, c, inst in dosteps:
                    st = fn(c, t, h, 1)
                    if st > _WARNING:
                        raise self._fail(inst, "fmi2DoStep", st)
                self.steps_done = k + 1
                self.t = t_next = t0 + (k + 1) * h if k + 1 < last else sim.stop
                if simple:
                    for fn, c, vr, n, ptr, inst, fname in gets:
                        st = fn(c, vr, n, ptr)
                        if st > _WARNING:
                            raise self._fail(inst, fname, st)
                    for src, idx, dst in props:
                        take(src, idx, out=dst)
                else:
                    self._exchange()
                if (k + 1) % every == 0 or k + 1 == last:
                    if row_is_out:
                        r = data[self.row]
                        r[0] = t_next
                        r[1:] = real[:ncols]
                        self.row += 1
                    else:
                        self._record(t_next)
                if point is not None:
                    point(t_next, k + 1, k + 1 == last)
                    if not simple and reapply is not None:
                        self._exchange(reapply)
                if simple:
                    for fn, c, vr, n, ptr, inst, fname in sets:
                        st = fn(c, vr, n, ptr)
                        if st > _WARNING:
                            raise self._fail(inst, fname, st)
            self._chunk_done(bar, k1)

    def _loop_gauss_seidel(self, bar):
        sim = self.sim
        t0, h, every, last = sim.start, sim.h, sim.every, sim.n
        pos = {inst.name: i for i, inst in enumerate(sim.instances)}
        plan = []
        for name in sim.order:
            i = pos[name]
            inst = sim.instances[i]
            props = []
            for kind in self.kinds_in:
                js = [j for (c, v), (kk, j) in self.in_slot.items() if c == name and kk == kind]
                if js:
                    js.sort()
                    sl = slice(js[0], js[-1] + 1)
                    props.append((self.out[kind], self.src_idx[kind][sl], self.inp[kind][sl]))
            plan.append((inst.fn["fmi2DoStep"], inst.c, inst, props, self.sets[i], self.gets[i]))
        take, transfer = np.take, self._transfer
        point = self._point if self.pacer is not None or self.hook is not None else None
        reapply = self.view._reapply if self.view is not None else None
        for k0, k1 in self._chunks():
            for k in range(k0, k1):
                t = t0 + k * h
                t_next = t0 + (k + 1) * h if k + 1 < last else sim.stop
                for dostep, c, inst, props, sets, gets in plan:
                    self.t = t
                    for src, idx, dst in props:
                        take(src, idx, out=dst)
                    if reapply is not None:
                        reapply()
                    transfer((sets,))
                    st = dostep(c, t, h, 1)
                    if st > _WARNING:
                        raise self._fail(inst, "fmi2DoStep", st)
                    self.t = t_next
                    transfer((gets,))
                self.steps_done = k + 1
                if (k + 1) % every == 0 or k + 1 == last:
                    self._record(t_next)
                if point is not None:
                    point(t_next, k + 1, k + 1 == last)
            self._chunk_done(bar, k1)


def _read(path):
    """Read a system from a path with the project's SSP reader (raises SSPError)."""
    from .ssp.reader import read_system
    return read_system(path)


def simulate(system, start_time=None, stop_time=None, step_size=None, algorithm="jacobi",
             outputs=None, output_interval=None, csv_path=None, progress=None, parameters=None,
             echo=print, real_time=None, on_step=None):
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
        Write the rows to this CSV file as the run goes.
    progress : bool, optional
        Progress bar on stderr; default: when stderr is a terminal.
    parameters : dict, optional
        ``{"component.variable": value}`` set before initialization, over the
        system's parameter bindings.
    echo : callable or None
        Called with the run summary's text at the end (default print; None: quiet).
    real_time : float, optional
        Real-time factor (1.0 = wall clock, 2.0 = twice as fast): each
        communication point is reached no earlier than its wall-clock target;
        late points are counted in the summary (see :mod:`formation_fmu.hil`).
        Default: as fast as possible.
    on_step : callable, optional
        ``on_step(step)`` with a :class:`formation_fmu.hil.Step` at the start
        time and after every communication step: ``step.time``,
        ``step.get("comp.var")`` (outputs), ``step.set("comp.var", value)``
        (override an input for the next step).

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
    formation_fmu.hil.HookError
        *on_step* raised (its exception is the ``__cause__``); ``.result``
        holds the rows computed before; every FMU was terminated and freed.
    Interrupted
        Ctrl-C; ``.result`` holds the rows computed before; every FMU was
        terminated and freed, the CSV flushed.
    """
    sim = Simulation(system, start_time, stop_time, step_size, algorithm, outputs,
                     output_interval, parameters)
    try:
        res = sim.run(csv_path=csv_path, progress=progress, real_time=real_time,
                      on_step=on_step)
    except (FMUError, HookError, Interrupted) as exc:
        if echo is not None:
            echo(exc.summary.format())
        raise
    if echo is not None:
        echo(res.summary.format())
    return res.data
