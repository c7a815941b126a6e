"""What the robot link's sample delay costs: the paper's scenario offline with a transport
delay of D communication steps between each controller and its plant (the link's
``--delay-steps D + 1``; docs/hil.md, "Timing"), the formation errors against D.

``python -m formation_fmu.studies.delay --out docs/results`` writes ``delay.png`` and
``delay.json`` (docs/results.md, "The robot link's sample delay"); ``--native`` runs the
native FMUs, with the same table and figure.
"""
import argparse
import json
from pathlib import Path

#: The delays of docs/results.md [ms] at the paper's step of 1 ms.
DELAYS_MS = (0, 1, 2, 5, 10, 20)


def run_delays(delays=DELAYS_MS, build_dir="build", stop_time=20.0, native=False):
    """``{D: (data, metrics, system, value)}``: the paper's scenario with a TransportDelay of
    D steps (:func:`formation_fmu.build.targets.delayed_paper`), on the Python FMUs or, with
    *native*, on the native ones (the same robots' poses bit for bit:
    tests/test_transport_delay.py)."""
    from ..analysis.metrics import formation_metrics, formation_pairs
    from ..build.targets import delayed_paper
    from ..cosim import Simulation
    from ..ssp.reader import read_system
    out = {}
    for d in delays:
        system = read_system(delayed_paper(d, build_dir, "native" if native else "python"))
        sim = Simulation(system, stop_time=stop_time)
        data = sim.run(progress=False).data
        out[d] = (data, formation_metrics(data, formation_pairs(system, sim.value)), system,
                  sim.value)
    return out


def plot(runs, path):
    """The formation errors (rho, phi) of follower1 over time for every delay, and the
    largest error for t >= 12 s of both followers against the delay."""
    from ..analysis.metrics import formation_errors, formation_pairs
    from ..analysis.report import _plt
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    for d, (data, _, system, value) in runs.items():
        pair = formation_pairs(system, value)[0]
        rho, phi = formation_errors(data, pair)
        axes[0].plot(data["time"], rho, lw=1, label=f"D = {d} ms")
        axes[1].plot(data["time"], phi, lw=1, label=f"D = {d} ms")
    ds = list(runs)
    for f, marker in (("follower1", "o"), ("follower2", "s")):
        axes[2].semilogy(ds, [runs[d][1][f]["max_rho_error"] for d in ds], marker + "-",
                         label=f"{f} max |rho_d - rho|, t >= 12 s [m]")
        axes[2].semilogy(ds, [runs[d][1][f]["max_phi_error"] for d in ds], marker + "--",
                         label=f"{f} max |phi_d - phi|, t >= 12 s [rad]")
    axes[2].axhline(0.01, color="k", lw=0.8, ls=":", label="the paper's band, 0.01")
    for ax, title in zip(axes, ("follower1: rho_d - rho [m]", "follower1: phi_d - phi [rad]",
                                "largest error for t >= 12 s against D")):
        ax.set_title(title, fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_xlabel("time [s]")
    axes[1].set_xlabel("time [s]")
    axes[2].set_xlabel("transport delay D [ms] (link: --delay-steps D + 1 at h = 1 ms)")
    axes[2].set_xticks(ds)
    fig.suptitle("the paper's scenario with a transport delay of D steps between controller "
                 "and plant (h = 1 ms)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m formation_fmu.studies.delay",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="docs/results", help="folder of delay.png and delay.json")
    ap.add_argument("--build-dir", default="build")
    ap.add_argument("--native", action="store_true",
                    help="the native C FMUs (<build-dir>/fmus-native, built when missing or "
                    "stale): the same table and figure")
    a = ap.parse_args(argv)
    runs = run_delays(build_dir=a.build_dir, native=a.native)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    plot(runs, out / "delay.png")
    table = {str(d): m for d, (_, m, _, _) in runs.items()}
    (out / "delay.json").write_text(json.dumps(table, indent=2) + "\n")
    for d, m in table.items():
        print(f"D = {d} ms: " + "; ".join(
            f"{f} max rho error {v['max_rho_error']:.3e} m, phi {v['max_phi_error']:.3e} rad, "
            f"requirement {'met' if v['requirement_met'] else 'NOT met'}" for f, v in m.items()))
    print(f"wrote {out / 'delay.png'} and delay.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
