"""Reference model: the co-simulated closed loop as a python-control interconnection.

The system of FMUs (LeaderTrajectory, RobotPlant, FormationController) run by a
Jacobi master with communication step ``h`` is rebuilt here as an
interconnection (:func:`control.interconnect`) of discrete-time nonlinear I/O
systems (:func:`control.nlsys`, ``dt = h``) and simulated with
:func:`control.input_output_response`.  Every equation is a call into
:mod:`formation_fmu.core` -- :func:`~formation_fmu.core.plant.advance` (which samples
:func:`~formation_fmu.core.plant.disturbance_sample`),
:func:`~formation_fmu.core.formation.control`,
:func:`~formation_fmu.core.trajectory.leader_state` -- never into an FMU.

Why a discrete-time interconnection is exact
--------------------------------------------
python-control simulates a discrete-time system as::

    y[k]   = outfcn(t_k, x[k], u[k])
    x[k+1] = updfcn(t_k, x[k], u[k])

and an interconnection first computes every subsystem output ``y[k]`` and
routes it to the inputs ``u[k]`` (``_compute_static_io``), then updates every
subsystem with those inputs.  Each component below is a Moore machine: its
output function reads only its state (and ``t``), never its input.  That is
precisely the FMUs' time semantics (docs/architecture.md: no output depends
directly on an input), and then step ``k`` of the interconnection is step ``k``
of the Jacobi master: the inputs of every component at ``t_k`` are the outputs
of the others at ``t_k``, and every component advances from ``t_k`` to
``t_(k+1)`` with them.  Component by component:

==================  =====================================  ==========================================
component           state ``x[k]``                         ``y[k]`` / ``x[k+1]``
==================  =====================================  ==========================================
LeaderTrajectory    heading output at ``t_(k-1)``          ``y[k] = leader_state(t_k - t_0,
                    (0, the output's start value, at k=0)  theta_prev=x[k])``, ``x[k+1] = theta(y[k])``
                                                           (``t_k`` computed as the FMU does,
                                                           ``t_(k-1) + h``)
RobotPlant          pose and velocities at ``t_k`` and     ``y[k]`` = pose, velocities, accelerations
                    the torques and disturbance at the     of (4) with the held inputs, wheel speeds,
                    end of step ``k-1`` (zero at k=0)      disturbance; ``x[k+1] = advance(x[k], t_k,
                                                           h, ..., tau[k])`` (RK4 sub-steps on the
                                                           disturbance's sample pieces)
FormationController the outputs computed at step ``k-1``   ``y[k] = x[k]``, ``x[k+1] = control(u[k])``
                    (zero at k=0)                          and ``formation_measures(u[k])``
==================  =====================================  ==========================================

So the torque a plant holds over ``[t_k, t_(k+1)]`` is ``y_c[k] = x_c[k]``,
the law evaluated on the outputs at ``t_(k-1)``, and zero over the first step:
the controller's one-step delay and zero initial output hold by construction.
The disturbance is part of the plant, as in the FMU: a function of time,
piecewise constant on the plant's sample period ``h_d``, its value a pure
function of ``(seed, k)`` (:func:`~formation_fmu.core.plant.disturbance_sample`);
``advance`` splits each communication step at the sample boundaries inside it.
So the interconnection has no exogenous input.

Results are numpy structured arrays with a ``time`` field and one field
``"<component>.<variable>"`` per output of every component, the runner's names.
"""
import math
from dataclasses import replace

import numpy as np

from ..core import formation, plant, trajectory
from ..core.params import (PAPER_F_MAX, PAPER_GAINS, PIONEER, Gains, ParameterError,
                          RobotParams, check_gains, check_positive, check_robot)
from ..scenarios.shipped import PAPER

#: Start values of the FMUs' parameters (a test checks them against the
#: modelDescription.xml of the built FMUs).
DEFAULTS = {
    "LeaderTrajectory": {
        "profile": 0, "x0": 0.0, "y0": 0.0, "theta0": 0.0, "v_ref": 1.0, "radius": 5.0,
        "amplitude": 1.0, "wavelength": 10.0, "size": 5.0, "period": 30.0},
    "RobotPlant": {
        **PIONEER._asdict(), "x0": 0.0, "y0": 0.0, "theta0": 0.0, "v0": 0.0, "omega0": 0.0,
        "f_m1": PAPER_F_MAX, "f_m2": PAPER_F_MAX, "sigma1": PAPER_F_MAX / 2,
        "sigma2": PAPER_F_MAX / 2, "seed": 1, "h_d": 1e-3, "h_max": 1e-3},
    "FormationController": {
        "rho_d": 2.0, "phi_d": math.pi / 4, **PAPER_GAINS._asdict(), "g_min": 1e-3,
        "tau_max": 50.0, **PIONEER._asdict()},
}

#: Inputs and outputs of each model, in the FMUs' order.
INPUTS = {
    "LeaderTrajectory": ("v_in", "omega_in"),
    "RobotPlant": ("tau_l", "tau_r", "f1_ext", "f2_ext"),
    "FormationController": ("x_l", "y_l", "theta_l", "v_l", "omega_l", "v_dot_l",
                            "omega_dot_l", "x_f", "y_f", "theta_f", "v_f", "omega_f"),
}
OUTPUTS = {
    "LeaderTrajectory": ("x", "y", "theta", "v", "omega", "v_dot", "omega_dot"),
    "RobotPlant": ("x", "y", "theta", "v", "omega", "v_dot", "omega_dot", "omega_wl",
                   "omega_wr", "f1", "f2"),
    "FormationController": ("tau_l", "tau_r", "s1", "s2", "x_e", "y_e", "theta_e", "rho",
                            "phi", "det_G"),
}

# -- the three components ----------------------------------------------------

def _resolve(comp):
    """Parameters of a ComponentSpec with the FMU defaults filled in, checked.

    Raises
    ------
    ParameterError
        Unknown model or parameter, a value out of range, a non-zero input
        start value (the reference starts every input at 0.0), or profile 4.
    """
    where = f"component {comp.name} ({comp.model})"
    if comp.model not in DEFAULTS:
        raise ParameterError(f"component {comp.name}: model {comp.model!r} is none of "
                             f"{', '.join(DEFAULTS)}")
    defaults = DEFAULTS[comp.model]
    p = dict(defaults)
    for key, value in comp.parameters.items():
        if key in INPUTS[comp.model]:
            if value != 0.0:
                raise ParameterError(f"{where}: input start value {key} = {value!r} is not "
                                     "modelled by the reference (inputs start at 0.0)")
        elif key not in defaults:
            raise ParameterError(f"{where}: unknown parameter {key} = {value!r}")
        else:
            p[key] = value
    try:
        for key, value in p.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value):
                raise ParameterError(f"{key} = {value!r} is not a finite number")
        if comp.model == "RobotPlant":
            check_robot(RobotParams(*(p[k] for k in RobotParams._fields)))
            check_positive("h_max", p["h_max"])
            check_positive("h_d", p["h_d"])
            for key in ("f_m1", "f_m2", "sigma1", "sigma2"):
                if p[key] < 0.0:
                    raise ParameterError(f"{key} = {p[key]!r} must be >= 0")
        elif comp.model == "FormationController":
            check_gains(Gains(*(p[k] for k in Gains._fields)))
            check_robot(RobotParams(*(p[k] for k in RobotParams._fields)))
            for key in ("rho_d", "g_min", "tau_max"):
                check_positive(key, p[key])
        elif p["profile"] not in (0, 1, 2, 3):
            raise ParameterError(f"profile = {p['profile']!r}: the reference has the "
                                 "closed-form profiles 0 (line), 1 (circle), 2 (sinusoid) "
                                 "and 3 (eight); 4 (input) is not modelled")
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None
    return p


def leader_system(name, params, dt, start_time=0.0):
    """LeaderTrajectory as a discrete-time :func:`control.nlsys`.

    State: the heading output at the previous sample (0.0 at the start, the
    FMU's start value), passed as ``theta_prev`` so that the heading is
    continuous exactly as in the FMU.

    Parameters
    ----------
    name : str
    params : dict
        Complete LeaderTrajectory parameters (see :data:`DEFAULTS`).
    dt : float
        Communication step [s].
    start_time : float
        t_0 [s].

    Notes
    -----
    The profile is evaluated at the time the FMU computes: ``doStep(t_(k-1), h)``
    sets the outputs at ``(t_(k-1) + h) - t_0`` with ``t_(k-1) = t_0 + (k-1) h``
    (the runner's grid), which can differ from ``t_k - t_0`` in the last bit.
    Doing the same floating-point operations keeps the reference bit-identical.
    """
    p = params
    args = (p["x0"], p["y0"], p["theta0"], p["v_ref"], p["radius"], p["amplitude"],
            p["wavelength"], p["size"], p["period"])
    profile = int(p["profile"])

    def state(t, x):
        k = int(round((float(t) - start_time) / dt))
        t_fmu = start_time + (k - 1) * dt + dt if k > 0 else start_time
        return trajectory.leader_state(profile, t_fmu - start_time, *args,
                                       theta_prev=float(x[0]))

    def outfcn(t, x, u, params):
        return state(t, x)

    def updfcn(t, x, u, params):
        return (state(t, x)[2],)

    return _nlsys(updfcn, outfcn, name, "LeaderTrajectory", ("theta_prev",), dt)


def plant_system(name, params, dt):
    """RobotPlant as a discrete-time :func:`control.nlsys`.

    State ``(x, y, theta, v, omega, tau_l, tau_r, f1, f2)``: the robot's state
    at ``t_k``, the torques held over the last step and the disturbance at its
    end (they give the accelerations the FMU outputs).  Inputs: the FMU's four.
    The update is :func:`formation_fmu.core.plant.advance` over one
    communication step from ``t_k``.
    """
    p = params
    robot = tuple(float(p[k]) for k in RobotParams._fields)
    h_max, h_d = float(p["h_max"]), float(p["h_d"])
    seed = int(p["seed"])
    f_max = (float(p["f_m1"]), float(p["f_m2"]))
    sigma = (float(p["sigma1"]), float(p["sigma2"]))
    m, I, r, b, d = robot

    def outfcn(t, x, u, params):
        x_, y_, th, v, w, tau_l, tau_r, f1, f2 = x.tolist()
        v_dot, w_dot = plant.accelerations(v, w, tau_l, tau_r, f1, f2, m, I, r, b, d)
        wl, wr = plant.wheel_speeds(v, w, r, b)
        return (x_, y_, th, v, w, v_dot, w_dot, wl, wr, f1, f2)

    def updfcn(t, x, u, params):
        tau_l, tau_r, f1_ext, f2_ext = u.tolist()
        new, (f1, f2) = plant.advance(tuple(x[:5].tolist()), float(t), dt, h_max, h_d, tau_l,
                                      tau_r, f1_ext, f2_ext, seed, f_max, sigma, *robot)
        return new + (tau_l, tau_r, f1, f2)

    return _nlsys(updfcn, outfcn, name, "RobotPlant",
                  ("x", "y", "theta", "v", "omega", "tau_l", "tau_r", "f1", "f2"), dt)


def controller_system(name, params, dt):
    """FormationController as a discrete-time :func:`control.nlsys`.

    State: its ten outputs, zero at the start; the output is the state and the
    update evaluates :func:`formation_fmu.core.formation.control` and
    :func:`~formation_fmu.core.formation.formation_measures` on the inputs
    sampled at ``t_k``, so they appear at ``t_(k+1)``.
    """
    p = params
    gains = Gains(*(float(p[k]) for k in Gains._fields))
    robot = RobotParams(*(float(p[k]) for k in RobotParams._fields))
    rho_d, phi_d = float(p["rho_d"]), float(p["phi_d"])
    g_min, tau_max = float(p["g_min"]), float(p["tau_max"])

    def outfcn(t, x, u, params):
        return x

    def updfcn(t, x, u, params):
        x_l, y_l, th_l, v_l, w_l, vd_l, wd_l, x_f, y_f, th_f, v_f, w_f = u.tolist()
        out = formation.control(x_l, y_l, th_l, v_l, w_l, vd_l, wd_l, x_f, y_f, th_f, v_f,
                                w_f, rho_d, phi_d, gains, robot, g_min, tau_max)
        rho, phi = formation.formation_measures(x_l, y_l, th_l, x_f, y_f)
        return (out.tau_l, out.tau_r, out.s1, out.s2, out.x_e, out.y_e, out.theta_e,
                rho, phi, out.det_G)

    return _nlsys(updfcn, outfcn, name, "FormationController",
                  OUTPUTS["FormationController"], dt)


def _nlsys(updfcn, outfcn, name, kind, states, dt):
    import control
    return control.nlsys(updfcn, outfcn, name=name, dt=dt, states=list(states),
                         inputs=list(INPUTS[kind]),
                         outputs=list(OUTPUTS[kind]))


def initial_state(kind, params):
    """The state vector of one component at t_0 (see the module docstring)."""
    if kind == "LeaderTrajectory":
        return [0.0]
    if kind == "RobotPlant":
        return [params[k] for k in ("x0", "y0", "theta0", "v0", "omega0")] + [0.0] * 4
    return [0.0] * len(OUTPUTS[kind])


# -- the interconnection -------------------------------------------------------

def _check_connections(scenario, kinds):
    """Every connection joins an existing output to an input, each input once."""
    problems = []
    driven = set()
    for c in scenario.connections:
        text = f"connection {c.start_element}.{c.start_connector} -> " \
               f"{c.end_element}.{c.end_connector}"
        for comp, var, table, what in ((c.start_element, c.start_connector, OUTPUTS, "output"),
                                       (c.end_element, c.end_connector, INPUTS, "input")):
            if var not in table[kinds[comp]]:
                problems.append(f"{text}: {comp} ({kinds[comp]}) has no {what} {var!r}")
        if (c.end_element, c.end_connector) in driven:
            problems.append(f"{text}: input {c.end_element}.{c.end_connector} is "
                            "connected more than once")
        driven.add((c.end_element, c.end_connector))
    if problems:
        raise ParameterError(f"scenario {scenario.name}: " + "; ".join(problems))


def build(scenario, step_size, start_time=0.0):
    """The interconnected discrete-time system of a scenario.

    Parameters
    ----------
    scenario : formation_fmu.scenarios.model.Scenario
        Components (model and parameters) and connections.  Unconnected inputs
        are 0.0, the FMUs' start value of every input.
    step_size : float
        Communication step h [s], the sampling period of the interconnection.
    start_time : float
        t_0 [s].

    Returns
    -------
    system : control.InterconnectedSystem
        Outputs: every output of every component, named ``component_variable``;
        no inputs (the disturbance is the plants' own).
    x0 : numpy.ndarray
        The initial state.
    fields : list of str
        ``"component.variable"`` for each system output, in order.
    resolved : dict of str to dict
        Every component's complete parameters.

    Raises
    ------
    ParameterError
        Bad parameters or connections (the message names component and variable).
    """
    import control
    check_positive("step_size", step_size)
    resolved = {c.name: _resolve(c) for c in scenario.components}
    kinds = {c.name: c.model for c in scenario.components}
    _check_connections(scenario, kinds)
    systems, x0, fields = [], [], []
    for name, kind in kinds.items():
        p = resolved[name]
        if kind == "LeaderTrajectory":
            systems.append(leader_system(name, p, step_size, start_time))
        elif kind == "RobotPlant":
            systems.append(plant_system(name, p, step_size))
        else:
            systems.append(controller_system(name, p, step_size))
        x0 += initial_state(kind, p)
        fields += [f"{name}.{var}" for var in OUTPUTS[kind]]
    connections = [[f"{c.end_element}.{c.end_connector}",
                    f"{c.start_element}.{c.start_connector}"] for c in scenario.connections]
    # an empty list would be read as one empty connection (python-control 0.10.2)
    system = control.interconnect(
        systems, connections=connections or False, inplist=[], outlist=list(fields),
        inputs=[], outputs=[f.replace(".", "_") for f in fields], dt=step_size,
        check_unused=False, name="reference")
    return system, np.array(x0, dtype=float), fields, resolved


def time_grid(step_size, stop_time, start_time=0.0):
    """Communication points ``t_k = t_0 + k h``, k = 0..N, ``N = (stop - t_0) / h``.

    Raises
    ------
    ParameterError
        Unless N is an integer >= 1 (relative tolerance 1e-9, as the runner).
    """
    for name, value in (("start_time", start_time), ("stop_time", stop_time)):
        if not math.isfinite(value):
            raise ParameterError(f"{name} = {value!r} is not a finite number")
    check_positive("step_size", step_size)
    ratio = (stop_time - start_time) / step_size
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-9 * ratio:
        raise ParameterError(f"(stop_time - start_time) / step_size = ({stop_time!r} - "
                             f"{start_time!r}) / {step_size!r} = {ratio!r} must be an "
                             "integer >= 1")
    return start_time + step_size * np.arange(n + 1)


def simulate(scenario, step_size=None, stop_time=None, start_time=None):
    """Simulate the reference of a scenario with :func:`control.input_output_response`.

    Parameters
    ----------
    scenario : formation_fmu.scenarios.model.Scenario
    step_size, stop_time, start_time : float, optional
        Communication step and interval [s]; default: the scenario's experiment.

    Returns
    -------
    numpy.ndarray
        Structured array, one row per communication point: ``time`` and
        ``"component.variable"`` for every output of every component.

    Raises
    ------
    ParameterError
        Bad parameters or connections (the message names component and variable).
    """
    import control
    exp = scenario.experiment
    step_size = exp.step_size if step_size is None else step_size
    stop_time = exp.stop_time if stop_time is None else stop_time
    start_time = exp.start_time if start_time is None else start_time
    system, x0, fields, resolved = build(scenario, step_size, start_time)
    t = time_grid(step_size, stop_time, start_time)
    resp = control.input_output_response(system, t, 0.0, x0)
    out = np.zeros(len(t), dtype=[("time", "f8")] + [(f, "f8") for f in fields])
    out["time"] = resp.time
    y = np.atleast_2d(resp.outputs)
    for i, f in enumerate(fields):
        out[f] = y[i]
    return out


def without_disturbance(scenario):
    """A copy of *scenario* with f_m1 = f_m2 = 0 on every RobotPlant."""
    comps = tuple(
        replace(c, parameters={**c.parameters, "f_m1": 0.0, "f_m2": 0.0})
        if c.model == "RobotPlant" else c for c in scenario.components)
    return replace(scenario, components=comps)


def reference_paper(step_size=1e-3, stop_time=20.0, disturbance=True):
    """The paper's closed loop (:data:`formation_fmu.scenarios.shipped.PAPER`) by the reference model.

    Parameters
    ----------
    step_size : float
        Communication step h [s].
    stop_time : float
        End of the run [s] (from t_0 = 0).
    disturbance : bool
        False sets f_m1 = f_m2 = 0 on both followers (no disturbance).

    Returns
    -------
    numpy.ndarray
        Structured array as returned by :func:`simulate`.
    """
    scenario = PAPER if disturbance else without_disturbance(PAPER)
    return simulate(scenario, step_size, stop_time, 0.0)
