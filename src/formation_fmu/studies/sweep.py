"""Monte Carlo sweeps of a scenario file on dask.distributed.

``formation sweep FILE.toml --runs N --vary KEY=DIST ...`` draws N parameter
sets from the sweep's seed (reproducible, in run order; a window of runs at a
time, :class:`.windows.WindowDraws`), submits the runs to a dask cluster
(a :class:`~dask.distributed.LocalCluster` of worker processes by default, an
existing scheduler with ``--scheduler ADDRESS``), several runs per dask task and at
most a window of them in flight (:func:`.sweep_runs.run_tasks`), collects the results
with :func:`~dask.distributed.as_completed` behind a progress bar and writes

``runs.parquet``
    one row per run, written as the runs finish (in that order; :func:`.windows.read_rows`
    gives them in run order): ``run``, ``status`` (``ok`` or ``failed``), ``error``,
    the drawn values (one column per key path), the metrics of
    :func:`formation_fmu.analysis.metrics.run_metrics` (``worst.*`` and per follower),
    ``wall_time`` [s] and ``worker``;
``sweep.json``
    the command's parameters, counts, wall time, whether it was interrupted, and the
    summary table (min, median, max of the worst follower's metrics over the runs
    that are ok, :func:`.windows.summary`, read from ``runs.parquet``; also printed);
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
and its error; it neither stops nor loses the others.  Ctrl-C (or SIGTERM) cancels
what has not finished and keeps the rows that have; the same command with
``--resume`` runs only the runs the table does not hold.  The client's memory does
not grow with N while the runs run; the summary and the histograms at the end are read
from the table a row group at a time, the summary's medians gathering one float column
(8 MB per 10^6 runs) (benchmarks/bench_sweep_memory.py, docs/performance.md).
"""
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormationError
from ..signals import by_signal, exit_code
from ..scenarios.reader import ScenarioFileError, from_data
from .draws import SweepError, Vary, apply_draw, check_runs
from .sweep_cluster import check_scheduler, resolve_workers
from .sweep_runs import expected_cost, run_one, run_tasks  # noqa: F401 (the sweep's API)
from .sweep_table import plot_table
from .windows import (RowsFile, WindowDraws, count_failed, earlier, finished, identity,
                      read_rows, summary, summary_lines, table_columns)

#: Runs drawn at a time (their draws and scenario data live until the run finishes).
TAKE = 256


class SweepOutputError(FormationError):
    """The sweep's table or sweep.json could not be written (exit 1); ``.result`` holds
    every finished row (:class:`SweepResult`)."""

    def __init__(self, message, result):
        super().__init__(message)
        self.result = result


# -- the sweep (client) -------------------------------------------------------------------


@dataclass
class SweepResult:
    """The sweep's facts and its table; ``rows``: the table's rows in run order, read from
    the file when first asked for (finished runs only if interrupted)."""
    info: dict
    table: Path = None
    _rows: list = None
    #: the signal that interrupted the sweep (SIGINT, SIGTERM), None if it ran to its end
    stop_signal: int = None

    @property
    def rows(self):
        if self._rows is None:
            self._rows = read_rows(self.table) if self.table is not None else []
        return self._rows


def read_fmus(fmu_dir):
    """``{model: bytes}`` of the three FMUs in *fmu_dir* (sent to the workers once)."""
    from ..build.python_fmus import MODELS
    return {m: (Path(fmu_dir) / f"{m}.fmu").read_bytes() for m in MODELS}


def sweep(sf, runs, varies=(), seed=0, out_dir=None, scheduler=None, workers=None,
          stop_time=None, t_from=None, progress=None, fmu_dir=None, build_dir="build",
          on_result=None, echo=print, resume=False, window=None, reuse=True, batch=None):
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
    resume : bool
        Keep the rows of the ``runs.parquet`` in *out_dir* and run only the runs it
        does not hold (the same scenario, seed, --vary and --stop-time: the same draws).
    window : int, optional
        Runs in flight at most (:func:`run_tasks`).
    reuse : bool
        The workers keep their FMU instances between runs (:func:`run_one`).
    batch : int, optional
        Runs per dask task (default: by the runs' wall time, :class:`.sweep_runs.Batches`);
        the rows do not depend on it.

    The rows go to ``runs.parquet`` as they finish (:class:`.windows.RowsFile`), the
    parameters are drawn a window at a time (:class:`.windows.WindowDraws`, the draws of
    :func:`.draws.draw_runs`): the client's memory does not grow with *runs*.

    Returns
    -------
    SweepResult
    """
    varies = [v if isinstance(v, Vary) else Vary.parse(v) for v in varies]
    if scheduler is None:
        workers = resolve_workers(workers)
    check_runs(runs)
    draws = WindowDraws(sf.data, runs, varies, seed)    # every value drawn and checked
    _check_times(sf, stop_time, t_from)
    probe = WindowDraws(sf.data, 1, varies, seed).take(1)[1][0]   # the keys and their types
    try:          # a key the file format does not know fails the sweep, before any run
        from_data(apply_draw(sf.data, probe), f"{sf.path or sf.scenario.name} with --vary")
    except ScenarioFileError as exc:
        if "unknown key" in str(exc):
            raise SweepError(str(exc)) from None
        # a bad drawn value is that run's failure, not the sweep's
    if scheduler is not None:
        check_scheduler(scheduler)      # before the FMUs are built: one line, bounded time
    out = Path(out_dir or Path("results") / f"sweep-{sf.scenario.name}")
    out.mkdir(parents=True, exist_ok=True)
    path = out / "runs.parquet"
    ident = identity(sf, runs, seed, draws.varies, stop_time, t_from)
    schema = table_columns(sf, probe)
    if resume:
        earlier(path, ident, [n for n, _ in schema])       # before the FMUs are built
    if fmu_dir is None:
        from ..build.targets import fmu_folder
        fmu_dir = fmu_folder(build_dir)
    fmus = read_fmus(fmu_dir)
    t_start = time.perf_counter()

    drawn = {}                          # the draws of the runs in flight
    # every run's steps and FMU instances are the probe's, unless --vary sets the experiment
    cost = ({} if any(v.key.startswith("experiment") for v in draws.varies) else
            {"cost": expected_cost({"draw": probe, "stop_time": stop_time}, sf.data)})

    def tasks():                        # drawn a window at a time, as the runs finish
        while draws.next < runs:
            first, taken = draws.take(TAKE)
            for i, d in enumerate(taken, first):
                if not done[i]:
                    drawn[i] = d
                    yield i, dict(draw=d, stop_time=stop_time, t_from=t_from, reuse=reuse,
                                  **cost)

    def labelled(i, row):
        return {"run": i, **drawn.pop(i), **row}
    done = finished(path, runs) if resume else np.zeros(runs, bool)
    counts = {"finished": int(done.sum()), "failed": 0, "resumed": int(done.sum())}
    if resume and counts["finished"]:
        counts["failed"] = count_failed(path)
    try:
        table = RowsFile(path, schema, ident, resume=resume)
    except OSError as exc:
        from ..errors import os_problem
        raise SweepOutputError(f"{os_problem(exc)} (writing {path})", None) from None

    def keep(row):
        table.write(row)
        counts["finished"] += 1
        counts["failed"] += row["status"] != "ok"
        if on_result is not None:
            on_result(row)
    interrupted = None
    try:
        with table:
            if counts["resumed"] < runs:            # else every run is in the table
                _, interrupted = run_tasks(tasks(), fmus, scheduler=scheduler, workers=workers,
                                           progress=progress, desc=f"sweep {sf.scenario.name}",
                                           name=sf.scenario.name, label=labelled,
                                           on_result=keep, window=window,
                                           total=runs - counts["resumed"], keep=False,
                                           batch=batch, base=sf.data)
    except OSError as exc:
        from ..errors import os_problem
        raise SweepOutputError(f"{os_problem(exc)} (writing {path}; the rows written before "
                               "are in it)", None) from None
    info = {"scenario": str(sf.path or sf.scenario.name), "runs": runs, "seed": seed,
            "vary": [f"{v.key}={v.kind}{v.args}" for v in varies] or ["followers[*].seed"],
            "scheduler": scheduler or f"LocalCluster({workers} worker processes)",
            "stop_time": stop_time, "t_from": t_from, "finished": counts["finished"],
            "failed": counts["failed"], "interrupted": bool(interrupted),
            "resumed": counts["resumed"], "wall_time": time.perf_counter() - t_start}
    result = SweepResult(info, path, stop_signal=interrupted or None)
    _write_outputs(result, out, sf.scenario.name)
    if echo is not None:
        if counts["finished"]:
            echo("\n".join(summary_lines(info["summary"])))
        echo(f"sweep {sf.scenario.name}: {counts['finished']}/{runs} runs finished, "
             f"{info['failed']} failed, {info['wall_time']:.1f} s; wrote {result.table}")
        if interrupted:
            echo(f"the finished runs are in {path}; the same command with --resume runs "
                 "the others")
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
    """sweep.json and the histograms (from the table on disk, which holds every finished
    row); a write that fails is a SweepOutputError naming what is kept."""
    try:
        result.info["table"] = result.table.name
        result.info["summary"] = summary(result.table)
        (out / "sweep.json").write_text(json.dumps(result.info, indent=2) + "\n")
        if result.info["summary"]["ok"] + result.info["summary"]["failed"]:
            plot_table(result.table, out / "distributions.png", name)
    except OSError as exc:
        from ..errors import os_problem
        raise SweepOutputError(f"{os_problem(exc)} (writing the sweep's results; every "
                               f"finished row is in {result.table})", result) from None

def command(args):
    """``formation sweep FILE.toml|NAME ...``: 0 every run ok; 1 some failed (a
    FormationError counting them); 130 or 143 interrupted by SIGINT or SIGTERM (the finished
    runs are written; SweepStopped); bad input raises (SweepError, ScenarioFileError: 2).
    Each error reaches the user through :func:`formation_fmu.cli.run_command`."""
    from ..scenarios import resolve
    sf = resolve(args.scenario)
    if sf is None:
        raise SweepError(f"{args.scenario}: not a scenario file (.toml) or a built-in "
                         "scenario's name")
    res = sweep(sf, args.runs, args.vary or (), seed=args.seed, out_dir=args.out,
                scheduler=args.scheduler, workers=args.workers, stop_time=args.stop_time,
                t_from=args.t_from, progress=False if args.no_progress else None,
                build_dir=args.build_dir, resume=getattr(args, "resume", False))
    if res.stop_signal is not None:
        raise SweepStopped(f"interrupted{by_signal(res.stop_signal)}: {res.info['finished']} of "
                           f"{res.info['runs']} runs finished and kept in {res.table} "
                           "(--resume runs the others)", res.stop_signal)
    if res.info["failed"]:
        raise FormationError(f"{res.info['failed']} of {res.info['runs']} runs failed (their "
                             f"status and error in {res.table})")
    return 0


class SweepStopped(FormationError):
    """A sweep interrupted by SIGINT or SIGTERM: its finished runs are written (exit 130, 143).

    >>> SweepStopped("interrupted", 15).exit_code
    143
    """

    def __init__(self, message, signum):
        super().__init__(message, exit_code=exit_code(signum))
        self.signum = signum
