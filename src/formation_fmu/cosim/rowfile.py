"""A run's output file read back: its column names, its row count, blocks of chosen columns.

The report of ``formation run`` takes what it needs from the file the run
wrote, block by block (:data:`BLOCK_ROWS` rows at a time), so its memory does
not grow with the run; a run's :class:`~formation_fmu.cosim.RunResult` made
with ``keep=False`` reads its ``data`` back from here.  Both formats of
:mod:`formation_fmu.cosim.sinks`: a CSV (parsed by ``numpy.loadtxt``, which
reads every float the CSV holds back to the same float) and a .npy file
(its header read by ``numpy.load(mmap_mode="r")``, its rows block by block).
:class:`MemoryRows` gives the same blocks from rows a run kept in memory.
"""
import csv
import itertools
from pathlib import Path

import numpy as np

from .sinks import NPY_MAGIC

#: Rows per block when a file is read back.
BLOCK_ROWS = 1 << 15


class MemoryRows:
    """Rows a run kept in memory (a structured float64 array) seen as their :class:`RowFile`:
    the same names, length and :meth:`blocks`, block for block the arrays the file gives
    (its numbers are the kept doubles, written as ``repr`` writes them), so what is
    computed block by block from them is what the file would give, without reading it."""

    def __init__(self, data):
        self.data = data
        self.names = list(data.dtype.names)

    def __len__(self):
        return len(self.data)

    def blocks(self, columns=None, size=BLOCK_ROWS):
        """As :meth:`RowFile.blocks`: structured arrays of *columns*, *size* rows each."""
        columns = list(self.names if columns is None else columns)
        missing = [c for c in columns if c not in self.names]
        if missing:
            raise KeyError(f"the run's rows: no column {missing[0]!r}")
        dtype = np.dtype([(c, np.float64) for c in columns])
        for a in range(0, len(self.data), size):
            part = self.data[a:a + size]
            out = np.empty(len(part), dtype)
            for c in columns:
                out[c] = part[c]
            yield out


class RowFile:
    """The rows of a CSV or .npy output file of the runner.

    Parameters
    ----------
    path : path
        The format is told by the file's first bytes (the .npy magic, else CSV).

    Attributes
    ----------
    path : Path
    format : {"csv", "npy"}
    names : list of str
        ``time`` and the ``component.variable`` columns.
    """

    def __init__(self, path):
        self.path = Path(path)
        with open(self.path, "rb") as f:
            self.format = "npy" if f.read(len(NPY_MAGIC)) == NPY_MAGIC else "csv"
        self._len = None
        if self.format == "npy":
            mapped = np.load(self.path, mmap_mode="r")
            self.names = list(mapped.dtype.names or ())
            self._len, self._offset, self._record = len(mapped), mapped.offset, mapped.dtype
            del mapped
        else:
            with open(self.path, newline="") as f:
                self.names = next(csv.reader(iter(f.readline, "")), [])
                self._offset = f.tell()

    def __len__(self):
        if self._len is None:           # a CSV: count its lines once
            n = 0
            with open(self.path, "rb") as f:
                f.seek(self._offset)
                for piece in iter(lambda: f.read(1 << 20), b""):
                    n += piece.count(b"\n")
            self._len = n
        return self._len

    def _dtype(self, columns):
        return np.dtype([(c, np.float64) for c in columns])

    def blocks(self, columns=None, size=BLOCK_ROWS):
        """The rows in blocks of *size*: structured arrays of the fields *columns* (default all).

        Raises
        ------
        KeyError
            a column the file does not have.
        """
        columns = list(self.names if columns is None else columns)
        missing = [c for c in columns if c not in self.names]
        if missing:
            raise KeyError(f"{self.path}: no column {missing[0]!r}")
        dtype = self._dtype(columns)
        if self.format == "npy":           # read, not mapped: the pages do not stay resident
            with open(self.path, "rb") as f:
                f.seek(self._offset)
                for a in range(0, self._len, size):
                    part = np.fromfile(f, self._record, count=min(size, self._len - a))
                    out = np.empty(len(part), dtype)
                    for c in columns:
                        out[c] = part[c]
                    yield out
            return
        idx = [self.names.index(c) for c in columns]
        with open(self.path, newline="") as f:
            f.seek(self._offset)
            while True:
                lines = list(itertools.islice(f, size))
                if not lines:
                    return
                table = np.loadtxt(lines, delimiter=",", usecols=idx, ndmin=2, dtype=np.float64)
                yield np.ascontiguousarray(table).view(dtype).reshape(-1)

    def read(self, columns=None):
        """Every row of *columns* (default all) as one structured array in memory."""
        parts = list(self.blocks(columns))
        if not parts:
            return np.zeros(0, self._dtype(self.names if columns is None else columns))
        return np.concatenate(parts) if len(parts) > 1 else parts[0]
