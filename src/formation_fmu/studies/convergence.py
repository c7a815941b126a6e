"""Convergence of the co-simulated closed loop in the communication step h.

The paper's system (:data:`formation_fmu.scenarios.shipped.PAPER`) is run by the
reference model (:mod:`formation_fmu.external.reference`, the same semantics as the
Jacobi co-simulation) with h = 10, 5, 2, 1 and 0.5 ms, the disturbance on
(or off), and every run is compared with the finest at the points of the
coarsest grid (every 10 ms).

The disturbance belongs to the plant: a function of time, piecewise constant
on the RobotPlant's sample period h_d = 1 ms, drawn from (seed, sample index),
and every communication step is split at the sample boundaries inside it.  So
every run sees the same disturbance signal and the runs approximate one
problem, with the disturbance on as in the paper.  (Before, one sample was
drawn per communication step: the signal depended on h and the study had to
turn it off.)

Measured errors, the maximum over both followers:

``pos``     max over t of the position difference |p_f(t) - p_f,ref(t)| [m]
``theta``   max over t of |theta_f - theta_f,ref| [rad]
``v``       max over t of |v_f - v_f,ref| [m/s]
``rho20``   |rho - rho_ref| at the stop time (20 s), rho from the poses [m]
``phi20``   |phi - phi_ref| at the stop time [rad]

The observed order between two consecutive steps h1 > h2 is
``p = log(e(h1) / e(h2)) / log(h1 / h2)`` (``log(e(2h)/e(h))/log 2`` for a
halving).  Because the "exact" solution is itself a run with h_f = 0.5 ms,
``e(h) ~ C (h^p - h_f^p)`` rather than ``C h^p``, which inflates ``p`` for the
pairs close to h_f; ``p*`` solves ``e(h1)/e(h2) = (h1^p - h_f^p)/(h2^p - h_f^p)``
for p and removes that bias.
"""
import csv
import math
from pathlib import Path

import numpy as np

from ..core import formation
from ..external.reference import reference_paper

#: Communication steps of the study [s], coarsest first; the last is the "exact" run.
STEPS = (10e-3, 5e-3, 2e-3, 1e-3, 0.5e-3)
#: The followers of the paper's system.
FOLLOWERS = ("follower1", "follower2")
#: Metric name, description, unit.
METRICS = (
    ("pos", "max_t |p_f - p_f,ref|", "m"),
    ("theta", "max_t |theta_f - theta_f,ref|", "rad"),
    ("v", "max_t |v_f - v_f,ref|", "m/s"),
    ("rho20", "|rho - rho_ref| at t_end", "m"),
    ("phi20", "|phi - phi_ref| at t_end", "rad"),
)


def run_all(steps=STEPS, stop_time=20.0, simulate=None, disturbance=True):
    """Run the paper's system once per communication step.

    Parameters
    ----------
    steps : sequence of float
        Communication steps [s].
    stop_time : float
        [s].
    simulate : callable, optional
        ``simulate(step_size, stop_time) -> structured array``; default the
        reference model.
    disturbance : bool
        The paper's disturbance on (default) or off (default *simulate* only).

    Returns
    -------
    dict of float to numpy.ndarray
    """
    if simulate is None:
        def simulate(h, stop):
            return reference_paper(h, stop, disturbance=disturbance)
    return {h: simulate(h, stop_time) for h in steps}


def _on_grid(result, h, sample_step):
    stride = round(sample_step / h)
    if stride < 1 or abs(stride * h - sample_step) > 1e-9 * sample_step:
        raise ValueError(f"sample step {sample_step!r} s is not a multiple of h = {h!r} s")
    return result[::stride]


def _measures(row):
    return [formation.formation_measures(row["leader.x"], row["leader.y"], row["leader.theta"],
                                         row[f"{f}.x"], row[f"{f}.y"]) for f in FOLLOWERS]


def errors(a, b):
    """The metrics of :data:`METRICS` between two results sampled on the same times."""
    if len(a) != len(b) or np.max(np.abs(a["time"] - b["time"])) > 1e-9:
        raise ValueError("the results are not sampled at the same times")
    out = {"pos": 0.0, "theta": 0.0, "v": 0.0}
    for f in FOLLOWERS:
        out["pos"] = max(out["pos"], float(np.max(np.hypot(a[f"{f}.x"] - b[f"{f}.x"],
                                                            a[f"{f}.y"] - b[f"{f}.y"]))))
        out["theta"] = max(out["theta"], float(np.max(np.abs(a[f"{f}.theta"] - b[f"{f}.theta"]))))
        out["v"] = max(out["v"], float(np.max(np.abs(a[f"{f}.v"] - b[f"{f}.v"]))))
    ma, mb = _measures(a[-1]), _measures(b[-1])
    out["rho20"] = max(abs(x[0] - y[0]) for x, y in zip(ma, mb))
    out["phi20"] = max(abs(x[1] - y[1]) for x, y in zip(ma, mb))
    return out


def observed_order(h1, h2, e1, e2):
    """``log(e1/e2) / log(h1/h2)``; NaN if an error is zero."""
    if e1 <= 0.0 or e2 <= 0.0:
        return math.nan
    return math.log(e1 / e2) / math.log(h1 / h2)


def corrected_order(h1, h2, hf, e1, e2):
    """p with ``e1/e2 = (h1^p - hf^p) / (h2^p - hf^p)`` (errors against a run at hf).

    The right-hand side grows monotonically from ``log(h1/hf)/log(h2/hf)``
    (p -> 0) without bound; NaN if ``e1/e2`` is below that limit or an error is 0.
    """
    from scipy.optimize import brentq
    if e1 <= 0.0 or e2 <= 0.0:
        return math.nan
    ratio = e1 / e2

    def g(p):
        return math.log((h1 ** p - hf ** p) / (h2 ** p - hf ** p)) - math.log(ratio)

    lo, hi = 1e-6, 20.0
    if g(lo) >= 0.0 or g(hi) <= 0.0:
        return math.nan
    return brentq(g, lo, hi, xtol=1e-10)


def fitted_order(h, e, hf):
    """Least-squares fit of ``log e = log C + log(h^p - hf^p)`` over all steps.

    Parameters
    ----------
    h, e : sequence of float
        Steps [s] (all > hf) and errors against the run at *hf*.
    hf : float
        Step of the "exact" run [s].

    Returns
    -------
    (p, C, spread)
        Order, constant and the largest ``|log(e / fit)|`` (0.1 means the
        points lie within about 10 % of the fitted curve); NaN if an error is 0.
    """
    from scipy.optimize import minimize_scalar
    h, e = np.asarray(h, float), np.asarray(e, float)
    if np.any(e <= 0.0) or len(h) < 2:
        return math.nan, math.nan, math.nan
    le = np.log(e)

    def resid(p):
        lg = np.log(h ** p - hf ** p)
        return le - lg - np.mean(le - lg)

    best = minimize_scalar(lambda p: float(np.sum(resid(p) ** 2)), bounds=(0.05, 6.0),
                           method="bounded", options={"xatol": 1e-8})
    p = float(best.x)
    c = float(np.exp(np.mean(le - np.log(h ** p - hf ** p))))
    return p, c, float(np.max(np.abs(resid(p))))


def table(runs, sample_step=None):
    """Errors of every run against the finest, and the observed orders.

    Parameters
    ----------
    runs : dict of float to numpy.ndarray
        Results by communication step, as from :func:`run_all`.
    sample_step : float, optional
        Spacing of the common time points [s]; default the coarsest step.

    Returns
    -------
    numpy.ndarray
        Structured array, one row per step except the finest, coarsest first:
        ``h`` [s] and for each metric m of :data:`METRICS` ``e_m``, ``p_m``
        (order against the previous, coarser row; NaN on the first) and
        ``pstar_m`` (the same, corrected for the finest run's own error).
    """
    steps = sorted(runs, reverse=True)
    hf = steps[-1]
    sample_step = steps[0] if sample_step is None else sample_step
    ref = _on_grid(runs[hf], hf, sample_step)
    names = [m for m, _, _ in METRICS]
    dtype = [("h", "f8")] + [(f"{k}_{m}", "f8") for m in names for k in ("e", "p", "pstar")]
    out = np.full(len(steps) - 1, np.nan, dtype=dtype)
    for i, h in enumerate(steps[:-1]):
        e = errors(_on_grid(runs[h], h, sample_step), ref)
        out["h"][i] = h
        for m in names:
            out[f"e_{m}"][i] = e[m]
            if i > 0:
                h1, e1 = out["h"][i - 1], out[f"e_{m}"][i - 1]
                out[f"p_{m}"][i] = observed_order(h1, h, e1, e[m])
                out[f"pstar_{m}"][i] = corrected_order(h1, h, hf, e1, e[m])
    return out


def _fmt(x, digits=3):
    return "" if not math.isfinite(x) else f"{x:.{digits}e}"


def _fmt_p(x):
    return "" if not math.isfinite(x) else f"{x:.2f}"


def markdown(tab, finest):
    """The table as Markdown: one column group (e, p, p*) per metric."""
    head = ["h [ms]"]
    for m, _, unit in METRICS:
        head += [f"e_{m} [{unit}]", "p", "p*"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in tab:
        cells = [f"{row['h'] * 1e3:g}"]
        for m, _, _ in METRICS:
            cells += [_fmt(row[f"e_{m}"]), _fmt_p(row[f"p_{m}"]), _fmt_p(row[f"pstar_{m}"])]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    fits = []
    for m, _, _ in METRICS:
        p, c, spread = fitted_order(tab["h"], tab[f"e_{m}"], finest)
        fits.append(f"{m}: p = {_fmt_p(p) or 'n/a'} (points within "
                    f"{_fmt_p(100 * (math.exp(spread) - 1)) if math.isfinite(spread) else 'n/a'} %)")
    lines.append("Order fitted over all steps, e = C (h^p - h_f^p): " + "; ".join(fits) + ".")
    lines.append("")
    lines.append(f"Errors against the run with h = {finest * 1e3:g} ms; "
                 + "; ".join(f"e_{m}: {d}" for m, d, _ in METRICS) + ".")
    return "\n".join(lines) + "\n"


def write_csv(tab, path):
    """Write the table to *path* (``h_s`` then ``e_m, p_m, pstar_m`` per metric)."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["h_s"] + [n for n in tab.dtype.names[1:]])
        for row in tab:
            w.writerow([repr(float(row["h"]))] + [repr(float(row[n])) for n in tab.dtype.names[1:]])


def plot(tab, finest, path, disturbance=True):
    """Log-log plot of every metric against h, with a slope-1 guide."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    h_ms = tab["h"] * 1e3
    fig, ax = plt.subplots(figsize=(7.0, 6.0))
    markers = "osd^v"
    for (m, desc, unit), mk in zip(METRICS, markers):
        ax.loglog(h_ms, tab[f"e_{m}"], marker=mk, label=f"{desc} [{unit}]")
    guide = tab["e_pos"][0] * (tab["h"] - finest) / (tab["h"][0] - finest)
    ax.loglog(h_ms, guide, "k--", lw=1, label="C (h - h_f), order 1")
    ax.loglog(h_ms, tab["e_pos"][0] * tab["h"] / tab["h"][0], "k:", lw=1, label="C h, order 1")
    ax.set_xticks(h_ms, [f"{x:g}" for x in h_ms])
    ax.minorticks_off()
    ax.set_xlabel("communication step h [ms]")
    ax.set_ylabel(f"error against h_f = {finest * 1e3:g} ms")
    ax.set_title(f"Paper scenario, disturbance {'on' if disturbance else 'off'}, "
                 "reference model")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def study(out, steps=STEPS, stop_time=20.0, echo=print, disturbance=True):
    """Run the study and write ``convergence.csv``, ``convergence.md`` and ``convergence.png``.

    Parameters
    ----------
    out : path
        Output folder (created).
    steps : sequence of float
        Communication steps [s]; the smallest is the "exact" run.
    stop_time : float
        [s].
    echo : callable or None
        Progress messages.
    disturbance : bool
        The paper's disturbance on (default) or off.

    Returns
    -------
    numpy.ndarray
        The table of :func:`table`.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    runs = {}
    for h in sorted(steps, reverse=True):
        if echo:
            echo(f"reference model, h = {h * 1e3:g} ms, 0..{stop_time:g} s, disturbance "
                 f"{'on' if disturbance else 'off'}")
        runs.update(run_all((h,), stop_time, disturbance=disturbance))
    tab = table(runs)
    finest = min(steps)
    write_csv(tab, out / "convergence.csv")
    (out / "convergence.md").write_text(markdown(tab, finest))
    plot(tab, finest, out / "convergence.png", disturbance)
    if echo:
        echo(markdown(tab, finest))
        for name in ("convergence.csv", "convergence.md", "convergence.png"):
            echo(f"wrote {out / name}")
    return tab
