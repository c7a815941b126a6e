"""The sinks of a run's rows: the CSV file, the .npy file, the rows kept in memory.

Each sink gets the rows chunk by chunk (:class:`formation_fmu.cosim.output.Output`)
and knows how many complete rows it holds (``kept``).  A file sink that
cannot write (``OSError``: a full disk, ``RLIMIT_FSIZE``, an I/O error) keeps
every complete row that reached the file (a CSV's complete lines, a .npy
file's whole rows) and cuts the rest of the chunk away before it raises, so a
CSV always ends in a complete line and a .npy file's header counts exactly
the rows that follow it.

``.npy`` (NumPy's format, version 1.0, or 3.0 for names beyond Latin-1): a
header of fixed size, rewritten after every chunk with the number of rows,
then the rows as raw little-endian float64.  Its dtype is structured, one
field per column (``time``, ``component.variable``), so
``numpy.load(path, mmap_mode="r")`` gives the same structured array as
:func:`formation_fmu.cosim.simulate`, mapped from the file.
"""
import collections
import csv
import functools
import importlib
import io
import struct
from pathlib import Path

import numpy as np

#: Output formats (``--format``), also the files' suffixes.
FORMATS = ("csv", "npy")
NPY_MAGIC = b"\x93NUMPY"


def _write_all(f, data):
    """Write every byte of *data* to the raw file *f* (a write may be partial).

    An OSError carries ``written``: how many bytes of *data* reached the file before it.
    """
    view = memoryview(data)
    done = 0
    try:
        while done < len(view):
            done += f.write(view[done:])
    except OSError as exc:
        exc.written = done
        raise


class _FileSink:
    """A file written in chunks; on an OSError cut back to its last complete row."""

    def __init__(self, path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.f = open(self.path, "wb", buffering=0)
        self.kept = 0           # complete rows in the file
        self.end = 0            # its size after them [bytes]
        self.broken = False     # a write failed: nothing more is written

    def _append(self, data, rows):
        """Append *data* (*rows* complete rows) at the end; cut back and raise on an OSError."""
        try:
            _write_all(self.f, data)
        except OSError as exc:
            self.broken = True
            size, complete = self._complete(data, rows, getattr(exc, "written", 0))
            self.end += size
            self.kept += complete
            self._cut_back()
            if exc.filename is None:
                exc.filename = str(self.path)
            raise
        self.end += len(data)
        self.kept += rows

    def _complete(self, data, rows, written):
        """``(bytes, rows)`` of the complete rows in the first *written* bytes of *data*
        (*rows* rows; 0 rows: a header, kept whole or not at all)."""
        return (len(data), rows) if written >= len(data) else (0, 0)

    def _cut_back(self):
        try:
            self.f.truncate(self.end)
            self.f.seek(self.end)
        except OSError:
            pass

    def close(self):
        self.f.close()


class CsvSink(_FileSink):
    """The CSV: a header (quoted where needed, :mod:`csv`), then rows of exact floats.

    Every float is written as Python's ``repr`` writes it (the shortest string
    that reads back to the same float): by the compiled formatter
    (``formation_fmu.cosim._steploop.format_csv``, :func:`compiled_format`)
    when it was built, else with ``repr`` (:func:`format_rows`); the same
    bytes either way.  The compiled formatter releases the GIL, so it formats
    in :data:`FORMATTERS` threads of the sink's own while the run steps on
    (the compiled stepping loop runs without the GIL too): ``write`` hands
    them a copy of the chunk and appends the text of the oldest chunk once
    more than :data:`QUEUED` wait, in order, in the run's thread (so a write
    error is raised where the rows were handed over, or at ``close``).

    Parameters
    ----------
    path : path
    names : list of str
    fmt : callable, optional
        ``fmt(block) -> bytes`` (default: :func:`compiled_format` if built, else
        :func:`format_rows`).
    thread : bool, optional
        Format in threads (default: with the compiled formatter).
    """

    #: Threads that format chunks.
    FORMATTERS = 2
    #: Chunks handed to them that may wait at once (then the oldest is written).
    QUEUED = 3

    def __init__(self, path, names, fmt=None, thread=None):
        super().__init__(path)
        buf = io.StringIO()
        # quoted where needed: an FMU variable may be named "x[1,2]", a component "lead,er"
        csv.writer(buf, lineterminator="\n").writerow(names)
        compiled = compiled_format()
        self.format = fmt or compiled or format_rows
        self._append(buf.getvalue().encode("utf-8"), 0)
        self.pool = None
        self.pending = collections.deque()      # (future text, rows), oldest first
        if thread if thread is not None else (compiled is not None and self.format is compiled):
            from concurrent.futures import ThreadPoolExecutor   # only a CSV run needs it
            self.pool = ThreadPoolExecutor(self.FORMATTERS,
                                           thread_name_prefix=f"csv {self.path.name}")

    def _complete(self, data, rows, written):
        if rows == 0 or written >= len(data):
            return super()._complete(data, rows, written)
        end = data.rfind(b"\n", 0, written) + 1          # a complete line is a complete row
        return end, data.count(b"\n", 0, end)

    def write(self, block):
        """Append *block* (a 2-D float array), flushed to the file (later, with threads)."""
        if not len(block) or self.broken:
            return
        if self.pool is None:
            self._append(self.format(block), len(block))
            return
        self.pending.append((self.pool.submit(self.format, block.copy()), len(block)))
        while len(self.pending) > self.QUEUED:
            self._write_oldest()

    def settle(self):
        """Write every chunk handed over so far (waiting for its formatting)."""
        while self.pending:
            self._write_oldest()

    def _write_oldest(self):
        text, rows = self.pending.popleft()
        if not self.broken:
            self._append(text.result(), rows)

    def close(self):
        """Write the chunks still being formatted, close the file (OSError if a write fails)."""
        try:
            self.settle()
        finally:
            self.pending.clear()
            if self.pool is not None:
                self.pool.shutdown(wait=True, cancel_futures=True)
                self.pool = None
            super().close()


def format_rows(block):
    """*block*'s rows as CSV lines (bytes): every float with ``repr``, ``,`` between, ``\\n`` after."""
    return ("\n".join(",".join(map(repr, r)) for r in block.tolist()) + "\n").encode("ascii")


@functools.cache
def compiled_format():
    """``format(block) -> bytes`` by ``_steploop.format_csv`` (same bytes as :func:`format_rows`),
    or None when the extension was not built; the same function at every call."""
    try:        # a compiled module: no .py file for the layer check to read
        fn = importlib.import_module(f"{__package__}._steploop").format_csv
    except (ImportError, AttributeError):
        return None
    return lambda block: fn(block, block.shape[1])


class NpySink(_FileSink):
    """A .npy file of a structured float64 array, one field per column, growing by chunks."""

    #: Digits reserved for the row count in the header.
    COUNT_DIGITS = 20

    def __init__(self, path, names):
        super().__init__(path)
        self.descr = [(n, np.dtype(np.float64).str) for n in names]
        self.width = len(names)
        probe = self._text(10 ** self.COUNT_DIGITS - 1)
        try:
            probe.encode("latin1")
            self.encoding, version = "latin1", 1
        except UnicodeEncodeError:
            self.encoding, version = "utf8", 3
        raw = probe.encode(self.encoding)
        length_bytes = 2 if version == 1 and len(raw) < 65000 else 4
        if length_bytes == 4 and version == 1:
            version = 2
        self.prefix_len = len(NPY_MAGIC) + 2 + length_bytes
        self.size = -(-(self.prefix_len + len(raw) + 1) // 64) * 64
        self.prefix = NPY_MAGIC + bytes([version, 0]) + struct.pack(
            "<H" if length_bytes == 2 else "<I", self.size - self.prefix_len)
        self._append(self._header(0), 0)

    def _text(self, count):
        return f"{{'descr': {self.descr!r}, 'fortran_order': False, 'shape': ({count},), }}"

    def _header(self, count):
        raw = self._text(count).encode(self.encoding)
        return self.prefix + raw + b" " * (self.size - self.prefix_len - len(raw) - 1) + b"\n"

    def _complete(self, data, rows, written):
        if rows == 0 or written >= len(data):
            return super()._complete(data, rows, written)
        whole = written // (8 * self.width)                # rows of float64, fixed size
        return whole * 8 * self.width, whole

    def write(self, block):
        """Append *block*'s rows and rewrite the header's count."""
        if not len(block):
            return
        self._append(np.ascontiguousarray(block, dtype="<f8").tobytes(), len(block))
        self._count()

    def _count(self):
        self.f.seek(0)
        try:
            _write_all(self.f, self._header(self.kept))
        finally:
            self.f.seek(self.end)

    def _cut_back(self):
        super()._cut_back()
        try:
            self._count()
        except OSError:
            pass


class MemorySink:
    """The rows kept in memory (``keep=True``): the run's result array."""

    path = None

    def __init__(self, names):
        self.names = names
        self.blocks = []
        self.kept = 0

    def write(self, block):
        self.blocks.append(block.copy())
        self.kept += len(block)

    def close(self):
        pass

    def result(self):
        """The rows as a structured array (``time`` and one field per name)."""
        dtype = np.dtype([(n, np.float64) for n in self.names])
        if not self.kept:
            return np.zeros(0, dtype)
        data = np.concatenate(self.blocks) if len(self.blocks) > 1 else self.blocks[0]
        self.blocks = [data]
        return data.view(dtype).reshape(-1)
