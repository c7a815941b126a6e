"""The report of a run of a formation system: figures, summary.json and a table.

Drawing and writing only: the run comes from :mod:`formation_fmu.cosim`, the
error figures from :mod:`formation_fmu.analysis.metrics`, and the main job that puts
them together is :mod:`formation_fmu.pipeline.jobs`.  Written to the output folder
(``results/paper/`` for ``formation run paper``):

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
    and real-time factor (see :func:`formation_fmu.analysis.metrics.formation_metrics`);
    after a failed or interrupted run, ``failure`` says what stopped it.

summary.json is written before the figures, and every file under its own
name only once complete (a temporary name, then a rename): a run stopped
while its report is written leaves complete files or none.
"""
import json
import math
import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .metrics import PHI_TOLERANCE, RHO_TOLERANCE, T_REQUIREMENT, formation_errors

#: The report's files in the output folder, besides the CSV.
SUMMARY_FILE = "summary.json"
FIGURE_FILES = ("fig1_trajectories.png", "fig2_errors.png")


@contextmanager
def complete_file(path):
    """A temporary name next to *path* to write to; renamed to *path* if the block ends well.

    An OSError names *path* (not the temporary name).
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.part{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        if exc.filename in (None, str(tmp), tmp):
            exc.filename, exc.filename2 = str(path), None
        raise
    finally:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass            # not ours to remove (a folder of that name); the error said so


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
        **({"failure": s.failure} if s.failure else {}),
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


def write_report(out_dir, result, pairs, metrics, echo=print, plot_data=None):
    """Figures, summary.json and the table of a run of a formation system.

    Parameters
    ----------
    out_dir : path
        Created if missing.
    result : formation_fmu.cosim.RunResult
    pairs : list of formation_fmu.analysis.metrics.Pair
    metrics : dict
        :func:`formation_fmu.analysis.metrics.formation_metrics` of the run, or ``{}``
        (not a formation system, or too few rows): no figures, no table.
    echo : callable or None
    plot_data : numpy.ndarray, optional
        The rows the figures draw (default ``result.data``): every row, or
        for a long run every k-th (:func:`formation_fmu.analysis.metrics.scan_rows`).

    Returns
    -------
    dict
        The content of summary.json.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = summary_dict(result.summary, metrics)
    write_summary(out, summary)
    if metrics:
        for draw, name in zip((plot_trajectories, plot_errors), FIGURE_FILES):
            with complete_file(out / name) as tmp:
                draw(result.data if plot_data is None else plot_data, pairs, tmp)
    if echo is not None and metrics:
        echo(format_table(metrics))
    return summary


def write_summary(out_dir, summary):
    """Write *summary* (a dict) to ``<out_dir>/summary.json``, complete or not at all."""
    with complete_file(Path(out_dir) / SUMMARY_FILE) as tmp:
        tmp.write_text(json.dumps(summary, indent=2) + "\n")
