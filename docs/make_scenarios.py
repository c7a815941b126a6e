"""Make docs/scenarios/: run every shipped scenario (but wedge50) and keep its figures and numbers.

    python docs/make_scenarios.py [--build-dir build] [--results results/scenarios]

Each scenario is run as ``formation run NAME`` runs it (results in
results/scenarios/NAME/); its two figures are copied to
docs/scenarios/NAME_trajectories.png and NAME_errors.png, and the table between
the markers in docs/scenarios.md is rewritten from the summaries.
"""
import argparse
import math
import shutil
from pathlib import Path

from formation_fmu.pipeline import scenario as scenario_run
from formation_fmu.scenarios.reader import builtin

DOCS = Path(__file__).resolve().parent
NAMES = ["paper", "wedge6", "chain4", "circle", "eight", "line_to_wedge", "leader_stop"]
BEGIN, END = "<!-- scenarios-table:begin -->", "<!-- scenarios-table:end -->"


def _fmt(x, spec=".2e"):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--build-dir", default="build")
    ap.add_argument("--results", default="results/scenarios")
    args = ap.parse_args(argv)
    rows = ["| scenario | followers | t [s] | worst final rho error [m] | worst final phi error "
            "[rad] | worst max rho error, t >= 12 s [m] | last settling (0.01 m, 0.01 rad) [s] |",
            "|---|---|---|---|---|---|---|"]
    for name in NAMES:
        sf = builtin(name)
        out = Path(args.results) / name
        result, summary = scenario_run.run(sf, out, build_dir=args.build_dir, echo=None,
                                           progress=False)
        for fig, suffix in (("fig1_trajectories.png", "trajectories"), ("fig2_errors.png", "errors")):
            shutil.copy(out / fig, DOCS / "scenarios" / f"{name}_{suffix}.png")
        f = summary["followers"].values()
        settle = [max(m["settling_time_rho"] or math.inf, m["settling_time_phi"] or math.inf)
                  for m in f]
        last = max(settle)
        rows.append(f"| {name} | {len(f)} | {sf.scenario.experiment.stop_time:g} | "
                    f"{_fmt(max(abs(m['final_rho_error']) for m in f))} | "
                    f"{_fmt(max(abs(m['final_phi_error']) for m in f))} | "
                    f"{_fmt(max(m.get('max_rho_error', math.nan) for m in f))} | "
                    f"{'not settled' if math.isinf(last) else format(last, '.2f')} |")
        print(rows[-1], flush=True)
    doc = DOCS / "scenarios.md"
    text = doc.read_text()
    head, rest = text.split(BEGIN)
    _, tail = rest.split(END)
    doc.write_text(head + BEGIN + "\n" + "\n".join(rows) + "\n" + END + tail)


if __name__ == "__main__":
    main()
