"""Monte Carlo sweeps on dask: draws, failures as rows, a LocalCluster, and a cluster of
separate processes started with dask's own command-line tools, one worker killed mid-sweep."""
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from formation_fmu.cli import main
from formation_fmu.scenarios.reader import builtin
from formation_fmu.studies.draws import SweepError, Vary, apply_draw, draw_runs, set_path
from formation_fmu.studies.sweep import expected_cost, read_fmus, run_one, sweep

DASK = Path(sys.executable).with_name("dask")


@pytest.mark.parametrize("text, kind, args", [
    ("controller.p1=uniform(0.5, 1.5)", "uniform", (0.5, 1.5)),
    ("followers[0].seed=uniform(1, 10)", "uniform", (1, 10)),
    ("followers[1].x0 = normal(1.0, 0.1)", "normal", (1.0, 0.1)),
    ('leader.profile=list("line", "circle")', "list", ("line", "circle")),
    ("controller.epsilon=list(0.0, 0.01, 0.1)", "list", (0.0, 0.01, 0.1)),
])
def test_vary_parses(text, kind, args):
    v = Vary.parse(text)
    assert (v.kind, v.args) == (kind, args)


@pytest.mark.parametrize("text, words", [
    ("controller.p1", "expected KEY="),
    ("controller.p1=beta(1, 2)", "expected KEY="),
    ("controller.p1=uniform(2, 1)", "a <= b"),
    ("controller.p1=uniform(1)", "two finite numbers"),
    ("controller.p1=normal(0, -1)", "sigma >= 0"),
    ("controller.p1=list()", "at least one"),
    ("followers[x].x0=list(1)", "not a key"),
    ("controller.p1=list(abc)", "not a value"),
])
def test_bad_vary_is_one_clear_error(text, words):
    with pytest.raises(SweepError, match=words):
        Vary.parse(text)


def test_draws_are_reproducible_and_seeds_vary_alone():
    data = builtin("paper").data
    a, b = draw_runs(data, 5, [], seed=3), draw_runs(data, 5, [], seed=3)
    assert a == b
    assert sorted(a[0]) == ["followers[0].seed", "followers[1].seed"]
    assert len({d["followers[0].seed"] for d in a}) == 5
    assert draw_runs(data, 5, [], seed=4) != a
    ints = draw_runs(data, 50, [Vary.parse("followers[0].seed=uniform(1, 3)")], 0)
    assert {d["followers[0].seed"] for d in ints} == {1, 2, 3}
    cyc = draw_runs(data, 4, [Vary.parse("controller.p1=list(1.0, 0.0)")], 0)
    assert [d["controller.p1"] for d in cyc] == [1.0, 0.0, 1.0, 0.0]


def test_set_path_creates_tables_and_checks_indices():
    data = {"followers": [{"x0": 0.0}]}
    set_path(data, "controller.p1", 2.0)
    set_path(data, "followers[0].x0", 1.5)
    assert data == {"followers": [{"x0": 1.5}], "controller": {"p1": 2.0}}
    with pytest.raises(SweepError, match=r"followers\[3\] does not exist \(followers has 1"):
        set_path(data, "followers[3].x0", 1.0)
    assert apply_draw(data, {"controller.p1": 3.0})["controller"]["p1"] == 3.0
    assert data["controller"]["p1"] == 2.0          # a copy


def test_apply_draw_is_a_copy_with_the_values_and_leaves_the_data():
    """A run's data: what a deep copy with the values set would be, the file's data unchanged
    (the copy shares only the tables and lists no drawn key path goes through)."""
    import copy
    data = builtin("paper").data
    before = copy.deepcopy(data)
    varies = [Vary.parse(v) for v in (
        "followers[0].x0=uniform(-1, 1)", "followers[1].seed=uniform(1, 1000)",
        "controller.p1=list(1.0, 0.5)", "disturbance.f_m1=uniform(0, 1)",
        "leader.v_ref=uniform(0.1, 1)", "experiment.stop_time=list(1.0, 2.0)")]
    for draw in draw_runs(data, 20, varies, 3) + draw_runs(data, 3, [], 1):
        want = copy.deepcopy(data)
        for key, value in draw.items():
            set_path(want, key, value)
        got = apply_draw(data, draw)
        assert got == want and data == before
        assert got["followers"] is not data["followers"] and got["followers"][1] is not \
            data["followers"][1]
    with pytest.raises(SweepError, match=r"followers\[5\] does not exist"):
        apply_draw(data, {"followers[5].x0": 1.0})
    assert data == before


def test_a_failing_run_is_a_row_with_its_error(fmu_dir):
    """Run in this process: a value the controller refuses (p1 < 0)."""
    data = apply_draw(builtin("paper").data, {"controller.p1": -1.0})
    row = run_one(7, data, {m: str(fmu_dir / f"{m}.fmu") for m in read_fmus(fmu_dir)},
                  stop_time=0.01)
    assert row["status"] == "failed"
    assert "controller.p1 = -1.0" in row["error"] and "run 7" in row["error"]


@pytest.fixture
def port_8787_taken():
    """127.0.0.1:8787 (dask's default dashboard port) bound here, unless another process has it."""
    s = socket.socket()
    try:
        s.bind(("127.0.0.1", 8787))
        s.listen()
    except OSError:
        pass                       # taken already: the condition holds either way
    yield
    s.close()


def test_localcluster_sweep_reports_every_run(fmu_dir, tmp_path, port_8787_taken, recwarn):
    """4 runs of the paper (0.3 s) on a LocalCluster of 2 processes: p1 = 1, 0 run, -1 fails.
    With port 8787 taken, dask's "Port 8787 is already in use" warning is not given."""
    res = sweep(builtin("paper"), 4, ["controller.p1=list(1.0, 0.0, -1.0)"], seed=1,
                out_dir=tmp_path, workers=2, stop_time=0.3, fmu_dir=fmu_dir, progress=False,
                echo=None)
    rows = res.rows
    assert [r["run"] for r in rows] == [0, 1, 2, 3]
    assert [r["controller.p1"] for r in rows] == [1.0, 0.0, -1.0, 1.0]
    assert [r["status"] for r in rows] == ["ok", "ok", "failed", "ok"]
    assert "controller.p1 = -1.0" in rows[2]["error"]
    assert rows[0]["worst.final_rho_error"] == rows[3]["worst.final_rho_error"]  # same values
    assert rows[0]["worst.chattering"] > 0.0
    assert len({r["worker"] for r in rows if r["worker"]}) >= 1
    info = json.loads((tmp_path / "sweep.json").read_text())
    assert info["finished"] == 4 and info["failed"] == 1 and not info["interrupted"]
    assert (tmp_path / "distributions.png").is_file()
    assert not [str(w.message) for w in recwarn if "8787" in str(w.message)]


#: Run in a fresh process (the forkserver belongs to the process, started by its first sweep).
WORKER_ENV_SCRIPT = """
import os, sys
from dask.distributed import Client
from formation_fmu.studies import sweep_cluster as S

def worker_view():
    return os.environ.get("FORMATION_TEST_VAR"), "formation_fmu.cosim.run" in sys.modules

def view():
    method = S.worker_start_method()
    with S.local_cluster(1) as cluster, Client(cluster) as client:
        return [method, *client.submit(worker_view, pure=False).result()]

if __name__ == "__main__":
    os.environ.pop("FORMATION_TEST_VAR", None)
    seen = [view(), view()]
    os.environ["FORMATION_TEST_VAR"] = "changed"
    seen.append(view())
    del os.environ["FORMATION_TEST_VAR"]
    seen.append(view())
    print(seen)
"""


def test_local_cluster_workers_see_the_sweeps_environment(tmp_path):
    """The workers are forked from the forkserver (the runner imported before their first
    task) while the environment is the one it started with; after a change they are
    spawned and see the change; back to that environment, forked again."""
    script = tmp_path / "worker_env.py"
    script.write_text(WORKER_ENV_SCRIPT)
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == str([
        ["forkserver", None, True], ["forkserver", None, True],
        ["spawn", "changed", False], ["forkserver", None, True]])


#: Run in a fresh process: the workers' malloc settings, and the client's environment after.
MALLOC_SCRIPT = """
import os
from dask.distributed import Client
from formation_fmu.studies import sweep_cluster as S

def worker_view():
    return os.environ.get("MALLOC_TRIM_THRESHOLD_"), os.environ.get("OMP_NUM_THREADS")

def view():
    with S.local_cluster(1) as cluster, Client(cluster) as client:
        return [*client.submit(worker_view, pure=False).result(),
                os.environ.get("MALLOC_TRIM_THRESHOLD_")]

if __name__ == "__main__":
    os.environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    seen = [view()]
    os.environ["MALLOC_TRIM_THRESHOLD_"] = "131072"
    seen.append(view())
    print(seen)
"""


def test_local_cluster_workers_keep_glibcs_malloc_unless_the_user_sets_it(tmp_path):
    """dask's MALLOC_TRIM_THRESHOLD_=65536 is not set for the sweep's own workers (nor left in
    the client's environment by its nannies); dask's other variables are (OMP_NUM_THREADS=1),
    and a MALLOC_TRIM_THRESHOLD_ of the user's environment reaches the workers."""
    script = tmp_path / "malloc_env.py"
    script.write_text(MALLOC_SCRIPT)
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120, env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == str([[None, "1", None],
                                                       ["131072", "1", "131072"]])


@pytest.mark.parametrize("edit, stop_time, cost", [
    ({}, None, 20000 * 5),                                  # the file's 20 s at 1 ms, 5 FMUs
    ({}, 2.0, 2000 * 5),
    ({"experiment": {"stop_time": 4.0, "step_size": 0.01}}, None, 400 * 5),
    ({"controller": {"p1": "x"}}, None, 0.0),               # fails at once in the worker
])
def test_expected_cost_orders_the_longest_runs_first(edit, stop_time, cost):
    data = {**builtin("paper").data, **edit}
    assert expected_cost({"data": data, "stop_time": stop_time}) == pytest.approx(cost)


def test_cli_sweep_bad_input_exit_2(tmp_path, capsys):
    assert main(["sweep", "paper", "--runs", "2", "--vary", "controller.pp1=list(1.0)",
                 "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "controller.pp1 = 1.0" in err[0] and "unknown key" in err[0]
    assert main(["sweep", "paper", "--runs", "2", "--vary", "followers[5].x0=list(1.0)",
                 "--out", str(tmp_path)]) == 2
    assert "followers[5] does not exist" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["sweep", "ablations"])
@pytest.mark.parametrize("workers", ["0", "-1"])
def test_cli_no_worker_process_is_bad_input(command, workers, tmp_path, capsys):
    """--workers 0 or less: one line naming the option and the value, exit 2, at once (a
    LocalCluster without workers waited for ever); nothing written."""
    args = (["sweep", "paper", "--runs", "2", "--out", str(tmp_path / "out")]
            if command == "sweep" else ["ablations", "--docs", str(tmp_path / "docs")])
    assert main(args + ["--workers", workers]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"formation {command}: --workers {workers}: need at least one worker process"]
    assert not (tmp_path / "out").exists() and not (tmp_path / "docs").exists()


def test_default_workers_are_the_usable_cpus():
    from formation_fmu.studies.sweep_cluster import default_workers, resolve_workers
    assert default_workers() == len(os.sched_getaffinity(0))
    assert resolve_workers(None) == default_workers() and resolve_workers(3) == 3
    with pytest.raises(SweepError, match="--workers 1.5"):
        resolve_workers(1.5)


def _stop(procs):
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + 15
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


@pytest.mark.slow
def test_sweep_on_a_cli_cluster_survives_a_killed_worker(fmu_dir, tmp_path, port_8787_taken):
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1; after the first result the
    worker that computed it is killed (its whole process group): every run is still reported.
    Their HTTP servers on free ports: no "Port 8787 is already in use" in their log."""
    from dask.distributed import Client
    sched_file = tmp_path / "scheduler.json"
    log = open(tmp_path / "dask.log", "w")
    procs = []
    # the killed worker cannot clean up: its temporary files stay in the test's folder
    (tmp_path / "tmp").mkdir()
    env = {**os.environ, "TMPDIR": str(tmp_path / "tmp")}
    try:
        procs.append(subprocess.Popen(
            [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sched_file)],
            stdout=log, stderr=subprocess.STDOUT, env=env,
            start_new_session=True))
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        for name in ("wA", "wB"):
            procs.append(subprocess.Popen(
                [str(DASK), "worker", address, "--name", name, "--nworkers", "1",
                 "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard",
                 "--dashboard-address", "127.0.0.1:0"],
                stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True))
        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
            names = {a: w["name"] for a, w in c.scheduler_info()["workers"].items()}
        by_name = {"wA": procs[1], "wB": procs[2]}
        killed = []

        def kill_first(row):
            if not killed and row["worker"] in names:
                victim = by_name[names[row["worker"]]]
                os.killpg(victim.pid, signal.SIGKILL)
                killed.append(names[row["worker"]])

        res = sweep(builtin("paper"), 10, [], seed=5, out_dir=tmp_path / "out",
                    scheduler=address, stop_time=0.5, fmu_dir=fmu_dir, progress=False,
                    on_result=kill_first, echo=None)
    finally:
        _stop(procs)
        log.close()
    assert killed
    assert "already in use" not in (tmp_path / "dask.log").read_text()
    rows = res.rows
    assert [r["run"] for r in rows] == list(range(10))
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    survivor = next(a for a, n in names.items() if n != killed[0])
    later = [r for r in rows[1:]]
    assert any(r["worker"] == survivor for r in later)
    assert all(p.poll() is not None for p in procs)
    # the sweep's seed fixes the draws: the same seeds as a sweep drawn again
    again = draw_runs(builtin("paper").data, 10, [], seed=5)
    assert [r["followers[0].seed"] for r in rows] == [d["followers[0].seed"] for d in again]
    assert all(math.isfinite(r["worst.final_rho_error"]) for r in rows)
    assert np.all(np.array([r["wall_time"] for r in rows]) > 0)


def test_localcluster_sweep_survives_a_killed_worker(fmu_dir, tmp_path):
    """The sweep's own LocalCluster: after the first result one of its worker processes
    (forked from the forkserver, or spawned if this process's environment changed since the
    forkserver started) is killed: every run is still reported (the killed worker's run
    again on a live one)."""
    import psutil
    killed = []

    def kill_a_worker(row):
        if killed:
            return
        workers = [p for p in psutil.Process().children(recursive=True)    # not the
                   if not p.children()                                      # forkserver
                   and "resource_tracker" not in " ".join(p.cmdline())]
        assert workers, "no worker process"
        workers[0].kill()
        killed.append(workers[0].pid)

    res = sweep(builtin("paper"), 8, [], seed=3, out_dir=tmp_path, workers=2, stop_time=0.5,
                fmu_dir=fmu_dir, progress=False, on_result=kill_a_worker, echo=None)
    assert killed
    rows = res.rows
    assert [r["run"] for r in rows] == list(range(8))
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows]
    try:
        assert psutil.Process(killed[0]).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        pass


def test_ctrl_c_keeps_the_finished_runs(fmu_dir, tmp_path):
    """A KeyboardInterrupt in the collecting loop (where Ctrl-C lands) after two results:
    the two rows are written, the rest cancelled, the sweep says it was interrupted."""
    seen = []

    def interrupt(row):
        seen.append(row["run"])
        if len(seen) == 2:
            raise KeyboardInterrupt

    res = sweep(builtin("paper"), 8, [], seed=2, out_dir=tmp_path, workers=1, stop_time=0.3,
                fmu_dir=fmu_dir, progress=False, on_result=interrupt, echo=None)
    rows = res.rows
    assert sorted(r["run"] for r in rows) == sorted(seen)
    assert res.info["interrupted"] and res.info["finished"] == 2
    assert json.loads((tmp_path / "sweep.json").read_text())["interrupted"] is True


def sweep_in_a_process(fmu_dir, tmp_path, tmpdir, runs):
    """``sweep(paper, runs)`` from a fresh Python process with TMPDIR=*tmpdir*: its stdout
    split (the worker start method, finished and failed runs)."""
    script = ("from formation_fmu.studies import sweep as S, sweep_cluster as C\n"
              "from formation_fmu.scenarios.reader import builtin\n"
              "if __name__ == '__main__':\n"
              "    print(C.worker_start_method())\n"
              f"    res = S.sweep(builtin('paper'), {runs}, out_dir={str(tmp_path / 'out')!r}, "
              f"stop_time=0.2, fmu_dir={str(fmu_dir)!r}, progress=False, echo=None)\n"
              "    print(res.info['finished'], res.info['failed'])\n")
    (tmp_path / "sweep_script.py").write_text(script)
    out = subprocess.run([sys.executable, str(tmp_path / "sweep_script.py")],
                         capture_output=True, text=True,
                         env={**os.environ, "TMPDIR": str(tmpdir)}, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_long_tmpdir_spawns_the_workers(fmu_dir, tmp_path):
    """With a TMPDIR too long for the forkserver's socket address the workers are spawned,
    and the sweep runs."""
    tmp = tmp_path / ("t" * 100)
    tmp.mkdir()
    assert sweep_in_a_process(fmu_dir, tmp_path, tmp, 2) == ["spawn", "2", "0"]


def test_api_sweep_leaves_no_temporary_folders(fmu_dir, tmp_path):
    """A sweep from Python, its workers forked (they end with os._exit, no atexit): when the
    process has ended, nothing of the runner's is left in the temporary folder."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    assert sweep_in_a_process(fmu_dir, tmp_path, tmp, 3) == ["forkserver", "3", "0"]
    left = [str(p.relative_to(tmp)) for p in tmp.rglob("*")
            if p.name.startswith(("formation", "worker-"))]
    assert left == []


def test_program_sweep_exits_clean(build_dir, tmp_path):
    """``formation sweep`` as a program (the forkserver's folder outside the root it
    removes): exit 0, nothing on stderr, no temporary folder of its own left behind."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    out = subprocess.run([sys.executable, "-m", "formation_fmu.cli", "sweep", "paper",
                          "--runs", "2", "--stop-time", "0.2", "--out", str(tmp_path / "out"),
                          "--build-dir", str(build_dir), "--no-progress"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stderr == ""
    assert "2/2 runs finished" in out.stdout
    assert list(tmp.iterdir()) == []
