#!/usr/bin/env python3
"""Runner benchmark: the paper's scenario beside fmpy's simulate_ssp, and the master overhead.

Usage: python benchmarks/bench_runner.py [--repeat 3] [--overhead-repeat 5]
       python benchmarks/bench_runner.py --against OTHER/src [--rounds 8]

1. The paper's scenario (build/ssp/paper.ssp, built if missing: 5 FMUs, 0-20 s
   at 1 ms, 20,000 steps), run in this process by
   * ``formation_fmu.cosim`` (Jacobi, every output recorded at every step, no CSV), and
   * ``fmpy.ssp.simulation.simulate_ssp`` on the same .ssp (which ignores the
     parameter bindings, so its robots run with the FMUs' defaults: same FMUs,
     same number of steps, not the same trajectories).
   Wall time from reading the .ssp to the returned array; real-time factor =
   20 s / wall time.  Median and spread (min-max) over ``--repeat`` runs.

2. Master overhead per FMU step, with trivial FMUs: five instances of a
   pythonfmu FMU whose ``do_step`` copies its one input to its one output,
   connected in a ring, 20,000 steps.
   * runner: the runner's stepping-loop wall time (``RunSummary.step_wall_time``)
     divided by steps x FMUs;
   * bare: the same five instances driven by the least any master must do --
     per step and FMU, one raw ``fmi2DoStep``, one ``fmi2GetReal`` and one
     ``fmi2SetReal`` with preallocated arrays (no propagation, recording or
     status bookkeeping), timed the same way;
   * overhead = runner - bare: what the master adds per FMU step (status
     checks, the numpy copy of outputs to inputs, the row written into the
     result array, the loop).

3. ``--against OTHER/src``: this checkout's runner against another version of
   the package (e.g. ``git archive BASE src | tar -x -C /tmp/base``, then
   ``--against /tmp/base/src``), both in this process (the other imported
   under another name), in alternating rounds (old, new, new, old, ...)
   after one warm-up run each, on the same paper.ssp and the same trivial
   FMU.  Per version: the paper scenario's wall time (read + run), its
   stepping loop and its CPU time (:func:`time.process_time`, which a loaded
   machine disturbs less than wall time), the ring's stepping loop and CPU
   time per FMU step; median (min-max), new / old of the medians, and the
   median (min-max) of new / old within each round.
"""
import argparse
import ctypes
import re
import statistics
import sys
import tempfile
import textwrap
import time
import zipfile
from pathlib import Path

# Before any FMU runs: a pythonfmu FMU puts its bundled copy of pythonfmu (without the
# builder's binaries) into sys.modules if pythonfmu is not imported yet.
from pythonfmu.builder import FmuBuilder

ROOT = Path(__file__).resolve().parents[1]
STEPS = 20000
H = 1e-3

TRIVIAL = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Real

class BenchRunnerHold(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        self.y = self.u
        return True
'''


def _stats(values):
    return statistics.median(values), min(values), max(values)


def bench_paper(repeat):
    from fmpy.ssp.simulation import simulate_ssp

    from formation_fmu.cosim import Simulation
    from formation_fmu.build.python_fmus import ensure_built
    from formation_fmu.ssp.reader import read_system

    ssp = ensure_built(ROOT / "build", echo=None)
    ours, peer, step_only = [], [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = Simulation(read_system(ssp)).run(progress=False)
        ours.append(time.perf_counter() - t0)
        step_only.append(res.summary.step_wall_time)
        assert len(res.data) == STEPS + 1
        t0 = time.perf_counter()
        out = simulate_ssp(str(ssp), stop_time=STEPS * H, step_size=H)
        peer.append(time.perf_counter() - t0)
        assert len(out) >= STEPS
    return ours, peer, step_only


def _build_trivial(tmp):
    script = tmp / "BenchRunnerHold.py"
    script.write_text(textwrap.dedent(TRIVIAL))
    raw = FmuBuilder.build_FMU(script, dest=tmp / "raw")
    fmu = tmp / "BenchRunnerHold.fmu"
    with zipfile.ZipFile(raw) as zin, zipfile.ZipFile(fmu, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":      # y does not depend on u
                data = re.sub(rb'(<Unknown index="\d+")', rb'\1 dependencies=""', data)
            zout.writestr(item, data)
    return fmu


def _bare(fmu, n_fmus):
    """Per FMU step: raw doStep + getReal(1) + setReal(1), preallocated arrays."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(fmu))
    slaves, calls = [], []
    for i in range(n_fmus):
        s = FMU2Slave(guid=md.guid, unzipDirectory=unzip,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=f"bare{i}")
        s.instantiate()
        s.setupExperiment(startTime=0.0, stopTime=STEPS * H)
        s.enterInitializationMode()
        s.exitInitializationMode()
        f = s._functions
        value = (ctypes.c_double * 1)()
        calls.append((f["fmi2DoStep"], f["fmi2GetReal"], f["fmi2SetReal"], s.component,
                      (ctypes.c_uint * 1)(vr["y"]), (ctypes.c_uint * 1)(vr["u"]), value))
        slaves.append(s)
    t0 = time.perf_counter()
    for k in range(STEPS):
        t = k * H
        for do_step, get, set_, c, vr_y, vr_u, value in calls:
            do_step(c, t, H, 1)
            get(c, vr_y, 1, value)
            set_(c, vr_u, 1, value)
    elapsed = time.perf_counter() - t0
    for s in slaves:
        s.terminate()
        s.freeInstance()
    return elapsed / (STEPS * n_fmus)


def _runner(fmu, n_fmus):
    from formation_fmu.cosim import Simulation
    from formation_fmu.ssp.model import Component, Connection, Experiment, System
    names = [f"hold{i}" for i in range(n_fmus)]
    comps = {n: Component(n, "", fmu) for n in names}
    cons = [Connection(names[i - 1], "y", names[i], "u") for i in range(n_fmus)]
    res = Simulation(System("ring", comps, cons, Experiment(0.0, STEPS * H, H))).run(
        progress=False)
    return res.summary.step_wall_time / (STEPS * n_fmus)


def bench_overhead(repeat, n_fmus=5):
    with tempfile.TemporaryDirectory(prefix="bench_runner_") as tmpd:
        fmu = _build_trivial(Path(tmpd))
        runner, bare = [], []
        for _ in range(repeat):
            runner.append(_runner(fmu, n_fmus))
            bare.append(_bare(fmu, n_fmus))
    return runner, bare


def _other_version(src, alias="formation_fmu_other"):
    """The package in *src* (another checkout's src/) imported as *alias*: Simulation, reader, model.

    Its modules import each other relatively, so the other version runs in
    this process beside this one (before the runner became a package it was
    ``formation_fmu.master``).
    """
    import importlib
    import importlib.util
    root = Path(src) / "formation_fmu"
    spec = importlib.util.spec_from_file_location(alias, root / "__init__.py",
                                                  submodule_search_locations=[str(root)])
    pkg = importlib.util.module_from_spec(spec)
    sys.modules[alias] = pkg
    spec.loader.exec_module(pkg)
    try:
        runner = importlib.import_module(f"{alias}.cosim")
    except ImportError:
        runner = importlib.import_module(f"{alias}.master")
    reader = importlib.import_module(f"{alias}.ssp.reader")
    model = importlib.import_module(f"{alias}.ssp.model")
    return runner.Simulation, reader.read_system, model


def _measure(Simulation, read_system, model, ssp, fmu):
    """One round of one version: paper (read + run) and the ring; wall and CPU times."""
    t0, c0 = time.perf_counter(), time.process_time()
    res = Simulation(read_system(ssp)).run(progress=False)
    out = {"paper_wall": time.perf_counter() - t0, "paper_cpu": time.process_time() - c0,
           "paper_step": res.summary.step_wall_time}
    assert len(res.data) == STEPS + 1
    names = [f"hold{i}" for i in range(5)]
    system = model.System("ring", {n: model.Component(n, "", fmu) for n in names},
                          [model.Connection(names[i - 1], "y", names[i], "u") for i in range(5)],
                          model.Experiment(0.0, STEPS * H, H))
    c0 = time.process_time()
    ring = Simulation(system).run(progress=False)
    out["ring_cpu"] = (time.process_time() - c0) / (STEPS * 5)
    out["ring_step"] = ring.summary.step_wall_time / (STEPS * 5)
    return out


def compare(other_src, rounds):
    """This checkout's runner against the package in *other_src*: alternating rounds, one process."""
    from formation_fmu.build.python_fmus import ensure_built
    from formation_fmu.cosim import Simulation
    from formation_fmu.ssp import model
    from formation_fmu.ssp.reader import read_system
    versions = {"old": _other_version(other_src), "new": (Simulation, read_system, model)}
    ssp = ensure_built(ROOT / "build", echo=None)
    results = {"old": [], "new": []}
    with tempfile.TemporaryDirectory(prefix="bench_runner_") as tmpd:
        fmu = _build_trivial(Path(tmpd))
        for which in ("old", "new"):                 # warm-up: imports, FMU modules, caches
            _measure(*versions[which], ssp, fmu)
        for r in range(rounds):
            for which in (("old", "new") if r % 2 == 0 else ("new", "old")):
                results[which].append(_measure(*versions[which], ssp, fmu))
    print(f"old = {other_src}, new = {Path(__file__).resolve().parents[1] / 'src'}; one process, "
          f"{rounds} alternating rounds after one warm-up each; median (min-max)")
    for key, label, scale, unit in (("paper_wall", "paper scenario, read + run", 1, "s"),
                                    ("paper_step", "paper scenario, stepping loop", 1, "s"),
                                    ("paper_cpu", "paper scenario, CPU time", 1, "s"),
                                    ("ring_step", "5 trivial FMUs, per FMU step", 1e6, "us"),
                                    ("ring_cpu", "5 trivial FMUs, CPU per FMU step", 1e6, "us")):
        (mo, lo_o, hi_o), (mn, lo_n, hi_n) = (_stats([x[key] * scale for x in results[w]])
                                              for w in ("old", "new"))
        # the same round's two measurements are closest in machine load: their ratio
        rm, rlo, rhi = _stats([n[key] / o[key] for o, n in zip(results["old"], results["new"])])
        print(f"  {label:<34} old {mo:7.3f} ({lo_o:.3f}-{hi_o:.3f}) {unit}  new {mn:7.3f} "
              f"({lo_n:.3f}-{hi_n:.3f}) {unit}  new/old: medians {mn / mo:.3f}, "
              f"per round {rm:.3f} ({rlo:.3f}-{rhi:.3f})")
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3, help="paper-scenario runs of each master")
    ap.add_argument("--overhead-repeat", type=int, default=5, help="trivial-FMU runs")
    ap.add_argument("--against", metavar="SRC", help="compare with the package in SRC "
                    "(another checkout's src/), alternating rounds")
    ap.add_argument("--rounds", type=int, default=8, help="--against: rounds (default 8)")
    args = ap.parse_args(argv)
    if args.against:
        return compare(args.against, args.rounds)

    ours, peer, step_only = bench_paper(args.repeat)
    sim = STEPS * H
    print(f"paper scenario, 5 FMUs, {sim:g} s at {H * 1e3:g} ms ({STEPS} steps), "
          f"{args.repeat} runs each; median (min-max)")
    print(f"{'master':<34} {'wall time [s]':>22} {'real-time factor':>24}")
    for name, w in (("formation_fmu.cosim (Jacobi)", ours),
                    ("fmpy.ssp.simulation.simulate_ssp", peer)):
        m, lo, hi = _stats(w)
        print(f"{name:<34} {m:>8.3f} ({lo:.3f}-{hi:.3f}) {sim / m:>10.1f} "
              f"({sim / hi:.1f}-{sim / lo:.1f})")
    m, lo, hi = _stats(step_only)
    print(f"  runner stepping loop only: {m:.3f} s ({lo:.3f}-{hi:.3f}), "
          f"real-time factor {sim / m:.1f}")

    runner, bare = bench_overhead(args.overhead_repeat)
    over = [r - b for r, b in zip(runner, bare)]
    print(f"\nmaster overhead, 5 trivial FMUs in a ring, {STEPS} steps, "
          f"{args.overhead_repeat} runs; per FMU step, median (min-max) [us]")
    for name, v in (("runner (stepping loop)", runner), ("bare doStep+getReal+setReal", bare),
                    ("overhead = runner - bare", over)):
        m, lo, hi = _stats(v)
        print(f"  {name:<30} {m * 1e6:6.2f} ({lo * 1e6:.2f}-{hi * 1e6:.2f})")
    rtf = sim / statistics.median(ours)
    oh = statistics.median(over) * 1e6
    print(f"\ntargets: real-time factor >= 10: {rtf:.1f} ({'met' if rtf >= 10 else 'NOT met'}); "
          f"overhead <= 5 us: {oh:.2f} us ({'met' if oh <= 5 else 'NOT met'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
