"""Monte Carlo sweeps of a scenario file on dask.distributed.

``formation sweep FILE.toml --runs N --vary KEY=DIST ...`` draws N parameter
sets from the sweep's seed (reproducible, in run order; a window of runs at a
time, :class:`.windows.WindowDraws`), submits one task per run to a dask cluster
(a :class:`~dask.distributed.LocalCluster` of worker processes by default, an
existing scheduler with ``--scheduler ADDRESS``), at most a window of them in
flight, collects the results with :func:`~dask.distributed.as_completed` behind a
progress bar and writes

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
not grow with N (benchmarks/bench_sweep_memory.py).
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
from ..signals import by_signal, exit_code, signum_of
from ..scenarios.reader import ScenarioFileError, from_data
from ..scenarios.schedule import ScheduleHook
from .draws import SweepError, Vary, apply_draw, check_runs
from .sweep_cluster import check_scheduler, connect, resolve_workers
from .sweep_table import plot_distributions
from .windows import (RowsFile, WindowDraws, columns, earlier, finished, identity, read_rows,
                      summary, summary_lines, table_columns)

#: Runs drawn at a time (their draws and scenario data live until the run finishes).
TAKE = 256
#: The table's columns the histograms read.
PLOTTED = ["status", "worst.settling_time", "worst.final_rho_error", "worst.final_phi_error"]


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


#: ``{folder: ScenarioRuns}``: the runs of this process with their FMU instances kept, one
#: per dask worker folder (a worker's .ssp files are removed with its folder).
_RUNS = {}


def scenario_runs():
    """This worker's :class:`formation_fmu.pipeline.scenario.ScenarioRuns` (made at its first run)."""
    from ..pipeline.scenario import ScenarioRuns
    try:
        from distributed import get_worker
        base = get_worker().local_directory
    except (ImportError, ValueError):
        base = None
    runs = _RUNS.get(base)
    if runs is None:
        runs = _RUNS[base] = ScenarioRuns(base)
    return runs


def run_one(index, data, fmus, stop_time=None, t_from=None, name="sweep", series=0, reuse=True):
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
    reuse : bool
        Run on the worker's kept FMU instances, reset between runs
        (:func:`scenario_runs`; the same rows as fresh ones), else on fresh instances
        from the run's own .ssp.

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
        hook = ScheduleHook(sf) if sf.schedule else None
        if reuse:               # the worker's FMU instances, reset (cosim.reuse)
            result = scenario_runs().run(sf, folder, on_step=hook, stop_time=stop,
                                         outputs=needed_outputs(pairs))
        else:
            with tempfile.TemporaryDirectory(prefix="formation-run-") as tmp:
                sim = simulation(sf, tmp, folder, compress=False, stop_time=stop,
                                 outputs=needed_outputs(pairs))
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
          on_result=None, echo=print, resume=False, window=None, reuse=True):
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

    def tasks():                        # drawn a window at a time, as the runs finish
        while draws.next < runs:
            first, taken = draws.take(TAKE)
            for i, d in enumerate(taken, first):
                if not done[i]:
                    drawn[i] = d
                    yield i, dict(data=apply_draw(sf.data, d), stop_time=stop_time,
                                  t_from=t_from, reuse=reuse)

    def labelled(i, row):
        return {"run": i, **drawn.pop(i), **row}
    done = finished(path, runs) if resume else np.zeros(runs, bool)
    counts = {"finished": int(done.sum()), "failed": 0, "resumed": int(done.sum())}
    if resume and counts["finished"]:
        counts["failed"] = int((columns(path, ["status"])["status"] != "ok").sum())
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
                                           total=runs - counts["resumed"], keep=False)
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
        plotted = columns(result.table, PLOTTED)
        if len(plotted["status"]):
            plot_distributions(plotted, out / "distributions.png", name)
    except OSError as exc:
        from ..errors import os_problem
        raise SweepOutputError(f"{os_problem(exc)} (writing the sweep's results; every "
                               f"finished row is in {result.table})", result) from None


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
              label=None, on_result=None, window=None, total=None, keep=True):
    """Run :func:`run_one` for every task on dask and collect the rows as they finish.

    At most *window* runs are in flight (submitted, not finished); each finished
    one makes room for the next.  The tasks of a list are submitted longest first
    (:func:`expected_cost`; equal ones in their order), so that the last to
    finish are short ones; an iterator's, in its order, each window's longest
    first.

    Parameters
    ----------
    tasks : list of dict, or iterable of (index, dict)
        Keyword arguments of :func:`run_one` (``data``, ``stop_time``, ``t_from``,
        ``series``, ``reuse``); a list's index is the task's position.  An iterable
        of pairs is taken as the window empties (give *total* for the progress bar).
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
    window : int, optional
        Runs in flight at most (default: 4 per worker thread, at least 16).
    keep : bool
        Return the rows (default); False: only hand them to *on_result* (memory
        bounded by the window, whatever the number of tasks).

    Returns
    -------
    (dict, int or None)
        ``{index: row}`` of the finished tasks (empty with ``keep=False``), and
        the signal that interrupted it (SIGINT, or SIGTERM while
        :func:`formation_fmu.signals.raising`), None if it was not.  A task whose future failed (KilledWorker,
        ...) is a row with status ``failed`` and the error.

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
    if isinstance(tasks, list):
        costs = [expected_cost(t) for t in tasks]
        total = len(tasks)
        pending = iter([(i, tasks[i]) for i in sorted(range(len(tasks)), key=lambda i: -costs[i])])
    else:
        pending = iter(tasks)
    rows = {}
    interrupted = None
    client, cluster = connect(scheduler, workers)
    bar = None
    try:
        fmus_f = client.scatter([fmus], broadcast=True)[0]
        token = hashlib.sha256(f"{time.time_ns()}".encode()).hexdigest()[:8]
        if window is None:
            window = max(16, 4 * sum(client.nthreads().values()))
        futures = {}

        def submit(n):
            batch = [t for _, t in zip(range(n), pending)]
            batch.sort(key=lambda it: -expected_cost(it[1]))
            for i, task in batch:
                fut = client.submit(run_one, i, fmus=fmus_f, name=name,
                                    key=f"formation-run-{i}-{token}", pure=False, **task)
                futures[fut] = i
                done.add(fut)

        done = as_completed()
        submit(window)
        bar = tqdm(total=total, desc=desc, unit="run", disable=(progress is False), leave=False)
        failed = 0
        try:
            for fut in done:
                i = futures.pop(fut)
                try:
                    row = fut.result()
                except Exception as exc:           # KilledWorker, a lost scheduler, ...
                    row = {"status": "failed", "error": f"{type(exc).__name__}: {exc}"[:500],
                           "worker": ""}
                fut.release()
                row = row if label is None else label(i, row)
                if keep:
                    rows[i] = row
                failed += row["status"] != "ok"
                bar.update(1)
                bar.set_postfix(failed=failed)
                if on_result is not None:
                    on_result(row)
                if len(futures) < window:
                    submit(window - len(futures))
        except KeyboardInterrupt as exc:       # Ctrl-C, or SIGTERM (signals.Stop)
            interrupted = signum_of(exc)
            client.cancel(list(futures))
    finally:
        if bar is not None:
            bar.close()
        client.close()
        if cluster is not None:
            cluster.close()
    return rows, interrupted


def command(args):
    """``formation sweep FILE.toml|NAME ...``: 0 every run ok; 1 some failed (a
    FormationError counting them); 130 or 143 interrupted by SIGINT or SIGTERM (the finished
    runs are written; SweepStopped); bad input raises (SweepError, ScenarioFileError: 2).
    Each error reaches the user through :func:`formation_fmu.cli.run_command`."""
    from ..scenarios.reader import resolve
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
