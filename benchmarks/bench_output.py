#!/usr/bin/env python3
"""The runner's output (issue 12, issue 9 item 4): no file, CSV, .npy; and peak memory of long runs.

Usage: python benchmarks/bench_output.py [--rounds 5] [--stop 20] [--soak 40 400 1200]
                                         [--formatter [REV]]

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

Formatter (``--formatter [REV]``, issue 21): ``_steploop.format_csv`` alone, in this process,
on the values of one paper-native.ssp run (20,001 rows of 50 doubles, in chunks of
``output.CHUNK_ROWS`` rows as ``formation run``'s CSV sink formats them): this tree's
``_steploop.c`` and ``shortest_repr.h`` against REV's (default ``PREVIOUS_FORMATTER``, the
exact 128-bit formatter before Schubfach's interval), both built into a temporary folder with
setup.py's flags and called in alternation, ``--rounds`` times; ns per value, median and
spread (min-max), CPU time of the thread.  Both outputs must be the same bytes, and those of
``format_rows`` (``repr``).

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

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_native import alternating_rounds, ensure_built  # noqa: E402

MODES = ("none", "csv", "csv-repr", "npy")
ROOT = Path(__file__).resolve().parents[1]
PREVIOUS_FORMATTER = "3c07d56"
FORMATTER_FILES = ("src/formation_fmu/cosim/_steploop.c", "fmu_sources/native_fmi/shortest_repr.h")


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


def _build_formatter(rev, folder):
    """format_csv of _steploop.c and shortest_repr.h as of git revision *rev* (None: this
    tree), built as a module of its own in *folder* with setup.py's flags."""
    import importlib.machinery
    import importlib.util

    from setuptools import Distribution, Extension
    folder.mkdir()
    for name in FORMATTER_FILES:
        text = ((ROOT / name).read_text() if rev is None else subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{rev}:{name}"], capture_output=True, text=True,
            check=True).stdout)
        (folder / Path(name).name).write_text(text)
    ext = Extension("_steploop", [str(folder / "_steploop.c")], include_dirs=[str(folder)],
                    extra_compile_args=["-O2", "-ffp-contract=off"])
    cmd = Distribution({"ext_modules": [ext]}).get_command_obj("build_ext")
    cmd.build_lib, cmd.build_temp = str(folder / "lib"), str(folder / "tmp")
    cmd.ensure_finalized()
    cmd.run()
    path = cmd.get_ext_fullpath("_steploop")
    loader = importlib.machinery.ExtensionFileLoader("_steploop", path)
    module = importlib.util.module_from_spec(importlib.util.spec_from_loader("_steploop", loader))
    loader.exec_module(module)
    return module.format_csv


def formatter(ssp, rev, rounds):
    """ns per value of format_csv, this tree's against *rev*'s, on a run's values."""
    import formation_fmu
    from formation_fmu.cosim.output import CHUNK_ROWS
    from formation_fmu.cosim.sinks import format_rows
    rows = formation_fmu.simulate(ssp)
    block = np.ascontiguousarray(np.column_stack([rows[n] for n in rows.dtype.names]),
                                 dtype=np.float64)
    with tempfile.TemporaryDirectory() as folder:
        fns = {"this tree": _build_formatter(None, Path(folder) / "new"),
               f"{rev}": _build_formatter(rev, Path(folder) / "old")}
    chunks = [block[i:i + CHUNK_ROWS] for i in range(0, len(block), CHUNK_ROWS)]
    want = format_rows(block)
    got = {name: [] for name in fns}
    for r in range(rounds):
        for name in list(fns)[r % 2:] + list(fns)[:r % 2]:
            fn = fns[name]
            t0 = time.thread_time_ns()
            out = [fn(c, c.shape[1]) for c in chunks]
            got[name].append((time.thread_time_ns() - t0) / block.size)
            if b"".join(out) != want:
                raise SystemExit(f"format_csv of {name} differs from repr")
    print(f"format_csv on {block.shape[0]} rows x {block.shape[1]} doubles ({len(want)} bytes) "
          f"in chunks of {CHUNK_ROWS} rows as the CSV sink gets them, {rounds} rounds "
          "alternating, thread CPU time\n")
    print("| formatter | ns per value | ratio of medians |")
    print("|---|---|---|")
    base = statistics.median(got[rev])
    for name, ns in got.items():
        print(f"| {name} | {statistics.median(ns):.1f} ({min(ns):.1f}-{max(ns):.1f}) "
              f"| {statistics.median(ns) / base:.2f} |")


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
    ap.add_argument("--formatter", nargs="?", const=PREVIOUS_FORMATTER, metavar="REV",
                    help="only format_csv: ns per value against REV's formatter "
                         f"(default {PREVIOUS_FORMATTER})")
    args = ap.parse_args()
    ssps = ensure_built()
    if args.formatter is not None:
        return formatter(ssps["native"], args.formatter, args.rounds)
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
