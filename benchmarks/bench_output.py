#!/usr/bin/env python3
"""The runner's output (issue 12, issue 9 item 4): no file, CSV, .npy; and peak memory of long runs.

Usage: python benchmarks/bench_output.py [--rounds 5] [--stop 20] [--soak 40 400 1200]

Speed: the paper's system (5 FMUs, 0 to ``--stop`` s at 1 ms, Jacobi, every output at
every step) on build/ssp/paper.ssp (pythonfmu FMUs) and build/ssp/paper-native.ssp (native
FMUs), the compiled stepping loop, each run in a fresh process:

``none``
    ``Simulation.run()``: the rows kept in memory, no file;
``csv``
    ``run(csv_path=..., keep=False)``: the CSV, formatted by the compiled formatter in the
    sink's thread (the ``formation run`` default);
``csv-repr``
    the same CSV formatted with ``repr`` in the run's thread (the formatter before);
``npy``
    ``run(npy_path=..., keep=False)``: the .npy file.

The modes alternate within a round (the order rotates from round to round).  Reported: wall
time from reading the .ssp to the returned result (files closed), medians and spread
(min-max) over the rounds, and the ratio of the medians to ``none``.  Each round checks that
the CSV of both formatters and the .npy file hold the same rows (SHA-256 of the rows).

Soak (``--soak``): ``formation run paper-native.ssp --format npy --stop-time T`` for each T
in a fresh process; its peak resident memory (VmHWM of /proc/self/status) after the report.
"""
import argparse
import hashlib
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_native import alternating_rounds, ensure_built  # noqa: E402

MODES = ("none", "csv", "csv-repr", "npy")


def _child(ssp, mode, stop, folder):
    import numpy as np

    from formation_fmu.cosim import Simulation
    from formation_fmu.cosim import run as run_module
    from formation_fmu.cosim.rowfile import RowFile
    from formation_fmu.cosim.sinks import CsvSink, format_rows
    from formation_fmu.ssp.reader import read_system
    if mode == "csv-repr":
        run_module.CsvSink = lambda path, names: CsvSink(path, names, fmt=format_rows,
                                                         thread=False)
    files = {"none": {}, "csv": {"csv_path": Path(folder) / "r.csv", "keep": False},
             "csv-repr": {"csv_path": Path(folder) / "r.csv", "keep": False},
             "npy": {"npy_path": Path(folder) / "r.npy", "keep": False}}[mode]
    t0 = time.perf_counter()
    res = Simulation(read_system(ssp), stop_time=stop).run(progress=False, **files)
    wall = time.perf_counter() - t0
    data = res.data if mode == "none" else RowFile(res.rows.path).read()
    table = np.ascontiguousarray(data).view(np.float64)
    print(json.dumps({"wall": wall, "loop": res.summary.step_wall_time,
                      "sha": hashlib.sha256(table.tobytes()).hexdigest()}))


def _run(ssp, mode, stop):
    with tempfile.TemporaryDirectory() as folder:
        out = subprocess.run([sys.executable, __file__, "--child", str(ssp), mode, str(stop),
                              folder], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _fmt(values):
    return f"{statistics.median(values):.3f} ({min(values):.3f}-{max(values):.3f})"


PEAK = """
import sys
from formation_fmu.cli import main
code = main(sys.argv[1:])
status = open("/proc/self/status").read()
print("VmHWM", [l.split()[1] for l in status.splitlines() if l.startswith("VmHWM")][0])
sys.exit(code)
"""


def soak(ssp, stops):
    print("| stop time [s] | rows | peak memory VmHWM [MB] | wall [s] |")
    print("|---|---|---|---|")
    for stop in stops:
        with tempfile.TemporaryDirectory() as folder:
            t0 = time.perf_counter()
            out = subprocess.run([sys.executable, "-c", PEAK, "run", str(ssp), "--out", folder,
                                  "--no-progress", "--format", "npy", "--stop-time", str(stop)],
                                 capture_output=True, text=True, check=True)
            wall = time.perf_counter() - t0
        kib = int(out.stdout.split("VmHWM")[-1].split()[0])
        print(f"| {stop:g} | {round(stop * 1000) + 1} | {kib / 1024:.1f} | {wall:.1f} |")


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        return _child(sys.argv[2], sys.argv[3], float(sys.argv[4]), sys.argv[5])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--stop", type=float, default=20.0, help="stop time [s] (1 ms steps)")
    ap.add_argument("--soak", type=float, nargs="*", metavar="STOP",
                    help="only the soak: peak memory of formation run for these stop times")
    ap.add_argument("--fmus", choices=("python", "native"), nargs="+",
                    default=["python", "native"])
    args = ap.parse_args()
    ssps = ensure_built()
    if args.soak is not None:
        return soak(ssps["native"], args.soak or [40.0, 400.0, 1200.0])
    print(f"{args.rounds} rounds, 0-{args.stop:g} s at 1 ms, fresh process per run\n")
    print("| FMUs | output | wall time [s] | stepping loop [s] | wall / none (medians) |")
    print("|---|---|---|---|---|")
    for fmus in args.fmus:
        ssp = ssps[fmus]
        got = alternating_rounds(lambda s, mode: _run(s, mode, args.stop), ssp, MODES,
                                 args.rounds, "outputs' rows")
        base = statistics.median(m["wall"] for m in got["none"])
        for mode in MODES:
            walls = [m["wall"] for m in got[mode]]
            print(f"| {fmus} | {mode} | {_fmt(walls)} | {_fmt([m['loop'] for m in got[mode]])} "
                  f"| {statistics.median(walls) / base:.2f} |", flush=True)


if __name__ == "__main__":
    main()
