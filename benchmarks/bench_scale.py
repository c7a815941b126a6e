#!/usr/bin/env python3
"""Scale benchmark: wall time per robot-step for wedges of 2 to 50 followers.

Usage: python benchmarks/bench_scale.py [--sizes 2 5 10 20 50] [--stop-time 2] [--rounds 3]
                                        [--native] [--loop auto|python|compiled] [--outputs C.V ...]
                                        [--plot docs/performance_scale.png]

Each size n is ``formation_fmu.scenarios.generate.wedge_toml(n)`` (the shipped
wedge50.toml for n = 50): 2 n + 1 FMU instances.  A run is the project's
runner (Jacobi, every output recorded, no CSV) over ``--stop-time`` seconds at
1 ms; the figure is the stepping loop's wall time (RunSummary.step_wall_time,
instantiation excluded) divided by steps x n (a robot = a follower's plant and
controller; the leader's share is spread over the followers).  Beside it, the
process's CPU time for the whole run (os.times, user + system, instantiation
included) per robot-step: on a shared machine the wall time also counts the
time other processes held the CPU, the CPU time does not.  The sizes
alternate within each round (2, 5, ..., 50, 2, 5, ...), so each size sees the
same load; medians and min-max over the rounds, and the ratio of each median
to the 2-follower median.  ``--native``: the native C FMUs (``<build-dir>/fmus-native``,
built when missing or stale; the .ssp as ``formation write-ssp FILE.toml --native``
writes it); ``--loop``: the runner's stepping loop (default: auto, the compiled one);
``--outputs``: record only these variables (the rows of 50 followers are 1,058 columns).
"""
import argparse
import os
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from formation_fmu.scenarios.generate import wedge_toml  # noqa: E402
from formation_fmu.scenarios.reader import loads  # noqa: E402
from formation_fmu.build.targets import fmu_folder  # noqa: E402
from formation_fmu.pipeline.scenario import simulation  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[2, 5, 10, 20, 50])
    ap.add_argument("--stop-time", type=float, default=2.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--build-dir", default=str(ROOT / "build"))
    ap.add_argument("--plot", help="write the plot here (PNG)")
    ap.add_argument("--native", action="store_true", help="the native C FMUs")
    ap.add_argument("--loop", default="auto", choices=("auto", "python", "compiled"))
    ap.add_argument("--outputs", nargs="+", metavar="COMP.VAR",
                    help="record only these (default: every output of every FMU)")
    args = ap.parse_args(argv)
    if args.native:
        from formation_fmu.build.native_fmus import ensure_native
        fmu_dir = ensure_native(args.build_dir)
    else:
        fmu_dir = fmu_folder(args.build_dir)
    kind = "native" if args.native else "pythonfmu"
    print(f"{kind} FMUs, {args.loop} loop, recording {' '.join(args.outputs or ['everything'])}; "
          "load average "
          f"{' '.join(f'{x:.1f}' for x in os.getloadavg())}", flush=True)
    cost = {n: [] for n in args.sizes}
    cpu = {n: [] for n in args.sizes}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for n in args.sizes:
                sf = loads(wedge_toml(n), f"wedge{n}")
                sim = simulation(sf, tmp, fmu_dir, stop_time=args.stop_time,
                                 outputs=args.outputs)
                t0 = os.times()
                res = sim.run(progress=False, loop=args.loop)
                t1 = os.times()
                s = res.summary
                user, system = t1.user - t0.user, t1.system - t0.system
                cost[n].append(s.step_wall_time / (s.steps_done * n))
                cpu[n].append((user + system) / (s.steps_done * n))
                print(f"round {r + 1}: {n:3d} followers ({s.components} FMUs, "
                      f"{len(res.data.dtype.names)} columns): {cost[n][-1] * 1e6:8.2f} us wall, "
                      f"{cpu[n][-1] * 1e6:8.2f} us CPU per robot-step; CPU {user + system:.3f} s "
                      f"of which system {system:.3f} s", flush=True)
    print(f"load average at the end: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    base = statistics.median(cost[args.sizes[0]])
    cbase = statistics.median(cpu[args.sizes[0]])
    print(f"\n| followers | FMU instances | wall time per robot-step [us] | ratio to "
          f"{args.sizes[0]} followers | CPU time per robot-step [us] | ratio |"
          "\n|---|---|---|---|---|---|")
    for n in args.sizes:
        v = [x * 1e6 for x in cost[n]]
        c = [x * 1e6 for x in cpu[n]]
        print(f"| {n} | {2 * n + 1} | {statistics.median(v):.2f} [{min(v):.2f}, {max(v):.2f}] | "
              f"{statistics.median(cost[n]) / base:.2f} | {statistics.median(c):.2f} "
              f"[{min(c):.2f}, {max(c):.2f}] | {statistics.median(cpu[n]) / cbase:.2f} |")
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, a = plt.subplots(figsize=(6.5, 3.8))
        med = [statistics.median(cost[n]) * 1e6 for n in args.sizes]
        lo = [min(cost[n]) * 1e6 for n in args.sizes]
        hi = [max(cost[n]) * 1e6 for n in args.sizes]
        a.errorbar(args.sizes, med, yerr=[[m - l for m, l in zip(med, lo)],
                                          [h - m for m, h in zip(med, hi)]], fmt="o-", capsize=3,
                   label="median [min, max]")
        a.axhline(base * 1e6 * 1.25, color="0.5", ls=":", label="1.25 x the 2-follower figure")
        a.set_xlabel("followers")
        a.set_ylabel("wall time per robot-step [us]")
        a.set_ylim(0, max(hi) * 1.2)
        a.legend(fontsize=8)
        a.set_title(f"scale: wedges, {kind} FMUs, {args.stop_time:g} s at 1 ms, "
                    f"{args.rounds} rounds")
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
