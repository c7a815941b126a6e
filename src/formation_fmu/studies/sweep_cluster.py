"""The dask cluster a sweep runs on: its own LocalCluster, or an existing scheduler, checked.

:func:`local_cluster` starts the sweep's own workers (forked from a forkserver
that imported the runner once, :func:`worker_start_method`) with the settings
of :data:`CLUSTER_CONFIG`.  :func:`check_scheduler` looks at a ``--scheduler``
address before dask does: the form ``tcp://HOST:PORT``, a TCP connection within
:data:`CONNECT_TIMEOUT`, and the first frame a dask server sends on every new
connection (its handshake: an 8-byte length, then at most
:data:`MAX_HANDSHAKE` bytes) within :data:`HANDSHAKE_TIMEOUT`.  dask's own
client writes first and then waits without a bound, so an HTTP server on the
port hung it for minutes and a proxy's answer read as a length made it
allocate 3.07 EiB; here either is one line and exit 2, an address nobody
answers on exit 1 (:class:`SchedulerUnreachable`).
"""
import socket
import struct
import time

from ..errors import FormationError
from .draws import SweepError

#: [s] to open the TCP connection to a ``--scheduler``.
CONNECT_TIMEOUT = 10.0
#: [s] for its first frame (a dask server sends it at once).
HANDSHAKE_TIMEOUT = 10.0
#: Largest first frame taken for a dask handshake [bytes] (dask's are a few hundred).
MAX_HANDSHAKE = 2**20


class SchedulerUnreachable(FormationError):
    """A ``--scheduler`` address nobody answers on (exit 1: the address may be right)."""


def scheduler_address(address):
    """``(host, port)`` of a ``--scheduler`` given as ``tcp://HOST:PORT`` or ``HOST:PORT``.

    Examples
    --------
    >>> scheduler_address("tcp://127.0.0.1:8786")
    ('127.0.0.1', 8786)
    >>> scheduler_address("not-an-address")
    Traceback (most recent call last):
    ...
    formation_fmu.studies.draws.SweepError: --scheduler not-an-address: not a dask scheduler address (tcp://HOST:PORT)
    """
    text = address[len("tcp://"):] if address.startswith("tcp://") else address
    host, sep, port = text.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if "://" in text or not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise SweepError(f"--scheduler {address}: not a dask scheduler address (tcp://HOST:PORT)")
    return host, int(port)


def _read(sock, n, deadline):
    data = b""
    while len(data) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise socket.timeout
        sock.settimeout(left)
        chunk = sock.recv(min(n - len(data), 2**16))
        if not chunk:
            raise ConnectionResetError("closed")
        data += chunk
    return data


def check_scheduler(address):
    """Raise unless a dask scheduler answers at *address* (see the module); return *address*.

    Raises
    ------
    SweepError
        Not an address; something answers that is no dask server (exit 2).
    SchedulerUnreachable
        No connection within :data:`CONNECT_TIMEOUT` (refused, unreachable; exit 1).
    """
    host, port = scheduler_address(address)
    try:
        sock = socket.create_connection((host, port), timeout=CONNECT_TIMEOUT)
    except OSError as exc:
        reason = "timed out" if isinstance(exc, socket.timeout) else (exc.strerror or str(exc))
        raise SchedulerUnreachable(f"--scheduler {address}: cannot reach {host}:{port} "
                                   f"({reason})") from None
    with sock:
        deadline = time.monotonic() + HANDSHAKE_TIMEOUT
        try:
            (size,) = struct.unpack("<Q", _read(sock, 8, deadline))
            if not 0 < size <= MAX_HANDSHAKE:
                raise SweepError(f"--scheduler {address}: not a dask scheduler ({host}:{port} "
                                 f"answered with a frame of {size} bytes; a dask handshake is "
                                 f"at most {MAX_HANDSHAKE})")
            _read(sock, size, deadline)
        except (socket.timeout, OSError):
            raise SweepError(f"--scheduler {address}: no dask handshake from {host}:{port} "
                             f"within {HANDSHAKE_TIMEOUT:g} s (not a dask scheduler?)") from None
    return address


def connect(scheduler, workers):
    """``(client, cluster)``: a Client of the sweep's own :func:`local_cluster` of *workers*
    processes (cluster None with *scheduler*: a Client of that scheduler, checked first)."""
    import dask
    from dask.distributed import Client
    if scheduler is None:
        from .sweep_worker import WorkerTemporaryFolder
        cluster = local_cluster(workers)
        with dask.config.set(CLIENT_CONFIG):
            client = Client(cluster)
        client.register_plugin(WorkerTemporaryFolder())
        return client, cluster
    check_scheduler(scheduler)
    with dask.config.set(CLIENT_CONFIG):
        return Client(scheduler, timeout=30), None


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
    # glibc's default malloc in the workers: dask's MALLOC_TRIM_THRESHOLD_=65536 (set in the
    # nannies' environment before the worker starts) also fixes the mmap threshold at 128 KiB,
    # so that each of a run's arrays above it (its result, every 20,001-row column of the
    # metrics) is mapped and unmapped anew: 1,367 page faults and 2-3 ms of CPU per paper run
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # every batched stream of dask (scheduler to each worker, client to scheduler) keeps its
    # last messages sent, 1,000 by default, for debugging: the scheduler's compute-task
    # messages hold their tasks, with every run's draws; with 1,000 of them the scheduler grew
    # by 45 MiB from 10^4 to 10^5 runs (docs/performance.md, "A sweep in bounded memory")
    "distributed.admin.low-level-log-length": 16,
}

#: Set in the client's process while it connects (its own batched stream to the scheduler).
CLIENT_CONFIG = {"distributed.admin.low-level-log-length":
                 CLUSTER_CONFIG["distributed.admin.low-level-log-length"]}


#: What the worker processes import before their first run: they are forked from a
#: server process that imported these once (:func:`worker_start_method`).
WORKER_MODULES = ["distributed", "numpy", "fmpy", "formation_fmu.studies.sweep",
                  "formation_fmu.studies.sweep_runs",
                  "formation_fmu.studies.draws", "formation_fmu.studies.sweep_cluster",
                  "formation_fmu.studies.sweep_worker", "formation_fmu.pipeline.scenario",
                  "formation_fmu.analysis.metrics", "formation_fmu.cosim.run",
                  "formation_fmu.cosim.reuse"]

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


