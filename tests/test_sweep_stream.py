"""A sweep in bounded memory (issue 21): the draws window by window, a bounded number of runs in
flight, the rows streamed to runs.parquet, an interrupted sweep resumed."""
import signal

import pytest

from formation_fmu import cli
from formation_fmu.scenarios.reader import builtin
from formation_fmu.signals import Stop
from formation_fmu.studies import sweep as sweep_module
from formation_fmu.studies.draws import Vary, draw_runs
from formation_fmu.studies.windows import WindowDraws, finished, read_rows

PAPER = builtin("paper")
VARIES = [Vary.parse("followers[0].x0=uniform(-1, 1)"), Vary.parse("controller.p1=list(1.0, 0.5, 2.0)"),
          Vary.parse("followers[1].seed=uniform(1, 1000)"), Vary.parse("controller.k1=normal(1, 0.1)")]


@pytest.mark.parametrize("varies", [[], VARIES])
@pytest.mark.parametrize("runs, take", [(1000, 64), (5001, 1000), (10, 3), (1, 1)])
def test_window_draws_are_draw_runs(varies, runs, take):
    want = draw_runs(PAPER.data, runs, varies, 11)
    draws, got = WindowDraws(PAPER.data, runs, varies, 11), []
    while draws.next < runs:
        first, window = draws.take(take)
        assert first == len(got) and 0 < len(window) <= take
        got += window
    assert got == want
    assert draws.take(5) == (runs, [])
    assert WindowDraws(PAPER.data, runs, varies, 12).take(runs)[1] != want


@pytest.mark.parametrize("window, batch", [(3, None), (8, 4)])
def test_at_most_window_runs_are_in_flight(native_fmus, window, batch):
    """Runs taken from the tasks and not finished: never more than the window, with one run
    per dask task or batches of 4."""
    fmus = {m: p.read_bytes() for m, p in native_fmus.items()}
    taken, seen = [], []

    def tasks():
        for i in range(24):
            taken.append(i)
            yield i, {"data": PAPER.data, "stop_time": 0.01}

    def on_result(row):
        seen.append(len(taken) - (len(seen) + 1))       # submitted and not finished
    rows, interrupted = sweep_module.run_tasks(tasks(), fmus, workers=2, progress=False,
                                               on_result=on_result, window=window, total=24,
                                               keep=False, batch=batch)
    assert not interrupted and rows == {} and len(seen) == 24 and len(taken) == 24
    assert max(seen) <= window - 1 and max(seen) >= 1


def test_dask_keeps_few_sent_messages_in_a_sweep(native_fmus):
    """dask's batched streams (the scheduler's to each worker, which carry the tasks with their
    runs' draws, and the client's to the scheduler) keep at most 16 of their last messages,
    not 1,000 (with 1,000 the scheduler grew by 45 MiB from 10^4 to 10^5 runs): 60 runs in
    tasks of one run each."""
    from dask.distributed import default_client
    fmus = {m: p.read_bytes() for m, p in native_fmus.items()}
    logs = []

    def on_result(row):
        client = default_client()
        streams = [client.scheduler_comm, *client.cluster.scheduler.stream_comms.values()]
        logs.append([(b.recent_message_log.maxlen, len(b.recent_message_log)) for b in streams])
    rows, _ = sweep_module.run_tasks(((i, {"data": PAPER.data, "stop_time": 0.01})
                                      for i in range(60)), fmus, workers=2, progress=False,
                                     on_result=on_result, total=60, keep=False, batch=1)
    assert len(logs) == 60 and all(len(streams) == 3 for streams in logs)
    assert all(most == 16 and n <= 16 for streams in logs for most, n in streams)
    assert max(n for streams in logs for _, n in streams) == 16     # the log is full: bounded


def test_batched_runs_give_the_rows_of_one_run_per_task(native_build, tmp_path, monkeypatch):
    """Several runs per dask task (batches of 7, and sized by the runs' wall time) and one run
    per task: the same table, run by run and bit for bit, a failed run (p1 = -1 refused) a row
    with its error in each."""
    import numpy as np
    options = dict(runs=40, varies=["controller.p1=list(1.0, 0.5, -1.0, 2.0, 0.7)",
                                    "followers[1].seed=uniform(1, 1000)"], seed=4,
                   stop_time=0.05, t_from=0.02, fmu_dir=native_build[0], workers=2,
                   progress=False, echo=None)
    from formation_fmu.studies import sweep_runs
    # sized by wall time: as large as the window allows, however long the runs take here
    monkeypatch.setattr(sweep_runs, "BATCH_SECONDS", 1e9)
    size, sizes = sweep_runs.Batches.size, []             # the runs per task submitted
    monkeypatch.setattr(sweep_runs.Batches, "size",
                        property(lambda self: sizes.append(size.fget(self)) or sizes[-1]))
    tables = {}
    for b in (1, 7, None):
        sizes.clear()
        tables[b] = sweep_module.sweep(PAPER, out_dir=tmp_path / str(b), batch=b, **options).rows
        assert set(sizes) == {b} if b else max(sizes) > 7
    one = tables[1]
    assert [r["run"] for r in one] == list(range(40))
    assert [r["status"] for r in one].count("failed") == 8
    assert all("p1" in r["error"] for r in one if r["status"] == "failed")
    for b in (7, None):
        assert _metrics(tables[b]) == _metrics(one)
        for a, c in zip(tables[b], one):              # the floats' bits too (-0.0, NaN kinds)
            floats = [k for k, v in a.items() if isinstance(v, float) and k != "wall_time"]
            assert np.array_equal(np.array([a[k] for k in floats]).view(np.int64),
                                  np.array([c[k] for k in floats]).view(np.int64))


def test_batches_are_sized_by_the_runs_wall_time():
    """One run per task until a run other than a worker's first has finished, then about
    BATCH_SECONDS of runs, at most MAX_BATCH, window / (2 threads) and, the runs' number
    given, the runs not yet submitted / (2 threads); a given batch whatever the runs take."""
    from formation_fmu.studies.sweep_runs import BATCH_SECONDS, MAX_BATCH, Batches
    sizes = Batches(None, 256, 2)
    assert sizes.size == 1 and not sizes.known
    sizes.seen({"wall_time": 10.0, "worker": "tcp://a"})     # each worker's first: not counted
    sizes.seen({"wall_time": 10.0, "worker": "tcp://b"})
    assert sizes.size == 1 and not sizes.known
    sizes.seen({"wall_time": BATCH_SECONDS / 8, "worker": "tcp://a"})   # (powers of 2: exact)
    sizes.seen({"status": "failed", "worker": ""})           # a lost task's row: no time
    assert sizes.size == 8 and sizes.known
    sizes.seen({"wall_time": 0.0, "worker": "tcp://b"})
    assert sizes.size == 16                                   # the mean: BATCH_SECONDS / 16
    sizes.seen({"wall_time": BATCH_SECONDS / 4, "worker": "tcp://a"})
    assert sizes.size == 8                                    # the mean: BATCH_SECONDS / 8
    assert Batches(None, 10**6, 2).size == 1
    fast = Batches(None, 10**6, 1)
    fast.seen({"wall_time": 1e-7, "worker": ""})
    assert fast.size == MAX_BATCH
    narrow = Batches(None, 8, 2)
    narrow.seen({"wall_time": 1e-7, "worker": ""})
    assert narrow.size == 2
    slow = Batches(None, 256, 2)
    slow.seen({"wall_time": 10 * BATCH_SECONDS, "worker": ""})
    assert slow.size == 1
    ending = Batches(None, 256, 2, total=100)                 # the last batches short
    ending.seen({"wall_time": 1e-7, "worker": ""})
    assert ending.size == 25                                  # 100 left / (2 threads x 2)
    ending.taken(87)
    assert ending.size == 4                                   # 13 left: 4, 4, 4, 1
    ending.taken(13)
    assert ending.size == 1
    fixed = Batches(5, 8, 2, total=6)
    fixed.seen({"wall_time": 1e-7, "worker": ""})
    fixed.taken(6)
    assert fixed.size == 5 and fixed.known


@pytest.mark.parametrize("batch", [0, -2, 1.5, True])
def test_a_batch_that_is_no_whole_number_of_runs_is_refused(native_fmus, batch):
    from formation_fmu.studies.draws import SweepError
    with pytest.raises(SweepError, match=f"batch {batch!r}: need at least one run per task"):
        sweep_module.run_tasks([], {}, workers=1, batch=batch)


def _metrics(rows):
    """The rows without the timing and the worker; NaN as a string (NaN != NaN)."""
    return [{k: ("nan" if v != v else v) for k, v in r.items() if k not in ("wall_time", "worker")}
            for r in rows]


def test_an_interrupted_sweep_keeps_its_rows_and_resumes(native_build, tmp_path, capsys):
    fmu_dir = native_build[0]
    options = dict(runs=14, varies=["controller.p1=uniform(0.5, 1.5)"], seed=5, stop_time=0.05,
                   t_from=0.02, fmu_dir=fmu_dir, workers=2, progress=False, window=4)
    full = sweep_module.sweep(PAPER, out_dir=tmp_path / "full", **options)
    assert full.info["finished"] == 14 and not full.info["interrupted"]

    def stop_after(n):
        count = []

        def on_result(row):
            count.append(row["run"])
            if len(count) == n:
                raise KeyboardInterrupt
        return on_result, count
    on_result, first_runs = stop_after(5)
    cut = sweep_module.sweep(PAPER, out_dir=tmp_path / "cut", on_result=on_result, **options)
    assert cut.info["interrupted"] and cut.info["finished"] == 5
    assert "with --resume" in capsys.readouterr().out
    path = tmp_path / "cut" / "runs.parquet"
    assert set(map(int, finished(path, 14).nonzero()[0])) == set(first_runs)              # every finished row kept
    again = []
    resumed = sweep_module.sweep(PAPER, out_dir=tmp_path / "cut", resume=True,
                                 on_result=lambda row: again.append(row["run"]), **options)
    assert set(again).isdisjoint(first_runs)               # not run again
    assert sorted(again + first_runs) == list(range(14))
    assert resumed.info["resumed"] == 5 and resumed.info["finished"] == 14
    assert _metrics(read_rows(path)) == _metrics(full.rows)
    assert [r["run"] for r in full.rows] == list(range(14))
    nothing = []                                           # complete: nothing to run
    done = sweep_module.sweep(PAPER, out_dir=tmp_path / "cut", resume=True,
                              on_result=nothing.append, **options)
    assert nothing == [] and done.info["finished"] == 14 and not done.info["interrupted"]
    assert _metrics(read_rows(path)) == _metrics(full.rows)


def test_rows_of_a_streamed_sweep_equal_the_fresh_runs(native_build, tmp_path):
    """reuse=True (the workers' instances kept) and reuse=False: the same table."""
    options = dict(runs=6, seed=2, stop_time=0.05, t_from=0.02, fmu_dir=native_build[0],
                   workers=2, progress=False)
    a = sweep_module.sweep(PAPER, out_dir=tmp_path / "a", **options)
    b = sweep_module.sweep(PAPER, out_dir=tmp_path / "b", reuse=False, **options)
    assert _metrics(a.rows) == _metrics(b.rows) and len(a.rows) == 6
    assert all(r["status"] == "ok" for r in a.rows)


def test_resume_refuses_the_table_of_another_sweep(native_build, tmp_path):
    """--resume with another --seed (other draws): one line naming the file, nothing run, the
    table as it was."""
    from formation_fmu.studies.draws import SweepError
    options = dict(runs=3, stop_time=0.02, t_from=0.01, fmu_dir=native_build[0], workers=1,
                   progress=False, out_dir=tmp_path, echo=None)
    sweep_module.sweep(PAPER, seed=1, **options)
    before = (tmp_path / "runs.parquet").read_bytes()
    with pytest.raises(SweepError, match=r"runs.parquet: the runs of another sweep .*--seed"):
        sweep_module.sweep(PAPER, seed=2, resume=True, **options)
    with pytest.raises(SweepError, match=r"the runs of another sweep"):
        sweep_module.sweep(PAPER, seed=1, resume=True, **{**options, "runs": 4})
    assert (tmp_path / "runs.parquet").read_bytes() == before


def test_the_summary_table_is_that_of_the_rows(native_build, tmp_path, capsys):
    """sweep.json's summary (read from runs.parquet row group by row group) against the rows: min,
    median and max of each worst.* metric over the runs that are ok; a failed run left out."""
    import json

    import numpy as np
    res = sweep_module.sweep(PAPER, 5, ["controller.p1=list(1.0, 0.5, -1.0, 2.0, 0.7)"], seed=0,
                             stop_time=0.05, t_from=0.02, fmu_dir=native_build[0], workers=2,
                             progress=False, out_dir=tmp_path)
    table = json.loads((tmp_path / "sweep.json").read_text())["summary"]
    ok = [r for r in res.rows if r["status"] == "ok"]
    assert table["ok"] == len(ok) == 4 and table["failed"] == 1
    for key in ("worst.final_rho_error", "worst.chattering", "worst.rms_phi_error"):
        v = [r[key] for r in ok]
        assert table[key] == {"min": min(v), "median": float(np.median(v)), "max": max(v),
                              "finite": 4}
    out = capsys.readouterr().out
    assert "| final_rho_error [m] |" in out and "4 runs ok, 1 failed" in out


def _table(path, runs, group, rng):
    """A sweep's table of *runs* rows in row groups of *group* (written as a sweep writes
    it, the runs out of order): a tenth failed (no metrics), and among the metrics of the
    others infinite, NaN, null, zero and tiny to large values; returns the rows written."""
    import numpy as np
    import pyarrow as pa

    from formation_fmu.studies.windows import SUMMARY, RowsFile
    keys = [f"worst.{m}" for m in SUMMARY]
    rows = []
    with RowsFile(path, [("run", pa.int64()), ("status", pa.string()), ("error", pa.string())]
                  + [(k, pa.float64()) for k in keys]) as table:
        table.group = group
        for i in rng.permutation(runs):
            row = {"run": int(i), "status": "ok"}
            if rng.random() < 0.1:
                row.update(status="failed", error="x")
            else:
                for k in keys:
                    u = rng.random()
                    row[k] = (np.inf if u < 0.05 else np.nan if u < 0.1 else None if u < 0.12
                              else 0.0 if u < 0.15 else float(np.exp(rng.normal(-8, 3))))
                row[keys[0]] = np.inf if rng.random() < 0.2 else float(rng.uniform(1, 9))
            table.write(row)
            rows.append(row)
    return rows


@pytest.fixture
def row_group_reads(monkeypatch):
    """The tables read from a Parquet file while the test runs: ``[(rows, columns)]``; a
    read of a whole file or column (ParquetFile.read, iter_batches, read_table) fails."""
    import pyarrow.parquet as pq
    reads, read_row_group = [], pq.ParquetFile.read_row_group

    def recorded(self, i, columns=None, **kw):
        t = read_row_group(self, i, columns=columns, **kw)
        reads.append((t.num_rows, tuple(t.column_names)))
        return t

    def whole(*a, **kw):
        raise AssertionError("a whole column read")
    monkeypatch.setattr(pq.ParquetFile, "read_row_group", recorded)
    for name in ("read", "iter_batches"):
        monkeypatch.setattr(pq.ParquetFile, name, whole)
    monkeypatch.setattr(pq, "read_table", whole)
    return reads


@pytest.mark.parametrize("runs", [1, 9, 60, 700])
def test_summary_and_histograms_from_row_groups_are_numpys_over_the_whole_columns(
        tmp_path, runs, monkeypatch, row_group_reads):
    """The summary table and the histograms' bars, computed from runs.parquet a row group of
    7 rows at a time, against numpy over the whole columns of the rows written (the bins as
    the histograms ask for them: equal bins of the settled runs' settling times, 24 bins of
    equal ratio of each final error's positive values); every read one row group of the
    columns needed."""
    import matplotlib.pyplot as plt
    import numpy as np

    from formation_fmu.studies import sweep_table
    from formation_fmu.studies.windows import SUMMARY, summary
    rows = _table(tmp_path / "runs.parquet", runs, 7, np.random.default_rng(runs))
    ok = [r for r in rows if r["status"] == "ok"]

    def column(key):
        v = np.array([np.nan if r[key] is None else r[key] for r in ok], float)
        return v[np.isfinite(v)]
    table = summary(tmp_path / "runs.parquet")
    assert (table["ok"], table["failed"]) == (len(ok), len(rows) - len(ok))
    for m in SUMMARY:
        v = column(f"worst.{m}")
        assert table[f"worst.{m}"] == ({"min": v.min(), "median": np.median(v), "max": v.max(),
                                        "finite": len(v)} if len(v) else None), m
    assert all(n <= 7 and set(c) <= {"status", *(f"worst.{m}" for m in SUMMARY)}
               for n, c in row_group_reads)
    row_group_reads.clear()

    kept, close = [], plt.close
    monkeypatch.setattr(plt, "close", kept.append)          # the figure stays to be read
    sweep_table.plot_table(tmp_path / "runs.parquet", tmp_path / "d.png", "paper")
    assert row_group_reads and all(n <= 7 and set(c) <= set(sweep_table.PLOTTED)
                                   for n, c in row_group_reads)
    fig = kept[-1]
    try:
        settle, final = fig.axes
        expect = []
        v = column("worst.settling_time")
        if len(v):
            expect.append(np.histogram(v, bins=min(30, max(5, len(v) // 3))))
        assert settle.get_title() == (f"{len(v)} settled, {len(ok) - len(v)} not, "
                                      f"{len(rows) - len(ok)} failed")
        for key in ("worst.final_rho_error", "worst.final_phi_error"):
            v = column(key)
            v = v[v > 0]
            if len(v):
                expect.append(np.histogram(v, np.logspace(np.log10(v.min()),
                                                          np.log10(v.max()) + 1e-9, 25)))
        drawn = [(np.array([p.get_height() for p in c]), np.array([p.get_x() for p in c]))
                 for ax in fig.axes for c in ax.containers]
        assert len(drawn) == len(expect)
        for (heights, xs), (counts, edges) in zip(drawn, expect):
            assert heights.tolist() == counts.tolist() and np.allclose(xs, edges[:-1])
    finally:
        close(fig)


def test_rows_wait_at_most_a_row_group_and_are_written_in_whole_row_groups(tmp_path):
    """RowsFile with row groups of 10 rows converted 3 at a time: while 25 rows are written
    (resumed from a file of 7 in row groups of 2), at most 2 wait as dicts and at most 9 as
    Arrow columns; the file holds row groups of 10, 10 and 5 rows (the last one short), the
    rows in the order given."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from formation_fmu.studies.windows import RowsFile, read_rows
    columns = [("run", pa.int64()), ("status", pa.string()), ("x", pa.float64())]
    path = tmp_path / "runs.parquet"
    with RowsFile(path, columns, "same sweep") as table:
        table.group = 2
        for i in range(7):
            table.write({"run": i, "status": "ok", "x": i / 2})
    with RowsFile(path, columns, "same sweep", resume=True) as table:
        table.group, table.chunk = 10, 3
        for i in range(7, 25):
            table.write({"run": i, "status": "ok", "x": i / 2})
            assert len(table.pending) <= 2 and sum(t.num_rows for t in table.waiting) <= 9
    f = pq.ParquetFile(path)
    assert [f.metadata.row_group(i).num_rows for i in range(f.num_row_groups)] == [10, 10, 5]
    assert [r["x"] for r in read_rows(path)] == [i / 2 for i in range(25)]
    assert pq.read_table(path).column("run").to_pylist() == list(range(25))


def test_a_pass_over_the_table_holds_one_row_group(tmp_path, row_group_reads):
    """The end of a sweep of 2,000 runs in row groups of 10 reads 200 row groups of at most
    10 rows each pass (one counting pass and one per metric for the summary; two for the
    histograms), whatever the number of runs."""
    import numpy as np

    from formation_fmu.studies import sweep_table
    from formation_fmu.studies.windows import SUMMARY, summary
    _table(tmp_path / "runs.parquet", 2000, 10, np.random.default_rng(0))
    summary(tmp_path / "runs.parquet")
    sweep_table.plot_table(tmp_path / "runs.parquet", tmp_path / "d.png", "paper")
    assert len(row_group_reads) == 200 * (1 + len(SUMMARY) + 2)
    assert max(n for n, _ in row_group_reads) == 10


@pytest.mark.parametrize("stop, code, text", [
    (lambda: KeyboardInterrupt(), 130, "interrupted: "),
    (lambda: Stop(signal.SIGTERM), 143, "interrupted by SIGTERM: "),
])
def test_an_interrupted_sweep_command_exits_with_its_signal_in_one_line(
        native_build, tmp_path, capsys, monkeypatch, stop, code, text):
    """formation sweep stopped after 3 runs: every finished row kept, the one line of the
    error model on stderr naming the file and --resume, and the shell's code of the signal."""
    real = sweep_module.sweep

    def stopping(*args, **kwargs):
        count = []

        def on_result(row):
            count.append(row)
            if len(count) == 3:
                raise stop()
        return real(*args, on_result=on_result, fmu_dir=native_build[0], window=2, **kwargs)
    monkeypatch.setattr(sweep_module, "sweep", stopping)
    out = tmp_path / "out"
    assert cli.main(["sweep", "paper", "--runs", "8", "--stop-time", "0.05", "--t-from", "0.02",
                     "--workers", "2", "--no-progress", "--out", str(out)]) == code
    err = capsys.readouterr().err.splitlines()
    assert err == [f"formation sweep: {text}3 of 8 runs finished and kept in "
                   f"{out / 'runs.parquet'} (--resume runs the others)"]
    assert int(finished(out / "runs.parquet", 8).sum()) == 3


def test_a_sweep_with_failed_runs_exits_1_counting_them(native_build, tmp_path, capsys,
                                                        monkeypatch):
    real = sweep_module.sweep
    monkeypatch.setattr(sweep_module, "sweep",
                        lambda *a, **k: real(*a, fmu_dir=native_build[0], **k))
    out = tmp_path / "out"
    code = cli.main(["sweep", "paper", "--runs", "3", "--stop-time", "0.05", "--t-from", "0.02",
                     "--vary", "plant.m=list(10.0, -1.0, 12.0)", "--workers", "2", "--no-progress",
                     "--out", str(out)])
    err = capsys.readouterr().err.splitlines()
    assert code == 1 and err[-1] == (f"formation sweep: 1 of 3 runs failed (their status and "
                                     f"error in {out / 'runs.parquet'})"), err
