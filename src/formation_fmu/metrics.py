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
import math
from dataclasses import dataclass

import numpy as np

from .core.formation import formation_measures, wrap_angle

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
    """Whether *data* holds what :func:`formation_metrics` needs: poses of every pair, two rows."""
    needed = {f"{p.leader}.{v}" for p in pairs for v in ("x", "y", "theta")} | {
        f"{p.follower}.{v}" for p in pairs for v in ("x", "y")}
    return bool(pairs) and needed <= set(data.dtype.names) and len(data) > 1


def formation_errors(data, pair):
    """``rho_d - rho`` [m] and ``phi_d - phi`` [rad] at every row, from the recorded poses.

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
    lx, ly, lth = (data[f"{pair.leader}.{v}"].tolist() for v in ("x", "y", "theta"))
    fx, fy = (data[f"{pair.follower}.{v}"].tolist() for v in ("x", "y"))
    rho, phi = zip(*map(formation_measures, lx, ly, lth, fx, fy))
    rho_d = pair.rho_d if pair.rho_d_t is None else np.asarray(pair.rho_d_t)
    phi_d = np.full(len(phi), pair.phi_d) if pair.phi_d_t is None else np.asarray(pair.phi_d_t)
    e_rho = rho_d - np.array(rho)
    e_phi = np.array([wrap_angle(d - p) for d, p in zip(phi_d.tolist(), phi)])
    return e_rho, e_phi


def settling_time(time, error, tolerance):
    """First time after which ``|error| <= tolerance`` holds to the end (None if not at the end)."""
    outside = np.flatnonzero(np.abs(error) > tolerance)
    if len(outside) == 0:
        return float(time[0])
    if outside[-1] == len(time) - 1:
        return None
    return float(time[outside[-1] + 1])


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
    t = data["time"]
    late = t >= t_from - 1e-12
    out = {}
    for p in pairs:
        e_rho, e_phi = formation_errors(data, p)
        m = {"controller": p.controller, "leader": p.leader, "rho_d": p.rho_d, "phi_d": p.phi_d,
             "final_rho_error": float(e_rho[-1]), "final_phi_error": float(e_phi[-1])}
        if late.any():
            m.update(rms_rho_error=float(np.sqrt(np.mean(e_rho[late] ** 2))),
                     rms_phi_error=float(np.sqrt(np.mean(e_phi[late] ** 2))),
                     max_rho_error=float(np.max(np.abs(e_rho[late]))),
                     max_phi_error=float(np.max(np.abs(e_phi[late]))))
            m["requirement_met"] = bool(m["max_rho_error"] <= RHO_TOLERANCE
                                        and m["max_phi_error"] <= PHI_TOLERANCE)
        else:
            m["requirement_met"] = None          # the run ends before t_from
        m["settling_time_rho"] = settling_time(t, e_rho, RHO_TOLERANCE)
        m["settling_time_phi"] = settling_time(t, e_phi, PHI_TOLERANCE)
        out[p.follower] = m
    return out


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


def run_metrics(data, pairs, t_from):
    """Per follower and worst over the formation, as one flat dict.

    Parameters
    ----------
    data : numpy.ndarray
        The runner's rows (with :func:`needed_outputs`).
    pairs : list of formation_fmu.report.Pair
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
