"""The compiled stepping loop: the steppers' ``run_chunk`` in C (``_steploop.c``), through ctypes.

The C loop is the body of :meth:`JacobiStepper.run_chunk` and
:meth:`GaussSeidelStepper.run_chunk` (:mod:`formation_fmu.cosim.algorithms`)
statement for statement, on the very arrays the Python stepper prepared: the
value-reference arrays and buffer pointers of the exchange's get/set calls,
the connection map (``src_idx``), the result rows.  It calls each FMU's
``fmi2DoStep``/``fmi2Get*``/``fmi2Set*`` through its raw address and returns
to Python at the end of a chunk or at the first status worse than warning;
then the same :class:`~formation_fmu.cosim.errors.FMUError` is raised (same
instance, function, time, rows kept).  So Ctrl-C/SIGTERM, the CSV, progress
and status handling between chunks are the run's, unchanged.

Which loop runs (``loop`` of :func:`~formation_fmu.cosim.simulate`, else the
environment variable ``FORMATION_LOOP``, else ``"auto"``):

``"auto"``
    the compiled loop if the extension was built, else the Python loop with a
    one-line notice in the run summary;
``"compiled"``
    the compiled loop; a :class:`SetupError` if it was not built;
``"python"``
    the Python loop (the reference the compiled loop is tested against).

A run with real-time pacing or an ``on_step`` hook steps in Python (the hook
and the pacer act at every communication point).  An FMI 3.0 FMU's calls go through two
small C adapters of the loop (``fl_fmi3_xfer``, ``fl_fmi3_dostep``: the FMI 3.0 signatures
behind the FMI 2.0 shape the loop calls, :mod:`formation_fmu.cosim.fmi3`).
"""
import ctypes
import importlib
import os
from functools import lru_cache

import numpy as np

from .algorithms import STEPPERS
from .errors import SetupError

LOOPS = ("auto", "python", "compiled")
#: The environment variable read when ``simulate(loop=None)``.
ENV = "FORMATION_LOOP"
_LAYOUT = 1


class _Call(ctypes.Structure):
    _fields_ = [("fn", ctypes.c_void_p), ("c", ctypes.c_void_p), ("vr", ctypes.c_void_p),
                ("n", ctypes.c_size_t), ("buf", ctypes.c_void_p)]


class _Fmi3(ctypes.Structure):
    """_steploop.c's fl_fmi3: an FMI 3.0 function and the instance it is called on."""
    _fields_ = [("fn", ctypes.c_void_p), ("instance", ctypes.c_void_p)]


class _Prop(ctypes.Structure):
    _fields_ = [("src", ctypes.c_void_p), ("idx", ctypes.c_void_p), ("dst", ctypes.c_void_p),
                ("n", ctypes.c_size_t), ("size", ctypes.c_size_t)]


class _Col(ctypes.Structure):
    _fields_ = [("buf", ctypes.c_void_p), ("idx", ctypes.c_ssize_t), ("is_real", ctypes.c_int64)]


class _Range(ctypes.Structure):
    _fields_ = [("a", ctypes.c_int64), ("b", ctypes.c_int64)]


class _Run(ctypes.Structure):
    _fields_ = [("t0", ctypes.c_double), ("h", ctypes.c_double), ("stop", ctypes.c_double),
                ("every", ctypes.c_int64), ("last", ctypes.c_int64),
                ("passes", ctypes.c_int64), ("simple", ctypes.c_int64),
                ("n_inst", ctypes.c_int64), ("dosteps", ctypes.POINTER(_Call)),
                ("gets", ctypes.POINTER(_Call)), ("n_gets", ctypes.c_int64),
                ("sets", ctypes.POINTER(_Call)), ("n_sets", ctypes.c_int64),
                ("props", ctypes.POINTER(_Prop)), ("n_props", ctypes.c_int64),
                ("gs_props", ctypes.POINTER(_Range)), ("gs_sets", ctypes.POINTER(_Range)),
                ("gs_gets", ctypes.POINTER(_Range)),
                ("data", ctypes.c_void_p), ("width", ctypes.c_int64),
                ("rows_cap", ctypes.c_int64),
                ("cols", ctypes.POINTER(_Col)), ("n_cols", ctypes.c_int64),
                ("row", ctypes.c_int64), ("steps_done", ctypes.c_int64), ("t", ctypes.c_double),
                ("status", ctypes.c_int64), ("call_kind", ctypes.c_int64),
                ("call_index", ctypes.c_int64)]


@lru_cache(maxsize=None)
def _functions():
    """``({algorithm: C function}, None)``, or ``(None, why not)`` when the extension is missing."""
    try:        # a compiled module: no .py file for the layer check to read
        _steploop = importlib.import_module(f"{__package__}._steploop")
    except ImportError as exc:
        return None, (f"formation_fmu.cosim._steploop not built ({exc}); install the package "
                      "again (pip install -e .) where a C compiler is")
    if getattr(_steploop, "LAYOUT", None) != _LAYOUT:
        return None, "formation_fmu.cosim._steploop is from another version; reinstall"
    proto = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(_Run), ctypes.c_int64, ctypes.c_int64)
    fmi3 = getattr(_steploop, "fmi3_xfer", None), getattr(_steploop, "fmi3_dostep", None)
    return {"jacobi": proto(_steploop.jacobi),
            "gauss-seidel": proto(_steploop.gauss_seidel),
            "fmi3": fmi3 if None not in fmi3 else None}, None


def available():
    """True if the compiled loop was built (``formation_fmu.cosim._steploop`` imports)."""
    return _functions()[0] is not None


def resolve_loop(loop):
    """The loop asked for: *loop*, else ``$FORMATION_LOOP``, else ``"auto"`` (checked).

    Raises
    ------
    SetupError
        an unknown value, or ``"compiled"`` when the extension is not built.
    """
    where = "loop"
    if loop is None:
        loop, where = os.environ.get(ENV) or "auto", ENV
    if loop not in LOOPS:
        raise SetupError(f"{where} = {loop!r} unknown; use one of {', '.join(LOOPS)}")
    if loop == "compiled" and not available():
        raise SetupError(f"{where} = 'compiled': the compiled stepping loop is not available: "
                         f"{_functions()[1]}")
    return loop


def make_stepper(run, loop):
    """The stepper of *run* for *loop* (see :func:`resolve_loop`): ``(stepper, notice or None)``."""
    python = STEPPERS[run.sim.algorithm](run)
    if loop == "python" or run.hil is not None:
        return python, None
    fns, why = _functions()
    if fns is None:
        return python, f"compiled stepping loop not available, the Python loop runs: {why}"
    if fns["fmi3"] is None and any(inst.fmi3 for inst in run.sim.instances):
        return python, ("FMI 3.0 FMUs step in the Python loop: formation_fmu.cosim._steploop "
                        "was built before its FMI 3.0 adapters; reinstall (pip install -e .)")
    return CompiledStepper(python, fns[run.sim.algorithm], fns["fmi3"]), None


def _addr(obj):
    return ctypes.cast(obj, ctypes.c_void_p).value


def _array(kind, items):
    return (kind * max(len(items), 1))(*items)


class CompiledStepper:
    """A Python stepper's ``run_chunk`` done by the C loop on that stepper's own arrays.

    Parameters
    ----------
    python : formation_fmu.cosim.algorithms.Stepper
        A :class:`JacobiStepper` or :class:`GaussSeidelStepper`, prepared for its run.
    fn : ctypes function
        ``fl_jacobi`` or ``fl_gauss_seidel``.
    fmi3 : (int, int) or None
        The addresses of ``fl_fmi3_xfer`` and ``fl_fmi3_dostep``: an FMI 3.0 instance's calls
        go through them (None: the run has no FMI 3.0 FMU).
    """

    def __init__(self, python, fn, fmi3=None):
        self.python, self.fn, self.fmi3 = python, fn, fmi3
        run = self.run = python.run
        ex, rows = run.exchange, run.rows
        t0, h, every, last, stop = python.grid
        if python.__class__.__name__ == "JacobiStepper":
            dosteps = [(fn_, c, inst) for fn_, c, inst in python.dosteps]
            gets, sets, props = python.gets, python.sets, python.props
            ranges = None
        else:
            dosteps, gets, sets, props, ranges = [], [], [], [], ([], [], [])
            for dostep, c, inst, p, s, g in python.plan:
                dosteps.append((dostep, c, inst))
                for lst, rng, new in ((props, ranges[0], p), (sets, ranges[1], s),
                                      (gets, ranges[2], g)):
                    rng.append((len(lst), len(lst) + len(new)))
                    lst.extend(new)
        # the failing call's (instance, function name) by call kind and index
        self.calls = ([(inst, "fmi2DoStep") for _, _, inst in dosteps],
                      [(x[5], x[6]) for x in gets], [(x[5], x[6]) for x in sets])
        self._keep = []
        cols = [None] * (rows.data.shape[1] - 1)
        for kind, (cc, idx) in rows.rec.items():
            buf = ex.out[kind]
            for col, j in zip(cc.tolist(), idx.tolist()):
                cols[col - 1] = (buf.ctypes.data, j, 1 if buf.dtype == np.float64 else 0)
        assert rows.data.flags.c_contiguous and rows.data.dtype == np.float64
        r = self.r = _Run(
            t0=t0, h=h, stop=stop, every=every, last=last, passes=run.sim.passes,
            simple=1 if run.sim.passes == 1 else 0,
            n_inst=len(dosteps), dosteps=self._calls([(*self._target(f, c, inst, "fmi2DoStep"),
                                                       None, 0, None) for f, c, inst in dosteps]),
            gets=self._calls(self._xfer(gets)), n_gets=len(gets),
            sets=self._calls(self._xfer(sets)), n_sets=len(sets),
            props=self._hold(_array(_Prop, [self._prop(p) for p in props])),
            n_props=len(props),
            data=rows.data.ctypes.data, width=rows.data.shape[1], rows_cap=rows.data.shape[0],
            cols=self._hold(_array(_Col, [_Col(*c) for c in cols])), n_cols=len(cols))
        if ranges is not None:
            r.gs_props, r.gs_sets, r.gs_gets = (
                self._hold(_array(_Range, [_Range(*x) for x in rng])) for rng in ranges)

    def _hold(self, obj):
        self._keep.append(obj)
        return obj

    def _calls(self, items):
        return self._hold(_array(_Call, [_Call(*x) for x in items]))

    def _target(self, fn, c, inst, fname):
        """``(function address, first argument)`` of one call: an FMI 2.0 instance's raw
        function on its component; an FMI 3.0 instance's fmi3 function through the C adapter
        (:mod:`formation_fmu.cosim.fmi3`)."""
        if not inst.fmi3:
            return _addr(fn), _addr(c)
        from .fmi3 import NAMES
        pair = self._hold(_Fmi3(_addr(inst.slave._functions[NAMES[fname]]), _addr(c)))
        return self.fmi3[fname == "fmi2DoStep"], ctypes.addressof(pair)

    def _xfer(self, calls):
        return [(*self._target(fn, c, inst, fname), ctypes.addressof(vr), n, _addr(ptr))
                for fn, c, vr, n, ptr, inst, fname in calls]

    def _prop(self, prop):
        src, idx, dst = prop
        for a in (src, idx, dst):
            assert a.flags.c_contiguous and a.ndim == 1
        assert idx.dtype.itemsize == ctypes.sizeof(ctypes.c_ssize_t) and src.dtype == dst.dtype
        self._keep.extend((src, idx, dst))
        return _Prop(src.ctypes.data, idx.ctypes.data, dst.ctypes.data, len(dst), dst.itemsize)

    def run_chunk(self, k0, k1):
        """As the Python stepper's ``run_chunk``: steps ``k0`` .. ``k1 - 1``, rows recorded."""
        run, rows, r = self.run, self.run.rows, self.r
        r.row, r.steps_done, r.t = rows.row, run.steps_done, run.t
        status = self.fn(ctypes.byref(r), k0, k1)
        run.t, run.steps_done, rows.row = r.t, r.steps_done, r.row
        if status:
            if r.call_kind == 3:
                raise RuntimeError(f"compiled loop: the result rows are full at t = {r.t!r} s")
            inst, fname = self.calls[r.call_kind][r.call_index]
            raise run.fail(inst, fname, status)
