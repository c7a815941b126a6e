"""The histograms of a sweep (``distributions.png``), drawn from its table's columns.

The table itself is written as the runs finish (:mod:`formation_fmu.studies.windows`).
"""
import numpy as np


def plot_distributions(columns, path, name):
    """Histograms of the worst settling time and of the worst final errors of the runs.

    *columns*: ``{"status": ..., "worst.settling_time": ..., "worst.final_rho_error": ...,
    "worst.final_phi_error": ...}``, one value per run (sequences of equal length; a
    failed run's metrics are not read).  A sweep in which no run finished (every one
    failed) gets the panels with their titles and no bars, and no warning.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FixedLocator, LogFormatterSciNotation, MaxNLocator, NullFormatter

    from ..analysis.report import log_ticks
    status = np.asarray(columns["status"], object)
    ok = status == "ok"
    total = len(status)

    def metric(key):
        return np.asarray(columns[key], float)[ok] if ok.any() else np.zeros(0)
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8))
    settle = metric("worst.settling_time")
    done = settle[np.isfinite(settle)]
    if len(done):
        a.hist(done, bins=min(30, max(5, len(done) // 3)), color="tab:blue")
    a.set_xlabel("settling time, last follower (0.01 m, 0.01 rad) [s]")
    a.set_ylabel("runs")
    a.set_title(f"{len(done)} settled, {len(settle) - len(done)} not, "
                f"{total - int(ok.sum())} failed")
    drawn = False
    for key, color, label in (("worst.final_rho_error", "tab:red", "|rho_d - rho| [m]"),
                              ("worst.final_phi_error", "tab:green", "|phi_d - phi| [rad]")):
        v = metric(key)
        v = v[np.isfinite(v) & (v > 0)]
        if len(v):
            bins = np.logspace(np.log10(v.min()), np.log10(v.max()) + 1e-9, 25)
            b.hist(v, bins=bins, alpha=0.6, color=color, label=label)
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
    fig.suptitle(f"sweep of {name}: {total} runs")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
