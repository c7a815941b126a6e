#!/usr/bin/env python3
"""A sweep in bounded memory (issue 21): the resident memory of the sweep's client process (the
client, the LocalCluster's scheduler and its nannies live in it) for 10^4, 10^5 and 10^6 short runs.

Usage: python benchmarks/bench_sweep_memory.py [--runs 10000 100000 1000000] [--stop-time 0.05]
                                               [--max-seconds 1200] [--workers 2]
                                               [--fmu-dir build/fmus-native] [--batch N]
                                               [--scheduler-process]

Each N runs in a child process of its own (nothing left over from another N):
``studies.sweep.sweep(paper, N, stop_time=0.05, t_from=0.02)`` on native FMUs, 2
workers, the followers' seeds drawn as ``formation sweep paper --runs N`` draws them,
rows streamed to a ``runs.parquet`` in a temporary folder.  A thread samples the RSS
of the child (psutil) and of its worker processes once a second, with the count of
finished runs.  A sweep not done after ``--max-seconds`` is interrupted as Ctrl-C
would (its finished rows kept); its figures are those of the runs it did, and say so.
The runs go several per dask task as a sweep sends them (``--batch N``: N per task;
``--batch 1``: one per task, as before the batches).

``--scheduler-process``: the scheduler in a process of its own, to measure it apart from the
client: ``dask scheduler`` and ``--workers`` ``dask worker`` processes (one thread each) on
127.0.0.1 with the settings of the sweep's own LocalCluster
(``studies.sweep_cluster.CLUSTER_CONFIG``, as DASK_* variables), the sweep given their
address (``--scheduler``); the client's process is then the client alone, and the
scheduler's RSS is sampled, with its kernel peak (VmHWM) at the end, beside it.

Printed per N: runs finished and runs per second; the client's RSS as the median
[min, max] of its samples once 5 % of the runs (at least 200) have finished (the
steady part), its peak (the kernel's ``ru_maxrss`` of the process, which the 1 s samples
can miss: the summary and the figures at the end are brief), each with its ratio to the
first N's (flat: <= 1.25); the same of the scheduler with ``--scheduler-process``; the
workers' peak RSS beside them.  The load average is printed.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def dask_env():
    """The environment of the scheduler and worker processes: the LocalCluster's settings."""
    from formation_fmu.studies.sweep_cluster import CLUSTER_CONFIG
    env = dict(os.environ)
    for key, value in CLUSTER_CONFIG.items():
        env["DASK_" + "__".join(key.replace("-", "_").upper().split("."))] = str(value)
    return env


def start_cluster(workers, folder):
    """``(address, scheduler process, [processes])``: ``dask scheduler`` and *workers*
    ``dask worker`` processes on 127.0.0.1 (their log in *folder*)."""
    dask = Path(sys.executable).with_name("dask")
    log = open(Path(folder) / "dask.log", "w")
    sched_file = Path(folder) / "scheduler.json"
    common = ["--host", "127.0.0.1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
    env = dask_env()
    sched = subprocess.Popen([str(dask), "scheduler", "--port", "0", "--scheduler-file",
                              str(sched_file), *common], stdout=log, stderr=subprocess.STDOUT,
                             env=env, start_new_session=True)
    deadline = time.monotonic() + 120
    while not sched_file.is_file() and time.monotonic() < deadline:
        time.sleep(0.2)
    address = json.loads(sched_file.read_text())["address"]
    procs = [subprocess.Popen([str(dask), "worker", address, "--nworkers", "1", "--nthreads",
                               "1", *common], stdout=log, stderr=subprocess.STDOUT, env=env,
                              start_new_session=True) for _ in range(workers)]
    from dask.distributed import Client
    with Client(address, timeout=60) as c:
        c.wait_for_workers(workers, timeout=120)
    return address, sched, procs


def stop_cluster(procs):
    import signal
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


def vm_hwm(pid):
    """The kernel's peak RSS of process *pid* [bytes] (VmHWM; 0 if unknown)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def child(args):
    import psutil

    from formation_fmu.scenarios.reader import builtin
    from formation_fmu.studies.sweep import sweep
    me = psutil.Process()
    samples, finished, stop = [], [0], threading.Event()
    cluster = tempfile.TemporaryDirectory(prefix="bench-sweep-cluster-")
    address, sched, procs = (start_cluster(args.workers, cluster.name) if args.scheduler_process
                             else (None, None, []))
    sched_ps = psutil.Process(sched.pid) if sched is not None else None
    t0 = time.perf_counter()

    def rss(p):
        try:
            return p.memory_info().rss
        except psutil.Error:
            return 0

    def workers_rss():
        total = 0
        for p in me.children(recursive=True):
            if sched is None or p.pid != sched.pid:
                total = max(total, rss(p))
        return total

    def sample():
        while not stop.wait(1.0):
            samples.append((time.perf_counter() - t0, finished[0], me.memory_info().rss,
                            workers_rss(), rss(sched_ps) if sched_ps is not None else 0))
    threading.Thread(target=sample, daemon=True).start()
    deadline = time.perf_counter() + args.max_seconds

    def on_result(row):
        finished[0] += 1
        if time.perf_counter() > deadline:
            raise KeyboardInterrupt
    try:
        with tempfile.TemporaryDirectory(prefix="bench-sweep-memory-") as tmp:
            res = sweep(builtin("paper"), args.child, seed=0, out_dir=tmp,
                        workers=None if address else args.workers, scheduler=address,
                        stop_time=args.stop_time, t_from=args.stop_time * 0.4,
                        fmu_dir=Path(args.fmu_dir), progress=False, echo=None,
                        on_result=on_result, batch=args.batch)
            size = (Path(tmp) / "runs.parquet").stat().st_size
        stop.set()
        sched_hwm = vm_hwm(sched.pid) if sched is not None else 0
    finally:
        stop_cluster(([sched] if sched is not None else []) + procs)
        cluster.cleanup()
    import resource            # the kernel's own peak of this process (KiB on Linux): what a
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024   # 1 s sample can miss
    print(json.dumps({"runs": args.child, "finished": res.info["finished"], "maxrss": maxrss,
                      "scheduler_hwm": sched_hwm,
                      "failed": res.info["failed"], "interrupted": res.info["interrupted"],
                      "wall_time": res.info["wall_time"], "table_bytes": size,
                      "samples": samples}))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--stop-time", type=float, default=0.05)
    ap.add_argument("--max-seconds", type=float, default=1200.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--fmu-dir", default=str(ROOT / "build/fmus-native"))
    ap.add_argument("--batch", type=int, help="runs per dask task (default: as a sweep sends them)")
    ap.add_argument("--scheduler-process", action="store_true",
                    help="dask scheduler and workers as processes of their own (the client alone "
                         "in the client's process; the scheduler's RSS apart)")
    ap.add_argument("--save", help="write the measurements (JSON) to this file too")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        return child(args)
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    results = []
    for n in args.runs:
        out = subprocess.run([sys.executable, __file__, "--child", str(n), "--stop-time",
                              str(args.stop_time), "--max-seconds", str(args.max_seconds),
                              "--workers", str(args.workers), "--fmu-dir", args.fmu_dir]
                             + (["--batch", str(args.batch)] if args.batch else [])
                             + (["--scheduler-process"] if args.scheduler_process else []),
                             capture_output=True, text=True)
        if out.returncode != 0:
            raise SystemExit(f"N = {n}: exit {out.returncode}\n{out.stderr[-3000:]}")
        r = json.loads(out.stdout.strip().splitlines()[-1])
        results.append(r)
        print(f"  N = {n}: {r['finished']} runs in {r['wall_time']:.0f} s"
              f"{' (interrupted at the time limit)' if r['interrupted'] else ''}, "
              f"{len(r['samples'])} samples, load {os.getloadavg()[0]:.2f}", flush=True)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    if args.save:
        Path(args.save).write_text(json.dumps(results) + "\n")
    report(results, args)


def report(results, args):
    """The table of *results*: steady RSS (median [min, max] of the samples once 5 % of the
    runs, at least 200, had finished) and peak of the client and (apart) the scheduler, each
    with its ratio to the first N's."""
    mib = 2 ** 20
    apart = args.scheduler_process
    base = {}
    where = []
    print(f"paper scenario, {args.stop_time:g} s per run, native FMUs, {args.workers} workers, "
          f"{args.batch or 'batches of'} runs per dask task{'' if args.batch else ' by wall time'}, "
          + ("the scheduler in a process of its own" if apart else
             "the LocalCluster's scheduler in the client's process")
          + "; RSS in MiB, steady: median [min, max] of the samples once 5 % of the runs had "
          "finished; ratios to the first N's\n")
    print("| runs asked | runs finished | runs/s | client RSS, steady | / first | client peak "
          "| / first | scheduler RSS, steady | / first | scheduler peak | / first "
          "| worker peak | runs.parquet |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")

    def ratio(name, value):
        base.setdefault(name, value)
        return f"{value / base[name]:.2f}"
    for r in results:
        start = max(200, 0.05 * r["finished"])
        kept = [s for s in r["samples"] if s[1] >= start] or r["samples"]
        steady = [s[2] / mib for s in kept]
        peak = max(max(s[2] for s in r["samples"]), r.get("maxrss", 0)) / mib
        wpeak = max(s[3] for s in r["samples"]) / mib
        done = f"{r['finished']}" + (" (time limit)" if r["interrupted"] else "")
        med = statistics.median(steady)
        cells = [f"{med:.1f} [{min(steady):.1f}, {max(steady):.1f}]", ratio("steady", med),
                 f"{peak:.1f}", ratio("peak", peak)]
        if apart:
            ssteady = [s[4] / mib for s in kept]
            speak = max(max(s[4] for s in r["samples"]), r.get("scheduler_hwm", 0)) / mib
            smed = statistics.median(ssteady)
            cells += [f"{smed:.1f} [{min(ssteady):.1f}, {max(ssteady):.1f}]",
                      ratio("ssteady", smed), f"{speak:.1f}", ratio("speak", speak)]
        else:
            cells += ["in the client's"] + ["-"] * 3
        at = max(r["samples"], key=lambda x: x[2])
        where.append(f"N = {r['runs']}: client peak {at[2] / mib:.1f} MiB at {at[0]:.0f} s of "
                     f"{r['wall_time']:.0f} s, {at[1]} runs finished; the last sample "
                     f"{r['samples'][-1][2] / mib:.1f} MiB at {r['samples'][-1][0]:.0f} s; "
                     f"the kernel's peak (ru_maxrss) {r.get('maxrss', 0) / mib:.1f} MiB"
                     + (f"; the scheduler's kernel peak (VmHWM) "
                        f"{r.get('scheduler_hwm', 0) / mib:.1f} MiB, its last sample "
                        f"{r['samples'][-1][4] / mib:.1f} MiB" if apart else ""))
        print(f"| {r['runs']} | {done} | {r['finished'] / r['wall_time']:.0f} | "
              + " | ".join(cells) + f" | {wpeak:.1f} | {r['table_bytes'] / mib:.1f} MiB |")
    print()
    for line in where:
        print(line)


if __name__ == "__main__":
    sys.exit(main())
