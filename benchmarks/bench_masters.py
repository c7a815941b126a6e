#!/usr/bin/env python3
"""Issue 12's benchmark: the runner against ecos, libcosim and fmpy on the paper system, native and pythonfmu FMUs.

Usage: python benchmarks/bench_masters.py [--rounds 5] [--stop 20] [--masters M,M,...]
                                          [--against SRC]

The paper's system (5 FMUs, 0 to ``--stop`` s at 1 ms) on build/ssp/paper.ssp
(pythonfmu FMUs) and build/ssp/paper-native.ssp (native FMUs; both built if missing),
every run in a fresh process, every master on both .ssp files in every round; the
order of the masters alternates from round to round (forwards, backwards).  Masters:

* ``compiled``: the runner (formation_fmu.cosim, Jacobi, every output recorded at
  every step, no CSV) with the compiled stepping loop (``loop="compiled"``);
* ``python``: the same with the Python stepping loop (``loop="python"``);
* ``base``: with ``--against SRC``, the runner of the package in SRC with the
  compiled loop (main before this work: ``git worktree add --detach /tmp/base COMMIT``,
  its ``cosim/_steploop`` built or copied; the child runs with ``PYTHONPATH=SRC``);
* ``ecos``: ecospy in the process, ``EcosSimulation`` + ``init`` + ``step_until``
  (ecos's own C++ loop; nothing recorded);
* ``libcosim``: libcosimpy, ``simulate_until`` with a time-series observer on every
  output (formation_fmu.external.libcosim.simulate);
* ``fmpy``: fmpy's ``simulate_ssp`` (formation_fmu.external.fmpy_ssp.simulate, the
  parameters passed by hand since fmpy ignores the bindings; it records every
  variable).

Before the rounds every master runs once for 10 ms on each .ssp (not counted), which
writes the packages' byte-code (the children run without ``PYTHONDONTWRITEBYTECODE``).
Each child measures its wall time (``time.perf_counter``) and CPU time
(``time.process_time``) from before reading the .ssp to the result (for the runner
also its stepping loop, the run summary's ``step_wall_time``), the import of the
master's package excluded.  Reported per .ssp and master: medians and min-max over
the rounds, and the median over the rounds of each master's time divided by the
compiled runner's in the same round (the machine is shared and noisy: ratios within
a round are the figures to read).  The three runners' rows are compared bit for
bit (SHA-256) in every round.  The load average is printed before each round.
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
from bench_native import ensure_built  # noqa: E402

MASTERS = ("compiled", "python", "base", "ecos", "libcosim", "fmpy")


def _child(master, ssp, stop):
    import hashlib
    out = {}
    if master in ("compiled", "python", "base"):
        from formation_fmu.cosim import Simulation
        from formation_fmu.ssp.reader import read_system
        import formation_fmu
        out["package"] = str(Path(formation_fmu.__file__).parents[1])
        w0, c0 = time.perf_counter(), time.process_time()
        res = Simulation(read_system(ssp), stop_time=stop).run(
            progress=False, loop="python" if master == "python" else "compiled")
        out["wall"], out["cpu"] = time.perf_counter() - w0, time.process_time() - c0
        out["loop"] = res.summary.step_wall_time
        out["sha"] = hashlib.sha256(res.data.tobytes()).hexdigest()
    elif master == "ecos":
        from ecospy import EcosSimulation

        from formation_fmu.external.common import summary
        w0, c0 = time.perf_counter(), time.process_time()
        sim = EcosSimulation(step_size=1e-3, ssp_path=str(ssp))
        sim.init(start_time=0.0, parameter_set=summary(ssp).parameter_set_name())
        sim.step_until(stop + 0.5e-3)
        out["wall"], out["cpu"] = time.perf_counter() - w0, time.process_time() - c0
        sim.terminate()
        sim.free()
    elif master == "libcosim":
        import libcosimpy.CosimExecution  # noqa: F401  (the import is not timed)

        from formation_fmu.external import libcosim
        w0, c0 = time.perf_counter(), time.process_time()
        res = libcosim.simulate(ssp, stop_time=stop)
        out["wall"], out["cpu"] = time.perf_counter() - w0, time.process_time() - c0
        assert len(res) == round(stop / 1e-3) + 1
    elif master == "fmpy":
        import fmpy.ssp.simulation  # noqa: F401  (the import is not timed)

        from formation_fmu.external import fmpy_ssp
        w0, c0 = time.perf_counter(), time.process_time()
        fmpy_ssp.simulate(ssp, stop_time=stop)
        out["wall"], out["cpu"] = time.perf_counter() - w0, time.process_time() - c0
    else:
        raise SystemExit(f"unknown master {master}")
    print(json.dumps(out))


def measure(master, ssp, stop, against):
    # byte-code written and used, as where the package is installed (not compiled per run)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    if master == "base":
        env["PYTHONPATH"] = str(against)
    proc = subprocess.run([sys.executable, __file__, "--child", master, str(ssp), str(stop)],
                          capture_output=True, text=True, timeout=1800, env=env, cwd=ROOT)
    if proc.returncode != 0:
        raise SystemExit(f"{master} on {ssp} failed (rc {proc.returncode}):\n{proc.stderr[-3000:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    if master == "base" and Path(out["package"]).resolve() != Path(against).resolve():
        raise SystemExit(f"--against {against}: the child imported {out['package']}")
    return out


def _fmt(values, digits=3):
    return (f"{statistics.median(values):.{digits}f} "
            f"({min(values):.{digits}f}-{max(values):.{digits}f})")


def _ratio(runs, to):
    """Medians over the rounds of wall and CPU time of *runs* / *to* in the same round."""
    return tuple(statistics.median(a[k] / b[k] for a, b in zip(runs, to)) for k in ("wall", "cpu"))


def _load():
    return " ".join(f"{x:.1f}" for x in os.getloadavg())


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        return _child(sys.argv[2], sys.argv[3], float(sys.argv[4]))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--stop", type=float, default=20.0, help="stop time [s] (1 ms steps)")
    ap.add_argument("--masters", default=",".join(MASTERS), help=f"subset of {','.join(MASTERS)}")
    ap.add_argument("--against", metavar="SRC", help="the package the 'base' master runs")
    args = ap.parse_args()
    masters = [m for m in args.masters.split(",") if m and (m != "base" or args.against)]
    if "compiled" not in masters:
        raise SystemExit("--masters must include 'compiled' (the ratios are to it)")
    ssps = ensure_built()
    against = Path(args.against).resolve() if args.against else None
    res = {(f, m): [] for f in ssps for m in masters}
    for m in masters:                 # writes the byte-code; FMUs' first load (not counted)
        for ssp in ssps.values():
            measure(m, ssp, 0.01, against)
    for r in range(args.rounds):
        print(f"round {r + 1}/{args.rounds}: load average {_load()}", flush=True)
        for m in (masters if r % 2 == 0 else masters[::-1]):
            for f, ssp in (ssps.items() if r % 2 == 0 else list(ssps.items())[::-1]):
                res[f, m].append(measure(m, ssp, args.stop, against))
                print(f"  {m:<9}{f:<8}{res[f, m][-1]['wall']:8.3f} s wall "
                      f"{res[f, m][-1]['cpu']:8.3f} s CPU", flush=True)
        for f in ssps:
            shas = {res[f, m][-1]["sha"] for m in masters if m in ("compiled", "python", "base")}
            if len(shas) != 1:
                raise SystemExit(f"{f}: the runners' rows differ in round {r + 1}")
    print(f"\nload average at the end: {_load()}")
    print(f"\npaper system, 0-{args.stop:g} s at 1 ms, {args.rounds} rounds, a fresh process "
          "per run; median (min-max); ratio = median over the rounds of time / the compiled "
          "runner's time on the same .ssp in the same round\n")
    print("| FMUs | master | wall [s] | CPU [s] | wall / compiled | CPU / compiled |")
    print("|---|---|---|---|---|---|")
    for f in ssps:
        for m in masters:
            walls = [x["wall"] for x in res[f, m]]
            cpus = [x["cpu"] for x in res[f, m]]
            rw, rc = _ratio(res[f, m], res[f, "compiled"])
            print(f"| {f} | {m} | {_fmt(walls)} | {_fmt(cpus)} | {rw:.2f} | {rc:.2f} |")
    for f in ssps:
        loops = {m: [x["loop"] for x in res[f, m]] for m in masters
                 if m in ("compiled", "python", "base")}
        print(f"\nstepping loop alone, {f}: " + ", ".join(f"{m} {_fmt(v)} s"
                                                      for m, v in loops.items()))
    print("\ntargets (ratios of medians over the rounds of per-round ratios):")
    up = _ratio(res["python", "compiled"], res["native", "compiled"])
    print(f"* the runner on native FMUs >= 10x the runner on pythonfmu FMUs: wall "
          f"{up[0]:.1f}x, CPU {up[1]:.1f}x")
    if "ecos" in masters:
        e = _ratio(res["native", "ecos"], res["native", "compiled"])
        print(f"* the runner faster than ecos's own loop on paper-native.ssp: ecos / runner "
              f"wall {e[0]:.2f}, CPU {e[1]:.2f}")
    if "base" in masters:
        for f in ssps:
            b = _ratio(res[f, "compiled"], res[f, "base"])
            print(f"* no slower than {against} on {f}: this / base wall {b[0]:.3f}, "
                  f"CPU {b[1]:.3f}")


if __name__ == "__main__":
    main()
