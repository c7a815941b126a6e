#!/usr/bin/env python3
"""The paper system on the FMI 3.0 native FMUs against the FMI 2.0 ones, in the runner.

Usage: python benchmarks/bench_fmi3.py [--rounds 7]

build/ssp/paper-native.ssp (FMI 2.0) and build/ssp/paper-fmi3.ssp (FMI 3.0), each with the
compiled and with the Python stepping loop: 5 FMUs, 0-20 s at 1 ms, Jacobi, every output kept
in memory; wall time of ``simulate`` from the .ssp path to the returned rows (one warm-up run
of each first: FMU extraction and the disk cache).  The four alternate within a round, in a
rotating order; median and spread (min-max) side by side.  Builds the FMUs
(``formation build --native``) when the archives are missing.
"""
import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=7)
    args = ap.parse_args(argv)
    ssp = ROOT / "build" / "ssp"
    if not ((ssp / "paper-native.ssp").is_file() and (ssp / "paper-fmi3.ssp").is_file()):
        subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "--native"], check=True,
                       cwd=ROOT)
    from formation_fmu.cosim import simulate
    cases = {f"FMI {v}, {loop} loop": (ssp / f"paper-{name}.ssp", loop.lower())
             for v, name in (("2.0", "native"), ("3.0", "fmi3")) for loop in ("compiled", "Python")}
    times = {name: [] for name in cases}
    for path, loop in cases.values():
        simulate(str(path), loop=loop)
    names = list(cases)
    for r in range(args.rounds):
        for name in names[r % 4:] + names[:r % 4]:
            path, loop = cases[name]
            t0 = time.perf_counter()
            simulate(str(path), loop=loop)
            times[name].append(time.perf_counter() - t0)
    print(f"paper system, 20 s at 1 ms, {args.rounds} rounds: wall time [s], median (min-max)")
    for name, ts in times.items():
        print(f"  {name:<24} {statistics.median(ts):7.3f} ({min(ts):.3f}-{max(ts):.3f})")


if __name__ == "__main__":
    main()
