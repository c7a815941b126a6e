"""Where the rows go: a fixed-size chunk buffer (:class:`Rows`) handed to the sinks (:class:`Output`).

A row is the time and every recorded variable (as float) at one recorded
communication point.  :class:`Rows` holds one chunk of rows (the stepping
loops, Python and compiled, fill it; the run calls them a chunk at a time),
so a run's memory does not grow with its length.  After each chunk
:class:`Output` hands the new rows to every sink
(:mod:`formation_fmu.cosim.sinks`: the CSV file, the .npy file, the rows in
memory when the caller keeps them) and the buffer starts over.  A sink
that cannot write (a full disk, a file size limit) keeps every complete row
that reached it (the rest of the chunk cut away) and the run stops with :class:`OutputError`; the other sinks
go on receiving the rows until the end.

A run may add columns of its own to every row (``columns``, e.g. the robot
link's: :class:`formation_fmu.hil.netlink.controller.Link`): an object with

``names``
    the extra columns' names, after the recorded variables;
``open(capacity)``
    called once before the run: at most *capacity* rows are ever waiting to
    be handed over (the row buffer's size);
``fill(block, row)``
    called once per row when the rows are handed to the sinks: *block* is the
    ``(m, len(names))`` float64 part of rows ``row .. row + m - 1`` of the run
    (0 the start time), to be written in place.

The rows then go to every sink with those columns; without ``columns``
nothing of this runs and the rows are handed over as they are.
"""
import sys

import numpy as np

from .errors import OutputError
from .instances import TYPES

#: Rows per chunk: the buffer holds a chunk and the row at the start time.
CHUNK_ROWS = 1000


def row_count(sim):
    """The rows a run of *sim* (a planned Simulation) records: ``t0``, every ``every``-th step
    and the last one."""
    return sim.n // sim.every + 1 + (1 if sim.n % sim.every else 0)


class Rows:
    """One chunk of result rows, and how a row is taken from the exchange's buffers.

    Parameters
    ----------
    sim : formation_fmu.cosim.Simulation
        ``recorded``, ``slot``, ``counts``, ``n`` and ``every`` are used.
    capacity : int
        Rows the buffer holds (a chunk of :data:`CHUNK_ROWS` and the first row).

    Attributes
    ----------
    data : numpy.ndarray
        ``(capacity, columns)`` float64, C order; rows ``0 .. row - 1`` are filled.
    row : int
        Rows in the buffer.
    done : int
        Rows of the buffer already handed to the sinks.
    total : int
        Rows handed over from earlier chunks.
    count : int
        Rows of the whole run.
    """

    def __init__(self, sim, capacity=CHUNK_ROWS + 1):
        self.names = ["time"] + [f"{c}.{v}" for c, v in sim.recorded]
        self.count = row_count(sim)
        self.data = np.zeros((min(capacity, self.count), len(self.names)))
        self.row = self.done = self.total = 0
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

    @property
    def recorded(self):
        """Rows recorded so far in the run."""
        return self.total + self.row

    @property
    def pending(self):
        """Rows in the buffer not handed to the sinks yet."""
        return self.row - self.done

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


class Output:
    """The sinks of a run's rows, fed from its :class:`Rows` buffer.

    Parameters
    ----------
    rows : Rows
    sinks : list
        Objects with ``path``, ``kept`` (complete rows written), ``write(block)``
        (a 2-D float array; raises OSError after cutting the file back to
        ``kept`` rows) and ``close()`` (:mod:`formation_fmu.cosim.sinks`).

    columns : object, optional
        The run's extra columns (module documentation), filled in a buffer of
        the buffer's size that is handed to the sinks instead of the rows.
    """

    def __init__(self, rows, sinks, columns=None):
        self.rows, self.sinks = rows, list(sinks)
        self.failed = set()
        self.error = None
        self.columns = columns
        self.wide = None
        if columns is not None:
            capacity, width = rows.data.shape
            columns.open(capacity)
            self.wide = np.full((capacity, width + len(columns.names)), np.nan)

    @property
    def files(self):
        """Whether any sink writes a file."""
        return any(s.path is not None for s in self.sinks)

    def flush(self, limit=None, settle=False):
        """Hand the pending rows (at most *limit*) to every sink; a full buffer starts over.

        *settle*: also wait until every sink has its rows in its file (a CSV
        sink's formatting threads done), as a paced run's wait wants.

        Raises
        ------
        OutputError
            the first time a sink fails (the others still got the rows).
        """
        rows = self.rows
        end = rows.row if limit is None else min(rows.row, rows.done + limit)
        error = None
        if end > rows.done:
            block = rows.data[rows.done:end]
            if self.columns is not None:
                wide = self.wide[:end - rows.done]
                width = block.shape[1]
                wide[:, :width] = block
                self.columns.fill(wide[:, width:], rows.total + rows.done)
                block = wide
            for i, sink in enumerate(self.sinks):
                if i in self.failed:
                    continue
                try:
                    sink.write(block)
                    if settle and hasattr(sink, "settle"):
                        sink.settle()
                except OSError as exc:
                    self.failed.add(i)
                    error = OutputError(sink.path, exc, rows.total + end, sink.kept)
            rows.done = end
        if rows.done == rows.row:
            rows.total += rows.row
            rows.row = rows.done = 0
        if error is not None and self.error is None:
            self.error = error
            raise error

    def close(self):
        """Close every sink (a sink's error on closing is the run's OutputError, if the first)."""
        for i, sink in enumerate(self.sinks):
            try:
                sink.close()
            except OSError as exc:
                if i not in self.failed and self.error is None:
                    self.error = OutputError(sink.path, exc, self.rows.recorded, sink.kept)


def progress_bar(progress, total, desc):
    """A tqdm bar on stderr, or None; *progress* None: only when stderr is a terminal."""
    show = progress if progress is not None else sys.stderr.isatty()
    if not show:
        return None
    from tqdm import tqdm
    return tqdm(total=total, unit="step", desc=desc, leave=False, file=sys.stderr,
                mininterval=0.25)
