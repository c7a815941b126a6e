#!/usr/bin/env python3
"""Cost of one communication step of each FMU through fmpy's FMU2Slave.

One measured step = setReal(all inputs) + doStep + getReal(all outputs), the
calls a master makes per FMU and step.  Each FMU is compared, in the same run,
with its peer: a trivial pythonfmu FMU with the same numbers of inputs and
outputs whose doStep does nothing, i.e. the cost of fmpy + pythonfmu alone.
Prints median and p99 [us] over N steps (default 20,000) per FMU.

Target (issue 2): median <= 30 us for the controller and for the plant.

Usage: python benchmarks/bench_fmus.py [--steps 20000] [--repeat 3]
"""
import argparse
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

from formation_fmu.build.python_fmus import build_all
from formation_fmu.cosim.host import Slave

TARGET_US = 30.0

PEER = textwrap.dedent('''
    from pythonfmu import Fmi2Causality, Fmi2Slave, Real

    class Peer{n_in}x{n_out}(Fmi2Slave):
        def __init__(self, **kwargs):
            super().__init__(**kwargs)
            for i in range({n_in}):
                setattr(self, f"u{{i}}", 0.0)
                self.register_variable(Real(f"u{{i}}", causality=Fmi2Causality.input))
            for i in range({n_out}):
                setattr(self, f"y{{i}}", 0.0)
                self.register_variable(Real(f"y{{i}}", causality=Fmi2Causality.output))

        def do_step(self, current_time, step_size):
            return True
''')

# inputs that keep each model in its normal regime
INPUTS = {
    "RobotPlant": {"tau_l": 0.2, "tau_r": 0.25},
    "FormationController": {"x_l": 0.0, "v_l": 1.0, "x_f": -1.4, "y_f": -1.4, "v_f": 1.0},
    "LeaderTrajectory": {},
}


def build_peer(n_in, n_out, out_dir):
    from pythonfmu.builder import FmuBuilder

    from formation_fmu.build.wrapper import fix_fmu
    src = Path(out_dir) / f"peer{n_in}x{n_out}.py"
    src.write_text(PEER.format(n_in=n_in, n_out=n_out))
    return fix_fmu(FmuBuilder.build_FMU(src, dest=out_dir))    # the FMUs' wrapper library


def time_steps(path, name, steps, inputs=None):
    s = Slave(path, name)
    s.initialize()
    ins = [s.vr[n] for n in s.names("input")]
    outs = [s.vr[n] for n in s.names("output")]
    values = [float((inputs or {}).get(n, 0.0)) for n in s.names("input")]
    fmu = s.fmu
    h = 1e-3
    dt = np.empty(steps)
    clock = time.perf_counter
    for k in range(steps):
        t0 = clock()
        fmu.setReal(ins, values)
        fmu.doStep(k * h, h)
        fmu.getReal(outs)
        dt[k] = clock() - t0
    s.close()
    return dt * 1e6, len(ins), len(outs)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3, help="runs per FMU; the median run is shown")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        fmus = build_all(Path(tmp) / "fmus", echo=None)
        print(f"{'FMU':<22}{'in/out':>7}{'median us':>11}{'p99 us':>9}{'spread':>16}"
              f"{'peer median':>13}{'peer p99':>10}  target")
        ok = True
        for path in fmus:
            model = path.stem
            runs = [time_steps(path, f"{model}{r}", args.steps, INPUTS[model]) for r in range(args.repeat)]
            meds = [np.median(r[0]) for r in runs]
            dt, n_in, n_out = runs[int(np.argsort(meds)[len(meds) // 2])]
            peer = build_peer(n_in, n_out, tmp)
            pruns = [time_steps(peer, f"peer{model}{r}", args.steps)[0] for r in range(args.repeat)]
            pdt = pruns[int(np.argsort([np.median(p) for p in pruns])[len(pruns) // 2])]
            med = float(np.median(dt))
            verdict = ""
            if model in ("RobotPlant", "FormationController"):
                verdict = "ok" if med <= TARGET_US else "MISSED"
                ok &= med <= TARGET_US
            print(f"{model:<22}{n_in:>3}/{n_out:<3}{med:>11.1f}{np.percentile(dt, 99):>9.1f}"
                  f"{min(meds):>8.1f}-{max(meds):<7.1f}{np.median(pdt):>13.1f}"
                  f"{np.percentile(pdt, 99):>10.1f}  {verdict}")
        print(f"steps per run: {args.steps}, runs: {args.repeat}; spread = min-max of the run medians")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
