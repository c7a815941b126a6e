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
import hashlib
import json
import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormationError
from ..scenarios.reader import ScenarioFileError, from_data
from ..scenarios.schedule import ScheduleHook
from .draws import SweepError, Vary, apply_draw, draw_runs
from .sweep_cluster import check_scheduler, connect, resolve_workers
from .sweep_table import plot_distributions, write_table_with_reason


class SweepOutputError(FormationError):
    """The sweep's table or sweep.json could not be written (exit 1); ``.result`` holds
    every finished row (:class:`SweepResult`)."""

    def __init__(self, message, result):
        super().__init__(message)
        self.result = result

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
    _check_times(sf, stop_time, t_from)
    datas = [apply_draw(sf.data, d) for d in draws]
    try:          # a key the file format does not know fails the sweep, before any run
        from_data(datas[0], f"{sf.path or sf.scenario.name} with --vary")
    except ScenarioFileError as exc:
        if "unknown key" in str(exc):
            raise SweepError(str(exc)) from None
        # a bad drawn value is that run's failure, not the sweep's
    if scheduler is not None:
        check_scheduler(scheduler)      # before the FMUs are built: one line, bounded time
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
    result = SweepResult(ordered, info, None)
    _write_outputs(result, out, sf.scenario.name)
    if echo is not None:
        echo(f"sweep {sf.scenario.name}: {len(ordered)}/{runs} runs finished, "
             f"{info['failed']} failed, {info['wall_time']:.1f} s; wrote {result.table}")
    return result


def _check_times(sf, stop_time, t_from):
    """SweepError unless --stop-time ends the file's run on its grid and --t-from is finite."""
    if stop_time is not None:
        data = {k: v for k, v in sf.data.items() if k != "schedule"}   # its times: the file's
        data["experiment"] = {**data.get("experiment", {}), "stop_time": stop_time}
        try:
            from_data(data, str(sf.path or sf.scenario.name))
        except ScenarioFileError as exc:
            reason = str(exc)
            key = "experiment.stop_time = "
            if key in reason:
                reason = reason.split(key, 1)[1].split(": ", 1)[-1]
            raise SweepError(f"--stop-time {stop_time!r}: {reason}") from None
    if t_from is not None and (isinstance(t_from, bool) or not isinstance(t_from, (int, float))
                               or not math.isfinite(t_from)):
        raise SweepError(f"--t-from {t_from!r}: not a finite number")


def _write_outputs(result, out, name):
    """sweep.json, the table and the histograms; every finished row is in the table (a CSV
    if pyarrow refuses their types) or, if a write fails, in the SweepOutputError raised."""
    try:
        result.table, reason = write_table_with_reason(result.rows, out)
        if reason is not None:
            result.info["table_note"] = reason
        result.info["table"] = result.table.name
        (out / "sweep.json").write_text(json.dumps(result.info, indent=2) + "\n")
        if result.rows:
            plot_distributions(result.rows, out / "distributions.png", name)
    except OSError as exc:
        from ..errors import os_problem
        raise SweepOutputError(f"{os_problem(exc)} (writing the sweep's results; "
                               f"{len(result.rows)} finished rows in memory only)",
                               result) from None


def expected_cost(task):
    """Steps times FMU instances of a task of :func:`run_tasks` (0 for data that fails at once)."""
    try:
        sf = from_data(task["data"])
    except ScenarioFileError:
        return 0.0
    exp = sf.scenario.experiment
    stop = exp.stop_time if task.get("stop_time") is None else task["stop_time"]
    return (stop - exp.start_time) / exp.step_size * len(sf.scenario.components)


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
    from dask.distributed import as_completed
    from tqdm import tqdm
    rows = {}
    interrupted = False
    client, cluster = connect(scheduler, workers)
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


def command(args):
    """``formation sweep FILE.toml|NAME ...``: 0 every run ok, 1 some failed, 130 interrupted
    (the finished runs are written); bad input raises (SweepError, ScenarioFileError: 2)."""
    from ..scenarios.reader import resolve
    sf = resolve(args.scenario)
    if sf is None:
        raise SweepError(f"{args.scenario}: not a scenario file (.toml) or a built-in "
                         "scenario's name")
    res = sweep(sf, args.runs, args.vary or (), seed=args.seed, out_dir=args.out,
                scheduler=args.scheduler, workers=args.workers, stop_time=args.stop_time,
                t_from=args.t_from, progress=False if args.no_progress else None,
                build_dir=args.build_dir)
    if res.info["interrupted"]:
        return 130
    return 1 if res.info["failed"] else 0
