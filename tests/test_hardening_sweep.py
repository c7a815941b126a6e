"""Hardening of ``formation sweep`` (issue 20 R12-R16, R21; issue 19: the draw's type).

Every bad input is one line on stderr and exit 2 before any run (an unreachable scheduler:
exit 1), in bounded time: the commands that hung or allocated without bound run in a child
process with a timeout and an address-space limit.
"""
import math
import re
import resource
import socket
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import pytest

from formation_fmu.cli import main
from formation_fmu.scenarios.reader import builtin
from formation_fmu.studies.draws import MAX_RUNS, SweepError, Vary, draw_runs
from formation_fmu.studies.sweep_table import plot_distributions
from formation_fmu.studies.windows import RowsFile, read_rows

FORMATION = Path(sys.executable).with_name("formation")
BOUND = 60
MEMORY = 2 * 2**30


def _limit_memory():
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY, MEMORY))


def formation(*args, cwd=None):
    """``formation ARGS`` in a child: (exit code, stderr, seconds); a hang fails the test."""
    t0 = time.monotonic()
    try:
        p = subprocess.run([str(FORMATION), *map(str, args)], capture_output=True, text=True,
                           timeout=BOUND, cwd=cwd, preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired:
        pytest.fail(f"formation {' '.join(map(str, args))[:200]} did not end within {BOUND} s")
    return p.returncode, p.stderr, time.monotonic() - t0


def _one_line(err):
    assert "Traceback" not in err, err
    lines = [x for x in err.strip().splitlines() if x.startswith("formation sweep:")]
    assert len(lines) == 1 and len(err.strip().splitlines()) == 1, err
    return lines[0]


def _sweep_cli(capsys, build_dir, tmp_path, *args):
    code = main(["sweep", "paper", "--no-progress", "--build-dir", str(build_dir),
                 "--out", str(tmp_path / "out"), *args])
    return code, capsys.readouterr().err


PAPER = builtin("paper").data


# -- issue 19: the draw follows the declared type of the parameter ------------------------


def test_uniform_with_integer_bounds_draws_reals_for_a_real_parameter():
    draws = draw_runs(PAPER, 200, [Vary.parse("controller.p1=uniform(-1,1)")], seed=0)
    values = [d["controller.p1"] for d in draws]
    assert all(isinstance(v, float) and -1.0 <= v <= 1.0 for v in values)
    assert len(set(values)) == 200, "reals, not the integers -1, 0, 1"


@pytest.mark.parametrize("text", ["followers[0].seed=uniform(1, 3)",
                                  "followers[0].seed=uniform(1.0, 3.0)",
                                  "followers[0].seed=uniform(0.5, 3.5)"])
def test_uniform_draws_integers_for_an_integer_parameter(text):
    values = [d["followers[0].seed"] for d in draw_runs(PAPER, 60, [Vary.parse(text)], 0)]
    assert all(type(v) is int for v in values) and set(values) == {1, 2, 3}


def test_normal_on_an_integer_parameter_draws_integers():
    values = [d["disturbance.seed"]
              for d in draw_runs(PAPER, 50, [Vary.parse("disturbance.seed=normal(100, 5)")], 0)]
    assert all(type(v) is int for v in values) and 70 < min(values) <= max(values) < 130


def test_the_help_says_the_draw_follows_the_type(capsys):
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "declared type" in out and "Real" in out and "Integer" in out


# -- R12: bounds numpy refused, a negative seed ---------------------------------------------


def test_uniform_over_the_whole_float_range_draws_finite_values():
    draws = draw_runs(PAPER, 100, [Vary.parse("controller.p1=uniform(-1e308,1e308)")], 0)
    values = [d["controller.p1"] for d in draws]
    assert all(math.isfinite(v) and -1e308 <= v <= 1e308 for v in values)
    assert min(values) < -1e306 and max(values) > 1e306


def test_uniform_with_a_bound_beyond_int64_on_a_real_parameter():
    draws = draw_runs(PAPER, 20, [Vary.parse("controller.p1=uniform(0,100000000000000000000)")],
                      0)
    values = [d["controller.p1"] for d in draws]
    assert all(isinstance(v, float) and 0 <= v <= 1e20 for v in values)


@pytest.mark.parametrize("text, words", [
    ("followers[0].seed=uniform(0,100000000000000000000)", "outside the FMI 2.0 Integer range"),
    ("followers[0].seed=uniform(0.2,0.8)", "no integer in [0.2, 0.8]"),
    ("controller.p1=list(1.0, \"x\")", "'x' is not a number (controller.p1 is Real)"),
    ("followers[0].seed=list(1, 2.5)", "2.5 is not an integer (followers[0].seed is Integer)"),
    ("leader.profile=list(\"line\", 3)", "3 is not a string (leader.profile is a string)"),
    ("experiment.algorithm=uniform(0, 1)", "experiment.algorithm is a string"),
])
def test_values_that_do_not_fit_the_parameter_are_refused_before_any_run(text, words):
    with pytest.raises(SweepError, match=re.escape(words)):
        draw_runs(PAPER, 3, [Vary.parse(text)], 0)


@pytest.mark.parametrize("args, words", [
    (["--seed", "-1", "--runs", "2"], "--seed -1: a seed is a whole number >= 0"),
    (["--runs", "1000000000"], f"--runs 1000000000: more than the {MAX_RUNS} runs a sweep"),
    (["--runs", "0"], "--runs 0: need at least one run"),
    (["--runs", "2", "--vary", 'controller.p1=list(1.0, "x")'], "'x' is not a number"),
    (["--runs", "2", "--stop-time", "nan"], "--stop-time nan: "),
    (["--runs", "2", "--stop-time", "-1"], "--stop-time -1.0: "),
    (["--runs", "2", "--stop-time", "0.0105"], "--stop-time 0.0105: "),
    (["--runs", "2", "--t-from", "inf"], "--t-from inf: "),
    (["--runs", "2", "--scheduler", "not-an-address"], "--scheduler not-an-address: "),
    (["--runs", "2", "--scheduler", "tcp://127.0.0.1:99999"], "--scheduler tcp://127.0.0.1:99999: "),
])
def test_bad_sweep_input_is_one_line_and_exit_2(capsys, build_dir, tmp_path, args, words):
    t0 = time.monotonic()
    code, err = _sweep_cli(capsys, build_dir, tmp_path, *args)
    assert code == 2 and words in _one_line(err), err
    assert time.monotonic() - t0 < 10, "refused before any cluster starts"
    assert not (tmp_path / "out" / "runs.parquet").exists()


def test_a_billion_runs_is_refused_at_once_in_bounded_memory(build_dir, tmp_path):
    """It died on a 7.45 GiB allocation with a traceback."""
    code, err, seconds = formation("sweep", "paper", "--runs", "1000000000", "--no-progress",
                                   "--build-dir", build_dir, "--out", tmp_path / "o",
                                   cwd=tmp_path)
    assert code == 2 and "--runs 1000000000" in _one_line(err), err


# -- R14: a failed write never loses the finished rows --------------------------------------


def test_a_row_pyarrow_refuses_is_kept_as_a_failed_run_with_every_other_row(tmp_path):
    import pyarrow as pa
    path = tmp_path / "runs.parquet"
    schema = [("run", pa.int64()), ("status", pa.string()), ("error", pa.string()),
              ("x", pa.float64())]
    with RowsFile(path, schema) as table:
        table.group = 2
        for row in ({"run": 0, "status": "ok", "x": 1.0}, {"run": 1, "status": "ok", "x": "text"},
                    {"run": 2, "status": "ok", "x": 3.0}):
            table.write(row)
    back = read_rows(path)
    assert [(r["run"], r["status"], r["x"]) for r in back] == [(0, "ok", 1.0), (1, "failed", None),
                                                                (2, "ok", 3.0)]
    assert "refused this run's values" in back[1]["error"]


# -- R21: every run failed -----------------------------------------------------------------


def test_the_plot_of_a_sweep_in_which_every_run_failed_warns_nothing(tmp_path):
    rows = [{"run": i, "status": "failed", "error": "x"} for i in range(3)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plot_distributions({k: [r.get(k) for r in rows] for k in
                            ["status", "worst.settling_time", "worst.final_rho_error",
                             "worst.final_phi_error"]}, tmp_path / "d.png", "paper")
    assert (tmp_path / "d.png").stat().st_size > 0


# -- R15: the scheduler's address ------------------------------------------------------------


class _Server:
    """A TCP server on 127.0.0.1 that accepts and then sends *greeting* (or nothing)."""

    def __init__(self, greeting=None):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen()
        self.port = self.sock.getsockname()[1]
        self.greeting = greeting
        self.conns = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(c)
            if self.greeting is not None:
                try:
                    c.sendall(self.greeting)
                except OSError:
                    pass

    def close(self):
        for c in self.conns:
            c.close()
        self.sock.close()


@pytest.mark.parametrize("greeting, code, words", [
    (None, 2, "no dask handshake"),                       # an HTTP server waits for a request
    (b"HTTP/1.1 400 Bad Request\r\n\r\n", 2, "not a dask scheduler"),   # a proxy's answer
    (b"\x08\x00\x00\x00\x00\x00\x00\x00abc", 2, "no dask handshake"),   # cut short
])
def test_a_scheduler_that_is_no_dask_scheduler_is_one_line_in_bounded_time(
        build_dir, tmp_path, greeting, code, words):
    server = _Server(greeting)
    try:
        rc, err, seconds = formation("sweep", "paper", "--runs", "2", "--no-progress",
                                     "--scheduler", f"tcp://127.0.0.1:{server.port}",
                                     "--build-dir", build_dir, "--out", tmp_path / "o",
                                     cwd=tmp_path)
    finally:
        server.close()
    line = _one_line(err)
    assert rc == code and words in line and f"127.0.0.1:{server.port}" in line, err
    assert seconds < 30


def test_an_unreachable_scheduler_is_exit_1(build_dir, tmp_path):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()                                     # nobody listens there
    rc, err, seconds = formation("sweep", "paper", "--runs", "2", "--no-progress",
                                 "--scheduler", f"tcp://127.0.0.1:{port}", "--build-dir",
                                 build_dir, "--out", tmp_path / "o", cwd=tmp_path)
    line = _one_line(err)
    assert rc == 1 and "cannot reach" in line and f"127.0.0.1:{port}" in line, err


def test_a_real_dask_scheduler_passes_the_check():
    """The probe reads a dask server's handshake as dask sends it (not only refusals)."""
    import logging

    from dask.distributed import LocalCluster

    from formation_fmu.studies.sweep_cluster import check_scheduler
    with LocalCluster(n_workers=0, processes=False, protocol="tcp://", host="127.0.0.1",
                      dashboard_address=None, silence_logs=logging.ERROR,
                      scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}) as cluster:
        address = cluster.scheduler_address
        t0 = time.monotonic()
        assert check_scheduler(address) == address
        assert check_scheduler(address.replace("tcp://", "")) == address.replace("tcp://", "")
        assert time.monotonic() - t0 < 5
