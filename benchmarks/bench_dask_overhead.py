#!/usr/bin/env python3
"""dask's own CPU use while a sweep runs: dask's defaults against the sweep's CLUSTER_CONFIG.

Usage: python benchmarks/bench_dask_overhead.py [--runs 10] [--stop-time 10] [--rounds 2]

Each round starts two LocalClusters of 2 worker processes one after the other,
both through :func:`formation_fmu.studies.sweep_cluster.local_cluster`: one with dask's
defaults (only the workers' profiler off, as the sweep had it before), one with
:data:`formation_fmu.studies.sweep_cluster.CLUSTER_CONFIG`.  Each runs the same ``--runs``
paper runs (:func:`formation_fmu.studies.sweep.run_one`), and the CPU time of each
thread is read from ``/proc/self/task`` before the first run and after the
last, in this process (the scheduler, the nannies and the client share its
"IO loop" thread; the main thread waits for the results) and in each worker
(its event loop runs in the main thread, the runs in the task thread).  The
figures are CPU time per second of wall time (% of one core) over that span:
what dask's periodic jobs take from the cores the runs need.  Such shares hold
on a loaded machine too, where wall times do not.
"""
import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from formation_fmu.studies import draws, sweep, sweep_cluster  # noqa: E402
from formation_fmu.scenarios.reader import builtin  # noqa: E402
from formation_fmu.build.targets import fmu_folder  # noqa: E402

#: What the sweep set before CLUSTER_CONFIG: dask's defaults, the profiler off.
DEFAULTS = {"distributed.worker.profile.enabled": False}


def thread_cpu():
    """``{"main" | "task" | "other": CPU seconds}`` of this process's threads."""
    import threading
    tick = os.sysconf("SC_CLK_TCK")
    names = {t.native_id: t.name for t in threading.enumerate()}
    out = {}
    for tid in os.listdir("/proc/self/task"):
        with open(f"/proc/self/task/{tid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        name = names.get(int(tid), "")
        kind = ("main" if name == "MainThread" else "io loop" if name == "IO loop"
                else "task" if "Dask-Default-Threads" in name else "other")
        out[kind] = out.get(kind, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return out


def one(config, datas, fmus, stop_time):
    """{"client io loop", "client main", "worker event loop", "worker runs"}: % of a core."""
    from dask.distributed import Client
    saved = sweep_cluster.CLUSTER_CONFIG
    sweep_cluster.CLUSTER_CONFIG = config
    try:
        cluster = sweep_cluster.local_cluster(2)
    finally:
        sweep_cluster.CLUSTER_CONFIG = saved
    with cluster, Client(cluster) as client:
        f = client.scatter([fmus], broadcast=True)[0]
        c0, w0, t0 = thread_cpu(), client.run(thread_cpu), time.perf_counter()
        futures = [client.submit(sweep.run_one, i, d, f, stop_time=stop_time, pure=False)
                   for i, d in enumerate(datas)]
        assert all(r["status"] == "ok" for r in client.gather(futures))
        c1, w1, span = thread_cpu(), client.run(thread_cpu), time.perf_counter() - t0

    def pct(a, b, k):
        return 100.0 * (b.get(k, 0.0) - a.get(k, 0.0)) / span
    return {"client io loop": pct(c0, c1, "io loop"), "client main": pct(c0, c1, "main"),
            "worker event loop": statistics.mean(pct(w0[a], w1[a], "main") for a in w1),
            "worker runs": statistics.mean(pct(w0[a], w1[a], "task") for a in w1)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--stop-time", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--build-dir", default=str(ROOT / "build"))
    args = ap.parse_args(argv)
    sf = builtin("paper")
    datas = [draws.apply_draw(sf.data, d) for d in draws.draw_runs(sf.data, args.runs, [], 0)]
    fmus = sweep.read_fmus(fmu_folder(args.build_dir))
    got = {"dask defaults": [], "CLUSTER_CONFIG": []}
    loads = []
    for r in range(args.rounds):
        for name, config in (("dask defaults", DEFAULTS), ("CLUSTER_CONFIG", sweep_cluster.CLUSTER_CONFIG)):
            loads.append(os.getloadavg()[0])
            got[name].append(one(config, datas, fmus, args.stop_time))
            print(f"round {r + 1}, {name}: " + ", ".join(
                f"{k} {v:.2f} %" for k, v in got[name][-1].items()), flush=True)
    print(f"\n{args.runs} paper runs of {args.stop_time:g} s on 2 workers, {args.rounds} rounds, "
          f"load average {min(loads):.1f} to {max(loads):.1f}; % of one core, median [min, max]")
    keys = list(got["dask defaults"][0])
    print("| | " + " | ".join(keys) + " |\n|---|" + "---|" * len(keys))
    for name, rows in got.items():
        cells = []
        for k in keys:
            v = [row[k] for row in rows]
            cells.append(f"{statistics.median(v):.2f} [{min(v):.2f}, {max(v):.2f}]")
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
