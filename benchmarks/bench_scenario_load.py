#!/usr/bin/env python3
"""Load time of a scenario file against its size: chains and wedges of 10 to 1,000 followers.

Usage: python benchmarks/bench_scenario_load.py [--sizes 10 100 300 1000] [--rounds 5]

Each size n is ``chain_toml(n)`` (every follower behind the one ahead: the longest walks
to the leader) and ``wedge_toml(n)`` (two wings); a load is
:func:`formation_fmu.scenarios.reader.loads` of the text (TOML parse, every check, the
Scenario built), timed with ``time.perf_counter``.  The sizes alternate within each
round, so each sees the same load of the machine; the medians and min-max over the
rounds, the time per follower, and the ratio of each size's time per follower to the
smallest size's: 1 for linear checks (a 1,000-chain took 28 s before, issue 20 R10).
"""
import argparse
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from formation_fmu.scenarios.generate import chain_toml, wedge_toml  # noqa: E402
from formation_fmu.scenarios.reader import MAX_FOLLOWERS, loads  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 100, 300, MAX_FOLLOWERS])
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args(argv)
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}", flush=True)
    kinds = {"chain": chain_toml, "wedge": wedge_toml}
    texts = {(k, n): make(n) for k, make in kinds.items() for n in args.sizes}
    times = {key: [] for key in texts}
    loads(texts[next(iter(texts))])                 # the FMU interfaces, read once
    for _ in range(args.rounds):
        for key, text in texts.items():
            t0 = time.perf_counter()
            sf = loads(text)
            times[key].append(time.perf_counter() - t0)
            assert len(sf.followers) == key[1]
    print("| shape | followers | file [bytes] | load, median [ms] | min-max [ms] | "
          "per follower [us] | x smallest |")
    print("|---|---|---|---|---|---|---|")
    for k in kinds:
        base = None
        for n in args.sizes:
            t = times[(k, n)]
            med = statistics.median(t)
            per = med / n
            base = base or per
            print(f"| {k} | {n} | {len(texts[(k, n)].encode())} | {med * 1e3:.1f} | "
                  f"{min(t) * 1e3:.1f}-{max(t) * 1e3:.1f} | {per * 1e6:.0f} | "
                  f"{per / base:.2f} |")


if __name__ == "__main__":
    main()
