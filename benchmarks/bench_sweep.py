#!/usr/bin/env python3
"""Sweep benchmark: N runs of the paper's scenario, serial against 2 dask worker processes.

Usage: python benchmarks/bench_sweep.py [--runs 40] [--stop-time 20] [--rounds 2] [--workers 2]
                                        [--plain] [--setup-only]

* serial: the N runs one after another in this process, each through
  :func:`formation_fmu.studies.sweep.run_one` (what a worker executes: the scenario
  checked, its .ssp written, the run, the metrics);
* dask: the same N runs (the same drawn seeds) through
  :func:`formation_fmu.studies.sweep.run_tasks` on a LocalCluster of ``--workers``
  worker processes (one thread each), wall time from creating the cluster to
  the last result, cluster start-up and shutdown included;
* plain (with ``--plain``): the same N runs on a ``concurrent.futures``
  ProcessPoolExecutor of ``--workers`` spawned processes (FMUs by path, one run
  per call, pool start and shutdown included): what two processes give
  without dask's machinery, so that the gap between serial and dask is split
  into what the machine gives two processes and what dask costs.

First the set-up of one run is measured alone: the CPU time of ``run_one``
for a run of one 1 ms step (the scenario checked, its .ssp written and read,
the FMUs instantiated, the metrics), median and min-max of 20 after a first
one; ``--setup-only`` stops there.

Before each round and after its dask round, :func:`capacity` measures what the
machine gives two processes at that moment: a fixed pure-Python loop (no memory
traffic, no FMU, no dask) alone, then two copies at once.  On a virtual machine
whose CPUs are shared with other guests this moves from round to round, and it
is the ceiling of any 2-process speedup.

The modes alternate for ``--rounds`` rounds (serial, [plain,] dask, serial, ...)
so that all see the same load on a shared machine; medians and min-max are
printed, with the speedup = median serial / median dask.  The machine's other
load is printed too (os.getloadavg before each round).

Each dask round is also taken apart, from the rows (each run's ``wall_time``
and ``worker``) and the time each row reached this process:

* start: from creating the cluster to the first run's start (worker processes
  started: forked from the forkserver, which the first sweep of the process starts
  and which imports dask and the runner, or spawned, each importing them,
  :func:`formation_fmu.studies.sweep_cluster.worker_start_method`; the FMUs scattered, the runs
  submitted);
* per worker: runs, busy time (sum of the runs' wall times), the first run
  against the median of the others (imports, FMU extraction and loading in a
  fresh process), idle time between its runs (scheduling, results);
* tail: how long one worker had nothing left while the other still ran;
* close: from the last result to the cluster shut down;
* CPU time: this process (the client, the scheduler and the nannies live in
  it; ``os.times``; of it, the main thread that submits and waits for the
  results), the worker processes (psutil's CPU times of every process below
  this one, the forkserver and the workers it forked included, read when each
  result arrives: what they used since the round began), against the serial
  round's CPU time.  On a machine shared
  with other load the wall times move, these CPU times much less.
"""
import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from formation_fmu.scenarios.reader import builtin  # noqa: E402
from formation_fmu.build.targets import fmu_folder  # noqa: E402
from formation_fmu.studies.draws import apply_draw, draw_runs  # noqa: E402
from formation_fmu.studies.sweep import read_fmus, run_one, run_tasks  # noqa: E402


def cpu_times():
    """(CPU time of this process, of its children that have exited) [s]."""
    t = os.times()
    return t.user + t.system, t.children_user + t.children_system


def descendants_cpu():
    """``{pid: CPU time [s]}`` of every process below this one (workers, forkserver)."""
    import psutil
    out = {}
    for p in psutil.Process().children(recursive=True):
        try:
            t = p.cpu_times()
        except psutil.Error:            # gone meanwhile
            continue
        out[p.pid] = t.user + t.system
    return out


#: A fixed piece of pure-Python work (no memory traffic, no I/O, no dask, no FMU).
LOOP = ("import time\nc = time.process_time()\ns = 0\nfor i in range({n}):\n    s += i * i % 7\n"
        "print(time.process_time() - c)")


def capacity(n=10_000_000):
    """What the machine gives two processes now: one process runs :data:`LOOP` alone, then two
    run it at once.  Returns (CPU time alone [s], mean CPU time of the two [s], 2 x alone /
    mean): the throughput of two processes against one's, the ceiling of any 2-process
    speedup at that moment (2.0 on two free cores)."""
    import subprocess
    cmd = [sys.executable, "-c", LOOP.format(n=n)]
    alone = float(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
    both = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True) for _ in range(2)]
    pair = [float(p.communicate()[0]) for p in both]
    mean = sum(pair) / 2
    return alone, mean, 2 * alone / mean


def setup_cost(datas, paths, n=20):
    """CPU time [s] of run_one for one 1 ms step: (median, min, max) of *n* after a first."""
    run_one(0, datas[0], paths, stop_time=0.001)
    cpu = []
    for i in range(n):
        c = time.process_time()
        row = run_one(i, datas[i % len(datas)], paths, stop_time=0.001)
        cpu.append(time.process_time() - c)
        assert row["status"] == "ok", row["error"]
    return statistics.median(cpu), min(cpu), max(cpu)


def dask_round(datas, fmus, stop_time, workers):
    """One dask round: (wall time, rows by index, breakdown dict)."""
    arrived = []
    c0 = cpu_times()
    d0, d1 = descendants_cpu(), {}

    def on_result(row):
        arrived.append((time.perf_counter(), row))
        d1.update(descendants_cpu())
    m0 = time.thread_time()
    t0 = time.perf_counter()
    from formation_fmu.studies.sweep_cluster import worker_start_method
    method = worker_start_method()
    got, _ = run_tasks([dict(data=d, stop_time=stop_time) for d in datas], fmus,
                       workers=workers, progress=False,
                       on_result=on_result)
    t_end = time.perf_counter()
    main_cpu = time.thread_time() - m0
    c1 = cpu_times()
    by_worker = {}
    for t, row in arrived:          # in the order they arrived: per worker, in its order
        by_worker.setdefault(row["worker"], []).append((t - row["wall_time"], t, row["wall_time"]))
    per = []
    for runs in by_worker.values():
        busy = sum(w for _, _, w in runs)
        rest = [w for _, _, w in runs[1:]] or [runs[0][2]]
        per.append({"runs": len(runs), "busy": busy, "first": runs[0][2],
                    "median": statistics.median(rest),
                    "idle": (runs[-1][1] - runs[0][0]) - busy, "end": runs[-1][1]})
    ends = [p["end"] for p in per]
    info = {"start": min(t - w for t, row in arrived for w in [row["wall_time"]]) - t0,
            "method": method, "workers": per, "tail": max(ends) - min(ends),
            "close": t_end - max(ends),
            "cpu_client": c1[0] - c0[0], "cpu_main": main_cpu,
            "cpu_workers": sum(t - d0.get(pid, 0.0) for pid, t in d1.items())}
    return t_end - t0, got, info


def plain_round(datas, paths, stop_time, workers):
    """One round on a ProcessPoolExecutor: (wall time, rows in order, CPU of the processes)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    c0 = cpu_times()
    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as ex:
        futures = [ex.submit(run_one, i, d, paths, stop_time=stop_time)
                   for i, d in enumerate(datas)]
        rows = [f.result() for f in futures]
    wall = time.perf_counter() - t0
    c1 = cpu_times()
    return wall, rows, (c1[0] - c0[0]) + (c1[1] - c0[1])


def show(info, serial_cpu):
    print(f"    start {info['start']:.2f} s (cluster, workers by {info['method']}, scatter, submit); "
          f"tail {info['tail']:.2f} s; close {info['close']:.2f} s")
    for k, p in enumerate(info["workers"]):
        print(f"    worker {k}: {p['runs']} runs, busy {p['busy']:.1f} s, first run "
              f"{p['first']:.2f} s against {p['median']:.2f} s (median of the others), "
              f"idle between runs {p['idle']:.2f} s")
    total = info["cpu_client"] + info["cpu_workers"]
    print(f"    CPU: client process {info['cpu_client']:.1f} s (its main thread, which waits "
          f"for the results: {info['cpu_main']:.2f} s), workers {info['cpu_workers']:.1f} s, "
          f"total {total:.1f} s = {total / serial_cpu:.3f} x serial ({serial_cpu:.1f} s)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--build-dir", default=str(ROOT / "build"))
    ap.add_argument("--plain", action="store_true",
                    help="also a ProcessPoolExecutor of --workers processes (no dask)")
    ap.add_argument("--setup-only", action="store_true",
                    help="measure the set-up of one run and stop")
    args = ap.parse_args(argv)
    sf = builtin("paper")
    datas = [apply_draw(sf.data, d) for d in draw_runs(sf.data, args.runs, [], seed=0)]
    fmu_dir = fmu_folder(args.build_dir)
    paths = {m: str(fmu_dir / f"{m}.fmu") for m in read_fmus(fmu_dir)}
    fmus = read_fmus(fmu_dir)
    med, lo, hi = setup_cost(datas, paths)
    print(f"set-up of one run (run_one of one 1 ms step): {med:.4f} s CPU [{lo:.4f}, {hi:.4f}], "
          f"load average {os.getloadavg()[0]:.2f}", flush=True)
    if args.setup_only:
        return
    serial, dask, serial_cpu, infos, loads, caps = [], [], [], [], [], []
    plain, plain_cpu = [], []
    for r in range(args.rounds):
        loads.append(os.getloadavg()[0])
        print(f"round {r + 1}: load average {loads[-1]:.2f}", flush=True)
        caps.append(capacity())
        t = time.perf_counter()
        c = time.process_time()
        rows = [run_one(i, d, paths, stop_time=args.stop_time) for i, d in enumerate(datas)]
        serial_cpu.append(time.process_time() - c)
        serial.append(time.perf_counter() - t)
        assert all(x["status"] == "ok" for x in rows), [x["error"] for x in rows]
        print(f"  serial   {serial[-1]:7.1f} s (CPU {serial_cpu[-1]:.1f} s)", flush=True)
        if args.plain:
            wall, prow, cpu = plain_round(datas, paths, args.stop_time, args.workers)
            plain.append(wall)
            plain_cpu.append(cpu)
            assert [x["worst.final_rho_error"] for x in prow] == \
                [x["worst.final_rho_error"] for x in rows]
            print(f"  plain x{args.workers} {wall:7.1f} s (CPU {cpu:.1f} s = "
                  f"{cpu / serial_cpu[-1]:.3f} x serial)", flush=True)
        loads.append(os.getloadavg()[0])
        wall, got, info = dask_round(datas, fmus, args.stop_time, args.workers)
        dask.append(wall)
        infos.append(info)
        assert len(got) == args.runs and all(x["status"] == "ok" for x in got.values())
        same = all(got[i]["worst.final_rho_error"] == rows[i]["worst.final_rho_error"]
                   for i in range(args.runs))
        print(f"  dask x{args.workers} {dask[-1]:7.1f} s  (same metrics as serial: {same})",
              flush=True)
        show(info, serial_cpu[-1])
        caps.append(capacity())
        print(f"    machine: two processes at once did {caps[-2][2]:.2f} x (before the round) and "
              f"{caps[-1][2]:.2f} x (after) the work of one alone (LOOP: {caps[-1][0]:.2f} s CPU "
              f"alone, {caps[-1][1]:.2f} s each of two); this round's speedup "
              f"{serial[-1] / dask[-1]:.2f}", flush=True)
    loads.append(os.getloadavg()[0])

    def fmt(v, unit=" s"):
        return f"{statistics.median(v):.1f}{unit} [{min(v):.1f}, {max(v):.1f}]"
    print(f"\n{args.runs} runs of paper, {args.stop_time:g} s each, {args.rounds} rounds, "
          f"{os.cpu_count()} CPUs, load average {min(loads):.2f} to {max(loads):.2f}")
    print(f"| serial | {fmt(serial)} |\n| dask, {args.workers} worker processes | {fmt(dask)} |")
    if plain:
        print(f"| ProcessPoolExecutor, {args.workers} processes | {fmt(plain)} |")
    print(f"speedup (median / median): {statistics.median(serial) / statistics.median(dask):.2f}")
    if plain:
        print(f"speedup of the plain processes: "
              f"{statistics.median(serial) / statistics.median(plain):.2f}; CPU time "
              f"{fmt(plain_cpu)}")
    print(f"the machine's two-process throughput (capacity(), before and after each round): "
          f"{statistics.median(c[2] for c in caps):.2f} [{min(c[2] for c in caps):.2f}, "
          f"{max(c[2] for c in caps):.2f}] x one process")
    print(f"worker start: {', '.join(i['method'] for i in infos)}")
    dask_cpu = [i["cpu_client"] + i["cpu_workers"] for i in infos]
    print(f"CPU time: serial {fmt(serial_cpu)}, dask {fmt(dask_cpu)} (client process "
          f"{fmt([i['cpu_client'] for i in infos])})")
    print("dask overheads, median of the rounds: start "
          f"{statistics.median(i['start'] for i in infos):.2f} s, tail "
          f"{statistics.median(i['tail'] for i in infos):.2f} s, close "
          f"{statistics.median(i['close'] for i in infos):.2f} s")


if __name__ == "__main__":
    main()
