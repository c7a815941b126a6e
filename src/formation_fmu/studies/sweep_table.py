"""The histograms of a sweep (``distributions.png``), drawn from its table.

The table itself is written as the runs finish (:mod:`formation_fmu.studies.windows`);
the histograms are counted from it in two passes over its row groups
(:func:`histograms`: the bins' ends, then the counts), so drawing them holds a row group,
whatever the number of runs.
"""
import numpy as np

#: The settling time's column, and the final errors' columns with their colours and labels.
SETTLE = "worst.settling_time"
FINAL = (("worst.final_rho_error", "tab:red", "|rho_d - rho| [m]"),
         ("worst.final_phi_error", "tab:green", "|phi_d - phi| [rad]"))
#: The table's columns the histograms read.
PLOTTED = ["status", SETTLE, *(key for key, _, _ in FINAL)]


def _ok(group, key, ok):
    """The values of *key* of the runs that are ok in one row group (as floats)."""
    return np.asarray(group[key], float)[ok] if ok.any() else np.zeros(0)


def histograms(groups):
    """The histograms' data: ``{"runs", "ok", "settled", SETTLE: (counts, edges) or None,
    <final error>: (counts, edges) or None}``, the counts and edges numpy's histogram
    gives for the whole columns (the settling times of the runs that are ok and settled in
    ``min(30, max(5, n // 3))`` equal bins; each final error's positive values in 24 bins
    of equal ratio from its min to its max).

    *groups*: a callable giving, each time it is called, an iterator over the table's row
    groups (``{column: values}`` of :data:`PLOTTED`); two passes: the number of values and
    their min and max (the bins' ends), then the counts, bin by bin additive."""
    runs = ok_runs = 0
    ends = {key: [0, np.inf, -np.inf] for key in (SETTLE, *(k for k, _, _ in FINAL))}

    def kept(group, key, ok):
        v = _ok(group, key, ok)
        return v[np.isfinite(v)] if key == SETTLE else v[np.isfinite(v) & (v > 0)]
    for g in groups():
        ok = np.asarray(g["status"], object) == "ok"
        runs += len(ok)
        ok_runs += int(ok.sum())
        for key, end in ends.items():
            v = kept(g, key, ok)
            if len(v):
                end[:] = end[0] + len(v), min(end[1], v.min()), max(end[2], v.max())
    bins = {}           # numpy's arguments for each histogram: what matplotlib's hist gave it
    for key, (n, lo, hi) in ends.items():
        if n and key == SETTLE:
            bins[key] = {"bins": min(30, max(5, n // 3)), "range": (lo, hi)}
        elif n:
            bins[key] = {"bins": np.logspace(np.log10(lo), np.log10(hi) + 1e-9, 25)}
    hist = {key: np.histogram(np.zeros(0), **kw) for key, kw in bins.items()}
    if hist:
        for g in groups():
            ok = np.asarray(g["status"], object) == "ok"
            for key, kw in bins.items():
                hist[key][0][:] += np.histogram(kept(g, key, ok), **kw)[0]
    out = {"runs": runs, "ok": ok_runs, "settled": ends[SETTLE][0]}
    out.update({key: hist.get(key) for key in ends})
    return out


def plot_distributions(columns, path, name):
    """Histograms of the worst settling time and of the worst final errors of the runs.

    *columns*: ``{"status": ..., "worst.settling_time": ..., "worst.final_rho_error": ...,
    "worst.final_phi_error": ...}``, one value per run (sequences of equal length; a
    failed run's metrics are not read).  A sweep in which no run finished (every one
    failed) gets the panels with their titles and no bars, and no warning.
    """
    draw_distributions(histograms(lambda: iter([columns])), path, name)


def plot_table(table, path, name):
    """:func:`plot_distributions` of the sweep's table at *table* (``runs.parquet``), read
    a row group at a time (:func:`.windows.row_groups`)."""
    from .windows import row_groups
    draw_distributions(histograms(lambda: row_groups(table, PLOTTED)), path, name)


def draw_distributions(h, path, name):
    """The figure of :func:`histograms`' data *h*, written to *path*."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FixedLocator, LogFormatterSciNotation, MaxNLocator, NullFormatter

    from ..analysis.report import log_ticks

    def bars(ax, counts_edges, **kw):   # the bars hist draws for the values themselves
        counts, edges = counts_edges
        ax.hist(edges[:-1], bins=edges, weights=counts, **kw)
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8))
    if h[SETTLE] is not None:
        bars(a, h[SETTLE], color="tab:blue")
    a.set_xlabel("settling time, last follower (0.01 m, 0.01 rad) [s]")
    a.set_ylabel("runs")
    a.set_title(f"{h['settled']} settled, {h['ok'] - h['settled']} not, "
                f"{h['runs'] - h['ok']} failed")
    drawn = False
    for key, color, label in FINAL:
        if h[key] is not None:
            bars(b, h[key], alpha=0.6, color=color, label=label)
            drawn = True
    if drawn:
        b.set_xscale("log")
        lo, hi = b.get_xlim()
        b.xaxis.set_major_locator(FixedLocator(log_ticks(lo, hi)))    # labels that do not overlap
        b.xaxis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False,
                                                            minor_thresholds=(np.inf, np.inf)))
        b.xaxis.set_minor_formatter(NullFormatter())
        b.legend(fontsize=8)
    else:
        b.text(0.5, 0.5, "no run finished", ha="center", va="center", transform=b.transAxes)
    b.set_xlabel("final error, worst follower")
    for ax in (a, b):
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))      # runs: whole numbers
    fig.suptitle(f"sweep of {name}: {h['runs']} runs")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
