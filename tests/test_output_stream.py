"""The runner's output streamed (issue 9 item 4, issue 12): a chunk buffer, its sinks, the report read back.

* ``keep=False`` keeps no rows in memory: the rows read back from the CSV or the
  .npy file are those of ``keep=True``, bit for bit;
* the .npy file is valid after a complete, a failed and an interrupted run, and
  holds exactly the rows kept;
* the report from results.npy equals the report from results.csv (summary and
  figures, byte for byte), and the block-by-block metrics equal the metrics of
  the whole array;
* figures of a long run are drawn from every k-th row and the last one;
* a run's extra columns (``columns``, the robot link's) are filled once per row as the
  chunk is handed over, after the recorded variables, which stay bit for bit the same.
"""
import json
import os
import signal

import numpy as np
import pytest

from formation_fmu.cosim import Interrupted, SetupError, Simulation, simulate
from formation_fmu.cosim.output import CHUNK_ROWS
from formation_fmu.cosim.rowfile import MemoryRows, RowFile
from formation_fmu.analysis.metrics import (FormationScan, formation_metrics, formation_pairs,
                                   pose_columns, scan_rows)
from formation_fmu.pipeline import jobs
from formation_fmu.pipeline.jobs import run_system
from formation_fmu.ssp.reader import read_system

FORMATS = ["csv", "npy"]


def _bits(a):
    return {n: a[n].view(np.uint64) for n in a.dtype.names}


def assert_same_rows(a, b):
    assert a.dtype.names == b.dtype.names and len(a) == len(b)
    for name, bits in _bits(a).items():
        assert np.array_equal(bits, _bits(b)[name]), name


@pytest.fixture(scope="module")
def native_system(paper_native_ssp):
    return read_system(paper_native_ssp)


@pytest.fixture(scope="module")
def kept(native_system):
    """The paper's system on native FMUs, 0-2.5 s (three chunks), rows kept in memory."""
    return Simulation(native_system, stop_time=2.5).run(progress=False)


@pytest.mark.parametrize("fmt", FORMATS)
def test_rows_read_back_equal_rows_kept(native_system, kept, tmp_path, fmt):
    path = tmp_path / f"r.{fmt}"
    res = Simulation(native_system, stop_time=2.5).run(progress=False, keep=False,
                                                       **{f"{fmt}_path": path})
    assert res.rows is not None and res.rows.format == fmt
    assert len(res.rows) == res.summary.rows == 2501 > 2 * CHUNK_ROWS
    assert res.rows.names == list(kept.data.dtype.names)
    assert_same_rows(res.data, kept.data)        # read back whole, on first use
    blocks = list(res.rows.blocks(["time", "leader.x"], size=999))
    assert [len(b) for b in blocks] == [999, 999, 503]
    assert np.array_equal(np.concatenate(blocks)["leader.x"], kept.data["leader.x"])


def test_npy_file_is_the_structured_array(native_system, kept, tmp_path):
    path = tmp_path / "r.npy"
    data = simulate(native_system, stop_time=2.5, npy_path=path, csv_path=tmp_path / "r.csv",
                    echo=None, progress=False)
    assert_same_rows(data, kept.data)
    assert_same_rows(np.load(path), kept.data)
    mapped = np.load(path, mmap_mode="r")
    assert isinstance(mapped, np.memmap) and mapped.shape == (2501,)
    assert_same_rows(RowFile(tmp_path / "r.csv").read(), kept.data)


def test_keep_false_needs_a_file(native_system):
    with pytest.raises(SetupError, match="keep=False keeps the rows nowhere"):
        Simulation(native_system, stop_time=0.1).run(progress=False, keep=False)


@pytest.mark.parametrize("fmt", FORMATS)
def test_interrupted_run_keeps_valid_file_with_exactly_the_rows_kept(native_system, kept,
                                                                     tmp_path, fmt):
    """SIGINT in the middle of a chunk (from the hook): the file holds every row recorded."""
    path = tmp_path / f"r.{fmt}"

    def hook(step):
        if step.time >= 1.2345:
            os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(Interrupted) as info:
        Simulation(native_system, stop_time=2.5).run(progress=False, keep=False, on_step=hook,
                                                     **{f"{fmt}_path": path})
    rows = info.value.summary.rows
    assert 1235 <= rows < 2501
    back = RowFile(path).read()
    assert len(back) == rows
    assert_same_rows(back, kept.data[:rows])
    if fmt == "npy":
        assert np.load(path).shape == (rows,)
    else:
        assert path.read_bytes().endswith(b"\n")


@pytest.fixture(scope="module")
def reports(native_system, tmp_path_factory):
    """``formation run`` of the paper on native FMUs, 0-13 s, once per format."""
    out = {}
    for fmt in FORMATS:
        d = tmp_path_factory.mktemp(f"report_{fmt}")
        res, summary = run_system(native_system, d, echo=None, progress=False,
                                  output_format=fmt, stop_time=13.0)
        out[fmt] = (d, res, summary)
    return out


@pytest.mark.slow
def test_report_from_npy_equals_report_from_csv(reports):
    (dc, rc, sc), (dn, rn, sn) = reports["csv"], reports["npy"]
    assert (dc / "results.csv").exists() and not (dc / "results.npy").exists()
    assert (dn / "results.npy").exists() and not (dn / "results.csv").exists()
    assert sc["followers"] and sc["followers"] == sn["followers"]
    assert json.loads((dn / "summary.json").read_text())["followers"] == sn["followers"]
    for fig in ("fig1_trajectories.png", "fig2_errors.png"):
        assert (dc / fig).read_bytes() == (dn / fig).read_bytes(), fig
    assert rc.kept and rn.kept          # 13 s fit in KEEP_BYTES: the report took them from memory


@pytest.mark.slow
def test_report_metrics_equal_the_metrics_of_the_whole_array(native_system, reports):
    d, res, summary = reports["csv"]
    pairs = formation_pairs(native_system, Simulation(native_system).value)
    assert summary["followers"] == formation_metrics(res.data, pairs)


@pytest.mark.slow
@pytest.mark.parametrize("block", [7, 1000, 4096])
def test_metrics_block_by_block(native_system, reports, block):
    """Finals, maxima and settling times exact over any blocks; RMS to the last bits."""
    d, res, summary = reports["npy"]
    pairs = formation_pairs(native_system, Simulation(native_system).value)
    got, plot = scan_rows(res.rows, pairs, block_rows=block)
    want = summary["followers"]
    assert got.keys() == want.keys()
    for f in want:
        for key, value in want[f].items():
            if key.startswith("rms_"):
                assert got[f][key] == pytest.approx(value, rel=1e-12), key
            else:
                assert got[f][key] == value, key
    assert len(plot) == len(res.rows)


def test_settling_across_a_block_boundary():
    """The last row outside the band ends a block: the next block's first time settles it."""
    from formation_fmu.analysis.metrics import Pair
    t = np.arange(10.0)
    data = np.zeros(10, [(n, float) for n in ("time", "l.x", "l.y", "l.theta", "f.x", "f.y")])
    data["time"], data["f.x"] = t, -1.0               # rho = 1 = rho_d, phi = 0 = phi_d
    data["f.x"][4] = -1.5                            # rho error 0.5 at t = 4
    pair = Pair("f", "c", "l", 1.0, 0.0)
    whole = formation_metrics(data, [pair])["f"]
    assert whole["settling_time_rho"] == 5.0
    scan = FormationScan()
    scan.add(data[:5], [pair]).add(data[5:], [pair])
    assert scan.result()["f"] == whole


@pytest.mark.parametrize("n, most", [(20001, 50000), (20001, 5000), (10, 3)])
def test_long_runs_are_drawn_from_every_kth_row_and_the_last(tmp_path, n, most):
    from formation_fmu.analysis.metrics import Pair
    names = ["time", "l.x", "l.y", "l.theta", "f.x", "f.y"]
    table = np.zeros((n, len(names)))
    table[:, 0] = np.arange(n) * 1e-3
    table[:, 4] = -1.0
    from formation_fmu.cosim.sinks import NpySink
    sink = NpySink(tmp_path / "r.npy", names)
    sink.write(table)
    sink.close()
    pair = Pair("f", "c", "l", 1.0, 0.0)
    _, plot = scan_rows(RowFile(tmp_path / "r.npy"), [pair], max_plot=most, block_rows=777)
    k = -(-n // most)
    want = list(range(0, n, k)) + ([n - 1] if (n - 1) % k else [])
    assert np.array_equal(plot["time"], table[want, 0])
    assert len(plot) <= most + 1 and list(plot.dtype.names) == pose_columns([pair])


class _RowNumbers:
    """Extra columns of a run (formation_fmu.cosim.output): each row's number and its
    recorded time as the on_step hook saw it at that row's point."""

    names = ["extra.row", "extra.hook_time"]

    def __init__(self, every, n):
        self.every, self.n, self.seen = every, n, {}

    def open(self, capacity):
        self.capacity = capacity

    def hook(self, step):
        k = step.index
        if k % self.every == 0 or k == self.n:
            self.seen[k // self.every + (1 if k % self.every else 0)] = step.time

    def fill(self, block, row):
        assert len(block) <= self.capacity
        for i in range(len(block)):
            block[i] = (row + i, self.seen.pop(row + i))


@pytest.mark.parametrize("fmt, interval", [("csv", None), ("npy", 0.003)])
def test_extra_columns_go_to_every_sink_after_the_recorded_ones(native_system, kept, tmp_path,
                                                                fmt, interval):
    """A run's ``columns``: filled once per row when the chunk is handed over, after the
    recorded variables in memory and in the file; the recorded rows are those of a run
    without them, bit for bit (every step over three chunks; an output interval)."""
    path = tmp_path / f"r.{fmt}"
    sim = Simulation(native_system, stop_time=2.5, output_interval=interval)
    cols = _RowNumbers(sim.every, sim.n)
    res = sim.run(progress=False, on_step=cols.hook, columns=cols, **{f"{fmt}_path": path})
    names = list(kept.data.dtype.names)
    assert list(res.data.dtype.names) == names + cols.names
    back = RowFile(path).read()
    assert_same_rows(back, res.data)
    plain = kept.data if interval is None else Simulation(
        native_system, stop_time=2.5, output_interval=interval).run(progress=False).data
    assert_same_rows(res.data[names], plain)
    assert np.array_equal(res.data["extra.row"], np.arange(len(plain)))
    assert np.array_equal(res.data["extra.hook_time"], plain["time"]) and not cols.seen


@pytest.mark.parametrize("fmt", FORMATS)
def test_rows_in_memory_give_the_files_blocks(native_system, kept, tmp_path, fmt):
    """MemoryRows: block for block the arrays the run's file gives, bit for bit, and so the
    same metrics and figure rows from a block-by-block scan (blocks of 999 rows: three)."""
    path = tmp_path / f"r.{fmt}"
    res = Simulation(native_system, stop_time=2.5).run(progress=False, keep=False,
                                                       **{f"{fmt}_path": path})
    memory, file = MemoryRows(kept.data), res.rows
    assert memory.names == file.names and len(memory) == len(file) == 2501
    columns = ["time", "leader.x", "follower1.theta"]
    pairs_ = list(zip(memory.blocks(columns, size=999), file.blocks(columns, size=999)))
    assert len(pairs_) == 3
    for a, b in pairs_:
        assert_same_rows(a, b)
    with pytest.raises(KeyError, match="no column 'nothing'"):
        next(memory.blocks(["nothing"]))
    pairs = formation_pairs(native_system, Simulation(native_system).value)
    (m1, p1), (m2, p2) = (scan_rows(r, pairs, t_from=1.0, block_rows=999) for r in (memory, file))
    assert m1 and m1 == m2
    assert_same_rows(p1, p2)


def test_the_report_from_memory_equals_the_report_from_the_file(native_system, tmp_path,
                                                                 monkeypatch):
    """``formation run``'s report of a run that fits in KEEP_BYTES (rows taken from memory)
    and of the same run read back from its CSV (KEEP_BYTES 0): summary.json's metrics and
    both figures byte for byte."""
    runs = {}
    for keep in (jobs.KEEP_BYTES, 0):
        monkeypatch.setattr(jobs, "KEEP_BYTES", keep)
        d = tmp_path / f"keep{keep}"
        res, summary = run_system(native_system, d, echo=None, progress=False, stop_time=2.5)
        runs[keep] = (d, res, summary)
    (d1, r1, s1), (d2, r2, s2) = runs.values()
    assert r1.kept and not r2.kept and r2._data is None
    assert s1["followers"] and s1["followers"] == s2["followers"]
    for fig in ("fig1_trajectories.png", "fig2_errors.png"):
        assert (d1 / fig).read_bytes() == (d2 / fig).read_bytes(), fig


def test_formation_run_no_figures(paper_native_ssp, tmp_path, capsys):
    """``formation run --no-figures``: the rows, summary.json and the table, no figures; the
    metrics those of the run with figures."""
    from formation_fmu.cli import main
    out = {}
    for flag in ([], ["--no-figures"]):
        d = tmp_path / ("plain" if not flag else "no_figures")
        assert main(["run", str(paper_native_ssp), "--out", str(d), "--no-progress",
                     "--stop-time", "2.5", *flag]) == 0
        out[bool(flag)] = d, capsys.readouterr().out
    (d1, text1), (d2, text2) = out[False], out[True]
    assert (d2 / "results.csv").read_bytes() == (d1 / "results.csv").read_bytes()
    assert not list(d2.glob("*.png")) and len(list(d1.glob("*.png"))) == 2
    assert (json.loads((d2 / "summary.json").read_text())["followers"]
            == json.loads((d1 / "summary.json").read_text())["followers"])
    assert "follower1" in text2 and "(results.csv, summary.json)" in text2
    assert "fig1_trajectories.png" in text1
