"""A sweep of any size in bounded memory: draws window by window, the rows streamed to Parquet.

* :class:`WindowDraws` gives the parameter sets of
  :func:`formation_fmu.studies.draws.draw_runs` -- the same values for the same seed --
  a window at a time: draw_runs draws each key's N values from one generator, the keys
  one after the other; here each key gets a copy of the generator as it stands where
  that key's draws begin (found by drawing the keys before it in chunks and dropping the
  values: numpy's generators give the same stream in chunks as in one call), so a
  window of W runs holds W values per key, whatever N.  Every value is drawn once up
  front in that pass, so a value the key refuses fails the sweep before any run, as
  before.
* :class:`RowsFile` writes the rows to ``runs.parquet`` as they come, in row groups of
  :attr:`RowsFile.group` rows (16,000), with a schema fixed at the start (``run``, the drawn
  keys, the status columns, the metrics; a missing value is null) and the sweep's
  identity in its metadata (scenario, runs, seed, --vary, times: :func:`identity`); on a
  resume it first checks that identity, copies the rows of the earlier file row group by
  row group, and :func:`finished` says which runs they are.  Closing it (also on Ctrl-C
  and SIGTERM) leaves a complete file.  A process killed outright (SIGKILL, power loss)
  leaves no footer: the rows of that invocation are lost (an earlier file of a resume is
  replaced only when the new one is complete).
* :func:`row_groups` reads the table a row group at a time (:attr:`RowsFile.group` rows),
  only the columns asked for: :func:`summary` (the summary table) and the histograms
  (:mod:`.sweep_table`) come from the file in passes over its row groups, not from rows
  or whole columns kept in memory; what grows with the runs is the one float column a
  median needs (8 MB per 10^6 runs).
"""
import copy
import os
from pathlib import Path

import numpy as np

from .draws import SweepError, Vary, check_seed

#: Draws made at a time while the generators' starting points are found.
CHUNK = 4096


def default_varies(data, varies):
    """*varies*, or every follower's ``seed`` when there are none (as draw_runs does)."""
    from .draws import SEED_MAX
    if varies:
        return list(varies)
    n = len(data.get("followers", []))
    if n == 0:
        raise SweepError("--runs alone varies the followers' seeds, and there are none")
    return [Vary(f"followers[{i}].seed", "uniform", (1, SEED_MAX)) for i in range(n)]


class WindowDraws:
    """The draws of ``draw_runs(data, runs, varies, seed)``, taken in order with :meth:`take`."""

    def __init__(self, data, runs, varies, seed):
        self.varies = default_varies(data, varies)
        self.runs = runs
        self.next = 0
        rng = np.random.default_rng(check_seed(seed))
        self._rngs = []
        for v in self.varies:
            self._rngs.append(copy.deepcopy(rng))
            if v.kind == "list":
                v.draw(rng, len(v.args))            # checked; a list draws nothing
                continue
            for start in range(0, runs, CHUNK):     # checked, and the generator moved on
                v.draw(rng, min(CHUNK, runs - start))

    def take(self, n):
        """``(first run, [draw dict])`` of the next *n* runs (fewer at the end)."""
        start = self.next
        n = max(0, min(n, self.runs - start))
        columns = {}
        for v, rng in zip(self.varies, self._rngs):
            if v.kind == "list":
                values = v.draw(rng, len(v.args))
                columns[v.key] = [values[(start + i) % len(values)] for i in range(n)]
            else:
                columns[v.key] = v.draw(rng, n)
        self.next += n
        return start, [{k: columns[k][i] for k in columns} for i in range(n)]


#: The key of the sweep's identity in the table's metadata.
IDENTITY = b"formation.sweep"


def identity(sf, runs, seed, varies, stop_time, t_from):
    """What makes a sweep's runs the same runs (a resume must give the same): a JSON text
    (the scenario's name and a digest of its data, so an edited file is another sweep)."""
    import hashlib
    import json
    content = hashlib.sha256(json.dumps(sf.data, sort_keys=True, default=repr).encode())
    return json.dumps({"scenario": sf.scenario.name, "content": content.hexdigest()[:16],
                       "runs": runs,
                       "seed": seed, "vary": [f"{v.key}={v.kind}{v.args}" for v in varies],
                       "stop_time": stop_time, "t_from": t_from}, sort_keys=True)


def finished(path, runs):
    """A bool array of *runs*: True for the runs the ``runs.parquet`` at *path* holds
    (all False if there is none); a run number outside [0, runs) is a SweepError."""
    done = np.zeros(runs, bool)
    if not Path(path).is_file():
        return done
    for group in row_groups(path, ["run"]):
        held = group["run"].astype(np.int64)
        if len(held) and (held.min() < 0 or held.max() >= runs):
            bad = held.max() if held.max() >= runs else held.min()
            raise SweepError(f"{path}: holds run {int(bad)}, not a run of --runs {runs}")
        done[held] = True
    return done


def earlier(path, ident, names):
    """The ``pyarrow.parquet.ParquetFile`` of the table at *path* to resume (None if there is
    none); a SweepError unless its identity is *ident* and its columns are *names*."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    if not Path(path).is_file():
        return None
    try:
        old = pq.ParquetFile(path)
    except (pa.ArrowException, OSError) as exc:
        raise SweepError(f"{path}: not a sweep's table ({exc})") from None
    was = (old.schema_arrow.metadata or {}).get(IDENTITY, b"").decode()
    if was != ident or old.schema_arrow.names != list(names):
        raise SweepError(f"{path}: the runs of another sweep ({was or 'no sweep'}); --resume "
                         "needs the same scenario, --runs, --seed, --vary, --stop-time and "
                         "--t-from")
    return old


class RowsFile:
    """``runs.parquet`` written row group by row group; ``with`` closes it (a complete file).

    *columns*: ``[(name, pyarrow type)]`` of every row; a row's other keys are refused
    (ValueError), its missing ones null.  *ident*: the sweep's :func:`identity`, kept in
    the file's metadata.  *resume*: copy the rows of the file already at *path* first
    (read row group by row group; a SweepError if its identity or columns are not
    these), then replace it when closed.

    The rows wait as dicts until :attr:`chunk` of them are there, then as Arrow columns
    until :attr:`group` are there, which are written as one row group: the writer keeps
    each row group's description (24 KB for the paper's 28 columns) until the file is
    closed, which in row groups of 1,000 rows grew the client by 24 MB per 10^6 runs; in
    row groups of 16,000 that is 1.5 MB, and what waits is at most a row group's columns
    (about 4 MB) and a chunk of dicts.
    """

    #: rows per row group
    group = 16_000
    #: rows converted from dicts to Arrow columns at a time
    chunk = 1000

    def __init__(self, path, columns, ident="", resume=False):
        import pyarrow as pa
        import pyarrow.parquet as pq
        self.path = Path(path)
        self.schema = pa.schema(columns, metadata={IDENTITY: ident.encode()})
        self.names = [c[0] for c in columns]
        self.pending = []               # rows as dicts
        self.waiting = []               # Arrow tables of rows not yet written
        self.rows = 0                   # rows written or waiting
        old = earlier(self.path, ident, self.schema.names) if resume else None
        self.tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.part")
        # the strings dictionary-encoded, not the numbers (mostly distinct: the writer's
        # dictionaries of 16,000 of them in each column were 12 MB of its memory)
        self.writer = pq.ParquetWriter(self.tmp, self.schema, use_dictionary=[
            f.name for f in self.schema if f.type == pa.string()])
        if old is not None:
            for i in range(old.num_row_groups):
                self._wait(old.read_row_group(i).cast(self.schema))

    def write(self, row):
        extra = set(row) - set(self.names)
        if extra:
            raise ValueError(f"row with columns the table does not have: {sorted(extra)}")
        self.pending.append(row)
        if len(self.pending) >= min(self.chunk, self.group):
            self._convert()

    def _wait(self, table):
        """Add *table* to the rows waiting; write each full row group of them."""
        import pyarrow as pa
        self.waiting.append(table)
        self.rows += table.num_rows
        while sum(t.num_rows for t in self.waiting) >= self.group:
            t = pa.concat_tables(self.waiting)
            self.writer.write_table(t.slice(0, self.group), row_group_size=self.group)
            self.waiting = [t.slice(self.group)] if t.num_rows > self.group else []

    def _convert(self):
        """The pending rows as Arrow columns, waiting.  A row whose values the column types
        refuse becomes a failed run naming why (every finished run keeps its row)."""
        import pyarrow as pa
        if not self.pending:
            return
        refused = (pa.ArrowException, TypeError, ValueError, OverflowError)

        def table(rows):
            return pa.Table.from_pylist([{k: r.get(k) for k in self.names} for r in rows],
                                        schema=self.schema)
        try:
            t = table(self.pending)
        except refused:
            parts = []
            for r in self.pending:
                try:
                    parts.append(table([r]))
                except refused as exc:
                    parts.append(table([{"run": r.get("run"), "status": "failed",
                                         "error": f"the table refused this run's values "
                                                  f"({type(exc).__name__}: {exc})"[:500]}]))
            t = pa.concat_tables(parts)
        self.pending = []
        self._wait(t)

    def flush(self):
        """Write every row given so far (the last row group may be short)."""
        import pyarrow as pa
        self._convert()
        if self.waiting:
            t = pa.concat_tables(self.waiting)
            self.writer.write_table(t, row_group_size=self.group)
            self.waiting = []

    def close(self):
        """Write what is pending, close the file and put it in place."""
        if self.writer is None:
            return
        try:
            self.flush()
        finally:
            self.writer.close()
            self.writer = None
            os.replace(self.tmp, self.path)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def read_rows(path, columns=None):
    """The rows of the table at *path* (``runs.parquet``; or *columns* of it) in run order,
    as dicts; a null is None."""
    import pyarrow.parquet as pq
    if not Path(path).is_file():
        return []
    table = pq.read_table(path, columns=None if columns is None else
                          list(dict.fromkeys(["run", *columns])))
    table = table.sort_by("run")
    if columns is not None and "run" not in columns:
        table = table.drop(["run"])
    return table.to_pylist()


def _values(column):
    """One column of a row group as an ndarray: strings as an object array holding each
    distinct string once (a null as None), numbers as floats (a null as NaN)."""
    if column.type == "string":
        enc = column.combine_chunks().dictionary_encode()
        values = np.array(enc.dictionary.to_pylist() + [None], object)
        return values[enc.indices.fill_null(len(enc.dictionary)).to_numpy()]
    return column.to_numpy(zero_copy_only=False).astype(float)


def row_groups(path, names):
    """``{name: ndarray}`` of the columns *names* of the table at *path*, one row group at
    a time (as :func:`_values` gives them): what a pass over the table holds is one row
    group of these columns, whatever the number of runs."""
    import pyarrow.parquet as pq
    with pq.ParquetFile(path) as f:
        for i in range(f.num_row_groups):
            group = f.read_row_group(i, columns=list(names))
            yield {name: _values(group.column(name)) for name in names}


def count_failed(path):
    """The runs of the table at *path* whose status is not ``ok``."""
    return sum(int((g["status"] != "ok").sum()) for g in row_groups(path, ["status"]))


#: The metrics of the summary table (worst over the formation).
SUMMARY = {"settling_time": "s", "final_rho_error": "m", "final_phi_error": "rad",
           "rms_rho_error": "m", "rms_phi_error": "rad", "chattering": "N.m/s"}


def summary(path):
    """The summary table of a sweep from its file: ``{"ok": n, "failed": n, "worst.<m>":
    {"min", "median", "max", "finite"}}`` over the runs with status ok (NaN-free values;
    None when there is none).

    Read in passes over the row groups (:func:`row_groups`): one counts the runs and
    each metric's finite values, then one per metric gathers its finite values into an
    array of that length, whose min, max and median (numpy's, the array partitioned in
    place) are those of the whole column's values."""
    keys = [f"worst.{m}" for m in SUMMARY]
    total = ok_runs = 0
    finite = dict.fromkeys(keys, 0)
    for g in row_groups(path, ["status", *keys]):
        ok = g["status"] == "ok"
        total += len(ok)
        ok_runs += int(ok.sum())
        for key in keys:
            finite[key] += int(np.isfinite(g[key][ok]).sum())
    out = {"ok": ok_runs, "failed": total - ok_runs}
    for key in keys:
        if not finite[key]:
            out[key] = None
            continue
        v, n = np.empty(finite[key]), 0
        for g in row_groups(path, ["status", key]):
            x = g[key][g["status"] == "ok"]
            x = x[np.isfinite(x)]
            v[n:n + len(x)] = x
            n += len(x)
        lo, hi = float(v.min()), float(v.max())
        out[key] = {"min": lo, "median": float(np.median(v, overwrite_input=True)),  # reorders v
                    "max": hi, "finite": n}
    return out


def summary_lines(table):
    """The summary table as Markdown lines (what ``formation sweep`` prints)."""
    lines = [f"{table['ok']} runs ok, {table['failed']} failed; worst follower per run:",
             "| metric | min | median | max | runs |", "|---|---|---|---|---|"]
    for m in SUMMARY:
        s = table[f"worst.{m}"]
        name = f"{m} [{SUMMARY[m]}]"
        lines.append(f"| {name} | - | - | - | 0 |" if s is None else
                     f"| {name} | {s['min']:.4g} | {s['median']:.4g} | {s['max']:.4g} "
                     f"| {s['finite']} |")
    return lines


def table_columns(sf, draw):
    """``[(name, pyarrow type)]`` of a sweep's table: ``run``, the drawn keys (types of the
    values in *draw*), ``status``, ``error``, ``worker``, every metric, ``wall_time``."""
    import pyarrow as pa
    from ..analysis.metrics import run_metric_names
    kinds = {bool: pa.bool_(), int: pa.int64(), float: pa.float64(), str: pa.string()}
    columns = [("run", pa.int64())]
    columns += [(k, kinds.get(type(v), pa.float64())) for k, v in draw.items()]
    columns += [("status", pa.string()), ("error", pa.string()), ("worker", pa.string())]
    columns += [(k, pa.float64()) for k in run_metric_names([f.name for f in sf.followers])]
    columns += [("wall_time", pa.float64())]
    return columns
