"""Where the rows go: the result array in memory (:class:`Rows`), the CSV file, the progress bar.

A row is the time and every recorded variable (as float) at one recorded
communication point.  :class:`Rows` preallocates every row of the run and
records from the exchange's output buffers; :class:`CsvWriter` appends rows
to the CSV file as the run goes (the runner writes a chunk at a time and at
the end, also after a failure).
"""
import csv
import sys
from pathlib import Path

import numpy as np

from .fmus import TYPES


class Rows:
    """The result rows of a run, preallocated, and how a row is taken from the buffers.

    Parameters
    ----------
    sim : formation_fmu.cosim.Simulation
        ``recorded``, ``slot``, ``counts``, ``n`` and ``every`` are used.
    """

    def __init__(self, sim):
        self.names = ["time"] + [f"{c}.{v}" for c, v in sim.recorded]
        count = sim.n // sim.every + 1 + (1 if sim.n % sim.every else 0)
        self.data = np.zeros((count, len(self.names)))
        self.row = 0
        # per type: (columns of the row, indices into that type's output buffer)
        self.rec = {}
        for kind in TYPES:
            cols = [1 + i for i, key in enumerate(sim.recorded) if sim.slot[key][0] == kind]
            idx = [sim.slot[key][1] for key in sim.recorded if sim.slot[key][0] == kind]
            if cols:
                self.rec[kind] = (np.array(cols, np.intp), np.array(idx, np.intp))
        # fast path: every recorded variable is Real and the Real buffer is exactly the row
        real_idx = self.rec.get("Real", (None, np.array([], np.intp)))[1]
        self.row_is_out = (list(self.rec) in (["Real"], []) and len(real_idx) == sim.counts["Real"]
                           and np.array_equal(real_idx, np.arange(sim.counts["Real"])))
        self.out = None

    def attach(self, out):
        """Record from *out*, the exchange's output buffers (``{type: ndarray}``)."""
        self.out = out

    def record(self, t):
        """Append the row at time *t* [s]."""
        r = self.data[self.row]
        r[0] = t
        if self.row_is_out:
            r[1:] = self.out["Real"][:len(r) - 1]
        else:
            for kind, (cols, idx) in self.rec.items():
                r[cols] = self.out[kind][idx]
        self.row += 1

    def result(self):
        """The rows recorded so far as a structured array (``time`` and one field per name)."""
        data = self.data[:self.row].copy()
        dtype = np.dtype([(n, np.float64) for n in self.names])
        return data.view(dtype).reshape(-1) if data.size else np.zeros(0, dtype)


class CsvWriter:
    """CSV written as the run goes: header, then chunks of rows, flushed after each.

    The header is written with :mod:`csv` (a name holding ``,``, ``"`` or a line
    break is quoted), the rows as plain numbers.
    """

    def __init__(self, path, names):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(self.path, "w", newline="")
        # quoted where needed: an FMU variable may be named "x[1,2]", a component "lead,er"
        csv.writer(self.f, lineterminator="\n").writerow(names)
        self.written = 0

    def write(self, rows):
        """Append *rows* (a 2-D float array); every float written with ``repr`` (exact)."""
        if len(rows):
            self.f.write("\n".join(",".join(map(repr, r)) for r in rows.tolist()) + "\n")
            self.f.flush()
        self.written += len(rows)

    def catch_up(self, rows):
        """Write every row of *rows* (:class:`Rows`) not written yet."""
        self.write(rows.data[self.written:rows.row])

    def close(self):
        self.f.close()


def progress_bar(progress, total, desc):
    """A tqdm bar on stderr, or None; *progress* None: only when stderr is a terminal."""
    show = progress if progress is not None else sys.stderr.isatty()
    if not show:
        return None
    from tqdm import tqdm
    return tqdm(total=total, unit="step", desc=desc, leave=False, file=sys.stderr,
                mininterval=0.25)
