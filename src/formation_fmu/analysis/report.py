"""The report of a run of a formation system: figures, summary.json and a table.

Drawing and writing only: the run comes from :mod:`formation_fmu.cosim`, the
error figures from :mod:`formation_fmu.analysis.metrics`, and the main job that puts
them together is :mod:`formation_fmu.pipeline.jobs`.  Written to the output folder
(``results/paper/`` for ``formation run paper``):

``results.csv``
    every output of every component at every communication point (the runner's CSV);
``fig1_trajectories.png``
    the paper's Fig. 1: leader and followers in the x-y plane, start and end
    markers and the formation shape at six instants spread over the run;
``fig2_errors.png``
    the paper's Fig. 2: ``rho_d - rho`` and ``phi_d - phi`` of both followers
    over time, with a zoom on the end of the run (scaled to the errors after they
    settle) and the 0.01 tolerance band;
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

from .metrics import PHI_TOLERANCE, RHO_TOLERANCE, T_REQUIREMENT, formation_errors, settling_time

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
_CYCLE = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown",
          "tab:pink", "tab:olive", "tab:cyan")      # MAX_LEGEND followers, each its own


#: How many instants Fig. 1 marks the formation at, spread evenly over the run.
SNAPSHOTS = 6


def snapshot_times(time, count=SNAPSHOTS):
    """*count* instants from the first to the last row, evenly spaced (0, 4, ..., 20 s for
    the paper's 20 s, 0, 12, ..., 60 s for a 60 s run).

    >>> snapshot_times([0.0, 30.0]).tolist()
    [0.0, 6.0, 12.0, 18.0, 24.0, 30.0]
    """
    return np.linspace(float(time[0]), float(time[-1]), count)


def trajectories_figure(data, pairs, instants=None):
    """Fig. 1 as a matplotlib figure: leader and followers in the x-y plane, the formation
    shape at *instants* [s] (default :func:`snapshot_times` of the run).

    A leader that is itself a follower (a chain, a tree) is drawn once, as that follower;
    the one or more leaders that follow nobody are drawn in black.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(12, 3.9))
    t = data["time"]
    followers = {p.follower for p in pairs}
    roots = [name for name in dict.fromkeys(p.leader for p in pairs) if name not in followers]
    robots = [(name, "leader" if name == "leader" else f"{name} (leader)", "black")
              for name in roots] + [
        (p.follower, f"{p.follower} (rho_d = {p.rho_d:g} m, phi_d = {math.degrees(p.phi_d):+.0f} deg)",
         _CYCLE[i % len(_CYCLE)]) for i, p in enumerate(pairs)]
    for name, label, color in robots:
        x, y = data[f"{name}.x"], data[f"{name}.y"]
        ax.plot(x, y, color=color, lw=1.6, label=label)
        ax.plot(x[0], y[0], "o", color=color, ms=7, mfc="white", mew=1.6)
        ax.plot(x[-1], y[-1], "s", color=color, ms=7)
    if instants is None:
        instants = snapshot_times(t)
    shown = [t0 for t0 in instants if t[0] - 1e-9 <= t0 <= t[-1] + 1e-9]
    lead = pairs[0].leader
    near = 0.02 * max(np.ptp(data[f"{lead}.x"]), np.ptp(data[f"{lead}.y"]), 1e-9)
    marks = []                  # [x, y, times]: instants at one place share one label
    for t0 in shown:
        k = int(np.argmin(np.abs(t - t0)))
        for p in pairs:
            ax.plot([data[f"{p.leader}.x"][k], data[f"{p.follower}.x"][k]],
                    [data[f"{p.leader}.y"][k], data[f"{p.follower}.y"][k]],
                    color="0.55", lw=0.9, ls="--", zorder=0)
        lx, ly = float(data[f"{lead}.x"][k]), float(data[f"{lead}.y"][k])
        same = [m for m in marks if math.hypot(m[0] - lx, m[1] - ly) < near]
        if same:
            same[0][2].append(t[k])      # a closed path: back where an earlier mark is
        else:
            marks.append([lx, ly, [t[k]]])
    for lx, ly, times in marks:
        ax.annotate("t = " + ", ".join(f"{v:g}" for v in times) + " s", (lx, ly),
                    textcoords="offset points", xytext=(0, 12), ha="center", fontsize=8,
                    color="0.3")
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
    return fig


def plot_trajectories(data, pairs, path, instants=None):
    """Fig. 1 (:func:`trajectories_figure`) written to *path*."""
    return _save(trajectories_figure(data, pairs, instants), path)


def zoom_start(time, zoom_from=None):
    """Where the error figure's zoom begins: *zoom_from*, by default 10 s or the second
    half of a run shorter than 20 s."""
    if zoom_from is not None:
        return float(zoom_from)
    t0, t1 = float(time[0]), float(time[-1])
    return min(10.0, t0 + 0.5 * (t1 - t0))


def zoom_limit(time, errors, tolerance, zoom_from):
    """Half the height of a zoom panel: the largest ``|error|`` after each error's
    settling time (after *zoom_from*; all of it there for an error that never settles),
    with a margin, and at least twice the tolerance (the band is seen).

    >>> t = np.arange(0.0, 20.0, 1.0)
    >>> zoom_limit(t, [np.where(t < 5, 1.0, 0.001)], 0.01, 10.0)     # settled: the band
    0.02
    >>> round(zoom_limit(t, [np.full(20, -0.15)], 0.01, 10.0), 4)    # never settles: its data
    0.1725
    """
    peak = 0.0
    for e in errors:
        e = np.asarray(e, float)
        ts = settling_time(time, e, tolerance)
        start = zoom_from if ts is None else max(zoom_from, ts)
        late = np.abs(e[np.asarray(time) >= start])
        late = late[np.isfinite(late)]
        if len(late):
            peak = max(peak, float(late.max()))
    return max(2.0 * tolerance, 1.15 * peak)


def errors_figure(data, pairs, zoom_from=None):
    """Fig. 2 as a matplotlib figure: rho_d - rho and phi_d - phi of each follower over
    time, and a zoom from :func:`zoom_start` scaled by :func:`zoom_limit`."""
    plt = _plt()
    t = data["time"]
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.2), sharex="col",
                             gridspec_kw={"width_ratios": (1.6, 1)})
    errors = [formation_errors(data, p) for p in pairs]
    zoom_from = zoom_start(t, zoom_from)
    zoom = t >= zoom_from
    rows = (("rho_d - rho [m]", 0, RHO_TOLERANCE), ("phi_d - phi [rad]", 1, PHI_TOLERANCE))
    for r, (label, j, tol) in enumerate(rows):
        for i, (p, e) in enumerate(zip(pairs, errors)):
            color = _CYCLE[i % len(_CYCLE)]
            axes[r, 0].plot(t, e[j], color=color, lw=1.2, label=p.follower)
            if zoom.any():
                axes[r, 1].plot(t[zoom], e[j][zoom], color=color, lw=1.0, label=p.follower)
        axes[r, 0].set_ylabel(label)
        axes[r, 0].axhline(0.0, color="0.5", lw=0.6)
        ax = axes[r, 1]
        ax.axhspan(-tol, tol, color="tab:green", alpha=0.12)
        if t[0] <= T_REQUIREMENT <= t[-1]:
            for a in axes[r]:
                a.axvline(T_REQUIREMENT, color="tab:green", lw=0.8, ls=":")
        lim = zoom_limit(t, [e[j] for e in errors], tol, zoom_from)
        ax.set_ylim(-lim, lim)
        ax.set_ylabel(label)
        for a in axes[r]:
            a.grid(True, alpha=0.3)
    axes[0, 0].set_title("Formation errors")
    axes[0, 1].set_title(f"Zoom, t >= {zoom_from:g} s")
    if len(pairs) <= MAX_LEGEND:
        # one legend, beside the full curves: in a zoom scaled to its data it hid some
        from matplotlib.patches import Patch
        band = Patch(color="tab:green", alpha=0.12,
                     label=f"zoom: +-{RHO_TOLERANCE:g} m, +-{PHI_TOLERANCE:g} rad "
                           f"(required for t >= {T_REQUIREMENT:g} s)")
        handles = axes[0, 0].get_legend_handles_labels()[0] + [band]
        axes[0, 0].legend(handles=handles, fontsize=8)
    for a in axes[1]:
        a.set_xlabel("time [s]")
    fig.tight_layout()
    return fig


def plot_errors(data, pairs, path, zoom_from=None):
    """Fig. 2 (:func:`errors_figure`) written to *path*."""
    return _save(errors_figure(data, pairs, zoom_from), path)


def log_ticks(low, high):
    """Tick values for a log axis from *low* to *high* whose labels do not crowd: the
    powers of ten, else 1, 2 and 5 times them, else every whole multiple, the first of
    these with two ticks in the range (a narrow range has few).

    >>> log_ticks(2.5e-6, 4e-5)
    [5e-06, 1e-05, 2e-05]
    >>> log_ticks(1.2e-5, 3.5e-5)
    [2e-05, 3e-05]
    >>> log_ticks(1e-9, 1e-2)[:3]
    [1e-09, 1e-08, 1e-07]
    """
    decades = range(math.floor(math.log10(low)), math.ceil(math.log10(high)) + 1)
    ticks = []
    for subs in ((1,), (1, 2, 5), range(1, 10)):
        ticks = [float(f"{m}e{d}") for d in decades for m in subs
                 if low <= float(f"{m}e{d}") <= high]
        if len(ticks) >= 2:
            break
    return ticks


def _save(fig, path):
    fig.savefig(path, dpi=130)
    _plt().close(fig)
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
    """*v* formatted by *spec*; None as "-" in the same width."""
    return format("-", ">" + spec.split(".")[0]) if v is None else format(v, spec)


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


def write_report(out_dir, result, pairs, metrics, echo=print, plot_data=None, figures=True):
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
    figures : bool
        Draw the figures (default; ``formation run --no-figures``: not).

    Returns
    -------
    dict
        The content of summary.json.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = summary_dict(result.summary, metrics)
    write_summary(out, summary)
    if metrics and figures:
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
