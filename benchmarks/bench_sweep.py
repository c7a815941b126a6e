#!/usr/bin/env python3
"""Sweep benchmark: N runs of the paper's scenario, serial against 2 dask worker processes.

Usage: python benchmarks/bench_sweep.py [--runs 40] [--stop-time 20] [--rounds 2] [--workers 2]

* serial: the N runs one after another in this process, each through
  :func:`formation_fmu.sweep.run_one` (what a worker executes: the scenario
  checked, its .ssp written, the run, the metrics);
* dask: the same N runs (the same drawn seeds) through
  :func:`formation_fmu.sweep.run_tasks` on a LocalCluster of ``--workers``
  worker processes (one thread each), wall time from creating the cluster to
  the last result, cluster start-up and shutdown included.

The two alternate for ``--rounds`` rounds (serial, dask, serial, dask, ...) so
that both see the same load on a shared machine; medians and min-max are
printed, with the speedup = median serial / median dask.  The machine's other
load is printed too (os.getloadavg before each round).
"""
import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from formation_fmu.scenario_file import builtin  # noqa: E402
from formation_fmu.scenario_run import fmu_folder  # noqa: E402
from formation_fmu.sweep import apply_draw, draw_runs, read_fmus, run_one, run_tasks  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--build-dir", default=str(ROOT / "build"))
    args = ap.parse_args(argv)
    sf = builtin("paper")
    datas = [apply_draw(sf.data, d) for d in draw_runs(sf.data, args.runs, [], seed=0)]
    fmu_dir = fmu_folder(args.build_dir)
    paths = {m: str(fmu_dir / f"{m}.fmu") for m in read_fmus(fmu_dir)}
    fmus = read_fmus(fmu_dir)
    serial, dask = [], []
    for r in range(args.rounds):
        print(f"round {r + 1}: load average {os.getloadavg()[0]:.2f}", flush=True)
        t = time.perf_counter()
        rows = [run_one(i, d, paths, stop_time=args.stop_time) for i, d in enumerate(datas)]
        serial.append(time.perf_counter() - t)
        assert all(x["status"] == "ok" for x in rows), [x["error"] for x in rows]
        print(f"  serial   {serial[-1]:7.1f} s", flush=True)
        t = time.perf_counter()
        got, _ = run_tasks([dict(data=d, stop_time=args.stop_time) for d in datas], fmus,
                           workers=args.workers, progress=False)
        dask.append(time.perf_counter() - t)
        assert len(got) == args.runs and all(x["status"] == "ok" for x in got.values())
        same = all(got[i]["worst.final_rho_error"] == rows[i]["worst.final_rho_error"]
                   for i in range(args.runs))
        print(f"  dask x{args.workers} {dask[-1]:7.1f} s  (same metrics as serial: {same})",
              flush=True)

    def fmt(v):
        return f"{statistics.median(v):.1f} s [{min(v):.1f}, {max(v):.1f}]"
    print(f"\n{args.runs} runs of paper, {args.stop_time:g} s each, {args.rounds} rounds, "
          f"{os.cpu_count()} CPUs")
    print(f"| serial | {fmt(serial)} |\n| dask, {args.workers} worker processes | {fmt(dask)} |")
    print(f"speedup (median / median): {statistics.median(serial) / statistics.median(dask):.2f}")


if __name__ == "__main__":
    main()
