#!/usr/bin/env python3
"""The runner's two stepping loops: the Python loop against the compiled loop (issue 12).

Usage: python benchmarks/bench_loop.py [--rounds 5] [--stop 20]

The paper's system (5 FMUs, 0 to ``--stop`` s at 1 ms, Jacobi, every output recorded at
every step, no CSV) on build/ssp/paper.ssp (pythonfmu FMUs) and build/ssp/paper-native.ssp
(native FMUs; both built if missing), each run in a fresh process with
``simulate(..., loop="python")`` or ``loop="compiled"``, the two loops alternating within a
round (which goes first alternates too).  Reported: the wall time from reading the .ssp to
the returned rows, and the stepping loop alone (the run summary's ``step_wall_time``);
medians and spread (min-max) over the rounds.  Each round also checks that the two loops
gave bit-identical rows (their SHA-256).
"""
import argparse
import hashlib
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_native import ensure_built  # noqa: E402

LOOPS = ("python", "compiled")


def _child(ssp, loop, stop):
    from formation_fmu.cosim import Simulation
    from formation_fmu.ssp.reader import read_system
    t0 = time.perf_counter()
    res = Simulation(read_system(ssp), stop_time=stop).run(progress=False, loop=loop)
    wall = time.perf_counter() - t0
    print(json.dumps({"wall": wall, "loop": res.summary.step_wall_time,
                      "sha": hashlib.sha256(res.data.tobytes()).hexdigest()}))


def _run(ssp, loop, stop):
    out = subprocess.run([sys.executable, __file__, "--child", str(ssp), loop, str(stop)],
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _fmt(values):
    return (f"{statistics.median(values):.3f} ({min(values):.3f}-{max(values):.3f})")


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        return _child(sys.argv[2], sys.argv[3], float(sys.argv[4]))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--stop", type=float, default=20.0, help="stop time [s] (1 ms steps)")
    args = ap.parse_args()
    ssps = ensure_built()
    print(f"{args.rounds} rounds, 0-{args.stop:g} s at 1 ms, fresh process per run\n")
    print("| FMUs | loop | wall time [s] | stepping loop [s] | loop speed-up (median) |")
    print("|---|---|---|---|---|")
    for fmus, ssp in ssps.items():
        got = {loop: [] for loop in LOOPS}
        for r in range(args.rounds):
            order = LOOPS if r % 2 == 0 else LOOPS[::-1]
            shas = set()
            for loop in order:
                m = _run(ssp, loop, args.stop)
                got[loop].append(m)
                shas.add(m["sha"])
            if len(shas) != 1:
                raise SystemExit(f"{ssp}: the two loops' rows differ in round {r + 1}")
        med = {loop: statistics.median(m["loop"] for m in got[loop]) for loop in LOOPS}
        for loop in LOOPS:
            speed = f"{med['python'] / med[loop]:.1f}x" if loop == "compiled" else "1"
            print(f"| {fmus} | {loop} | {_fmt([m['wall'] for m in got[loop]])} | "
                  f"{_fmt([m['loop'] for m in got[loop]])} | {speed} |")


if __name__ == "__main__":
    main()
