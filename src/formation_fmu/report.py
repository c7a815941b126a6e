"""The main job and its report: run a formation system, compute the errors, plot, summarize.

``formation run paper`` calls :func:`run_paper`: it builds the FMUs and the
.ssp archive if they are missing or stale, runs the paper's scenario with the
runner and writes ``results/paper/``:

``results.csv``
    every output of every component at every communication point (the runner's CSV);
``fig1_trajectories.png``
    the paper's Fig. 1: leader and followers in the x-y plane, start and end
    markers and the formation shape at a few instants;
``fig2_errors.png``
    the paper's Fig. 2: ``rho_d - rho`` and ``phi_d - phi`` of both followers
    over time, with a zoom on the end of the run and the 0.01 tolerance band;
``summary.json``
    final, RMS and maximum errors over ``t >= 12 s``, settling times, wall time
    and real-time factor (see :func:`formation_metrics`).

The errors are computed from the recorded poses with
:func:`formation_fmu.core.formation.formation_measures`, not from the
controllers' own ``rho``/``phi`` outputs (those are one step late: the
controller shows at ``t_(k+1)`` what it measured at ``t_k``).
"""
import json
import math
from dataclasses import dataclass
from pathlib import Path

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


def formation_pairs(system):
    """Every (leader, follower, controller) of a system, from the controllers' connections.

    A controller is a component whose inputs ``x_f`` and ``x_l`` are connected;
    the follower and the leader are the components feeding them.  ``rho_d`` and
    ``phi_d`` are the controller's bound parameters, else the FMU's start values.

    Returns
    -------
    list of Pair
        In SSD order of the controllers.
    """
    src = {(c.end_element, c.end_connector): c.start_element for c in system.connections}
    pairs = []
    for name, comp in system.components.items():
        if (name, "x_f") in src and (name, "x_l") in src:
            values = dict(_start_values(comp.fmu, ("rho_d", "phi_d")))
            values.update({k: comp.parameters[k] for k in ("rho_d", "phi_d")
                           if k in comp.parameters})
            pairs.append(Pair(src[(name, "x_f")], name, src[(name, "x_l")],
                              float(values["rho_d"]), float(values["phi_d"])))
    return pairs


def _start_values(fmu, names):
    from fmpy import read_model_description
    md = read_model_description(str(fmu))
    return [(v.name, float(v.start)) for v in md.modelVariables
            if v.name in names and v.start is not None]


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


# -- figures -------------------------------------------------------------------------------


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


COLORS = {"leader": "black"}
#: Followers beyond which the figures carry no legend (it would not fit).
MAX_LEGEND = 8
_CYCLE = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange")


def plot_trajectories(data, pairs, path, instants=(0.0, 4.0, 8.0, 12.0, 16.0, 20.0)):
    """Fig. 1: leader and followers in the x-y plane; formation shape at *instants* [s]."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(12, 3.9))
    t = data["time"]
    leaders = list(dict.fromkeys(p.leader for p in pairs))
    robots = [(l, "leader", "black") for l in leaders] + [
        (p.follower, f"{p.follower} (rho_d = {p.rho_d:g} m, phi_d = {math.degrees(p.phi_d):+.0f} deg)",
         _CYCLE[i % len(_CYCLE)]) for i, p in enumerate(pairs)]
    for name, label, color in robots:
        x, y = data[f"{name}.x"], data[f"{name}.y"]
        ax.plot(x, y, color=color, lw=1.6, label=label)
        ax.plot(x[0], y[0], "o", color=color, ms=7, mfc="white", mew=1.6)
        ax.plot(x[-1], y[-1], "s", color=color, ms=7)
    shown = [t0 for t0 in instants if t[0] - 1e-9 <= t0 <= t[-1] + 1e-9]
    for t0 in shown:
        k = int(np.argmin(np.abs(t - t0)))
        for p in pairs:
            ax.plot([data[f"{p.leader}.x"][k], data[f"{p.follower}.x"][k]],
                    [data[f"{p.leader}.y"][k], data[f"{p.follower}.y"][k]],
                    color="0.55", lw=0.9, ls="--", zorder=0)
        lx, ly = data[f"{pairs[0].leader}.x"][k], data[f"{pairs[0].leader}.y"][k]
        ax.annotate(f"t = {t[k]:g} s", (lx, ly), textcoords="offset points", xytext=(0, 12),
                    ha="center", fontsize=8, color="0.3")
    ax.plot([], [], "o", color="0.3", mfc="white", label="start")
    ax.plot([], [], "s", color="0.3", label="end")
    ax.plot([], [], color="0.55", ls="--", lw=0.9, label="formation (leader-follower)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("Trajectories in the x-y plane")
    ax.grid(True, alpha=0.3)
    if len(pairs) <= MAX_LEGEND:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return Path(path)


def plot_errors(data, pairs, path, zoom_from=10.0):
    """Fig. 2: rho_d - rho and phi_d - phi of each follower over time, and a zoom."""
    plt = _plt()
    t = data["time"]
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.2), sharex="col",
                             gridspec_kw={"width_ratios": (1.6, 1)})
    errors = [formation_errors(data, p) for p in pairs]
    zoom = t >= zoom_from
    rows = (("rho_d - rho [m]", 0, RHO_TOLERANCE, "m"), ("phi_d - phi [rad]", 1, PHI_TOLERANCE, "rad"))
    for r, (label, j, tol, unit) in enumerate(rows):
        for i, (p, e) in enumerate(zip(pairs, errors)):
            color = _CYCLE[i % len(_CYCLE)]
            axes[r, 0].plot(t, e[j], color=color, lw=1.2, label=p.follower)
            if zoom.any():
                axes[r, 1].plot(t[zoom], e[j][zoom], color=color, lw=1.0, label=p.follower)
        axes[r, 0].set_ylabel(label)
        axes[r, 0].axhline(0.0, color="0.5", lw=0.6)
        ax = axes[r, 1]
        ax.axhspan(-tol, tol, color="tab:green", alpha=0.12,
                   label=f"+-{tol:g} {unit} (required for t >= {T_REQUIREMENT:g} s)")
        if t[0] <= T_REQUIREMENT <= t[-1]:
            for a in axes[r]:
                a.axvline(T_REQUIREMENT, color="tab:green", lw=0.8, ls=":")
        ax.set_ylim(-2 * tol, 2 * tol)
        ax.set_ylabel(label)
        for a in axes[r]:
            a.grid(True, alpha=0.3)
    axes[0, 0].set_title("Formation errors")
    axes[0, 1].set_title(f"Zoom, t >= {zoom_from:g} s")
    if len(pairs) <= MAX_LEGEND:
        axes[0, 0].legend(fontsize=8)
        axes[0, 1].legend(fontsize=7, loc="upper right")
    for a in axes[1]:
        a.set_xlabel("time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return Path(path)


# -- summary -------------------------------------------------------------------------------


def summary_dict(run_summary, metrics):
    """What summary.json holds: the run (steps, wall time, real-time factor) and the metrics."""
    s = run_summary
    return {
        "system": s.system, "algorithm": s.algorithm, "start_time": s.start_time,
        "stop_time": s.stop_time, "step_size": s.step_size, "steps": s.steps_done,
        "rows": s.rows, "components": s.components, "wall_time": s.wall_time,
        "step_wall_time": s.step_wall_time, "real_time_factor": s.real_time_factor,
        "loops": s.loops, "fmu_warnings": s.warnings,
        **({"real_time": {"target_factor": s.real_time,
                          "achieved_factor": s.achieved_real_time_factor,
                          "steps_late": s.steps_late, "max_lateness": s.max_lateness}}
           if s.real_time is not None else {}),
        "requirement": {"rho_tolerance": RHO_TOLERANCE, "phi_tolerance": PHI_TOLERANCE,
                        "from_time": T_REQUIREMENT,
                        "met": (all(m["requirement_met"] for m in metrics.values())
                                if metrics and all(m["requirement_met"] is not None
                                                   for m in metrics.values()) else None)},
        "followers": metrics,
    }


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def format_table(metrics):
    """A short text table of the followers' error figures."""
    head = (f"{'follower':<11} {'final rho':>10} {'final phi':>10} {'rms rho':>9} {'rms phi':>9} "
            f"{'max rho':>9} {'max phi':>9} {'settle rho':>10} {'settle phi':>10}  requirement")
    lines = [head, f"{'':<11} {'[m]':>10} {'[rad]':>10} {'[m]':>9} {'[rad]':>9} {'[m]':>9} "
             f"{'[rad]':>9} {'[s]':>10} {'[s]':>10}  (t >= {T_REQUIREMENT:g} s)"]
    for name, m in metrics.items():
        req = {True: "met", False: "NOT met", None: "-"}[m["requirement_met"]]
        lines.append(
            f"{name:<11} {m['final_rho_error']:>10.2e} {m['final_phi_error']:>10.2e} "
            f"{_fmt(m.get('rms_rho_error'), '9.2e')} {_fmt(m.get('rms_phi_error'), '9.2e')} "
            f"{_fmt(m.get('max_rho_error'), '9.2e')} {_fmt(m.get('max_phi_error'), '9.2e')} "
            f"{_fmt(m['settling_time_rho'], '10.3f')} {_fmt(m['settling_time_phi'], '10.3f')}  "
            f"{req}")
    return "\n".join(lines)


def write_report(system, result, out_dir, echo=print, pairs=None):
    """Figures, summary.json and the table for a run of a formation system.

    Parameters
    ----------
    system : System
    result : formation_fmu.cosim.RunResult
    out_dir : path
    echo : callable or None
    pairs : list of Pair, optional
        Default :func:`formation_pairs` of *system* (constant rho_d, phi_d).

    Returns
    -------
    dict
        The content of summary.json.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if pairs is None:
        pairs = formation_pairs(system)
    names = set(result.data.dtype.names)
    needed = {f"{p.leader}.{v}" for p in pairs for v in ("x", "y", "theta")} | {
        f"{p.follower}.{v}" for p in pairs for v in ("x", "y")}
    metrics = {}
    if pairs and needed <= names and len(result.data) > 1:
        metrics = formation_metrics(result.data, pairs)
        plot_trajectories(result.data, pairs, out / "fig1_trajectories.png")
        plot_errors(result.data, pairs, out / "fig2_errors.png")
    summary = summary_dict(result.summary, metrics)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if echo is not None and metrics:
        echo(format_table(metrics))
    return summary


# -- the main job --------------------------------------------------------------------------


def run_paper(out_dir="results/paper", build_dir="build", progress=None, echo=print,
              real_time=None, **options):
    """The main job: build what is missing, run the paper's scenario, write the report.

    Parameters
    ----------
    out_dir : path
        Where results.csv, the figures and summary.json go.
    build_dir : path
        Where the FMUs and the .ssp archive are (built when missing).
    progress : bool, optional
        Progress bar (default: on a terminal).
    echo : callable or None
    real_time : float, optional
        Real-time factor (see :func:`formation_fmu.simulate`); default: as fast as possible.
    **options
        Passed to :class:`formation_fmu.cosim.Simulation` (``stop_time``,
        ``step_size``, ``algorithm``, ``output_interval``, ``outputs``,
        ``parameters``); default: the system's DefaultExperiment (0-20 s, 1 ms),
        Jacobi, every output at every step.

    Returns
    -------
    (RunResult, dict)
        The run and the content of summary.json.
    """
    from .build import ensure_built
    from .cosim import Simulation
    from .ssp.reader import read_system
    ssp = ensure_built(build_dir, echo=echo)
    system = read_system(ssp)
    out = Path(out_dir)
    result = Simulation(system, **options).run(csv_path=out / "results.csv", progress=progress,
                                               real_time=real_time)
    if echo is not None:
        echo(result.summary.format())
    return result, write_report(system, result, out, echo=echo)


# -- the command line ------------------------------------------------------------------------


def run_command(args):
    """``formation run PATH|paper`` (see :mod:`formation_fmu.cli`).

    Exit codes: 0 done, 1 an FMU failed during the run (or the build failed),
    2 bad input (the system, the options).  Errors are one line on stderr.
    """
    import sys

    from .build import BuildError
    from .cosim import FMUError, Interrupted, SetupError, Simulation
    from .ssp.errors import SSPError

    def fail(code, message):
        print(f"formation run: {message}", file=sys.stderr)
        return code

    options = {k: getattr(args, k) for k in ("stop_time", "step_size", "algorithm",
                                             "output_interval", "outputs")
               if getattr(args, k) is not None}
    progress = False if args.no_progress else None
    real_time = getattr(args, "real_time", None)
    try:
        if args.path == "paper" and not Path(args.path).exists():
            out = Path(args.out or "results/paper")
            if args.csv:
                return fail(2, "--csv: the main job writes OUT/results.csv; use --out")
            result, summary = run_paper(out, progress=progress, real_time=real_time, **options)
        else:
            from .ssp.reader import read_system
            # a folder such as the committed ssp/ holds no FMUs: look in build/fmus too
            system = read_system(args.path, fmu_search=(Path("build/fmus"),))
            out = Path(args.out or Path("results") / system.name)
            csv = Path(args.csv) if args.csv else out / "results.csv"
            result = Simulation(system, **options).run(csv_path=csv, progress=progress,
                                                       real_time=real_time)
            print(result.summary.format())
            summary = write_report(system, result, out)
        print(f"wrote {out}/ (results.csv, summary.json"
              + (", fig1_trajectories.png, fig2_errors.png" if summary["followers"] else "")
              + ")")
        return 0
    except (SetupError, SSPError) as exc:
        return fail(2, exc)
    except (FMUError, Interrupted) as exc:
        if exc.summary is not None:
            print(exc.summary.format())
        code = 130 if isinstance(exc, Interrupted) else 1
        return fail(code, f"{exc} ({len(exc.result) if exc.result is not None else 0} rows kept)")
    except BuildError as exc:
        return fail(1, f"build failed: {exc}")
    except OSError as exc:
        return fail(2, exc)
