#!/usr/bin/env python3
"""The runner's set-up: warm (the same process again) and cold (`formation run paper` started afresh).

Usage: python benchmarks/bench_setup.py [--rounds 20] [--processes 3] [--cold 5] [--against SRC]
       python benchmarks/bench_setup.py --parts [--rounds 20] [--against SRC]

**Set-up** is the span from calling ``read_system(ssp)`` to the first communication
step: ``Simulation(read_system(ssp)).run()`` up to the moment the stepping loop
would start (``Run._step``), i.e. reading and checking the .ssp (extraction, XML,
schemas, bindings, every FMU's model description), planning, loading, instantiating
and initializing every FMU, the initial exchange and row, the stepper.  The
benchmark replaces ``Run._step`` by a marker that returns at once, so nothing is
stepped (the FMUs are then freed as after a run).

* **warm**: in a fresh process per (version, .ssp), one set-up to warm up, then
  ``--rounds`` set-ups; wall time (``time.perf_counter``) and the process's CPU time
  (``time.process_time``), median and min-max over every round of ``--processes``
  processes; versions alternate, so does their order.  Beside it, the CPU time of each
  process's first set-up (imports made lazily, the FMUs loaded for the first time);
* **cold**: ``formation run paper`` (``cli.main``) in a fresh process, from just before
  the process is spawned to the first step (the child prints ``time.perf_counter()``
  there and exits: on Linux both read CLOCK_MONOTONIC), ``--cold`` runs per version,
  alternating, with byte-code written and used (``PYTHONDONTWRITEBYTECODE`` removed
  from the children's environment, one run first to write it);
* ``--against SRC``: the same for the package in SRC (e.g. main before the change:
  ``git worktree add --detach /tmp/base COMMIT``, its ``cosim/_steploop`` built or
  copied, then ``--against /tmp/base/src``), each child with ``PYTHONPATH=SRC``.

* ``--parts``: where the warm set-up's CPU time goes, per part (the functions in
  :data:`PARTS`, each wrapped to add up its ``time.process_time``), mean per set-up over
  ``--rounds`` after one warm-up, one process per version and .ssp.  Parts nest: "read
  the system" holds the first six, "instantiate + initialize" holds "load + instantiate".

On build/ssp/paper.ssp (pythonfmu FMUs) and build/ssp/paper-native.ssp (native FMUs),
both built if missing.  The load average is printed: the machine is shared.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_native import ensure_built  # noqa: E402


def _stop_at_first_step(run_module, on_first):
    """Replace ``Run._step`` (the stepping loop) by ``on_first()``."""
    def first_step(self, stepper, bar):
        on_first()
    run_module.Run._step = first_step


def _child_warm(ssp, rounds):
    from formation_fmu.cosim import Simulation
    from formation_fmu.cosim import run as run_module
    from formation_fmu.ssp.reader import read_system
    mark = {}
    _stop_at_first_step(run_module, lambda: mark.update(wall=time.perf_counter(),
                                                        cpu=time.process_time()))
    out = {"wall": [], "cpu": [], "package": str(Path(run_module.__file__).parents[2])}
    for r in range(rounds + 1):
        w0, c0 = time.perf_counter(), time.process_time()
        Simulation(read_system(ssp)).run(progress=False)
        if r:                        # round 0: the process's first set-up
            out["wall"].append(mark["wall"] - w0)
            out["cpu"].append(mark["cpu"] - c0)
        else:
            out["first_cpu"] = mark["cpu"] - c0
    print(json.dumps(out))


#: (module, attribute, label) of the parts ``--parts`` times; absent ones are skipped.
PARTS = (
    ("formation_fmu.ssp.reader", "read_system", "read the system (all of the below)"),
    ("formation_fmu.ssp.reader", "open_source", "  open the .ssp (check, extract)"),
    ("formation_fmu.ssp.reader", "read_xml_file", "  parse the .ssd (safe XML)"),
    ("formation_fmu.ssp.reader", "read_xml_digest", "  parse the .ssd (safe XML)"),
    ("formation_fmu.ssp.bindings", "read_xml_file", "  parse the .ssv files"),
    ("formation_fmu.ssp.bindings", "read_xml_digest", "  parse the .ssv files"),
    ("formation_fmu.ssp.reader", "conforms", "  schema check of the .ssd"),
    ("formation_fmu.ssp.bindings", "conforms", "  schema check of the .ssv files"),
    ("formation_fmu.ssp.reader", "model_description", "  the FMUs' model descriptions"),
    ("formation_fmu.cosim.instances", "Unit.__init__", "runner: Unit (each FMU file)"),
    ("formation_fmu.cosim.run", "Run._initialize", "instantiate + initialize (all FMUs)"),
    ("formation_fmu.cosim.instances", "Instance.instantiate", "  load + instantiate (fmpy, FMU)"),
    ("formation_fmu.cosim.run", "Exchange", "exchange buffers and calls"),
    ("formation_fmu.cosim.run", "make_stepper", "the stepper"),
)


def _child_parts(ssp, rounds):
    import importlib

    from formation_fmu.cosim import Simulation
    from formation_fmu.cosim import run as run_module
    acc = {}

    def timed(f, label):
        def wrapper(*args, **kwargs):
            c0 = time.process_time()
            try:
                return f(*args, **kwargs)
            finally:
                acc[label] = acc.get(label, 0.0) + time.process_time() - c0
        return wrapper
    for module, attr, label in PARTS:
        owner = importlib.import_module(module)
        *path, name = attr.split(".")
        for part in path:
            owner = getattr(owner, part)
        if hasattr(owner, name):
            setattr(owner, name, timed(getattr(owner, name), label))
    from formation_fmu.ssp.reader import read_system      # the wrapped one
    mark = {}
    _stop_at_first_step(run_module, lambda: mark.update(cpu=time.process_time()))
    total = 0.0
    for r in range(rounds + 1):
        if r == 1:
            acc.clear()
            total = 0.0
        c0 = time.process_time()
        Simulation(read_system(ssp)).run(progress=False)
        total += mark["cpu"] - c0
    out = {"set-up (all)": total / rounds}
    out.update({label: acc[label] / rounds for _, _, label in PARTS if label in acc})
    print(json.dumps(out))


def _child_cold(argv):
    from formation_fmu.cosim import run as run_module

    def first():
        print(f"FIRST {time.perf_counter():.9f}", flush=True)
        os._exit(0)
    _stop_at_first_step(run_module, first)
    from formation_fmu.cli import main
    main(argv)


def _env(src):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    if src is not None:
        env["PYTHONPATH"] = str(src)
    return env


def warm(ssp, rounds, src):
    proc = subprocess.run([sys.executable, __file__, "--child-warm", str(ssp), str(rounds)],
                          capture_output=True, text=True, check=True, env=_env(src), cwd=ROOT)
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    if src is not None and Path(out["package"]).resolve() != Path(src).resolve():
        raise SystemExit(f"--against {src}: the child imported {out['package']}")
    return out


def cold(src, out_dir):
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, __file__, "--child-cold", "run", "paper", "--out",
                           str(out_dir), "--no-progress"], capture_output=True, text=True,
                          env=_env(src), cwd=ROOT, timeout=600)
    lines = [x for x in proc.stdout.splitlines() if x.startswith("FIRST ")]
    if not lines:
        raise SystemExit(f"cold run failed (rc {proc.returncode}): {proc.stderr[-2000:]}")
    return float(lines[0].split()[1]) - t0


def parts(ssps, versions, rounds):
    """Print the table of ``--parts``: CPU time per part, mean per warm set-up [ms]."""
    got = {}
    for fmus, ssp in ssps.items():
        for n, src in versions.items():
            proc = subprocess.run([sys.executable, __file__, "--child-parts", str(ssp),
                                   str(rounds)], capture_output=True, text=True, check=True,
                                  env=_env(src), cwd=ROOT)
            got[fmus, n] = json.loads(proc.stdout.strip().splitlines()[-1])
    cols = list(got)
    print(f"\nwarm set-up, CPU time per part, mean of {rounds} set-ups [ms]\n")
    print("| part | " + " | ".join(f"{f}, {n}" for f, n in cols) + " |")
    print("|---|" + "---|" * len(cols))
    labels = ["set-up (all)"] + list(dict.fromkeys(label for _, _, label in PARTS))
    for label in labels:
        cells = [f"{got[c][label] * 1e3:.2f}" if label in got[c] else "-" for c in cols]
        print(f"| {label.strip() if not label.startswith('  ') else '- ' + label.strip()} | "
              + " | ".join(cells) + " |")
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


def _fmt(values, scale=1e3):
    return (f"{statistics.median(values) * scale:.1f} "
            f"({min(values) * scale:.1f}-{max(values) * scale:.1f})")


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--child-warm":
        return _child_warm(sys.argv[2], int(sys.argv[3]))
    if len(sys.argv) > 1 and sys.argv[1] == "--child-cold":
        return _child_cold(sys.argv[2:])
    if len(sys.argv) > 1 and sys.argv[1] == "--child-parts":
        return _child_parts(sys.argv[2], int(sys.argv[3]))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=20, help="warm set-ups per process")
    ap.add_argument("--processes", type=int, default=3, help="processes per version and .ssp")
    ap.add_argument("--cold", type=int, default=5, help="cold starts per version")
    ap.add_argument("--against", metavar="SRC", help="also the package in SRC (another version)")
    ap.add_argument("--parts", action="store_true", help="CPU time per part of the set-up")
    args = ap.parse_args()
    ssps = ensure_built()
    versions = {"this checkout": None}
    if args.against:
        versions[f"{args.against}"] = Path(args.against).resolve()
    names = list(versions)
    print(f"load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if args.parts:
        return parts(ssps, versions, args.rounds)
    print(f"\nwarm set-up (read_system to the first step), {args.processes} processes x "
          f"{args.rounds} rounds; median (min-max) [ms]\n")
    print("| FMUs | package | wall [ms] | CPU [ms] | first set-up of a process, CPU [ms] |")
    print("|---|---|---|---|---|")
    for fmus, ssp in ssps.items():
        got = {n: {"wall": [], "cpu": [], "first": []} for n in names}
        for p in range(args.processes):
            for n in (names if p % 2 == 0 else names[::-1]):
                m = warm(ssp, args.rounds, versions[n])
                got[n]["wall"] += m["wall"]
                got[n]["cpu"] += m["cpu"]
                got[n]["first"].append(m["first_cpu"])
        for n in names:
            print(f"| {fmus} | {n} | {_fmt(got[n]['wall'])} | {_fmt(got[n]['cpu'])} | "
                  f"{_fmt(got[n]['first'])} |")
    if args.cold:
        print(f"\ncold `formation run paper`, spawn to the first step, {args.cold} runs "
              "(after one run writing the byte-code); median (min-max) [ms]\n")
        print("| package | wall [ms] |")
        print("|---|---|")
        with tempfile.TemporaryDirectory(prefix="bench_setup_") as tmp:
            for n in names:
                cold(versions[n], Path(tmp) / "prime")
            got = {n: [] for n in names}
            for r in range(args.cold):
                for n in (names if r % 2 == 0 else names[::-1]):
                    got[n].append(cold(versions[n], Path(tmp) / f"run{r}"))
        for n in names:
            print(f"| {n} | {_fmt(got[n])} |")
    print(f"\nload average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
