"""The runs of a sweep: one run in a worker (:func:`run_one`), and many on dask (:func:`run_tasks`).

:func:`run_one` runs one drawn scenario on the worker's kept FMU instances and returns its
row (a failed run is a row too).  :func:`run_tasks` sends runs to a dask cluster a window at
a time, several per dask task (:func:`run_batch`, :class:`Batches`), and hands on each run's
row as its batch finishes; :func:`formation_fmu.studies.sweep.sweep` and the ablations
(:mod:`formation_fmu.studies.ablations`) call it.
"""
import hashlib
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from ..scenarios.reader import ScenarioFileError, from_data
from ..scenarios.schedule import ScheduleHook
from ..signals import signum_of
from .draws import SweepError, apply_draw
from .sweep_cluster import connect, resolve_workers

# -- one run (in a worker) ---------------------------------------------------------------------


#: ``(fmus, digest)`` of the last FMUs a run of this process was given: the same dict for
#: every run of a sweep in a worker (scattered once), hashed once.
_DIGEST = [None, None]


def _fmu_folder(fmus):
    """A folder holding the FMUs given as ``{model: bytes}``, written once per content in the
    dask worker's own local directory (removed with the worker), else the temporary folder."""
    if _DIGEST[0] is not fmus:
        _DIGEST[:] = fmus, hashlib.sha256(b"".join(fmus[m] for m in sorted(fmus))).hexdigest()[:16]
    digest = _DIGEST[1]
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


def run_one(index, data, fmus, stop_time=None, t_from=None, name="sweep", series=0, reuse=True,
            draw=None):
    """Run one drawn scenario and return its metrics; never raises for a failed run.

    Parameters
    ----------
    index : int
        The run's number (names it in messages).
    data : dict
        The scenario file's data with this run's values (or without them, given *draw*).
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
    draw : dict, optional
        ``{key path: value}``: this run's values, set in a copy of *data* first
        (:func:`.draws.apply_draw`; a sweep sends its scenario's data once, each run's draw).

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
        if draw is not None:
            data = apply_draw(data, draw)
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


# -- many runs on dask ---------------------------------------------------------------------


def expected_cost(task, base=None):
    """Steps times FMU instances of a task of :func:`run_tasks` (0 for data that fails at once):
    its ``cost`` if it has one, else from its ``data`` (or *base* with its ``draw``)."""
    if "cost" in task:
        return task["cost"]
    try:
        data = task["data"] if "data" in task else apply_draw(base, task["draw"])
        sf = from_data(data)
    except (ScenarioFileError, SweepError):
        return 0.0
    exp = sf.scenario.experiment
    stop = exp.stop_time if task.get("stop_time") is None else task["stop_time"]
    return (stop - exp.start_time) / exp.step_size * len(sf.scenario.components)


def run_batch(items, fmus, name="sweep", base=None):
    """:func:`run_one` of each ``(index, task)`` of *items* in turn, in one worker: their rows
    (a task with a ``draw`` and no ``data`` runs on *base*, the sweep's scenario data)."""
    return [run_one(i, fmus=fmus, name=name, **({"data": base, **task} if "draw" in task
                                                 else task)) for i, task in items]


#: [s] a batch's wall time aimed at (:func:`run_tasks`): dask's cost per task, about 12 ms
#: of event-loop CPU in the client's process and the worker (docs/performance.md, "Where a
#: worker's extra CPU went"), shared by the runs of the batch.
BATCH_SECONDS = 1.0
#: Runs in one batch at most.
MAX_BATCH = 64


class Batches:
    """How many runs go into one dask task (:func:`run_tasks`).

    *batch* given: that many (a whole number >= 1).  None: as many as take about
    :data:`BATCH_SECONDS` by the mean wall time of the runs finished so far, each
    worker's first run left out (it pays the worker's imports, its FMUs written,
    loaded and instantiated); one per task until such a run has finished (:attr:`known`);
    at most :data:`MAX_BATCH`, at most *window* / (2 threads), so that every worker
    thread has a batch running and one waiting, and, with *total* runs given, at most
    1 / (2 threads) of the runs not yet submitted (:meth:`taken`): the last batches are
    short, so that the workers finish together.
    """

    def __init__(self, batch, window, threads, total=None):
        if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int)
                                  or batch < 1):
            raise SweepError(f"batch {batch!r}: need at least one run per task")
        self.fixed = batch
        self.threads = max(1, threads)
        self.most = max(1, min(MAX_BATCH, window // (2 * self.threads)))
        self.time, self.runs = 0.0, 0
        self.left = total               # runs not yet submitted (None: not known)
        self.workers = set()            # the workers whose first run has finished

    def seen(self, row):
        """Count the wall time of a finished run (not a worker's first)."""
        worker = row.get("worker")
        if worker and worker not in self.workers:
            self.workers.add(worker)
            return
        t = row.get("wall_time")
        if isinstance(t, float) and math.isfinite(t):
            self.time += t
            self.runs += 1

    def taken(self, n):
        """*n* more runs submitted."""
        if self.left is not None:
            self.left = max(0, self.left - n)

    @property
    def known(self):
        """Whether the size comes from the runs' wall time yet (or is given)."""
        return self.fixed is not None or self.runs > 0

    @property
    def size(self):
        if self.fixed is not None:
            return self.fixed
        if not self.runs:
            return 1
        size = max(1, min(self.most, int(BATCH_SECONDS / max(self.time / self.runs, 1e-6))))
        if self.left is not None:
            size = min(size, max(1, -(-self.left // (2 * self.threads))))
        return size


def run_tasks(tasks, fmus, scheduler=None, workers=None, progress=None, desc="runs", name="sweep",
              label=None, on_result=None, window=None, total=None, keep=True, batch=None,
              base=None):
    """Run :func:`run_one` for every task on dask and collect the rows as they finish.

    At most *window* runs are in flight (submitted, not finished); finished ones
    make room for the next.  The runs go to the workers in batches, several runs per
    dask task (:func:`run_batch`, :class:`Batches`: for short runs dask's own cost
    per task would be most of a run's); each run's row is handed on by itself, as
    with one run per task, and the rows are the same.  The tasks of a list are
    submitted longest first (:func:`expected_cost`; equal ones in their order), so
    that the last to finish are short ones; an iterator's, in its order, each
    window's longest first.

    Parameters
    ----------
    tasks : list of dict, or iterable of (index, dict)
        Keyword arguments of :func:`run_one` (``data`` or ``draw``, ``stop_time``,
        ``t_from``, ``series``, ``reuse``), and optionally the run's ``cost`` (else
        :func:`expected_cost`); a list's index is the task's position.  An iterable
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
        as Ctrl-C would: the rows handed on before it are the finished ones).
    window : int, optional
        Runs in flight at most (default: 2 batches of :data:`MAX_BATCH` per worker
        thread, or 4 of *batch* runs when it is given; at least 16).
    keep : bool
        Return the rows (default); False: only hand them to *on_result* (memory
        bounded by the window, whatever the number of tasks).
    batch : int, optional
        Runs per dask task (default: by their wall time, :class:`Batches`).
    base : dict, optional
        The scenario data of the tasks that give a ``draw`` (sent to every worker once).

    Returns
    -------
    (dict, int or None)
        ``{index: row}`` of the finished tasks (empty with ``keep=False``), and
        the signal that interrupted it (SIGINT, or SIGTERM while
        :func:`formation_fmu.signals.raising`), None if it was not.  A task whose future
        failed (KilledWorker, ...) gives each of its runs a row with status ``failed``
        and the error.

    Raises
    ------
    SweepError
        *workers* is not a whole number >= 1 (a LocalCluster without workers would
        wait for ever), *batch* not one >= 1.
    """
    if scheduler is None:
        workers = resolve_workers(workers)
    Batches(batch, 2, 1)                            # checked before the cluster starts
    from dask.distributed import as_completed
    from tqdm import tqdm
    if isinstance(tasks, list):
        costs = [expected_cost(t, base) for t in tasks]
        total = len(tasks)
        order = sorted(range(len(tasks)), key=lambda i: -costs[i])
        pending = ((i, {**tasks[i], "cost": costs[i]}) for i in order)   # not parsed again
    else:
        pending = iter(tasks)
    rows = {}
    interrupted = None
    client, cluster = connect(scheduler, workers)
    bar = None
    try:
        fmus_f, base_f = client.scatter([fmus, base], broadcast=True)
        token = hashlib.sha256(f"{time.time_ns()}".encode()).hexdigest()[:8]
        threads = sum(client.nthreads().values())
        if window is None:
            window = max(16, 2 * threads * MAX_BATCH if batch is None else 4 * threads * batch)
        sizes = Batches(batch, window, threads, total)
        futures = {}                    # future -> the indices of its runs
        flying = [0]                    # runs in flight

        def submit(n):
            taken = [t for _, t in zip(range(n), pending)]
            taken.sort(key=lambda it: -expected_cost(it[1], base))
            size = sizes.size
            sizes.taken(len(taken))
            for k in range(0, len(taken), size):
                part = [(i, {n: v for n, v in t.items() if n != "cost"})
                        for i, t in taken[k:k + size]]
                fut = client.submit(run_batch, part, fmus=fmus_f, name=name, base=base_f,
                                    key=f"formation-run-{part[0][0]}-{token}", pure=False)
                futures[fut] = [i for i, _ in part]
                flying[0] += len(part)
                done.add(fut)

        done = as_completed()
        def limit():    # until the runs' time is known, one run per task, the threads' share
            return window if sizes.known else min(window, 2 * max(1, threads))
        submit(limit())
        bar = tqdm(total=total, desc=desc, unit="run", disable=(progress is False), leave=False)
        failed = 0
        try:
            for fut in done:
                indices = futures.pop(fut)
                flying[0] -= len(indices)
                try:
                    got = fut.result()
                except Exception as exc:           # KilledWorker, a lost scheduler, ...
                    error = f"{type(exc).__name__}: {exc}"[:500]
                    got = [{"status": "failed", "error": error, "worker": ""} for _ in indices]
                fut.release()
                for i, row in zip(indices, got):
                    sizes.seen(row)
                    row = row if label is None else label(i, row)
                    if keep:
                        rows[i] = row
                    failed += row["status"] != "ok"
                    bar.update(1)
                    bar.set_postfix(failed=failed)
                    if on_result is not None:
                        on_result(row)
                room = limit() - flying[0]
                if room >= sizes.size or (room > 0 and not futures):
                    submit(room)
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
