"""Formation metrics of a run: who follows whom, the formation errors, settling, the requirement.

Independent of plotting and of the runner: plain functions on the runner's
structured array (``time`` and ``component.variable`` fields).  The errors are
computed from the recorded poses with
:func:`formation_fmu.core.formation.formation_measures`, not from the
controllers' own ``rho``/``phi`` outputs (those are one step late: the
controller shows at ``t_(k+1)`` what it measured at ``t_k``).
"""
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
