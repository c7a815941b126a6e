"""The exchange buffers: typed arrays of every output and input, and the calls that fill them.

One numpy buffer per type holds every output the runner reads (instances in
SSD order, each a contiguous slice), one per type every input it sets.
Value-reference arrays and ctypes pointers into those slices are built once,
so that moving values is one ``fmi2Get...``/``fmi2Set...`` call per instance
and type, and propagating outputs to inputs one :func:`numpy.take` per type.

An input the ``on_step`` hook may override but no connection feeds is *held*:
it gets a slot after the outputs, read from the FMU after initialization and
written by the hook, so that propagation keeps its value.
"""
import ctypes

import numpy as np

from .errors import WARNING
from .instances import CTYPE, GET, NPTYPE, SET, TYPES


class Exchange:
    """The buffers of one run and the preallocated get/set calls of every instance.

    Parameters
    ----------
    sim : formation_fmu.cosim.Simulation
    in_slot, in_counts
        The inputs the run sets (see :meth:`Simulation.input_slots`).
    fail : callable
        ``fail(instance, function, status)`` -> the exception to raise for a
        status worse than warning.

    Attributes
    ----------
    out, inp : dict
        ``{type: ndarray}``: outputs (and held inputs), inputs.
    gets, sets : list
        Per instance (SSD order): ``[(fn, c, vr, n, ptr, instance, fname)]``.
    src_idx : dict
        ``{type: ndarray}``: ``inp[t] = out[t][src_idx[t]]`` propagates.
    kinds_in : list of str
        The types with at least one input.
    """

    def __init__(self, sim, in_slot, in_counts, fail):
        self.sim = sim
        self.in_slot = in_slot
        self.fail = fail
        # an unconnected input (only with a hook) is fed from a slot after the outputs,
        # which holds its value: read from the FMU after initialization, then the hook's
        held, n_held = {}, dict.fromkeys(TYPES, 0)
        for key, (kind, _) in in_slot.items():
            if key not in sim.src_of:
                held[key] = sim.counts[kind] + n_held[kind]
                n_held[kind] += 1
        self.out = {k: np.zeros(max(sim.counts[k] + n_held[k], 1), NPTYPE[k]) for k in TYPES}
        self.inp = {k: np.zeros(max(in_counts[k], 1), NPTYPE[k]) for k in TYPES}
        self.gets, self.sets = [], []
        self.held_gets = []
        for inst in sim.instances:
            g, s = [], []
            for kind in TYPES:
                rv = [(inst.unit.variables[v].valueReference, sim.slot[(inst.name, v)][1])
                      for v in sim.read[inst.name] if sim.slot[(inst.name, v)][0] == kind]
                if rv:
                    g.append(self._call(inst, GET[kind], kind, rv, self.out[kind]))
                iv = [(inst.unit.variables[v].valueReference, in_slot[(c, v)][1])
                      for (c, v) in in_slot if c == inst.name and in_slot[(c, v)][0] == kind]
                if iv:
                    s.append(self._call(inst, SET[kind], kind, iv, self.inp[kind]))
                hv = [(inst.unit.variables[v].valueReference, j) for (c, v), j in held.items()
                      if c == inst.name and in_slot[(c, v)][0] == kind]
                if hv:
                    self.held_gets.append(self._call(inst, GET[kind], kind, hv, self.out[kind]))
            self.gets.append(g)
            self.sets.append(s)
        # propagation: input buffer <- output buffer at the sources' slots
        self.src_idx = {}
        for kind in TYPES:
            idx = np.zeros(in_counts[kind], np.intp)
            for (c, v), (k, j) in in_slot.items():
                if k == kind:
                    idx[j] = held[(c, v)] if (c, v) in held else sim.slot[sim.src_of[(c, v)]][1]
            self.src_idx[kind] = idx
        self.kinds_in = [k for k in TYPES if in_counts[k]]
        self.held = held

    @staticmethod
    def _call(inst, fname, kind, pairs, buf):
        """One preallocated get/set call: values go straight to/from a slice of *buf*."""
        pairs.sort(key=lambda p: p[1])
        slots = [p[1] for p in pairs]
        assert slots == list(range(slots[0], slots[0] + len(slots)))   # contiguous by build
        n = len(pairs)
        vr = (ctypes.c_uint * n)(*[p[0] for p in pairs])
        ptr = ctypes.cast(buf.ctypes.data + slots[0] * buf.itemsize,
                          ctypes.POINTER(CTYPE[kind]))
        return (inst.fn[fname], inst.c, vr, n, ptr, inst, fname)

    def transfer(self, per_instance):
        """Make the get (or set) calls of every instance."""
        for calls in per_instance:
            for fn, c, vr, n, ptr, inst, fname in calls:
                st = fn(c, vr, n, ptr)
                if st > WARNING:
                    raise self.fail(inst, fname, st)

    def propagate(self):
        """Every input buffer from the output buffer at its sources' slots."""
        for kind in self.kinds_in:
            np.take(self.out[kind], self.src_idx[kind], out=self.inp[kind])

    def exchange(self, reapply=None):
        """Read every output and set every connected input, as many passes as needed.

        *reapply* (the hook's overrides) is called after each propagation.
        """
        for _ in range(self.sim.passes):
            self.transfer(self.gets)
            self.propagate()
            if reapply is not None:
                reapply()
            self.transfer(self.sets)
