"""The paper's ablations: what each part of the controller buys, measured through the FMUs.

``formation ablations`` runs every case below on dask (the sweep's machinery,
:func:`formation_fmu.studies.sweep.run_tasks`), writes one figure per group into
``docs/results/``, all rows into ``docs/results/ablations.json``, and rewrites the
tables between the markers ``<!-- ablation:GROUP:begin/end -->`` in
``docs/results.md``.

Groups (all on the paper's scenario unless said otherwise; the random cases run
with several disturbance seeds, the same seeds for every case of a group, and
the tables give the median and the range over the seeds):

``switching``
    P = diag(p1, p2) = 0 (no switching term) against the paper's P = diag(1, 1),
    under the paper's disturbance (|f_i| <= 0.5).
``boundary``
    the boundary layer epsilon (sgn(s) -> sat(s / epsilon)) against sgn: formation
    error against torque chattering.
``mismatch``
    the plants' m and I at 70 % and 130 % of the controllers' nominal values.
``disturbance``
    disturbance bounds above what P covers: random (|f_i| <= f_m, sigma = f_m / 2)
    and constant (the plants' inputs f1_ext = f2_ext = c set at t = 0 by the
    schedule, random part off).
``circle``
    the leader on circles of several radii, disturbance off: the steady heading
    error theta_e against -asin(D_f / R) and against Theorem 1's claim theta_e -> 0.
"""
import copy
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..scenarios.reader import builtin

GROUPS = ("switching", "boundary", "mismatch", "disturbance", "circle")
#: End of the transient for the paper's 20 s runs (the paper's requirement holds from 12 s).
T_FROM = 12.0
#: Circle runs: 40 s, steady state from 25 s.
CIRCLE_STOP, CIRCLE_FROM = 40.0, 25.0


@dataclass
class Case:
    """One configuration: *edits* (key path -> value) of the paper's file data."""
    group: str
    label: str
    edits: dict = field(default_factory=dict)
    schedule: list = field(default_factory=list)
    random: bool = True            # run with every seed (else once)
    stop_time: float = 20.0
    t_from: float = T_FROM
    data: dict = None              # a whole scenario instead of edits of the paper's
    info: dict = field(default_factory=dict)


def heading_gap(d_f, d_l, radius):
    """The steady heading error on a circle: ``theta_e = -asin(D_f / (R + D_l))`` [rad].

    The controller puts the virtual follower (D_f ahead of the follower) on the
    virtual leader (D_l to the right of the leader).  On a left circle of radius
    R the virtual leader runs on the circle of radius R + D_l; a follower whose
    heading is tangent to its own circle and whose point D_f ahead lies on that
    circle has a heading behind the leader's by asin(D_f / (R + D_l)).  For
    phi_d = 0 (D_l = 0) it is docs/control-law.md's -asin(D_f / R).

    Examples
    --------
    >>> round(heading_gap(1.5, 0.0, 10.0), 5)
    -0.15057
    """
    return -math.asin(d_f / (radius + d_l))


def _constant_disturbance(c, followers=("follower1", "follower2")):
    return [{"time": 0.0, "set": {f"{f}.{v}": c for f in followers for v in ("f1_ext", "f2_ext")}}]


def _circle_data(radius, paper_formation):
    d = copy.deepcopy(builtin("paper").data)
    d["name"] = "circle"
    d["experiment"]["stop_time"] = CIRCLE_STOP
    d["leader"] = {"profile": "circle", "radius": radius, "v_ref": 1.0}
    d["disturbance"] = {"f_m1": 0.0, "f_m2": 0.0}
    if not paper_formation:
        d["followers"] = [{"name": "follower1", "rho_d": 2.0, "phi_d": 0.0, "x0": -2.2,
                           "y0": -0.3, "theta0": 0.0}]
    return d


def cases():
    """Every ablation case, in table order."""
    out = [Case("switching", "P = 0 (no switching term)", {"controller.p1": 0.0, "controller.p2": 0.0}),
           Case("switching", "P = diag(1, 1) (the paper's)")]
    for eps in (0.0, 0.001, 0.01, 0.1, 1.0):
        out.append(Case("boundary", "sgn (epsilon = 0, paper)" if eps == 0 else f"epsilon = {eps:g} m/s",
                        {"controller.epsilon": eps}, info={"epsilon": eps}))
    for fm, fi in ((1.0, 1.0), (0.7, 0.7), (1.3, 1.3), (0.7, 1.3), (1.3, 0.7)):
        label = ("nominal (plant = controller)" if fm == fi == 1.0
                 else f"plant m {fm * 100 - 100:+.0f} %, I {fi * 100 - 100:+.0f} %")
        out.append(Case("mismatch", label, {"plant.m": 10.0 * fm, "plant.I": round(0.34 * fi, 6)},
                        info={"m": fm, "I": fi}))
    for fm in (0.5, 1.0, 2.0, 4.0):
        out.append(Case("disturbance", f"random, bound f_m = {fm:g}",
                        {"disturbance.f_m1": fm, "disturbance.f_m2": fm,
                         "disturbance.sigma1": fm / 2, "disturbance.sigma2": fm / 2},
                        info={"kind": "random", "bound": fm}))
    for c in (0.5, 0.7, 0.8, 0.9, 1.0, 2.0):
        out.append(Case("disturbance", f"constant, f1 = f2 = {c:g}",
                        {"disturbance.f_m1": 0.0, "disturbance.f_m2": 0.0},
                        _constant_disturbance(c), random=False,
                        info={"kind": "constant", "bound": c}))
    for paper_formation in (False, True):
        for radius in (5.0, 10.0, 20.0, 40.0):
            label = (f"R = {radius:g} m, " + ("paper formation (phi_d = +-pi/4)"
                                              if paper_formation else "one follower, phi_d = 0"))
            out.append(Case("circle", label, random=False, stop_time=CIRCLE_STOP,
                            t_from=CIRCLE_FROM, data=_circle_data(radius, paper_formation),
                            info={"radius": radius, "paper_formation": paper_formation}))
    return out


def case_data(case, seeds):
    """The scenario data of *case* with *seeds* (one per follower), or without seeds."""
    from .draws import set_path
    d = copy.deepcopy(case.data if case.data is not None else builtin("paper").data)
    for k, v in case.edits.items():
        set_path(d, k, v)
    if case.schedule:
        d["schedule"] = d.get("schedule", []) + copy.deepcopy(case.schedule)
    if seeds is not None:
        for f, s in zip(d["followers"], seeds):
            f["seed"] = int(s)
    return d


def run(groups=GROUPS, n_seeds=4, seed=0, scheduler=None, workers=None, fmu_dir=None,
        build_dir="build", progress=None, series=10):
    """Run the cases of *groups*; return ``[(case, [row per seed])]``."""
    from .sweep import read_fmus, run_tasks
    from .sweep_cluster import resolve_workers
    if scheduler is None:
        workers = resolve_workers(workers)      # before anything is built or run
    if fmu_dir is None:
        from ..build.targets import fmu_folder
        fmu_dir = fmu_folder(build_dir)
    rng = np.random.default_rng(seed)
    seed_sets = [tuple(int(x) for x in rng.integers(1, 2 ** 31 - 2, 2)) for _ in range(n_seeds)]
    chosen = [c for c in cases() if c.group in groups]
    tasks, owner = [], []
    for ci, c in enumerate(chosen):
        for seeds in (seed_sets if c.random else [None]):
            tasks.append(dict(data=case_data(c, seeds), stop_time=c.stop_time, t_from=c.t_from,
                              series=series))
            owner.append(ci)
    rows, interrupted = run_tasks(tasks, read_fmus(fmu_dir), scheduler=scheduler,
                                  workers=workers, progress=progress, desc="ablations",
                                  name="ablation")
    if interrupted:                      # the signal that stopped it: 130 or 143
        import signal

        from ..signals import Stop
        raise KeyboardInterrupt if interrupted == signal.SIGINT else Stop(interrupted)
    out = [(c, []) for c in chosen]
    for i in sorted(rows):
        out[owner[i]][1].append(rows[i])
    return out


# -- tables --------------------------------------------------------------------------------


def _stat(rows, key):
    v = np.array([r.get(key, math.nan) if r["status"] == "ok" else math.nan for r in rows], float)
    return v


def _cell(v, spec=".2e"):
    """Median and range of the finite values; 'not settled (k/n)' style notes for NaN."""
    ok = v[np.isfinite(v)]
    if len(ok) == 0:
        return "-"
    med = format(float(np.median(ok)), spec)
    text = med if len(v) == 1 or ok.min() == ok.max() else \
        f"{med} [{format(float(ok.min()), spec)}, {format(float(ok.max()), spec)}]"
    if len(ok) < len(v):
        text += f" ({len(v) - len(ok)} of {len(v)}: none)"
    return text


def table(group, results):
    """The Markdown table of one group."""
    rows = [(c, rs) for c, rs in results if c.group == group]
    if group == "circle":
        lines = ["| case | follower | D_f [m] | D_l [m] | theta_e, mean t >= 25 s [rad] | "
                 "-asin(D_f / (R + D_l)) [rad] | Theorem 1 | RMS rho_d - rho [m] | "
                 "RMS phi_d - phi [rad] |", "|---|---|---|---|---|---|---|---|---|"]
        for c, rs in rows:
            r = rs[0]
            if r["status"] != "ok":
                lines.append(f"| {c.label} | - | - | - | failed: {r['error']} | | | | |")
                continue
            phi = {x.get("name", f"follower{i + 1}"): (x["rho_d"], x["phi_d"])
                   for i, x in enumerate(c.data["followers"])}
            for f, (rho_d, phi_d) in phi.items():
                d_f, d_l = rho_d * math.cos(phi_d), rho_d * math.sin(phi_d)
                pred = heading_gap(d_f, d_l, c.info["radius"])
                lines.append(f"| {c.label} | {f} | {d_f:.3f} | {d_l:+.3f} | "
                             f"{r[f + '.theta_e']:+.5f} | "
                             f"{pred:+.5f} | 0 | {r[f + '.rms_rho_error']:.2e} | "
                             f"{r[f + '.rms_phi_error']:.2e} |")
        return "\n".join(lines)
    n = max(len(rs) for _, rs in rows)
    lines = [f"| case | RMS rho_d - rho, t >= {T_FROM:g} s [m] | RMS phi_d - phi [rad] | "
             "settling time (0.01 m, 0.01 rad) [s] | chattering, TV(tau)/s, t >= 12 s [N.m/s] | "
             "runs |", "|---|---|---|---|---|---|"]
    for c, rs in rows:
        failed = sum(r["status"] != "ok" for r in rs)
        lines.append(f"| {c.label} | {_cell(_stat(rs, 'worst.rms_rho_error'))} | "
                     f"{_cell(_stat(rs, 'worst.rms_phi_error'))} | "
                     f"{_cell(_stat(rs, 'worst.settling_time'), '.2f')} | "
                     f"{_cell(_stat(rs, 'worst.chattering'), '.3g')} | {len(rs)}"
                     + (f" ({failed} failed)" if failed else "") + " |")
    lines.append("")
    lines.append(f"Worst follower of each run; median over the runs [min, max]; {n} run(s) per "
                 "case" + (", the same disturbance seeds for every case." if n > 1 else "."))
    return "\n".join(lines)


# -- figures -------------------------------------------------------------------------------


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _first_ok(rs):
    return next((r for r in rs if r["status"] == "ok" and "series" in r), None)


def plot(group, results, path):
    """The figure of one group."""
    plt = _plt()
    rows = [(c, rs) for c, rs in results if c.group == group]
    if group in ("switching", "mismatch"):
        fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4))
        for c, rs in rows:
            r = _first_ok(rs)
            if r is None:
                continue
            s = r["series"]
            err = np.maximum(np.abs(s["follower1.e_rho"]), np.abs(s["follower2.e_rho"]))
            a.semilogy(s["time"], np.maximum(err, 1e-7), lw=1, label=c.label)
            zoom = (s["time"] >= 12.0) & (s["time"] <= 13.0)
            b.plot(s["time"][zoom], s["follower1.tau_l"][zoom], lw=0.8, label=c.label)
        a.axhline(0.01, color="green", ls=":", lw=1, label="0.01 m")
        a.set_xlabel("time [s]")
        a.set_ylabel("max over followers |rho_d - rho| [m]")
        a.legend(fontsize=7)
        b.set_xlabel("time [s]")
        b.set_ylabel("follower1 tau_l [N.m] (every 10th step)")
        b.set_title("torque, 12 to 13 s")
        a.set_title(f"{group}: first seed")
    elif group == "boundary":
        fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4))
        x = [np.median(_stat(rs, "worst.chattering")) for _, rs in rows]
        y = [np.median(_stat(rs, "worst.rms_rho_error")) for _, rs in rows]
        a.loglog(x, y, "o-")
        for (c, _), xi, yi in zip(rows, x, y):
            a.annotate(f"eps = {c.info['epsilon']:g}", (xi, yi), fontsize=8,
                       textcoords="offset points", xytext=(4, 4))
        a.set_xlabel("chattering: total variation of tau per second [N.m/s] (median)")
        a.set_ylabel("RMS rho_d - rho, t >= 12 s [m] (median)")
        a.set_title("boundary layer: error against chattering")
        for c, rs in rows:
            r = _first_ok(rs)
            if r is None:
                continue
            s = r["series"]
            zoom = (s["time"] >= 12.0) & (s["time"] <= 12.5)
            b.plot(s["time"][zoom], s["follower1.tau_l"][zoom], lw=0.8, label=c.label)
        b.set_xlabel("time [s]")
        b.set_ylabel("follower1 tau_l [N.m] (every 10th step)")
        b.legend(fontsize=7)
    elif group == "disturbance":
        fig, a = plt.subplots(figsize=(7.5, 4.2))
        for kind, marker in (("random", "o-"), ("constant", "s-")):
            sel = [(c, rs) for c, rs in rows if c.info["kind"] == kind]
            a.loglog([c.info["bound"] for c, _ in sel],
                     [np.median(_stat(rs, "worst.rms_rho_error")) for _, rs in sel],
                     marker, label=f"{kind}: RMS rho error")
            a.loglog([c.info["bound"] for c, _ in sel],
                     [np.median(_stat(rs, "worst.rms_phi_error")) for _, rs in sel],
                     marker, alpha=0.5, label=f"{kind}: RMS phi error [rad]")
        a.axvline(1.0 / math.sqrt(2.0), color="0.4", ls=":", lw=1,
                  label="p2 / D_f = 0.71: |G f| <= P ends")
        a.axhline(0.01, color="green", ls=":", lw=1, label="0.01 requirement")
        a.set_xlabel("disturbance bound f_m (random) or value c (constant) [m/s2, rad/s2]")
        a.set_ylabel("RMS error, t >= 12 s")
        a.legend(fontsize=7)
        a.set_title("disturbance above what P covers")
    else:
        fig, a = plt.subplots(figsize=(7.5, 4.2))
        rr = np.linspace(4.0, 45.0, 200)
        q = math.sqrt(2.0)
        for d_f, d_l, color in ((2.0, 0.0, "black"), (q, q, "tab:red"), (q, -q, "tab:orange")):
            a.plot(rr, [heading_gap(d_f, d_l, x) for x in rr], color=color, lw=1,
                   label=f"-asin(D_f / (R + D_l)), D_f = {d_f:.2f}, D_l = {d_l:+.2f} m")
        for c, rs in rows:
            r = rs[0]
            if r["status"] != "ok":
                continue
            keys = [k for k in r if k.endswith(".theta_e") and not k.startswith("worst")]
            for k in keys:
                marker = "o" if not c.info["paper_formation"] else ("^" if "1" in k else "v")
                a.plot(c.info["radius"], r[k], marker, color="black" if not c.info["paper_formation"]
                       else "tab:red", ms=6, mfc="none")
        a.plot([], [], "o", color="black", mfc="none", label="measured, one follower, phi_d = 0")
        a.plot([], [], "^", color="tab:red", mfc="none", label="measured, follower1 (phi_d = +pi/4)")
        a.plot([], [], "v", color="tab:red", mfc="none", label="measured, follower2 (phi_d = -pi/4)")
        a.axhline(0.0, color="0.4", lw=0.8, label="Theorem 1: theta_e -> 0")
        a.set_xlabel("leader's circle radius R [m]")
        a.set_ylabel("theta_e, mean over t >= 25 s [rad]")
        a.legend(fontsize=7)
        a.set_title("curved paths: the heading error that remains")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_docs(results, docs="docs"):
    """Figures in ``docs/results/``, rows in ``docs/results/ablations.json``, tables in results.md."""
    docs = Path(docs)
    (docs / "results").mkdir(parents=True, exist_ok=True)
    groups = list(dict.fromkeys(c.group for c, _ in results))
    for g in groups:
        plot(g, results, docs / "results" / f"{g}.png")
    dump = [{"group": c.group, "case": c.label, "runs": [{k: v for k, v in r.items()
                                                          if k != "series"} for r in rs]}
            for c, rs in results]
    (docs / "results" / "ablations.json").write_text(json.dumps(dump, indent=1, default=float) + "\n")
    doc = docs / "results.md"
    text = doc.read_text() if doc.is_file() else ""
    for g in groups:
        begin, end = f"<!-- ablation:{g}:begin -->", f"<!-- ablation:{g}:end -->"
        block = begin + "\n" + table(g, results) + "\n" + end
        if begin in text and end in text:
            head, rest = text.split(begin)
            text = head + block + rest.split(end, 1)[1]
        else:
            text += f"\n## {g}\n\n{block}\n"
    doc.write_text(text)
    return doc


def command(args):
    """``formation ablations``: run, write the docs; 0, or 1 if a run failed (each named), 2 on
    a bad option, 130 on Ctrl-C (docs not written); through :func:`formation_fmu.cli.run_command`."""
    import sys
    from ..errors import FormationError, InputError
    groups = args.groups or GROUPS
    bad = [g for g in groups if g not in GROUPS]
    if bad:
        raise InputError(f"--groups {' '.join(bad)}: known {', '.join(GROUPS)}")
    if args.seeds < 1:
        raise InputError(f"--seeds {args.seeds}: need >= 1")
    # a bad --workers or --scheduler raises to the command line's handler, and so do Ctrl-C
    # and SIGTERM (before the docs are written: "interrupted by SIGINT", 130 or 143)
    results = run(groups, args.seeds, args.seed, args.scheduler, args.workers,
                  build_dir=args.build_dir, progress=False if args.no_progress else None)
    doc = write_docs(results, args.docs)
    failed = [(c.label, r["error"]) for c, rs in results for r in rs if r["status"] != "ok"]
    for label, err in failed:        # a failed run is a result: each named, the docs written
        print(f"formation ablations: {label}: {err}", file=sys.stderr)
    print(f"wrote {doc} and {Path(args.docs) / 'results'}/ ({len(results)} cases)")
    if failed:
        runs = sum(len(rs) for _, rs in results)
        raise FormationError(f"{len(failed)} of {runs} runs failed (each named above); "
                             f"the docs show the others")
    return 0

