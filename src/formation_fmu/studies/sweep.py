"""Monte Carlo sweeps of a scenario file on dask.distributed.

``formation sweep FILE.toml --runs N --vary KEY=DIST ...`` draws N parameter
sets from the sweep's seed (reproducible: the draws are made up front in the
client, in run order), submits one task per run to a dask cluster (a
:class:`~dask.distributed.LocalCluster` of worker processes by default, an
existing scheduler with ``--scheduler ADDRESS``), collects the results with
:func:`~dask.distributed.as_completed` behind a progress bar and writes

``runs.parquet`` (``runs.csv`` without pyarrow)
    one row per run: ``run``, ``status`` (``ok`` or ``failed``), ``error``, the
    drawn values (one column per key path), the metrics of
    :func:`formation_fmu.analysis.metrics.run_metrics` (``worst.*`` and per follower),
    ``wall_time`` [s] and ``worker``;
``sweep.json``
    the command's parameters, counts, wall time, whether it was interrupted;
``distributions.png``
    histograms of the settling time and of the final errors.

KEY is a key path of the scenario file (``controller.p1``,
``followers[0].x0``, ``disturbance.f_m1``, ``leader.v_ref``); DIST is
``uniform(a, b)`` (integers in [a, b] when both bounds are integers),
``normal(mu, sigma)`` or ``list(v1, v2, ...)`` (run i takes value i modulo the
length).  With ``--runs N`` and no ``--vary``, every follower's disturbance
seed is drawn (``followers[i].seed``).

A run that fails (a bad drawn value, an FMU error, NaN in the results, a worker
that died more often than the scheduler allows) is a row with its parameters
and its error; it neither stops nor loses the others.  Ctrl-C cancels what has
not finished and writes the rows that have.
"""
import copy
import hashlib
import json
import math
import re
import tempfile
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..scenarios.reader import ScenarioFileError, from_data
from ..scenarios.schedule import ScheduleHook

#: ``name`` or ``name[index]``, one step of a key path.
_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?")
_DIST = re.compile(r"\s*(uniform|normal|list)\s*\((.*)\)\s*\Z", re.S)
#: Largest seed drawn for ``--runs N`` alone.
SEED_MAX = 2 ** 31 - 2


class SweepError(InputError, ValueError):
    """Bad sweep input (a --vary that cannot be used): one line, exit 2."""


# -- key paths and distributions -------------------------------------------------------------


def parse_path(path):
    """``"followers[0].x0"`` -> ``[("followers", 0), ("x0", None)]``."""
    steps = []
    for part in path.split("."):
        m = _STEP.fullmatch(part)
        if not m:
            raise SweepError(f"--vary {path}: {part!r} is not a key (name or name[index])")
        steps.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return steps


def set_path(data, path, value):
    """Set key *path* of the scenario *data* (a dict, changed in place) to *value*.

    Missing tables are created (``controller.p1`` without a ``[controller]``);
    a list index must exist.
    """
    steps = parse_path(path)
    node = data
    for i, (key, index) in enumerate(steps):
        last = i == len(steps) - 1
        if not isinstance(node, dict):
            raise SweepError(f"--vary {path}: {'.'.join(k for k, _ in steps[:i])} is not a table")
        if index is None:
            if last:
                node[key] = value
                return
            node = node.setdefault(key, {})
        else:
            seq = node.get(key)
            if not isinstance(seq, list) or index >= len(seq):
                n = len(seq) if isinstance(seq, list) else 0
                raise SweepError(f"--vary {path}: {key}[{index}] does not exist "
                                 f"({key} has {n} entries)")
            if last:
                seq[index] = value
                return
            node = seq[index]


def _value(text, where):
    try:
        return tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        raise SweepError(f"{where}: {text.strip()!r} is not a value (a number, or a "
                         "string in quotes)") from None


@dataclass(frozen=True)
class Vary:
    """One ``--vary KEY=DIST``."""
    key: str
    kind: str
    args: tuple

    @classmethod
    def parse(cls, text):
        key, sep, dist = text.partition("=")
        key = key.strip()
        m = _DIST.match(dist)
        if not sep or not key or not m:
            raise SweepError(f"--vary {text}: expected KEY=uniform(a, b), KEY=normal(mu, sigma) "
                             "or KEY=list(v1, v2, ...)")
        parse_path(key)
        kind = m.group(1)
        args = tuple(_value(a, f"--vary {text}") for a in m.group(2).split(",")
                     if a.strip())
        numbers = all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args)
        if kind in ("uniform", "normal"):
            if len(args) != 2 or not numbers or not all(math.isfinite(a) for a in args):
                raise SweepError(f"--vary {text}: {kind} takes two finite numbers")
            if kind == "uniform" and not args[0] <= args[1]:
                raise SweepError(f"--vary {text}: uniform(a, b) needs a <= b")
            if kind == "normal" and not args[1] >= 0:
                raise SweepError(f"--vary {text}: normal(mu, sigma) needs sigma >= 0")
        elif not args:
            raise SweepError(f"--vary {text}: list() needs at least one value")
        return cls(key, kind, args)

    def draw(self, rng, n):
        """*n* values (a list) from *rng*."""
        if self.kind == "list":
            return [self.args[i % len(self.args)] for i in range(n)]
        if self.kind == "uniform":
            a, b = self.args
            if isinstance(a, int) and isinstance(b, int):
                return [int(v) for v in rng.integers(a, b + 1, n)]
            return [float(v) for v in rng.uniform(a, b, n)]
        mu, sigma = self.args
        return [float(v) for v in rng.normal(mu, sigma, n)]


def draw_runs(data, runs, varies, seed):
    """The parameter sets of a sweep: ``[{key path: value}]``, one dict per run, in order.

    With no *varies*, every follower's ``seed`` is drawn.
    """
    if runs < 1:
        raise SweepError(f"--runs {runs}: need at least one run")
    rng = np.random.default_rng(seed)
    if not varies:
        n = len(data.get("followers", []))
        if n == 0:
            raise SweepError("--runs alone varies the followers' seeds, and there are none")
        varies = [Vary(f"followers[{i}].seed", "uniform", (1, SEED_MAX)) for i in range(n)]
    columns = {v.key: v.draw(rng, runs) for v in varies}
    return [{k: columns[k][i] for k in columns} for i in range(runs)]


def apply_draw(data, draw):
    """A deep copy of scenario *data* with the drawn values set."""
    out = copy.deepcopy(data)
    for key, value in draw.items():
        set_path(out, key, value)
    return out


# -- one run (in a worker) ---------------------------------------------------------------------


def _fmu_folder(fmus):
    """A folder holding the FMUs given as ``{model: bytes}``, written once per content in the
    dask worker's own local directory (removed with the worker), else the temporary folder."""
    digest = hashlib.sha256(b"".join(fmus[m] for m in sorted(fmus))).hexdigest()[:16]
    try:
        from distributed import get_worker
        base = Path(get_worker().local_directory)
    except (ImportError, ValueError):
        base = Path(tempfile.gettempdir())
    folder = base / f"formation-sweep-fmus-{digest}"
    if not folder.is_dir():
        tmp = Path(tempfile.mkdtemp(prefix="formation-sweep-", dir=folder.parent))
        for model, data in fmus.items():
            (tmp / f"{model}.fmu").write_bytes(data)
        try:
            tmp.rename(folder)
        except OSError:           # another worker was faster
            import shutil
            shutil.rmtree(tmp, ignore_errors=True)
    return folder


def run_one(index, data, fmus, stop_time=None, t_from=None, name="sweep", series=0):
    """Run one drawn scenario and return its metrics; never raises for a failed run.

    Parameters
    ----------
    index : int
        The run's number (names it in messages).
    data : dict
        The scenario file's data with this run's values.
    fmus : dict
        ``{model: bytes}`` of the FMUs, or ``{model: path}``.
    stop_time, t_from : float, optional
        [s] the run's end (default: the file's) and the end of the transient for
        the metrics (default: 12 s, or 60 % of a shorter run).
    series : int
        > 0: also return ``series``, every *series*-th row of the time and of each
        follower's ``e_rho``, ``e_phi`` and its controller's ``tau_l``, ``theta_e``
        (``{name: ndarray}``, for plots).

    Returns
    -------
    dict
        ``status`` ("ok"/"failed"), ``error``, the metrics, ``wall_time``, ``worker``.
    """
    from ..analysis.metrics import needed_outputs, run_metrics
    from ..analysis.metrics import Pair
    from ..pipeline.scenario import simulation
    t0 = time.perf_counter()
    row = {"status": "failed", "error": ""}
    try:
        from distributed import get_worker
        row["worker"] = get_worker().address
    except (ImportError, ValueError):
        row["worker"] = "local"
    try:
        sf = from_data(data, f"{name} run {index}")
        exp = sf.scenario.experiment
        stop = exp.stop_time if stop_time is None else stop_time
        if t_from is None:
            t_from = min(12.0, exp.start_time + 0.6 * (stop - exp.start_time))
        pairs = [Pair(f.name, f.controller, f.follows, f.rho_d, f.phi_d) for f in sf.followers]
        if all(isinstance(v, (bytes, bytearray)) for v in fmus.values()):
            folder = _fmu_folder(fmus)
        else:
            folder = Path(next(iter(fmus.values()))).parent
        with tempfile.TemporaryDirectory(prefix="formation-run-") as tmp:
            sim = simulation(sf, tmp, folder, compress=False, stop_time=stop,
                             outputs=needed_outputs(pairs))
            hook = ScheduleHook(sf) if sf.schedule else None
            result = sim.run(progress=False, on_step=hook)
        res = result.data
        if hook is not None:
            pairs = hook.pairs(pairs, res["time"])
        for n in res.dtype.names:
            bad = np.flatnonzero(~np.isfinite(res[n]))
            if len(bad):
                raise FloatingPointError(f"{n} = {res[n][bad[0]]!r} at t = {res['time'][bad[0]]!r} s")
        row.update(run_metrics(res, pairs, t_from))
        if series:
            from ..analysis.metrics import formation_errors
            cut = slice(None, None, series)
            row["series"] = {"time": res["time"][cut].copy()}
            for p in pairs:
                e_rho, e_phi = formation_errors(res, p)
                row["series"].update({f"{p.follower}.e_rho": e_rho[cut],
                                      f"{p.follower}.e_phi": e_phi[cut],
                                      f"{p.follower}.tau_l": res[f"{p.controller}.tau_l"][cut].copy(),
                                      f"{p.follower}.theta_e": res[f"{p.controller}.theta_e"][cut].copy()})
        row["status"] = "ok"
    except Exception as exc:          # a failed run is a result, whatever the cause
        row["error"] = f"{type(exc).__name__}: {exc}".splitlines()[0][:500]
    row["wall_time"] = time.perf_counter() - t0
    return row


# -- the sweep (client) -------------------------------------------------------------------


@dataclass
class SweepResult:
    """Rows in run order (finished runs only if interrupted) and the sweep's facts."""
    rows: list
    info: dict
    table: Path = None


def read_fmus(fmu_dir):
    """``{model: bytes}`` of the three FMUs in *fmu_dir* (sent to the workers once)."""
    from ..build.python_fmus import MODELS
    return {m: (Path(fmu_dir) / f"{m}.fmu").read_bytes() for m in MODELS}


def sweep(sf, runs, varies=(), seed=0, out_dir=None, scheduler=None, workers=None,
          stop_time=None, t_from=None, progress=None, fmu_dir=None, build_dir="build",
          on_result=None, echo=print):
    """Run a sweep of scenario file *sf* on dask; see the module documentation.

    Parameters
    ----------
    sf : formation_fmu.scenarios.reader.ScenarioFile
    runs : int
    varies : sequence of Vary or str
    seed : int
        The sweep's seed: the same seed draws the same parameter sets.
    out_dir : path, optional
        Where the table, sweep.json and the plot go (default ``results/sweep-<name>``).
    scheduler : str, optional
        Address of an existing dask scheduler (``tcp://host:port``); default a
        LocalCluster of *workers* worker processes, one thread each.
    workers : int, optional
        Worker processes of the LocalCluster (default :func:`default_workers`).
    on_result : callable, optional
        ``on_result(row)`` after each finished run (tests use it to kill a worker).

    Returns
    -------
    SweepResult
    """
    varies = [v if isinstance(v, Vary) else Vary.parse(v) for v in varies]
    if scheduler is None:
        workers = resolve_workers(workers)
    draws = draw_runs(sf.data, runs, varies, seed)
    datas = [apply_draw(sf.data, d) for d in draws]
    try:          # a key the file format does not know fails the sweep, before any run
        from_data(datas[0], f"{sf.path or sf.scenario.name} with --vary")
    except ScenarioFileError as exc:
        if "unknown key" in str(exc):
            raise SweepError(str(exc)) from None
        # a bad drawn value is that run's failure, not the sweep's
    out = Path(out_dir or Path("results") / f"sweep-{sf.scenario.name}")
    out.mkdir(parents=True, exist_ok=True)
    if fmu_dir is None:
        from ..build.targets import fmu_folder
        fmu_dir = fmu_folder(build_dir)
    fmus = read_fmus(fmu_dir)
    t_start = time.perf_counter()
    tasks = [dict(data=datas[i], stop_time=stop_time, t_from=t_from) for i in range(runs)]

    rows, interrupted = run_tasks(tasks, fmus, scheduler=scheduler, workers=workers,
                                  progress=progress, desc=f"sweep {sf.scenario.name}",
                                  name=sf.scenario.name,
                                  label=lambda i, row: {"run": i, **draws[i], **row},
                                  on_result=on_result)
    ordered = [rows[i] for i in sorted(rows)]
    info = {"scenario": str(sf.path or sf.scenario.name), "runs": runs, "seed": seed,
            "vary": [f"{v.key}={v.kind}{v.args}" for v in varies] or ["followers[*].seed"],
            "scheduler": scheduler or f"LocalCluster({workers} worker processes)",
            "stop_time": stop_time, "t_from": t_from, "finished": len(ordered),
            "failed": sum(r["status"] != "ok" for r in ordered), "interrupted": interrupted,
            "wall_time": time.perf_counter() - t_start}
    table = write_table(ordered, out)
    (out / "sweep.json").write_text(json.dumps(info, indent=2) + "\n")
    if ordered:
        plot_distributions(ordered, out / "distributions.png", sf.scenario.name)
    if echo is not None:
        echo(f"sweep {sf.scenario.name}: {len(ordered)}/{runs} runs finished, "
             f"{info['failed']} failed, {info['wall_time']:.1f} s; wrote {table}")
    return SweepResult(ordered, info, table)


#: dask settings of the sweep's own LocalCluster (not of a cluster given by ``--scheduler``).
#: Each periodic job of dask wakes its process and, in a worker, takes the GIL from the run;
#: with these, on 2 workers running runs, the client's process (scheduler and nannies) uses
#: 1.1 % of a core instead of 5.0 % and each worker's event loop 0.6 % instead of 2.4 %
#: (benchmarks/bench_dask_overhead.py; docs/performance.md, "Sweeps on dask").
CLUSTER_CONFIG = {
    # the statistical profiler samples the task thread every 10 ms, under the GIL
    "distributed.worker.profile.enabled": False,
    # every server (scheduler, nannies, workers) measured its event loop's latency every 20 ms
    "distributed.admin.tick.interval": "1s",
    # psutil's CPU, memory, disk and network figures every 0.5 s, for a dashboard (there is none)
    "distributed.admin.system-monitor.interval": "5s",
    # the nannies' and workers' memory limits checked every 0.1 s: once a second is enough
    "distributed.worker.memory.monitor-interval": "1s",
    # a worker gets its next run when its thread is free (no second run queued in it): no
    # run waits behind a long one in one worker while the other has nothing left
    "distributed.scheduler.worker-saturation": 1.0,
}


def expected_cost(task):
    """Steps times FMU instances of a task of :func:`run_tasks` (0 for data that fails at once)."""
    try:
        sf = from_data(task["data"])
    except ScenarioFileError:
        return 0.0
    exp = sf.scenario.experiment
    stop = exp.stop_time if task.get("stop_time") is None else task["stop_time"]
    return (stop - exp.start_time) / exp.step_size * len(sf.scenario.components)


#: What the worker processes import before their first run: they are forked from a
#: server process that imported these once (:func:`worker_start_method`).
WORKER_MODULES = ["distributed", "numpy", "fmpy", "formation_fmu.studies.sweep",
                  "formation_fmu.studies.sweep_worker", "formation_fmu.pipeline.scenario",
                  "formation_fmu.analysis.metrics", "formation_fmu.cosim.run"]

#: The environment the forkserver started with (None: not started by a sweep yet).
_forkserver_env = None


def worker_start_method():
    """How the sweep's LocalCluster starts its worker processes: ``"forkserver"`` or ``"spawn"``.

    A spawned worker starts Python, imports dask and the runner (0.6 s of CPU)
    and, when it is closed, finalizes its interpreter (0.2 s before its nanny
    sees it exit).  A worker forked from multiprocessing's forkserver (a
    single-threaded process started once per client process, which imported
    :data:`WORKER_MODULES`) does neither: it exits with ``os._exit``.  The
    forkserver's children inherit the environment it started with, so the
    forkserver is used only while ``os.environ`` is what it was then (the
    first sweep of a process starts it); otherwise the workers are spawned and
    see the environment as it is now.  They are spawned too where the
    forkserver cannot listen: its Unix socket is named in multiprocessing's
    temporary folder, and with a long ``TMPDIR`` the name does not fit in a
    socket address (108 bytes).  (A forkserver that other code of the process
    started before its first sweep is used as it is: its preload and
    environment are that code's.)
    """
    import multiprocessing
    import os
    from multiprocessing import util
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return "spawn"
    # the socket: <temporary folder>/listener-XXXXXXXX and a NUL
    if len(os.fsencode(util.get_temp_dir())) + len("/listener-XXXXXXXX") + 1 > 108:
        return "spawn"
    return "forkserver" if _forkserver_env in (None, dict(os.environ)) else "spawn"


def default_workers():
    """Worker processes of a LocalCluster by default: the CPUs this process may run on."""
    import os
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:               # no sched_getaffinity on this platform
        return os.cpu_count() or 1


def resolve_workers(workers):
    """*workers* checked (a whole number >= 1: a LocalCluster without workers would wait
    for ever), or :func:`default_workers` for None; raises SweepError."""
    if workers is None:
        return default_workers()
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise SweepError(f"--workers {workers!r}: need at least one worker process")
    return workers


def local_cluster(workers):
    """A LocalCluster of *workers* processes, one thread each, set up for runs (CLUSTER_CONFIG).

    No dashboard, and the scheduler's HTTP server (which dask starts anyway, on
    port 8787 by default, warning when it is taken) on a free port of 127.0.0.1.
    The workers are forked from a forkserver when :func:`worker_start_method`
    allows it, else spawned.
    """
    import logging
    import os

    import dask
    from dask.distributed import LocalCluster
    global _forkserver_env
    method = worker_start_method()
    starts_forkserver = method == "forkserver" and _forkserver_env is None
    config = {**CLUSTER_CONFIG, "distributed.worker.multiprocessing-method": method}
    with dask.config.set(config):
        from distributed.utils import get_mp_context
        context = get_mp_context()   # dask sets its own forkserver preload once: ours, after it
        if starts_forkserver:
            context.set_forkserver_preload(WORKER_MODULES)
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                               silence_logs=logging.ERROR)
    if starts_forkserver:
        # the nannies set dask's pre-spawn variables (OMP_NUM_THREADS, ...) before the
        # forkserver started: this is its environment
        _forkserver_env = dict(os.environ)
    return cluster


def run_tasks(tasks, fmus, scheduler=None, workers=None, progress=None, desc="runs", name="sweep",
              label=None, on_result=None):
    """Run :func:`run_one` for every task on dask and collect the rows as they finish.

    The tasks are submitted longest first (:func:`expected_cost`; equal ones in
    their order), so that the last to finish are short ones.

    Parameters
    ----------
    tasks : list of dict
        Keyword arguments of :func:`run_one` (``data``, ``stop_time``, ``t_from``,
        ``series``); the index is the task's position.
    fmus : dict
        ``{model: bytes}``, scattered to every worker once.
    scheduler : str, optional
        An existing scheduler's address; default :func:`local_cluster` of
        *workers* processes (one thread each: the FMUs run Python under the GIL;
        default :func:`default_workers`).
    label : callable, optional
        ``label(index, row)`` returns the row to keep (e.g. with the drawn values).
    on_result : callable, optional
        ``on_result(row)`` after the row is kept (it may raise KeyboardInterrupt,
        as Ctrl-C would).

    Returns
    -------
    (dict, bool)
        ``{index: row}`` of the finished tasks, and whether it was interrupted.
        A task whose future failed (KilledWorker, ...) is a row with status
        ``failed`` and the error.

    Raises
    ------
    SweepError
        *workers* is not a whole number >= 1 (a LocalCluster without workers would
        wait for ever).
    """
    if scheduler is None:
        workers = resolve_workers(workers)
    from dask.distributed import Client, as_completed
    from tqdm import tqdm
    rows = {}
    interrupted = False
    cluster = None
    if scheduler is None:
        from .sweep_worker import WorkerTemporaryFolder
        cluster = local_cluster(workers)
        client = Client(cluster)
        client.register_plugin(WorkerTemporaryFolder())
    else:
        client = Client(scheduler, timeout=30)
    bar = None
    try:
        fmus_f = client.scatter([fmus], broadcast=True)[0]
        token = hashlib.sha256(f"{time.time_ns()}".encode()).hexdigest()[:8]
        costs = [expected_cost(t) for t in tasks]
        order = sorted(range(len(tasks)), key=lambda i: -costs[i])
        futures = {client.submit(run_one, i, fmus=fmus_f, name=name,
                                 key=f"formation-run-{i}-{token}", pure=False, **tasks[i]): i
                   for i in order}
        bar = tqdm(total=len(tasks), desc=desc, unit="run", disable=(progress is False),
                   leave=False)
        failed = 0
        try:
            for fut in as_completed(futures):
                i = futures[fut]
                try:
                    row = fut.result()
                except Exception as exc:           # KilledWorker, a lost scheduler, ...
                    row = {"status": "failed", "error": f"{type(exc).__name__}: {exc}"[:500],
                           "worker": ""}
                rows[i] = row = row if label is None else label(i, row)
                failed += row["status"] != "ok"
                bar.update(1)
                bar.set_postfix(failed=failed)
                if on_result is not None:
                    on_result(row)
        except KeyboardInterrupt:
            interrupted = True
            client.cancel(list(futures))
    finally:
        if bar is not None:
            bar.close()
        client.close()
        if cluster is not None:
            cluster.close()
    return rows, interrupted


def write_table(rows, out):
    """``runs.parquet`` (pyarrow) or ``runs.csv``: every row, every column (None if missing)."""
    columns = list(dict.fromkeys(k for r in rows for k in r))
    full = [{k: r.get(k) for k in columns} for r in rows]
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        import csv
        path = Path(out) / "runs.csv"
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=columns)
            w.writeheader()
            w.writerows(full)
        return path
    path = Path(out) / "runs.parquet"
    pq.write_table(pa.Table.from_pylist(full), path)
    return path


def read_table(path):
    """The rows of a sweep table (Parquet or CSV) as a list of dicts."""
    path = Path(path)
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq
        return pq.read_table(path).to_pylist()
    import csv
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def plot_distributions(rows, path, name):
    """Histograms of the worst settling time and of the worst final errors of the runs."""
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
    for key, color, label in (("worst.final_rho_error", "tab:red", "|rho_d - rho| [m]"),
                              ("worst.final_phi_error", "tab:green", "|phi_d - phi| [rad]")):
        v = np.array([r[key] for r in ok], float)
        v = v[np.isfinite(v) & (v > 0)]
        if len(v):
            bins = np.logspace(np.log10(v.min()), np.log10(v.max()) + 1e-9, 25)
            b.hist(v, bins=bins, alpha=0.6, color=color, label=label)
    b.set_xscale("log")
    lo, hi = b.get_xlim()
    b.xaxis.set_major_locator(FixedLocator(log_ticks(lo, hi)))    # labels that do not overlap
    b.xaxis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False,
                                                        minor_thresholds=(np.inf, np.inf)))
    b.xaxis.set_minor_formatter(NullFormatter())
    b.set_xlabel("final error, worst follower")
    b.legend(fontsize=8)
    for ax in (a, b):
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))      # runs: whole numbers
    fig.suptitle(f"sweep of {name}: {len(rows)} runs")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def command(args):
    """``formation sweep FILE.toml|NAME ...``: 0 every run ok, 1 some failed, 2 bad input,
    130 interrupted (the finished runs are written)."""
    import sys

    from ..scenarios.reader import resolve
    try:
        sf = resolve(args.scenario)
        if sf is None:
            raise SweepError(f"{args.scenario}: not a scenario file (.toml) or a built-in "
                             "scenario's name")
        res = sweep(sf, args.runs, args.vary or (), seed=args.seed, out_dir=args.out,
                    scheduler=args.scheduler, workers=args.workers, stop_time=args.stop_time,
                    t_from=args.t_from, progress=False if args.no_progress else None,
                    build_dir=args.build_dir)
    except (SweepError, ScenarioFileError) as exc:
        print(f"formation sweep: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"formation sweep: {exc}", file=sys.stderr)
        return 2
    if res.info["interrupted"]:
        return 130
    return 1 if res.info["failed"] else 0
