#!/usr/bin/env python3
"""Native (C) FMUs against the Python FMUs: per-step cost, and the paper system in four masters.

Usage: python benchmarks/bench_native.py [--rounds 3] [--steps 20000] [--tools runner,ecos,...]

1. Per FMU: one communication step through fmpy's FMU2Slave = setReal(all inputs) +
   doStep (1 ms) + getReal(all outputs) (benchmarks/bench_fmus.py's measurement),
   and the raw ctypes ``fmi2DoStep`` alone (the FMU's own cost plus one ctypes call; median),
   ``--steps`` steps per run; and each native FMU's ``fmi2DoStep`` in a C loop without
   Python (benchmarks/native_dostep.c, ten times ``--steps`` steps); the native and the Python FMU of a model alternate,
   one run each per round.
2. The paper's system (5 FMUs, 0-20 s at 1 ms) on build/ssp/paper.ssp and
   build/ssp/paper-native.ssp (built if missing), each run in a fresh process,
   Python and native alternating within a round:
   * ``runner``: formation_fmu.cosim (Jacobi, every output recorded, no CSV), wall
     time from reading the .ssp to the returned array (and its stepping loop alone);
   * ``ecos``: ecospy in the process, ``init`` + ``step_until(20 s)`` (ecos's own loop,
     nothing recorded);
   * ``libcosim``: libcosimpy, ``simulate_until(20 s)`` with a time-series observer on
     every output (formation_fmu.external.libcosim.simulate);
   * ``ecos-cli``: ecos's command-line program writing its CSV, the whole process
     (start-up and loading included); the Python FMUs need libpython preloaded, the
     native ones run with a plain environment.
   Real-time factor = 20 s / wall time.  Medians and spread (min-max) over the rounds.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
TOOLS = ("runner", "ecos", "libcosim", "ecos-cli")
SIM = 20.0


def _stats(values):
    return statistics.median(values), min(values), max(values)


def ensure_built():
    build = ROOT / "build"
    if not ((build / "ssp" / "paper.ssp").is_file() and (build / "ssp" / "paper-native.ssp").is_file()):
        subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "--native", "--out", str(build)],
                       check=True)
    return {"python": build / "ssp" / "paper.ssp", "native": build / "ssp" / "paper-native.ssp"}


def alternating_rounds(run, ssp, kinds, rounds, what="rows"):
    """``{kind: [measurement]}``: *rounds* rounds of ``run(ssp, kind)``, the order of *kinds*
    rotating from round to round; each round's measurements must agree on ``"sha"``."""
    got = {k: [] for k in kinds}
    for r in range(rounds):
        shas = set()
        for kind in kinds[r % len(kinds):] + kinds[:r % len(kinds)]:
            m = run(ssp, kind)
            got[kind].append(m)
            shas.add(m["sha"])
        if len(shas) != 1:
            raise SystemExit(f"{ssp}: the {what} differ in round {r + 1}")
    return got


def _child(tool, ssp):
    """One measurement in this (fresh) process: prints a JSON line."""
    out = {}
    if tool == "runner":
        from formation_fmu.cosim import Simulation
        from formation_fmu.ssp.reader import read_system
        t0 = time.perf_counter()
        res = Simulation(read_system(ssp)).run(progress=False)
        out["wall"] = time.perf_counter() - t0
        out["loop"] = res.summary.step_wall_time
    elif tool == "ecos":
        from ecospy import EcosSimulation

        from formation_fmu.external.common import summary
        t0 = time.perf_counter()
        sim = EcosSimulation(step_size=1e-3, ssp_path=str(ssp))
        sim.init(start_time=0.0, parameter_set=summary(ssp).parameter_set_name())
        sim.step_until(SIM + 0.5e-3)
        out["wall"] = time.perf_counter() - t0
        sim.terminate()
        sim.free()
    elif tool == "libcosim":
        from formation_fmu.external import libcosim
        t0 = time.perf_counter()
        res = libcosim.simulate(ssp)
        out["wall"] = time.perf_counter() - t0
        assert len(res) == 20001
    else:
        raise SystemExit(f"unknown tool {tool}")
    print(json.dumps(out))


def measure_system(tool, ssp, impl):
    if tool == "ecos-cli":
        from formation_fmu.external import ecos
        env = None if impl == "python" else {k: v for k, v in os.environ.items()
                                             if k not in ("LD_PRELOAD", "PYTHONHOME")}
        t0 = time.perf_counter()
        ecos.simulate_cli(ssp, env=env, timeout=900)
        return {"wall": time.perf_counter() - t0}
    proc = subprocess.run([sys.executable, __file__, "--child", tool, str(ssp)], capture_output=True,
                          text=True, timeout=900, check=True)
    return json.loads(proc.stdout.strip().splitlines()[-1])


def time_raw_dostep(path, name, steps, inputs):
    """Median [us] of the raw fmi2DoStep call (inputs set once), each call timed."""
    import numpy as np

    from formation_fmu.cosim.host import Slave
    s = Slave(path, name)
    s.initialize()
    if inputs:
        s.set(**inputs)
    do_step, c = s.fmu._functions["fmi2DoStep"], s.fmu.component
    clock, dt = time.perf_counter, np.empty(steps)
    for k in range(steps):
        t0 = clock()
        do_step(c, k * 1e-3, 1e-3, 1)
        dt[k] = clock() - t0
    s.close()
    return float(np.median(dt)) * 1e6


def c_loop(rounds, steps):
    """us per fmi2DoStep of each native FMU in benchmarks/native_dostep.c, per round."""
    import shutil
    import tempfile
    import zipfile
    from xml.etree import ElementTree as ET

    from formation_fmu.build.python_fmus import MODELS
    out = {m: [] for m in MODELS}
    with tempfile.TemporaryDirectory(prefix="bench_native_") as tmp:
        tmp = Path(tmp)
        exe = tmp / "native_dostep"
        for model in MODELS:
            with zipfile.ZipFile(ROOT / "build" / "fmus-native" / f"{model}.fmu") as z:
                z.extractall(tmp / model)
        subprocess.run([shutil.which("gcc") or "gcc", "-O2", "-I", str(tmp / MODELS[0] / "sources"),
                        str(Path(__file__).with_name("native_dostep.c")), "-o", str(exe), "-ldl"],
                       check=True)
        for _ in range(rounds):
            for model in MODELS:
                guid = ET.parse(tmp / model / "modelDescription.xml").getroot().get("guid")
                so = tmp / model / "binaries" / "linux64" / f"{model}.so"
                res = subprocess.run([str(exe), str(so), guid, str(10 * steps)], check=True,
                                     capture_output=True, text=True)
                out[model].append(float(res.stdout.split()[-1]))
    return out


def bench_fmus(rounds, steps):
    from bench_fmus import INPUTS, time_steps

    from formation_fmu.build.python_fmus import MODELS
    import numpy as np
    fmu = {"python": ROOT / "build" / "fmus", "native": ROOT / "build" / "fmus-native"}
    print(f"per FMU step through fmpy (setReal + doStep + getReal), {steps} steps per run, "
          f"{rounds} alternating rounds; median of the run medians (min-max) [us]")
    print(f"{'FMU':<22}{'':<9}{'Python':>22}{'native':>22}{'Python / native':>18}")
    for model in MODELS:
        meds = {(k, i): [] for k in ("fmpy", "raw") for i in ("python", "native")}
        for r in range(rounds):
            for impl in (("python", "native") if r % 2 == 0 else ("native", "python")):
                path = fmu[impl] / f"{model}.fmu"
                dt = time_steps(path, f"{impl}{model}{r}", steps, INPUTS[model])[0]
                meds["fmpy", impl].append(float(np.median(dt)))
                meds["raw", impl].append(time_raw_dostep(path, f"raw{impl}{model}{r}", steps,
                                                         INPUTS[model]))
        for kind, label in (("fmpy", "set+do+get"), ("raw", "raw doStep")):
            (mp, lp, hp), (mn, ln, hn) = _stats(meds[kind, "python"]), _stats(meds[kind, "native"])
            print(f"{model:<22}{label:<11}{mp:>8.2f} ({lp:.2f}-{hp:.2f}){mn:>10.2f} "
                  f"({ln:.2f}-{hn:.2f}){mp / mn:>12.1f}")
    print(f"native fmi2DoStep in a C loop without Python ({10 * steps} steps, {rounds} rounds) [us]")
    for model, values in c_loop(rounds, steps).items():
        m, lo, hi = _stats(values)
        print(f"{model:<22}{m:>8.3f} ({lo:.3f}-{hi:.3f})")


def bench_system(rounds, tools, ssps):
    print(f"\npaper system, 5 FMUs, {SIM:g} s at 1 ms (20,000 steps), {rounds} alternating rounds, "
          "a fresh process per run; median (min-max)")
    print(f"{'master':<10}{'FMUs':<8}{'wall [s]':>24}{'real-time factor':>26}{'speed-up':>10}")
    for tool in tools:
        res = {"python": [], "native": []}
        for r in range(rounds):
            for impl in (("python", "native") if r % 2 == 0 else ("native", "python")):
                res[impl].append(measure_system(tool, ssps[impl], impl))
        med = {}
        for impl in ("python", "native"):
            m, lo, hi = _stats([x["wall"] for x in res[impl]])
            med[impl] = m
            up = f"{med['python'] / m:>9.1f}x" if impl == "native" else ""
            print(f"{tool:<10}{impl:<8}{m:>10.3f} ({lo:.3f}-{hi:.3f}){SIM / m:>12.1f} "
                  f"({SIM / hi:.1f}-{SIM / lo:.1f}){up}")
        if tool == "runner":
            loops = {i: _stats([x["loop"] for x in res[i]]) for i in res}
            print(f"{'':<10}stepping loop only: Python {loops['python'][0]:.3f} s "
                  f"({loops['python'][1]:.3f}-{loops['python'][2]:.3f}), native "
                  f"{loops['native'][0]:.3f} s ({loops['native'][1]:.3f}-{loops['native'][2]:.3f}), "
                  f"speed-up {loops['python'][0] / loops['native'][0]:.1f}x")
            up = med["python"] / med["native"]
            print(f"{'':<10}target: runner on native FMUs >= 10x faster: {up:.1f}x "
                  f"({'met' if up >= 10 else 'NOT met'})")


def main(argv=None):
    if argv is None and len(sys.argv) == 4 and sys.argv[1] == "--child":
        return _child(sys.argv[2], sys.argv[3])
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--steps", type=int, default=20000, help="steps per per-FMU run")
    ap.add_argument("--tools", default=",".join(TOOLS), help=f"subset of {','.join(TOOLS)}")
    args = ap.parse_args(argv)
    ssps = ensure_built()
    bench_fmus(args.rounds, args.steps)
    bench_system(args.rounds, [t for t in args.tools.split(",") if t], ssps)
    return 0


if __name__ == "__main__":
    sys.exit(main())
