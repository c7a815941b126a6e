#!/usr/bin/env python3
"""Count processes that end abnormally at exit: `fmpy simulate` per FMU, and pytest sessions.

A process that loads a pythonfmu FMU whose wrapper library has the exit bug
(docs/importing.md, native/pythonfmu-export/README.md) sometimes aborts after
its work is done ("corrupted double-linked list", signal 6).  This script runs

* ``fmpy simulate <FMU>`` N times per FMU (default 300), each in a fresh
  process, and counts runs whose exit status is not 0;
* optionally the given pytest files M times (``--sessions M``), each session
  a fresh process, and counts sessions whose exit status is neither 0 nor 1
  (1 = a test failed, reported separately).

Prints one line per FMU / for the sessions: runs, abnormal exits, the exit
statuses seen, and the first line of stderr of the first abnormal run.

Usage::

    python benchmarks/exit_aborts.py --fmus build/fmus --runs 300
    python benchmarks/exit_aborts.py --runs 0 --sessions 50 tests/test_fmus.py tests/test_reference.py

The FMUs are those of ``--fmus`` (default build/fmus, made by ``formation build``).
"""
import argparse
import collections
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path


def count(cmd, runs, ok_codes=(0,), env=None, cwd=None, timeout=600, progress=0):
    """Run *cmd* *runs* times; return (Counter of exit statuses, first bad stderr line).

    With *progress* > 0, a line goes to stderr every *progress* runs.
    """
    statuses = collections.Counter()
    first_bad = ""
    for i in range(runs):
        if progress and i and i % progress == 0:
            print(f"  ... {i} runs: {dict(statuses)}", file=sys.stderr, flush=True)
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd,
                              timeout=timeout)
        statuses[proc.returncode] += 1
        if proc.returncode not in ok_codes and not first_bad:
            lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
            first_bad = lines[-1] if lines else "(no stderr)"
    return statuses, first_bad


def report(label, runs, statuses, first_bad, ok_codes=(0,)):
    bad = sum(n for rc, n in statuses.items() if rc not in ok_codes)
    seen = ", ".join(f"rc {rc}: {n}" for rc, n in sorted(statuses.items()))
    line = f"{label}: {bad} abnormal exits in {runs} runs ({seen})"
    if first_bad:
        line += f"; first: {first_bad}"
    print(line, flush=True)
    return bad


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fmus", default="build/fmus", help="folder of .fmu files")
    ap.add_argument("--runs", type=int, default=300, help="fmpy simulate runs per FMU")
    ap.add_argument("--sessions", type=int, default=0, help="pytest sessions")
    ap.add_argument("tests", nargs="*", help="pytest arguments for each session")
    args = ap.parse_args(argv)
    fmpy = shutil.which("fmpy") or sys.exit("fmpy is not on PATH")
    if args.runs:
        fmus = sorted(Path(args.fmus).glob("*.fmu"))
        if not fmus:
            sys.exit(f"{args.fmus}: no .fmu files (run `formation build`)")
        with tempfile.TemporaryDirectory(prefix="exit_aborts_") as tmp:
            out = os.path.join(tmp, "out.csv")
            for fmu in fmus:
                statuses, first = count([fmpy, "simulate", str(fmu), "--output-file", out],
                                        args.runs)
                report(f"fmpy simulate {fmu.name}", args.runs, statuses, first)
    if args.sessions:
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args.tests]
        statuses, first = count(cmd, args.sessions, ok_codes=(0, 1), timeout=3600, progress=5)
        report(f"pytest {' '.join(args.tests)}", args.sessions, statuses, first, (0, 1))
        if statuses.get(1):
            print(f"  ({statuses[1]} sessions had a failing test)")


if __name__ == "__main__":
    main()
