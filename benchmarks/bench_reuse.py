#!/usr/bin/env python3
"""Sweep runs at the stepping loop's cost (issue 21): N native paper runs on 2 dask workers, kept
instances against fresh ones, beside the bound 2 / (stepping loop of one run).

Usage: python benchmarks/bench_reuse.py [--runs 1000] [--rounds 2] [--workers 2]
                                        [--stop-time 20] [--fmu-dir build/fmus-native]
                                        [--batch N]

Each round, in this order (reversed every other round):

* ``loop``: the stepping loop of one run alone, in this process: 10 runs of the paper
  scenario (the sweep's recorded outputs, ``analysis.metrics.needed_outputs``) after one
  warm-up, each run's ``summary.step_wall_time``; median; beside it the wall time of
  that run's metrics (``run_metrics``, which every sweep run computes), median.  The bound of any sweep on
  W workers is W / that time (runs per second), every run's set-up, metrics and dask's
  share counted as zero;
* ``reuse``: :func:`formation_fmu.studies.sweep.run_tasks` of N runs (followers' seeds
  drawn as ``formation sweep`` draws them) on a LocalCluster of W one-thread workers,
  each worker keeping its FMU instances between runs
  (:class:`formation_fmu.pipeline.scenario.ScenarioRuns`, ``fmi2Reset``), the runs sent
  several per dask task as a sweep sends them (``--batch N``: N per task; 1 as before the
  batches);
* ``fresh``: the same N runs with ``reuse=False``: each run writes and reads its .ssp
  and instantiates its FMUs, as before issue 21.

CPU time per run: every process's (this one, the cluster's workers: psutil) from the first
result to the last, over N - 1, beside the CPU time of one run with its metrics in this
process: what dask and the sweep add, whatever the load; and by thread (psutil): the
client process's event-loop thread (where a LocalCluster's scheduler, nannies and the
client's messages run) and its others, each worker's event loop (its main thread) and
its task thread (the runs); the workers' minor page faults per run (/proc).

Runs per second: (N - 1) / the wall time from the first result to the last (the
cluster's start, the workers' first imports and its close excluded: paid once per sweep,
the same for both; the whole call's runs per second beside it), and the ratio to the
bound of the same round.  The rows of ``reuse`` and ``fresh`` must
be equal (metrics of every run), which is checked.  The load average is printed.
"""
import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _load():
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def loop_time(data, fmu_dir, stop, n=10):
    """Median stepping-loop wall time [s] of one paper run with the sweep's outputs, and the
    median wall time [s] of that run's metrics (``analysis.metrics.run_metrics``, as
    ``run_one`` computes them after the run)."""
    from formation_fmu.analysis.metrics import Pair, needed_outputs, run_metrics
    from formation_fmu.pipeline.scenario import ScenarioRuns
    from formation_fmu.scenarios.reader import from_data
    sf = from_data(data)
    pairs = [Pair(f.name, f.controller, f.follows, f.rho_d, f.phi_d) for f in sf.followers]
    runs = ScenarioRuns()
    times, metrics, cpu, around = [], [], [], []
    try:
        for _ in range(n + 1):
            c0 = time.process_time()
            t0 = time.perf_counter()
            res = runs.run(sf, fmu_dir, stop_time=stop, outputs=needed_outputs(pairs))
            around.append(time.perf_counter() - t0 - res.summary.step_wall_time)
            times.append(res.summary.step_wall_time)
            t0 = time.perf_counter()
            run_metrics(res.data, pairs, 0.6 * stop)
            metrics.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    finally:
        runs.close()
    med = statistics.median
    return med(times[1:]), med(metrics[1:]), med(cpu[1:]), med(around[1:])


def _cpu():
    """CPU time [s]: ``(this process (the client, the scheduler, the nannies), every process
    below it (the cluster's workers), this process's event-loop thread (dask's "IO loop":
    scheduler, nannies and the client's messages), the main threads below (each worker's
    event loop; the runs are in its task thread), the minor page faults below)``."""
    import threading

    import psutil
    me = psutil.Process()
    loops = {t.native_id for t in threading.enumerate() if t.name == "IO loop"}
    below = below_main = faults = 0.0
    for c in me.children(recursive=True):
        try:
            with open(f"/proc/{c.pid}/stat") as f:         # minflt: field 10
                faults += int(f.read().rsplit(")", 1)[1].split()[7])
            for t in c.threads():
                below += t.user_time + t.system_time
                if t.id == c.pid:
                    below_main += t.user_time + t.system_time
        except (psutil.Error, OSError):
            pass
    io_loop = sum(t.user_time + t.system_time for t in me.threads() if t.id in loops)
    return sum(me.cpu_times()[:2]), below, io_loop, below_main, faults


def sweep_once(data, draws, fmus, workers, stop, reuse, batch=None):
    """(runs per second from the first result to the last, runs per second of the whole
    run_tasks call with the cluster's start and close, the rows, CPU time per run from the
    first result to the last: [this process's, the workers'])."""
    from formation_fmu.studies.sweep import run_tasks
    # as a sweep sends them: each run's draw, the scenario's data once (base)
    tasks = [{"draw": d, "stop_time": stop, "reuse": reuse} for d in draws]
    stamps, cpu = [], []

    def on_result(row):
        stamps.append(time.perf_counter())
        if len(stamps) in (1, len(tasks)):
            cpu.append(_cpu())
    t0 = time.perf_counter()
    rows, interrupted = run_tasks(tasks, fmus, workers=workers, progress=False,
                                  on_result=on_result, batch=batch, base=data)
    t1 = time.perf_counter()
    if interrupted or len(rows) != len(tasks):
        raise SystemExit("the sweep was interrupted")
    failed = [r for r in rows.values() if r["status"] != "ok"]
    if failed:
        raise SystemExit(f"{len(failed)} runs failed: {failed[0]['error']}")
    return ((len(stamps) - 1) / (stamps[-1] - stamps[0]), len(tasks) / (t1 - t0), rows,
            [(b - a) / (len(stamps) - 1) for a, b in zip(cpu[0], cpu[-1])])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--fmu-dir", default=str(ROOT / "build/fmus-native"))
    ap.add_argument("--batch", type=int, help="runs per dask task (default: as a sweep sends them)")
    args = ap.parse_args()
    from formation_fmu.scenarios.reader import builtin
    from formation_fmu.studies.draws import draw_runs
    from formation_fmu.studies.sweep import read_fmus
    data = builtin("paper").data
    draws = draw_runs(data, args.runs, [], seed=0)
    fmus = read_fmus(args.fmu_dir)
    res = {"loop": [], "metrics": [], "cpu": [], "around": [], "reuse": [], "fresh": []}
    whole = {"reuse": [], "fresh": []}
    cpu = {"reuse": [], "fresh": []}
    print(f"load average before: {_load()}", flush=True)
    for r in range(args.rounds):
        order = ("loop", "reuse", "fresh") if r % 2 == 0 else ("fresh", "reuse", "loop")
        rows = {}
        for mode in order:
            if mode == "loop":
                loop, metrics, run_cpu, around = loop_time(data, Path(args.fmu_dir),
                                                           args.stop_time)
                res["loop"].append(loop)
                res["metrics"].append(metrics)
                res["cpu"].append(run_cpu)
                res["around"].append(around)
                print(f"  round {r + 1} loop: {1000 * loop:.1f} ms, metrics {1000 * metrics:.1f} "
                      f"ms (load {_load()})", flush=True)
                continue
            steady, overall, rows[mode], per_run = sweep_once(data, draws, fmus, args.workers,
                                                              args.stop_time, mode == "reuse",
                                                              args.batch)
            res[mode].append(steady)
            whole[mode].append(overall)
            cpu[mode].append(per_run)
            print(f"  round {r + 1} {mode}: {steady:.1f} runs/s (first to last result), "
                  f"{overall:.1f} runs/s with the cluster (load {_load()})", flush=True)
        keys = [k for k in rows["reuse"][0] if k not in ("wall_time", "worker")]
        for i in rows["reuse"]:
            a, b = rows["reuse"][i], rows["fresh"][i]
            if any(a[k] != b[k] and not (a[k] != a[k] and b[k] != b[k]) for k in keys):
                raise SystemExit(f"run {i}: the rows of reuse and fresh differ")
    print(f"load average after: {_load()}\n")
    bound = [args.workers / t for t in res["loop"]]
    med = statistics.median

    def fmt(v, d=1):
        return f"{med(v):.{d}f} [{min(v):.{d}f}, {max(v):.{d}f}]"
    print(f"{args.runs} runs of the paper scenario ({args.stop_time:g} s at 1 ms) on "
          f"{args.workers} workers, {args.rounds} rounds, median [min, max]\n")
    print("| | runs per second (first to last result) | of the bound (same round) "
          "| runs per second, cluster start and close included |")
    print("|---|---|---|---|")
    print(f"| bound: {args.workers} / stepping loop ({fmt([1000 * t for t in res['loop']])} ms)"
          f" | {fmt(bound)} | 1 | - |")
    for mode in ("reuse", "fresh"):
        ratio = [a / b for a, b in zip(res[mode], bound)]
        print(f"| {mode} | {fmt(res[mode])} | {fmt(ratio, 2)} | {fmt(whole[mode])} |")
    with_metrics = [args.workers / (a + b) for a, b in zip(res["loop"], res["metrics"])]
    print(f"\nCPU time per run [ms]: in this process (kept instances: reset, parameters, "
          f"the stepping loop, the result, the metrics) {fmt([1000 * t for t in res['cpu']])}; "
          f"in the sweep (every process, first to last result) reuse "
          f"{fmt([1000 * (t[0] + t[1]) for t in cpu['reuse']])}, fresh "
          f"{fmt([1000 * (t[0] + t[1]) for t in cpu['fresh']])}; of it the client's process "
          f"(client, scheduler, nannies) reuse {fmt([1000 * t[0] for t in cpu['reuse']])}, the "
          f"workers {fmt([1000 * t[1] for t in cpu['reuse']])}")
    print(f"of the client's process (reuse): its event-loop thread (the scheduler, the nannies, "
          f"the client's messages) {fmt([1000 * t[2] for t in cpu['reuse']])}, its other threads "
          f"(the sweep's loop over the results) {fmt([1000 * (t[0] - t[2]) for t in cpu['reuse']])}; "
          f"of the workers: their event loops {fmt([1000 * t[3] for t in cpu['reuse']])}, their "
          f"task threads (the runs) {fmt([1000 * (t[1] - t[3]) for t in cpu['reuse']])}; the "
          f"workers' minor page faults per run {fmt([t[4] for t in cpu['reuse']], 0)}")
    print(f"the metrics of one run (in this process, after the run): "
          f"{fmt([1000 * t for t in res['metrics']])} ms; {args.workers} / (stepping loop + "
          f"metrics) = {fmt(with_metrics)} runs per second")
    print(f"the run around its stepping loop (reset, parameters, set-up, the result array; "
          f"wall time): {fmt([1000 * t for t in res['around']])} ms")


if __name__ == "__main__":
    sys.exit(main())
