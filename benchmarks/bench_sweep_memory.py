#!/usr/bin/env python3
"""A sweep in bounded memory (issue 21): the resident memory of the sweep's client process (the
client, the LocalCluster's scheduler and its nannies live in it) for 10^4, 10^5 and 10^6 short runs.

Usage: python benchmarks/bench_sweep_memory.py [--runs 10000 100000 1000000] [--stop-time 0.05]
                                               [--max-seconds 1200] [--workers 2]
                                               [--fmu-dir build/fmus-native] [--batch N]

Each N runs in a child process of its own (nothing left over from another N):
``studies.sweep.sweep(paper, N, stop_time=0.05, t_from=0.02)`` on native FMUs, 2
workers, the followers' seeds drawn as ``formation sweep paper --runs N`` draws them,
rows streamed to a ``runs.parquet`` in a temporary folder.  A thread samples the RSS
of the child (psutil) and of its worker processes once a second, with the count of
finished runs.  A sweep not done after ``--max-seconds`` is interrupted as Ctrl-C
would (its finished rows kept); its figures are those of the runs it did, and say so.
The runs go several per dask task as a sweep sends them (``--batch N``: N per task;
``--batch 1``: one per task, as before the batches).

Printed per N: runs finished and runs per second; the client's RSS as the median
[min, max] of its samples once 5 % of the runs (at least 200) have finished (the
steady part), its peak (the kernel's ``ru_maxrss`` of the process, which the 1 s samples
can miss: the summary and the figures at the end are brief), and the peak's ratio to the
smallest N's peak (flat: <= 1.25); the workers' peak RSS beside it.  The load average is printed.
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


def child(args):
    import psutil

    from formation_fmu.scenarios.reader import builtin
    from formation_fmu.studies.sweep import sweep
    me = psutil.Process()
    samples, finished, stop = [], [0], threading.Event()
    t0 = time.perf_counter()

    def workers_rss():
        total = 0
        for p in me.children(recursive=True):
            try:
                total = max(total, p.memory_info().rss)
            except psutil.Error:
                pass
        return total

    def sample():
        while not stop.wait(1.0):
            samples.append((time.perf_counter() - t0, finished[0], me.memory_info().rss,
                            workers_rss()))
    threading.Thread(target=sample, daemon=True).start()
    deadline = time.perf_counter() + args.max_seconds

    def on_result(row):
        finished[0] += 1
        if time.perf_counter() > deadline:
            raise KeyboardInterrupt
    with tempfile.TemporaryDirectory(prefix="bench-sweep-memory-") as tmp:
        res = sweep(builtin("paper"), args.child, seed=0, out_dir=tmp, workers=args.workers,
                    stop_time=args.stop_time, t_from=args.stop_time * 0.4,
                    fmu_dir=Path(args.fmu_dir), progress=False, echo=None,
                    on_result=on_result, batch=args.batch)
        size = (Path(tmp) / "runs.parquet").stat().st_size
    stop.set()
    import resource            # the kernel's own peak of this process (KiB on Linux): what a
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024   # 1 s sample can miss
    print(json.dumps({"runs": args.child, "finished": res.info["finished"], "maxrss": maxrss,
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
                             + (["--batch", str(args.batch)] if args.batch else []),
                             capture_output=True, text=True)
        if out.returncode != 0:
            raise SystemExit(f"N = {n}: exit {out.returncode}\n{out.stderr[-3000:]}")
        r = json.loads(out.stdout.strip().splitlines()[-1])
        results.append(r)
        print(f"  N = {n}: {r['finished']} runs in {r['wall_time']:.0f} s"
              f"{' (interrupted at the time limit)' if r['interrupted'] else ''}, "
              f"{len(r['samples'])} samples, load {os.getloadavg()[0]:.2f}", flush=True)
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    mib = 2 ** 20
    base = None
    where = []
    print(f"paper scenario, {args.stop_time:g} s per run, native FMUs, {args.workers} workers, "
          f"{args.batch or 'batches of'} runs per dask task{'' if args.batch else ' by wall time'}; "
          "RSS in MiB, median [min, max] of the samples once 5 % of the runs had finished\n")
    print("| runs asked | runs finished | runs/s | client process RSS (steady) | client peak "
          "| peak / first N's | worker peak | runs.parquet |")
    print("|---|---|---|---|---|---|---|---|")
    for r in results:
        start = max(200, 0.05 * r["finished"])
        steady = [s[2] / mib for s in r["samples"] if s[1] >= start] or \
            [s[2] / mib for s in r["samples"]]
        peak = max(max(s[2] for s in r["samples"]), r.get("maxrss", 0)) / mib
        wpeak = max(s[3] for s in r["samples"]) / mib
        base = base or peak
        done = f"{r['finished']}" + (" (time limit)" if r["interrupted"] else "")
        at = max(r["samples"], key=lambda x: x[2])
        where.append(f"N = {r['runs']}: client peak {at[2] / mib:.1f} MiB at {at[0]:.0f} s of "
                     f"{r['wall_time']:.0f} s, {at[1]} runs finished; the last sample "
                     f"{r['samples'][-1][2] / mib:.1f} MiB at {r['samples'][-1][0]:.0f} s; "
                     f"the kernel's peak (ru_maxrss) {r.get('maxrss', 0) / mib:.1f} MiB")
        print(f"| {r['runs']} | {done} | {r['finished'] / r['wall_time']:.0f} "
              f"| {statistics.median(steady):.1f} [{min(steady):.1f}, {max(steady):.1f}] "
              f"| {peak:.1f} | {peak / base:.2f} | {wpeak:.1f} "
              f"| {r['table_bytes'] / mib:.1f} MiB |")
    print()
    for line in where:
        print(line)


if __name__ == "__main__":
    sys.exit(main())
