"""Formation metrics of a run: who follows whom, the formation errors, settling, the requirement.

Independent of plotting and of the runner: plain functions on the runner's
structured array (``time`` and ``component.variable`` fields).  The errors are
computed from the recorded poses with
:func:`formation_fmu.core.formation.formation_measures`, not from the
controllers' own ``rho``/``phi`` outputs (those are one step late: the
controller shows at ``t_(k+1)`` what it measured at ``t_k``).  For sweep tables
and ablations, :func:`run_metrics` gives one flat dict per run, with the torque
chattering (:func:`chattering`) beside the errors and the settling time.
"""
import functools
import importlib
import math
import sys
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ..core.formation import formation_measures, wrap_angle

#: The paper's requirement: both followers within these bounds for all t >= T_REQUIREMENT.
RHO_TOLERANCE = 0.01     # m
PHI_TOLERANCE = 0.01     # rad
T_REQUIREMENT = 12.0     # s


@dataclass
class Pair:
    """A follower with its formation controller and leader, found from the connections."""
    follower: str
    controller: str
    leader: str
    rho_d: float
    phi_d: float
    #: desired rho_d [m] and phi_d [rad] at every row, when they change during the run
    #: (a scenario file's schedule); None: the constants above hold throughout.
    rho_d_t: object = None
    phi_d_t: object = None


def formation_pairs(system, value):
    """Every (leader, follower, controller) of a system, from the controllers' connections.

    A controller is a component whose inputs ``x_f`` and ``x_l`` are connected;
    the follower and the leader are the components feeding them.

    Parameters
    ----------
    system : formation_fmu.ssp.model.System
    value : callable
        ``value(component, name)``: the value a variable had in the run
        (:meth:`formation_fmu.cosim.Simulation.value`), asked for the
        controllers' ``rho_d`` [m] and ``phi_d`` [rad].

    Returns
    -------
    list of Pair
        In SSD order of the controllers.
    """
    src = {(c.end_element, c.end_connector): c.start_element for c in system.connections}
    return [Pair(src[(name, "x_f")], name, src[(name, "x_l")],
                 float(value(name, "rho_d")), float(value(name, "phi_d")))
            for name in system.components if (name, "x_f") in src and (name, "x_l") in src]


def measurable(data, pairs):
    """Whether *data* holds what :func:`formation_metrics` needs: poses of every pair, two rows.

    *data*: the runner's structured array, or its output file read back
    (:class:`formation_fmu.cosim.rowfile.RowFile`).
    """
    names = data.dtype.names if hasattr(data, "dtype") else data.names
    return bool(pairs) and set(pose_columns(pairs)) <= set(names) and len(data) > 1


def pose_columns(pairs):
    """``time`` and the recorded poses the metrics and figures of *pairs* read, in order."""
    names = ["time"]
    for p in pairs:
        names += [f"{p.leader}.{v}" for v in ("x", "y", "theta")]
        names += [f"{p.follower}.{v}" for v in ("x", "y")]
    return list(dict.fromkeys(names))


def _elementwise(f):
    """*f* of :mod:`math` applied to each element of float arrays (broadcast together)."""
    def apply(*arrays):
        arrays = np.broadcast_arrays(*(np.asarray(a, float) for a in arrays))
        return np.fromiter(map(f, *(a.ravel().tolist() for a in arrays)), float,
                           arrays[0].size).reshape(arrays[0].shape)
    return apply


#: ``math``'s ``cos``, ``sin``, ``hypot``, ``atan2`` on arrays, element by element: the same
#: calls as the core's scalar formulas make (the arithmetic between them is numpy's
#: element-wise IEEE operations, as Python's on floats), so the errors of a whole run are
#: those of the core row by row, bit for bit, at about a tenth of the time
#: (tests/test_metrics.py).  numpy's own ``hypot`` differs from ``math.hypot`` in the last
#: bit for about 2.5 % of the paper run's rows.
ELEMENTWISE = SimpleNamespace(cos=_elementwise(math.cos), sin=_elementwise(math.sin),
                              hypot=_elementwise(math.hypot), atan2=_elementwise(math.atan2))


#: CPython versions whose ``math.hypot`` the compiled errors compute (``_errors.c``'s
#: ``py_hypot``: 3.10 and 3.11's algorithm; 3.12 changed it).
COMPILED_HYPOT_OF = ((3, 10), (3, 11))


@functools.lru_cache(maxsize=None)
def _compiled():
    """``formation_fmu.analysis._errors.errors``, or None: not built, or another Python's hypot."""
    if sys.version_info[:2] not in COMPILED_HYPOT_OF:
        return None
    try:        # a compiled module: no .py file for the layer check to read
        return importlib.import_module(f"{__package__}._errors").errors
    except ImportError:
        return None


def formation_errors(data, pair):
    """``rho_d - rho`` [m] and ``phi_d - phi`` [rad] at every row, from the recorded poses.

    The core's :func:`~formation_fmu.core.formation.formation_measures` and
    :func:`~formation_fmu.core.formation.wrap_angle` on the columns, with
    :data:`ELEMENTWISE`; where the package's C extension is built (``_errors.c``: the
    native FormationController's C port of those functions with ``math``'s hypot and
    atan2, :data:`COMPILED_HYPOT_OF`), by it, the same bits at about a quarter of the time,
    for runs whose values are finite and at most 1e300 in size (others as before: math's
    errors, numpy's warnings; tests/test_metrics.py).

    Parameters
    ----------
    data : numpy.ndarray
        The runner's structured array with ``<leader>.x, .y, .theta`` and
        ``<follower>.x, .y``.
    pair : Pair

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        The angle error is wrapped to (-pi, pi].
    """
    lx, ly, lth = (np.asarray(data[f"{pair.leader}.{v}"], float) for v in ("x", "y", "theta"))
    fx, fy = (np.asarray(data[f"{pair.follower}.{v}"], float) for v in ("x", "y"))
    rho_d = pair.rho_d if pair.rho_d_t is None else np.asarray(pair.rho_d_t, float)
    phi_d = pair.phi_d if pair.phi_d_t is None else np.asarray(pair.phi_d_t, float)
    compiled = _compiled()
    if compiled is not None:
        shape = np.broadcast_shapes(*(np.shape(a) for a in (lx, ly, lth, fx, fy, rho_d, phi_d)))
        cols = [np.ascontiguousarray(np.broadcast_to(a, shape)).ravel() if np.ndim(a)
                else float(a) for a in (lx, ly, lth, fx, fy, rho_d, phi_d)]
        if all(np.ndim(c) for c in cols[:5]):
            e_rho, e_phi = np.empty(shape), np.empty(shape)
            if compiled(*cols, e_rho.reshape(-1), e_phi.reshape(-1)):
                return e_rho, e_phi
    rho, phi = formation_measures(lx, ly, lth, fx, fy, m=ELEMENTWISE)
    return rho_d - rho, wrap_angle(phi_d - phi, m=ELEMENTWISE)


def settling_time(time, error, tolerance):
    """First time after which ``|error| <= tolerance`` holds to the end (None if not at the end)."""
    outside = np.flatnonzero(np.abs(error) > tolerance)
    if len(outside) == 0:
        return float(time[0])
    if outside[-1] == len(time) - 1:
        return None
    return float(time[outside[-1] + 1])


class _Settling:
    """:func:`settling_time` over blocks of rows: the row after the last one outside."""

    def __init__(self, tolerance):
        self.tolerance = tolerance
        self.start = self.after = None
        self.waiting = False        # the last row seen was outside: its successor decides

    def add(self, time, error):
        if self.start is None:
            self.start = float(time[0])
        if self.waiting:
            self.after, self.waiting = float(time[0]), False
        outside = np.flatnonzero(np.abs(error) > self.tolerance)
        if len(outside):
            if outside[-1] == len(time) - 1:
                self.after, self.waiting = None, True
            else:
                self.after = float(time[outside[-1] + 1])
        return self

    def result(self):
        if self.waiting:
            return None
        return self.start if self.after is None else self.after


class _Window:
    """Sum of squares, count and largest size of an error over the rows of the window."""

    def __init__(self):
        self.squares, self.n, self.largest = 0.0, 0, None

    def add(self, error):
        if len(error):
            self.squares += np.sum(error ** 2)
            self.n += len(error)
            top = np.max(np.abs(error))
            self.largest = top if self.largest is None else max(self.largest, top)

    def rms(self):
        return float(np.sqrt(self.squares / self.n))


class FormationScan:
    """:func:`formation_metrics` taken block by block, for runs read back from their file.

    One block gives exactly :func:`formation_metrics` of its rows; over several
    blocks the squares of the RMS errors are summed block by block (numpy's
    pairwise sum inside a block), so the RMS may differ in its last bits from
    one sum over the whole run.

    Parameters
    ----------
    t_from : float
        [s] start of the window of the RMS and maximum errors.
    """

    def __init__(self, t_from=T_REQUIREMENT):
        self.t_from = t_from
        self.state = {}

    def add(self, block, pairs):
        """The rows of *block* (structured: ``time`` and :func:`pose_columns`), with their *pairs*."""
        t = block["time"]
        late = t >= self.t_from - 1e-12
        for p in pairs:
            e_rho, e_phi = formation_errors(block, p)
            st = self.state.get(p.follower)
            if st is None:
                st = self.state[p.follower] = {
                    "window": (_Window(), _Window()),
                    "settle": (_Settling(RHO_TOLERANCE), _Settling(PHI_TOLERANCE))}
            st["pair"], st["final"] = p, (float(e_rho[-1]), float(e_phi[-1]))
            for w, s, e in zip(st["window"], st["settle"], (e_rho, e_phi)):
                w.add(e[late])
                s.add(t, e)
        return self

    def result(self):
        """``{follower: {...}}`` as :func:`formation_metrics` returns it."""
        out = {}
        for follower, st in self.state.items():
            p, (w_rho, w_phi) = st["pair"], st["window"]
            m = {"controller": p.controller, "leader": p.leader, "rho_d": p.rho_d,
                 "phi_d": p.phi_d, "final_rho_error": st["final"][0],
                 "final_phi_error": st["final"][1]}
            if w_rho.n:
                m.update(rms_rho_error=w_rho.rms(), rms_phi_error=w_phi.rms(),
                         max_rho_error=float(w_rho.largest), max_phi_error=float(w_phi.largest))
                m["requirement_met"] = bool(m["max_rho_error"] <= RHO_TOLERANCE
                                            and m["max_phi_error"] <= PHI_TOLERANCE)
            else:
                m["requirement_met"] = None          # the run ends before t_from
            m["settling_time_rho"] = st["settle"][0].result()
            m["settling_time_phi"] = st["settle"][1].result()
            out[follower] = m
        return out


def formation_metrics(data, pairs, t_from=T_REQUIREMENT):
    """Error figures of each follower.

    Returns
    -------
    dict
        ``{follower: {rho_d, phi_d, final_rho_error, final_phi_error,
        rms_rho_error, rms_phi_error, max_rho_error, max_phi_error (over t >=
        t_from), settling_time_rho, settling_time_phi (to 0.01 m / 0.01 rad),
        requirement_met}}``; errors in m and rad, times in s.
    """
    return FormationScan(t_from).add(data, pairs).result()


#: Rows the figures draw at most: a longer run is drawn from every k-th row,
#: k = ceil(rows / MAX_PLOT_ROWS), and its last row.
MAX_PLOT_ROWS = 50_000


def scan_rows(rows, pairs, at=None, t_from=T_REQUIREMENT, max_plot=MAX_PLOT_ROWS,
              block_rows=None):
    """One pass over a run's rows: the formation metrics and the rows the figures draw.

    Parameters
    ----------
    rows : formation_fmu.cosim.rowfile.RowFile or numpy.ndarray
        The run's output file read back block by block, or its rows in memory.
    pairs : list of Pair
    at : callable, optional
        ``at(time)`` -> *pairs* with their desired values at *time* (a
        scenario file's schedule); default: *pairs* throughout.
    max_plot : int
        See :data:`MAX_PLOT_ROWS`.
    block_rows : int, optional
        Rows read at a time (default
        :data:`formation_fmu.cosim.rowfile.BLOCK_ROWS`).

    Returns
    -------
    (dict, numpy.ndarray)
        :func:`formation_metrics` (exact for a run of up to one block,
        :data:`formation_fmu.cosim.rowfile.BLOCK_ROWS` rows; see
        :class:`FormationScan`) and the figures' rows (:func:`pose_columns`,
        every row of a run of up to *max_plot* rows).
    """
    at = at or (lambda time: pairs)
    n = len(rows)
    k = max(1, -(-n // max_plot))
    columns = pose_columns(pairs)
    blocks = (rows.blocks(columns, *([block_rows] if block_rows else [])) if hasattr(rows, "blocks")
              else [rows])
    scan, drawn, first = FormationScan(t_from), [], 0
    for block in blocks:
        scan.add(block, at(block["time"]))
        idx = np.arange((-first) % k, len(block), k)
        if first + len(block) == n and (n - 1) % k:
            idx = np.append(idx, len(block) - 1)        # the last row
        drawn.append(block[idx] if k > 1 or hasattr(rows, "blocks") else block)
        first += len(block)
    plot = np.concatenate(drawn) if len(drawn) > 1 else drawn[0]
    return scan.result(), plot


# -- flat figures of one run (sweep tables, ablations) ---------------------------------------

#: Output variables a metrics run needs of each pair (beyond the poses).
CONTROLLER_OUTPUTS = ("tau_l", "tau_r", "theta_e")


def needed_outputs(pairs):
    """``component.variable`` names :func:`run_metrics` reads, for ``Simulation(outputs=...)``."""
    names = []
    for p in pairs:
        names += [f"{p.leader}.{v}" for v in ("x", "y", "theta")]
        names += [f"{p.follower}.{v}" for v in ("x", "y")]
        names += [f"{p.controller}.{v}" for v in CONTROLLER_OUTPUTS]
    return list(dict.fromkeys(names))


def chattering(time, tau, t_from=None):
    """Total variation of *tau* per second [N.m/s] over ``time >= t_from`` (default: all).

    ``sum |tau_(k+1) - tau_k| / (t_end - t_from)``: 0 for a constant torque,
    about ``2 A / h`` for a torque switching by A at every step h.

    Examples
    --------
    >>> chattering(np.array([0.0, 0.5, 1.0]), np.array([1.0, -1.0, 1.0]))
    4.0
    """
    time, tau = np.asarray(time), np.asarray(tau)
    keep = slice(None) if t_from is None else time >= t_from - 1e-12
    t, x = time[keep], tau[keep]
    if len(t) < 2 or t[-1] <= t[0]:
        return math.nan
    return float(np.sum(np.abs(np.diff(x))) / (t[-1] - t[0]))


def _settle(time, e_rho, e_phi):
    """Settling time of both errors (NaN: not settled by the end)."""
    a = settling_time(time, e_rho, RHO_TOLERANCE)
    b = settling_time(time, e_phi, PHI_TOLERANCE)
    return math.nan if a is None or b is None else max(a, b)


#: The metrics of :func:`run_metrics`, per follower and ``worst``, in its order.
RUN_METRICS = ("final_rho_error", "final_phi_error", "rms_rho_error", "rms_phi_error",
               "settling_time", "chattering", "theta_e")


def run_metric_names(followers):
    """The keys :func:`run_metrics` returns for these followers, in its order."""
    return [f"{f}.{k}" for f in followers for k in RUN_METRICS] + \
        [f"worst.{k}" for k in RUN_METRICS]


def run_metrics(data, pairs, t_from):
    """Per follower and worst over the formation, as one flat dict.

    Parameters
    ----------
    data : numpy.ndarray
        The runner's rows (with :func:`needed_outputs`).
    pairs : list of formation_fmu.analysis.report.Pair
    t_from : float
        [s] the end of the transient: RMS errors, chattering and the mean
        heading error are taken over ``t >= t_from``.

    Returns
    -------
    dict
        ``<follower>.<name>`` and ``worst.<name>`` for: ``final_rho_error`` [m],
        ``final_phi_error`` [rad] (absolute values), ``rms_rho_error`` [m],
        ``rms_phi_error`` [rad], ``settling_time`` [s] (both errors within 0.01
        to the end; NaN: not settled), ``chattering`` [N.m/s] (the larger of
        tau_l's and tau_r's), ``theta_e`` [rad] (the controller's heading error,
        mean over the window, signed; ``worst`` is the largest in size).
    """
    t = data["time"]
    late = t >= t_from - 1e-12
    out = {}
    worst = {}
    for p in pairs:
        e_rho, e_phi = formation_errors(data, p)
        m = {
            "final_rho_error": abs(float(e_rho[-1])),
            "final_phi_error": abs(float(e_phi[-1])),
            "rms_rho_error": float(np.sqrt(np.mean(e_rho[late] ** 2))) if late.any() else math.nan,
            "rms_phi_error": float(np.sqrt(np.mean(e_phi[late] ** 2))) if late.any() else math.nan,
            "settling_time": _settle(t, e_rho, e_phi),
            "chattering": max(chattering(t, data[f"{p.controller}.{v}"], t_from)
                              for v in ("tau_l", "tau_r")),
            "theta_e": (float(np.mean(data[f"{p.controller}.theta_e"][late])) if late.any()
                        else math.nan),
        }
        for k, v in m.items():
            out[f"{p.follower}.{k}"] = v
            worst.setdefault(k, []).append(v)
    for k, values in worst.items():
        if any(math.isnan(v) for v in values):      # not settled / no window: the worst
            out[f"worst.{k}"] = math.nan
        elif k == "theta_e":
            out[f"worst.{k}"] = max(values, key=abs)
        else:
            out[f"worst.{k}"] = max(values)
    return out
