#!/usr/bin/env python3
"""Whole processes on paper-native.ssp: the runner's two entry points against ecos's process (issue 21).

Usage: python benchmarks/bench_startup.py [--rounds 9] [--ssp build/ssp/paper-native.ssp]
                                          [--cases simulate,simulate-spin,run,run-nofig,ecos]
                                          [--modes cached,nowrite,source,cold]
                                          [--against SRC]
       python benchmarks/bench_startup.py --parts 7
       python benchmarks/bench_startup.py --run-parts 7

Each case is one fresh process, from ``exec`` to exit, its CPU time (user + system,
from ``os.wait4``: the child and whatever it waited for) and its peak RSS:

* ``simulate``: ``python -c "import formation_fmu; formation_fmu.simulate(SSP)"``
  (every output kept in memory, nothing written);
* ``simulate-spin``: the same with ``OPENBLAS_THREAD_TIMEOUT=28`` in the environment,
  OpenBLAS's own default, which the package otherwise replaces by 20
  (``formation_fmu.OPENBLAS_QUIET``): numpy's OpenBLAS worker threads then busy-wait
  ~0.1 s after numpy's import, as before the package set it;
* ``run``: ``formation run SSP --out TMP --no-progress`` (the CSV, summary.json and the
  report's figures, as a user runs it: the console script's lines, :data:`CONSOLE_SCRIPT`);
* ``run-nofig``: the same with ``--no-figures`` (the CSV, summary.json, the table);
* ``ecos``: ``python -c`` with ecospy's ``EcosSimulation(step_size=1e-3, ssp_path=SSP)``,
  ``init(parameter_set=NAME)``, ``step_until(20)``, ``terminate``, ``free`` (ecos's
  whole process, nothing recorded, as docs/performance.md measures ecos elsewhere).

``--against SRC`` adds ``simulate@base``, ``run@base`` and ``run-nofig@base`` (for each of
them in ``--cases``; a version before ``--no-figures`` has no ``run-nofig``: leave it out
of ``--cases``): the same with ``PYTHONPATH=SRC``
(another version of the package, e.g. main before a change: ``git worktree add --detach
/tmp/base COMMIT`` with its ``cosim/_steploop`` built or copied, then ``--against
/tmp/base/src``).

In four modes:

* ``cached``: byte-code written and used (``PYTHONDONTWRITEBYTECODE`` removed, one
  unmeasured run of each case first), the runner's model-description cache on disk
  warm (``FORMATION_CACHE_DIR``, a folder of this benchmark's, filled by that run);
* ``nowrite``: byte-code not written (``PYTHONDONTWRITEBYTECODE=1``, as this environment
  runs) with the byte-code the installation wrote: for this checkout the package's own,
  which ``pip install -e .`` writes (setup.py, ``BuildExtAndByteCode``, as pip does for a
  wheel; checked fresh before the rounds), for ``--against`` a copy of SRC's sources
  without byte-code (a version before that wrote none at install); the standard library
  and the installed packages with theirs; the description cache warm, as in ``cached``;
* ``source``: as ``nowrite``, but the package's sources a fresh copy without
  ``__pycache__`` for each process, so every module of the package is compiled from source
  (a checkout on PYTHONPATH without an install, or its modules edited since);
* ``cold``: no byte-code (``PYTHONDONTWRITEBYTECODE=1`` and a fresh, empty
  ``PYTHONPYCACHEPREFIX``, so every module, the standard library's too, is compiled
  from source) and a fresh, empty ``FORMATION_CACHE_DIR``: a first process.

``--run-parts N``: the same for ``formation run SSP --no-figures`` (the console script's
process): its imports, reading, planning, the run with the CSV (and, of it, the CPU time of
the formatter threads), the report, the rest of the command, the exit.

``--parts N``: where a fresh ``simulate`` process's CPU time goes (byte-code and the
description cache warm): the interpreter's start, each import (in order, each after the
ones before it), reading, planning, the run, freeing, the exit (the whole process's CPU
time from ``os.wait4`` less the child's own count at its last line); median over N
processes.

Every round runs every (mode, case) once, the order alternating from round to round
(forward, then backward); the ratio is runner / ecos in the same round and mode,
median over the rounds.  The load average is printed before and after: the machine is
shared.
"""
import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = ("simulate", "simulate-spin", "run", "run-nofig", "ecos")
MODES = ("cached", "nowrite", "source", "cold")


def _argv(case, ssp, out, stop):
    case = case.removesuffix("@base")
    if case in ("simulate", "simulate-spin"):
        return [sys.executable, "-c",
                f"import formation_fmu; formation_fmu.simulate({str(ssp)!r})"]
    if case in ("run", "run-nofig"):
        # the console script's lines (``formation``, pyproject.toml [project.scripts]), for
        # whichever version PYTHONPATH gives: program() since it ends the process at once,
        # console() before
        return [sys.executable, "-c", CONSOLE_SCRIPT, "run", str(ssp), "--out", str(out),
                "--no-progress", *(["--no-figures"] if case == "run-nofig" else [])]
    if case == "ecos":
        return [sys.executable, "-c",
                "from ecospy import EcosSimulation\n"
                f"sim = EcosSimulation(step_size=1e-3, ssp_path={str(ssp)!r})\n"
                "sim.init(start_time=0.0, parameter_set='paper')\n"
                f"sim.step_until({stop!r})\n"
                "sim.terminate()\nsim.free()\n"]
    raise SystemExit(f"unknown case {case}")


#: What the ``formation`` console script runs (pip writes ``sys.exit(program())``).
CONSOLE_SCRIPT = ("import sys\nimport formation_fmu.cli as cli\nsys.argv[0] = 'formation'\n"
                  "sys.exit(cli.program() if hasattr(cli, 'program') else cli.console())\n")


def _sources(case, against, scratch, mode):
    """The package's folder on PYTHONPATH: SRC of ``--against`` for an ``@base`` case, else
    this checkout's; ``source`` (and ``nowrite`` of an ``@base`` case): a copy of it without
    any ``__pycache__`` (so every module of the package is compiled from source), made before
    the process starts."""
    src = Path(against) if case.endswith("@base") else ROOT / "src"
    if mode != "source" and not (mode == "nowrite" and case.endswith("@base")):
        return src
    copy = Path(tempfile.mkdtemp(prefix="src_", dir=scratch))
    shutil.copytree(src / "formation_fmu", copy / "formation_fmu",
                    ignore=shutil.ignore_patterns("__pycache__"))
    return copy


def _stale_byte_code(package):
    """The modules of *package* whose byte-code is missing or older than their source."""
    import importlib.util
    stale = []
    for path in sorted(package.rglob("*.py")):
        cached = Path(importlib.util.cache_from_source(str(path)))
        try:
            header = cached.read_bytes()[:16]
        except OSError:
            stale.append(path.relative_to(package))
            continue
        st = path.stat()
        if int.from_bytes(header[4:8], "little") & 1:          # hash-based: checked on import
            continue
        if (int.from_bytes(header[8:12], "little") != int(st.st_mtime) & 0xFFFFFFFF
                or int.from_bytes(header[12:16], "little") != st.st_size & 0xFFFFFFFF):
            stale.append(path.relative_to(package))
    return stale


def measure(case, mode, ssp, scratch, stop, against=None):
    """(CPU seconds, wall seconds, peak RSS MB) of one fresh process."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONDONTWRITEBYTECODE", "PYTHONPYCACHEPREFIX", "FORMATION_CACHE_DIR")}
    env["PYTHONPATH"] = str(_sources(case, against, scratch, mode))
    env.pop("OPENBLAS_THREAD_TIMEOUT", None)
    if case == "simulate-spin":
        env["OPENBLAS_THREAD_TIMEOUT"] = "28"
    if mode == "cold":
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        env["PYTHONPYCACHEPREFIX"] = tempfile.mkdtemp(prefix="pyc_", dir=scratch)
        env["FORMATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="desc_", dir=scratch)
    elif mode in ("nowrite", "source"):
        env["PYTHONDONTWRITEBYTECODE"] = "1"
        env["FORMATION_CACHE_DIR"] = str(Path(scratch) / "desc_warm")
    else:
        env["FORMATION_CACHE_DIR"] = str(Path(scratch) / "desc_warm")
    out = Path(tempfile.mkdtemp(prefix="out_", dir=scratch))
    w0 = time.perf_counter()
    proc = subprocess.Popen(_argv(case, ssp, out, stop), cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    err = proc.stderr.read()
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - w0
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise SystemExit(f"{case} ({mode}) failed, rc {proc.returncode}:\n{err.decode()[-3000:]}")
    if case.startswith("run") and not (out / "results.csv").is_file():
        raise SystemExit("formation run wrote no results.csv")
    shutil.rmtree(out, ignore_errors=True)
    for key in ("PYTHONPYCACHEPREFIX", "FORMATION_CACHE_DIR"):
        if mode == "cold":
            shutil.rmtree(env[key], ignore_errors=True)
    if Path(env["PYTHONPATH"]).parent == Path(scratch):      # a copy of the sources
        shutil.rmtree(env["PYTHONPATH"], ignore_errors=True)
    return ru.ru_utime + ru.ru_stime, wall, ru.ru_maxrss / 1024


#: The imports of ``--parts``, in this order (each after the ones before it): what
#: ``formation_fmu.simulate`` imports, the third-party packages first (fmpy and attrs not,
#: with the descriptions from the disk cache: formation_fmu.cosim.loader).
PARTS = ("numpy", "zipfile", "lxml.etree", "formation_fmu.ssp.reader", "formation_fmu.cosim")

#: The child of ``--parts`` (``python -c``: nothing imported before it but what it needs).
CHILD_PARTS = """
import gc, importlib, json, sys, time
t = time.process_time
out = {"start (interpreter, site, the modules timing needs)": t()}
for m in sys.argv[2:]:
    t0 = t()
    importlib.import_module(m)
    out["import " + m] = t() - t0
from formation_fmu.cosim import Simulation
from formation_fmu.ssp.reader import read_system
t0 = t()
system = read_system(sys.argv[1])
out["read_system (the .ssp extracted, its XML, each FMU's description)"] = t() - t0
t0 = t()
sim = Simulation(system)
out["Simulation() (each FMU's Unit: description, extraction)"] = t() - t0
t0 = t()
res = sim.run(progress=False)
out["run (load, instantiate, initialize, the 20,000 steps, free)"] = t() - t0
t0 = t()
del res, sim, system
gc.collect()
out["the result freed"] = t() - t0
out["total to here"] = t()
out = {k: 1000 * v for k, v in out.items()}
out["fmpy or attrs imported (1: yes)"] = float(any(m in sys.modules for m in ("fmpy", "attrs")))
print(json.dumps(out), file=sys.stderr)
"""


#: The child of ``--run-parts``: ``formation run SSP --out OUT --no-progress --no-figures`` as
#: the console script runs it (``cli.program``), each stage's CPU time taken around the
#: function that does it and printed by an atexit handler (program runs them before it ends).
CHILD_RUN_PARTS = """
import atexit, json, sys, time
t = time.process_time
out = {}
t0 = t()
import formation_fmu.cli as cli
import formation_fmu.pipeline.run, formation_fmu.pipeline.jobs as J
import formation_fmu.ssp.reader as R
import formation_fmu.cosim.simulation as S
import formation_fmu.cosim.sinks as K
out["start (interpreter, site, json)"] = t0
out["imports (the command's modules, numpy among them)"] = t() - t0
spent = {}

def timed(label, f):
    def w(*a, **k):
        t0 = t()
        try:
            return f(*a, **k)
        finally:
            spent[label] = spent.get(label, 0.0) + t() - t0
    return w

R.read_system = timed("read_system (the .ssp, its XML, the descriptions from the cache)",
                      R.read_system)
S.Simulation.__init__ = timed("Simulation() (three FMUs extracted in part, planned)",
                              S.Simulation.__init__)
S.Simulation.run = timed("run (load, initialize, 20,000 steps, the CSV formatted and written)",
                         S.Simulation.run)
J.report_run = timed("report (metrics from memory, summary.json, the table)", J.report_run)
fmt = K.compiled_format()
cpu = []

def counted(block):
    t0 = time.thread_time()
    try:
        return fmt(block)
    finally:
        cpu.append(time.thread_time() - t0)

K.compiled_format = lambda: counted

def report():           # an atexit handler: program() runs them, then ends the process
    total = t() - t0
    out.update(spent)
    out["  of run: the CSV's numbers formatted (formatter threads' CPU)"] = sum(cpu)
    out["the rest of the command (argparse, checks, output lines)"] = total - sum(spent.values())
    out["total to here"] = t()
    print(json.dumps({k: 1000 * v for k, v in out.items()}), file=sys.stderr)


atexit.register(report)
sys.argv = ["formation"] + sys.argv[1:]
t0 = t()
cli.program()
"""


def _children(argv, processes, scratch, exit_label, out_dir=False):
    """Run *argv* (a child that prints its parts as JSON on its last stderr line) in
    *processes* + 1 fresh processes, the first only to fill the caches; each one's parts [ms]
    with its exit (*exit_label*: the whole process's CPU from ``os.wait4`` less the child's
    own count at its last line) and the whole.  *out_dir*: ``--out DIR`` appended, a fresh
    folder each."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"),
               FORMATION_CACHE_DIR=str(Path(scratch) / "desc_warm"))
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    runs = []
    for i in range(processes + 1):
        out = Path(tempfile.mkdtemp(prefix="out_", dir=scratch))
        proc = subprocess.Popen(argv + (["--out", str(out)] if out_dir else []), env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                cwd=ROOT)
        text = proc.stderr.read()
        _, status, ru = os.wait4(proc.pid, 0)
        shutil.rmtree(out, ignore_errors=True)
        if os.waitstatus_to_exitcode(status) != 0:
            raise SystemExit(f"the parts' child failed: {text[-2000:]}")
        if i:
            run = __import__("json").loads(text.strip().splitlines()[-1])
            whole = 1000 * (ru.ru_utime + ru.ru_stime)
            flags = {k: run.pop(k) for k in list(run) if k.endswith("(1: yes)")}
            run[exit_label] = whole - run["total to here"]
            run["the whole process (os.wait4)"] = whole
            run.update(flags)
            runs.append(run)
    return runs


def _parts_table(runs, what):
    print(f"CPU time [ms] of each part of {what}, {len(runs)} processes, median [min, max]; "
          f"load average {_load()}\n")
    print("| part | CPU [ms] |")
    print("|---|---|")
    for k in runs[0]:
        print(f"| {k} | {_fmt([r[k] for r in runs], 1)} |")


def run_parts(ssp, processes, scratch):
    """``--run-parts``: where a fresh ``formation run --no-figures`` process's CPU time goes."""
    runs = _children([sys.executable, "-c", CHILD_RUN_PARTS, "run", str(ssp), "--no-progress",
                      "--no-figures"], processes, scratch,
                     "exit (the atexit handlers after this count, os._exit)", out_dir=True)
    _parts_table(runs, "formation run --no-figures")


def parts(ssp, processes, scratch):
    """``--parts``: where a fresh ``simulate`` process's CPU time goes."""
    runs = _children([sys.executable, "-c", CHILD_PARTS, str(ssp), *PARTS], processes, scratch,
                     "exit (atexit: the extracted folders removed; the interpreter's finalization)")
    _parts_table(runs, "a simulate process")


def _fmt(values, digits=3):
    return (f"{statistics.median(values):.{digits}f} "
            f"[{min(values):.{digits}f}, {max(values):.{digits}f}]")


def _load():
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=9)
    ap.add_argument("--ssp", default=str(ROOT / "build/ssp/paper-native.ssp"))
    ap.add_argument("--stop", type=float, default=20.0, help="ecos's step_until time [s]")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--parts", type=int, metavar="N",
                    help="only the CPU time of each import and step, N fresh processes")
    ap.add_argument("--run-parts", type=int, metavar="N",
                    help="only the CPU time of each stage of formation run --no-figures, "
                    "N fresh processes")
    ap.add_argument("--against", metavar="SRC",
                    help="also the cases simulate@base, run@base, run-nofig@base: the package "
                         "in SRC")
    args = ap.parse_args()
    ssp = Path(args.ssp).resolve()
    if not ssp.is_file():
        raise SystemExit(f"{ssp}: not found (formation build --native)")
    if args.parts or args.run_parts:
        scratch = tempfile.mkdtemp(prefix="bench_startup_")
        try:
            if args.parts:
                return parts(ssp, args.parts, scratch)
            return run_parts(ssp, args.run_parts, scratch)
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    cases = [c for c in args.cases.split(",") if c]
    if args.against:
        cases = [c for c in cases if c != "ecos"] + [
            f"{c}@base" for c in cases if c in ("simulate", "run", "run-nofig")] + (
            ["ecos"] if "ecos" in cases else [])
    modes = [m for m in args.modes.split(",") if m]
    stale = _stale_byte_code(ROOT / "src" / "formation_fmu") if "nowrite" in modes else []
    if stale:
        raise SystemExit(f"nowrite: {len(stale)} modules without fresh byte-code ({stale[0]}, "
                         "...): run `pip install -e .` (it writes the package's byte-code)")
    pairs = [(m, c) for m in modes for c in cases]
    scratch = tempfile.mkdtemp(prefix="bench_startup_")
    try:
        print(f"load average before: {_load()}", flush=True)
        for m, c in pairs:                   # byte-code and the description cache written
            if m != "cold":
                measure(c, m, ssp, scratch, args.stop, args.against)
        res = {p: [] for p in pairs}
        for r in range(args.rounds):
            order = pairs if r % 2 == 0 else pairs[::-1]
            for p in order:
                res[p].append(measure(*p[::-1], ssp, scratch, args.stop, args.against))
            print(f"round {r + 1}/{args.rounds} (load {_load()}): " + ", ".join(
                f"{m}/{c} {res[m, c][-1][0]:.3f}" for m, c in pairs), flush=True)
        print(f"load average after: {_load()}\n")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print(f"{ssp.name}, a fresh process per run, {args.rounds} rounds; median [min, max]; "
          "ratio: median over the rounds of CPU / ecos's CPU in the same round and mode\n")
    print("| mode | process | CPU [s] | wall [s] | peak RSS [MB] | CPU / ecos |")
    print("|---|---|---|---|---|---|")
    for m, c in pairs:
        cpu = [x[0] for x in res[m, c]]
        wall = [x[1] for x in res[m, c]]
        rss = [x[2] for x in res[m, c]]
        ratio = "-"
        if (m, "ecos") in res and c != "ecos":
            ratio = f"{statistics.median(a[0] / b[0] for a, b in zip(res[m, c], res[m, 'ecos'])):.2f}"
        print(f"| {m} | {c} | {_fmt(cpu)} | {_fmt(wall)} | {statistics.median(rss):.0f} | {ratio} |")


if __name__ == "__main__":
    main()
