#!/usr/bin/env python3
"""The paper's .ssp paced to the wall clock by libcosim or ecos (their own real-time modes).

Usage: python examples/realtime_external.py libcosim|ecos [--factor 1] [--stop-time 2]
                                            [--ssp build/ssp/paper.ssp]

* libcosim (libcosimpy): ``real_time_simulation_enabled(True)`` and
  ``real_time_factor_target(F)`` on the execution, then ``simulate_until``
  (integer nanoseconds) blocks until the stop time is reached, paced;
* ecos (ecospy): an ``EcosSimulationRunner`` steps the simulation in a native
  thread at ``set_real_time_factor(F)`` from ``start()`` to ``stop()``; here the
  script lets it run for ``stop_time / F`` seconds of wall time.

Prints one JSON line: tool, factor, wall time [s], simulated time reached [s],
follower1.x at the end [m].  Run it in its own process: a Python exception
inside an FMU crashes ecos (docs/importing.md).  See docs/hil.md.
"""
import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_libcosim(ssp, factor, stop_time, step=1e-3):
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    log_output_level(CosimLogLevel.WARNING)
    ns = 1_000_000_000
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=round(step * ns))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    if not (ex.real_time_simulation_enabled(True) and ex.real_time_factor_target(factor)):
        raise SystemExit("libcosim refused the real-time settings")
    t0 = time.perf_counter()
    if not ex.simulate_until(round(stop_time * ns)):
        raise SystemExit("libcosim failed (see its log)")
    wall = time.perf_counter() - t0
    index = {i.name.decode(): i.index for i in ex.slave_infos()}["follower1"]
    ref = {v.name.decode(): v.reference for v in ex.slave_variables(index)}["x"]
    x = obs.last_real_values(index, [ref])[0]
    return wall, ex.status().current_time / ns, x


def run_ecos(ssp, factor, stop_time, step=1e-3):
    from ecospy import EcosSimulation
    from ecospy.EcosSimulationRunner import EcosSimulationRunner

    from formation_fmu.external.common import summary
    sim = EcosSimulation(step_size=step, ssp_path=str(ssp))
    try:
        if not sim.init(parameter_set=summary(ssp).parameter_set_name()):
            raise SystemExit("ecos failed to initialize")
        runner = EcosSimulationRunner(sim)
        runner.set_real_time_factor(factor)
        t0 = time.perf_counter()
        runner.start()
        time.sleep(stop_time / factor)
        runner.stop()
        wall = time.perf_counter() - t0
        runner.free()
        reached, x = sim.get_time(), sim.get_real("follower1::x")
        sim.terminate()
    finally:
        sim.free()
    return wall, reached, x


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("tool", choices=("libcosim", "ecos"))
    ap.add_argument("--factor", type=float, default=1.0, help="real-time factor (default 1)")
    ap.add_argument("--stop-time", type=float, default=2.0, help="[s] (default 2)")
    ap.add_argument("--ssp", help="default: build/ssp/paper.ssp (built when missing)")
    args = ap.parse_args(argv)
    if args.ssp:
        ssp = Path(args.ssp)
    else:
        from formation_fmu.build.python_fmus import ensure_built
        ssp = ensure_built(ROOT / "build", echo=None)
    run = run_libcosim if args.tool == "libcosim" else run_ecos
    wall, reached, x = run(ssp, args.factor, args.stop_time)
    print(json.dumps({"tool": args.tool, "factor": args.factor, "wall_time": wall,
                      "simulated_time": reached, "follower1.x": x}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
