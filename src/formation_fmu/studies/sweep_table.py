"""What a sweep writes of its rows: the table (``runs.parquet``, else ``runs.csv``), read back,
and the histograms (``distributions.png``).

The table never loses a finished row to its own format: rows pyarrow cannot
put in one typed column (a value of another type than the rest of its column)
are written as ``runs.csv`` instead, every value as text, and the reason is
returned for ``sweep.json``.
"""
import csv
from pathlib import Path

import numpy as np


def _write_csv(path, columns, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=columns)
        w.writeheader()
        w.writerows(rows)
    return path


def write_table(rows, out):
    """``runs.parquet`` (pyarrow) or ``runs.csv``: every row, every column (None if missing).

    Returns the path written: ``runs.csv`` also when pyarrow refuses the rows'
    types (see the module; :func:`write_table_with_reason` says why).  An
    OSError (a full disk) is raised.
    """
    path, _ = write_table_with_reason(rows, out)
    return path


def write_table_with_reason(rows, out):
    """:func:`write_table`, and why the table is a CSV file when pyarrow was there (or None)."""
    columns = list(dict.fromkeys(k for r in rows for k in r))
    full = [{k: r.get(k) for k in columns} for r in rows]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return _write_csv(Path(out) / "runs.csv", columns, full), None
    try:
        table = pa.Table.from_pylist(full)
    except (pa.ArrowException, TypeError, ValueError, OverflowError) as exc:
        reason = f"pyarrow refused the rows ({type(exc).__name__}: {exc}); written as CSV"
        return _write_csv(Path(out) / "runs.csv", columns, full), reason.splitlines()[0][:300]
    path = Path(out) / "runs.parquet"
    pq.write_table(table, path)
    return path, None


def read_table(path):
    """The rows of a sweep table (Parquet or CSV) as a list of dicts."""
    path = Path(path)
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq
        return pq.read_table(path).to_pylist()
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_distributions(rows, path, name):
    """Histograms of the worst settling time and of the worst final errors of the runs.

    A sweep in which no run finished (every one failed) gets the panels with
    their titles and no bars, and no warning.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FixedLocator, LogFormatterSciNotation, MaxNLocator, NullFormatter

    from ..analysis.report import log_ticks
    ok = [r for r in rows if r["status"] == "ok"]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.8))
    settle = np.array([r["worst.settling_time"] for r in ok], float)
    done = settle[np.isfinite(settle)]
    if len(done):
        a.hist(done, bins=min(30, max(5, len(done) // 3)), color="tab:blue")
    a.set_xlabel("settling time, last follower (0.01 m, 0.01 rad) [s]")
    a.set_ylabel("runs")
    a.set_title(f"{len(done)} settled, {len(settle) - len(done)} not, "
                f"{len(rows) - len(ok)} failed")
    drawn = False
    for key, color, label in (("worst.final_rho_error", "tab:red", "|rho_d - rho| [m]"),
                              ("worst.final_phi_error", "tab:green", "|phi_d - phi| [rad]")):
        v = np.array([r[key] for r in ok], float)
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
    fig.suptitle(f"sweep of {name}: {len(rows)} runs")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
