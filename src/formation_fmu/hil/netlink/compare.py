"""The same answer as the offline run: a system through the robot link against the runner alone.

``python -m formation_fmu.hil.netlink.compare --out docs/hil`` runs the paper's
scenario twice: offline (the runner with the plants in the system) and through
the link at 1 kHz in real time (one ``formation hil robot`` process per
follower, optionally a proxy losing ``--loss`` of the datagrams each way), and
writes ``hil_vs_offline.png`` (``hil_loss10_vs_offline.png`` with --loss 0.1)
and ``.json``: the formation errors of both, their differences, the link's
report and how far the two runs agree bit for bit (docs/hil.md, "Same answer").
"""
import argparse
import json
from pathlib import Path

import numpy as np

from ...analysis.metrics import formation_errors, formation_metrics, formation_pairs
from . import launch
from .plan import is_robot as _is_robot
from .controller import run as run_linked


def exact_prefix(offline, hil, link, traces):
    """Points from the start up to which nothing was late: each state used was the one of its
    point and each robot applied the command of its tick.  Returns ``(k, identical)``:
    ``k`` the first point where that failed (the run's length if never) and whether every
    follower's pose agrees bit for bit with the offline run's before it."""
    k = link.k + 1
    for p, trace in zip(link.peers, traces):
        f = p.spec.component
        bad = np.flatnonzero((hil[f"{f}.state_age"] != 0) | (hil[f"{f}.link_mode"] != 0))
        if len(bad):
            k = min(k, int(bad[0]))
        if trace is not None and len(trace):
            wrong = np.flatnonzero(np.abs(trace["t"] - trace["command_t"]) > 1e-9)
            if len(wrong):       # tick j moves the robot to t_(j+1): row j+1 is the first off
                k = min(k, int(round(trace["t"][wrong[0]] / link.h)) + 1)
    same = all(np.array_equal(offline[f"{p.spec.component}.{v}"][:k],
                              hil[f"{p.spec.component}.{v}"][:k])
               for p in link.peers for v in ("x", "y", "theta"))
    return k, same


def on_robot_time(hil, link, follower):
    """*follower*'s rows of the link on the robot's time: row ``j`` holds the leader at
    ``t_j`` and the follower's state stamped ``t_j`` (the one a point used; the last if
    several).

    While the controller side lags the wall clock, a point ``t_k`` uses a state the robot
    measured later (negative age); comparing it with the leader at ``t_k`` would show the
    lag, not where the robot was.  Returns ``(view, rows)``: the rows with a state of that
    follower and their indices (the same rows of the offline run)."""
    n = len(hil)
    view = hil.copy()
    ts = hil["time"] - hil[f"{follower}.state_age"]
    ok = np.isfinite(ts)
    j = np.rint(ts[ok] / link.h).astype(np.intp)
    inside = (j >= 0) & (j < n)
    src, j = np.flatnonzero(ok)[inside], j[inside]
    for name in ("x", "y", "theta", "v", "omega"):
        view[f"{follower}.{name}"][j] = hil[f"{follower}.{name}"][src]
    rows = np.unique(j)
    return view[rows], rows


def compare(system_path, stop_time=20.0, loss=0.0, seed=1, hold_time=0.02, max_age=0.002,
            work=None, rt_priority=None, cpu_controller=None, cpu_robots=None, spin=0.0,
            delay_steps=1, offline_path=None, profile=None, key_file=None, busy=0):
    """Run offline and through the link; return ``(offline, hil, link, summary dict)``.

    *profile*: a proxy per robot with that emulated network (``formation hil proxy
    --profile``, seeded; *loss* then adds to it); *key_file*: both sides authenticated
    with that key (``--key``).

    *delay_steps*: the link's sample delay d; *offline_path*: the system run offline
    (default *system_path*; for d > 1 the system with a TransportDelay of d - 1 steps,
    :func:`delayed_system`).

    *rt_priority*, *cpu_controller*, *cpu_robots*, *spin*: the real-time configuration
    (:mod:`formation_fmu.hil.realtime`) of the link run: the controller side (this process,
    restored afterwards), the robots (``formation hil robot --rt-priority --cpu --spin``)
    and the proxies of *loss* (the same priority and CPU: the network, not a starved
    process, loses the datagrams).

    *busy*: that many busy loops at normal priority during the link run (a load made for
    the measurement, :func:`.launch.busy`).  The summary's ``cpu_per_step_us``: the CPU
    time (user + system) of each process over the link run, per point."""
    import os

    from ...cosim import Simulation
    from ..realtime import RealTime
    from .auth import load_key
    from ...ssp.reader import read_system
    system = read_system(system_path)
    sim = Simulation(read_system(offline_path) if offline_path else system, stop_time=stop_time)
    offline = sim.run(progress=False).data
    work = Path(work) if work is not None else None
    traces = []
    with launch.children() as kids:
        n = len([c for c in system.components.values() if _is_robot(c)])
        rt = [] if rt_priority is None else ["--rt-priority", str(rt_priority)]
        rt += [] if cpu_robots is None else ["--cpu", str(cpu_robots)]   # robots and proxies
        spun = rt + (["--spin", str(spin)] if spin else [])                # the robots only
        opts = (lambda i: ["--trace", str(work / f"robot{i}.csv"), *spun]) if work else \
            (lambda i: spun)
        keyed = ["--key", str(key_file)] if key_file is not None else []
        robots = [launch.robot(system_path, i, *opts(i), *keyed) for i in range(1, n + 1)]
        kids += robots
        urls = [r.url for r in robots]
        if loss or profile:
            spec = f"loss={loss}" if loss else ""
            net = ["--profile", profile] if profile else []
            proxies = [launch.proxy(u, "--to-robot", spec, "--to-controller", spec, "--seed",
                                    str(seed + i), *net, *rt) for i, u in enumerate(urls)]
            kids += proxies
            urls = [p.url for p in proxies]
        if busy:                  # a load made for the measurement: busy loops, bounded in time
            kids += [launch.busy(stop_time + 60) for _ in range(busy)]
        notices = []
        load0 = os.getloadavg()
        cpu0 = cpu_seconds([None] + [c.proc.pid for c in kids])
        with RealTime(rt_priority, cpu_controller, echo=notices.append,
                      who="controller side") as ctx:
            result, link = run_linked(system, urls, stop_time=stop_time, hold_time=hold_time,
                                      max_age=max_age, echo=None, spin=spin,
                                      delay_steps=delay_steps,
                                      key=load_key(key_file) if key_file is not None else None)
        load1 = os.getloadavg()
        cpu1 = cpu_seconds([None] + [c.proc.pid for c in kids])
        for r in robots:
            launch.stop(r)
        notices += [line for r in robots for line in r.lines if "not applied" in line
                    or "memory not locked" in line]
    if work:
        traces = [np.genfromtxt(work / f"robot{i}.csv", delimiter=",", names=True)
                  for i in range(1, n + 1)]
    hil = result.data
    pairs = formation_pairs(system, sim.value)
    m_off, m_hil, diff, aligned = formation_metrics(offline, pairs), {}, {}, {}
    for p in pairs:
        view, rows = on_robot_time(hil, link, p.follower)
        aligned[p.follower] = view
        m_hil.update(formation_metrics(view, [p]))
        off = offline[rows]
        (ro, po), (rh, ph) = formation_errors(off, p), formation_errors(view, p)
        late = off["time"] >= 12.0 - 1e-12
        diff[p.follower] = {
            "rows_compared": int(len(rows)),
            "max_abs_diff_rho_error": float(np.max(np.abs(ro - rh))),
            "max_abs_diff_phi_error": float(np.max(np.abs(po - ph))),
            "max_abs_diff_rho_error_t_ge_12": float(np.max(np.abs(ro - rh)[late]))
            if late.any() else None,
            "max_abs_diff_phi_error_t_ge_12": float(np.max(np.abs(po - ph)[late]))
            if late.any() else None}
    k, same = exact_prefix(offline, hil, link, traces if work else [None] * len(link.peers))
    summary = {"stop_time": stop_time, "loss": loss, "profile": profile,
               "authenticated": key_file is not None, "hold_time": hold_time,
               "delay_steps": delay_steps,
               "max_age": max_age, "offline": m_off, "hil": m_hil, "difference": diff,
               "exact_until_point": k, "exact_until_time": k * link.h,
               "bit_identical_before": same, "load_average": [load0[0], load1[0]],
               "busy_loops": busy,
               "cpu_per_step_us": cpu_per_step(cpu0, cpu1, link.k + 1,
                                               ["controller"] + [f"robot{i}" for i in
                                                                 range(1, n + 1)]
                                               + [f"proxy{i}" for i in range(1, n + 1)
                                                  if loss or profile]),
               "real_time": {"controller": ctx.state, "robots": [
                   line for r in robots for line in r.lines if ": real-time:" in line],
                   "spin": spin, "notices": notices},
               "robot_lines": [line for r in robots for line in r.lines
                               if line.startswith("robot ")],
               "link": link.report()}
    link.pairs, link.aligned = pairs, aligned
    return offline, hil, link, summary


def cpu_seconds(pids):
    """CPU time [s] (user + system) of each process of *pids* so far (None: this one)."""
    import os
    import time
    tick = os.sysconf("SC_CLK_TCK")
    out = []
    for pid in pids:
        if pid is None:
            out.append(time.process_time())
            continue
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rpartition(")")[2].split()
        out.append((int(fields[11]) + int(fields[12])) / tick)   # utime, stime
    return out


def cpu_per_step(cpu0, cpu1, points, names):
    """``{name: CPU [us] per point}`` from two :func:`cpu_seconds` (the first names)."""
    return {name: round((b - a) / points * 1e6, 1) for name, a, b in zip(names, cpu0, cpu1)}


def delayed_system(delay_steps, build_dir="build", native=False):
    """The paper's system with a TransportDelay of ``delay_steps - 1`` steps (built;
    *native*: on the native FMUs): the offline run of the link's sample delay *delay_steps*
    (:func:`formation_fmu.build.targets.delayed_paper`)."""
    from ...build.targets import delayed_paper
    return delayed_paper(delay_steps - 1, build_dir, "native" if native else "python")


def plot(offline, hil, pairs, path, title):
    """Formation errors of both runs over time (top rho, bottom phi) and their zoom;
    *hil*: ``{follower: its rows on the robot's time}`` (:func:`on_robot_time`)."""
    from ...analysis.report import _plt
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.2), sharex="col",
                             gridspec_kw={"width_ratios": (1.6, 1)})
    colors = ("tab:blue", "tab:red", "tab:green", "tab:purple")
    for i, p in enumerate(pairs):
        data = hil[p.follower]
        eo, eh = formation_errors(offline, p), formation_errors(data, p)
        for r in (0, 1):
            for c, t0 in ((0, -np.inf), (1, 10.0)):
                ax = axes[r, c]
                zo, zh = offline["time"] >= t0, data["time"] >= t0
                ax.plot(offline["time"][zo], eo[r][zo], color=colors[i], lw=1.4,
                        label=f"{p.follower} offline")
                ax.plot(data["time"][zh], eh[r][zh], color="k" if i == 0 else "0.45",
                        lw=0.9, ls="--", label=f"{p.follower} through the link")
    for r, label in ((0, "rho_d - rho [m]"), (1, "phi_d - phi [rad]")):
        for a in axes[r]:
            a.set_ylabel(label)
            a.grid(True, alpha=0.3)
    for a in axes[1]:
        a.set_xlabel("time [s]")
    axes[0, 0].set_title(title, fontsize=10)
    axes[0, 1].set_title("zoom, t >= 10 s", fontsize=10)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def table_row(summary):
    """One row of docs/hil.md's table of runs at normal priority from a :func:`compare`
    summary (its JSON): network and d, load average, busy loops, points late, commands too
    late to send, points held and stopped, the worse follower's max errors for t >= 12 s,
    their largest difference from the offline run, met or not, and the verdict of
    ``formation run --robots`` (:func:`.verdict.verdict`) with the largest share of a robot's
    points in hold or safe stop."""
    r, hil, diff = summary["link"], summary["hil"], summary["difference"]
    worst = max(hil.values(), key=lambda m: m["max_rho_error"])
    off = [max(v[f"max_abs_diff_{q}_error_t_ge_12"] for v in diff.values()) for q in ("rho",
                                                                                      "phi")]
    held = " / ".join(f"{rb['points']['holding']:,}, {rb['points']['safe_stop']:,}"
                      for rb in r["robots"])
    dropped = sum(rb.get("commands_dropped", 0) for rb in r["robots"])
    met = all(m["requirement_met"] for m in hil.values())
    from .verdict import verdict
    v = verdict({"link": r, "followers": hil})
    share = max(rb["degraded_share"] for rb in v["robots"])
    load = summary["load_average"]
    return (f"| `{summary['profile']}`, d = {summary['delay_steps']} | {load[0]:.1f}-{load[1]:.1f}"
            f" | {summary.get('busy_loops', 0)} | {r['points_late']:,} ({r['max_lateness'] * 1e3:.0f}"
            f" ms) | {dropped:,} | {held} | {worst['max_rho_error']:.1e}, "
            f"{max(m['max_phi_error'] for m in hil.values()):.1e} | {off[0]:.1e}, {off[1]:.1e} | "
            f"{'met' if met else 'not met'} | {'ok' if v['ok'] else 'exit 3'} ({share:.1%}) |")


def main(argv=None):
    """``python -m formation_fmu.hil.netlink.compare [--out DIR] [--loss P] [--stop-time S]``;
    ``--rows FILE.json ...`` prints :func:`table_row` of each."""
    if argv is None:
        import sys
        argv = sys.argv[1:]
    if argv[:1] == ["--rows"]:
        for f in argv[1:]:
            print(table_row(json.loads(Path(f).read_text())))
        return 0
    ap = argparse.ArgumentParser(prog="python -m formation_fmu.hil.netlink.compare",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--system", default="paper", help="a system (default: the paper's, built)")
    ap.add_argument("--out", default="docs/hil", help="folder for the figure and JSON")
    ap.add_argument("--stop-time", type=float, default=20.0)
    ap.add_argument("--loss", type=float, default=0.0, help="datagrams lost each way (0 .. 1)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--max-age", type=float, default=0.002, help="[s] (formation run's)")
    ap.add_argument("--hold-time", type=float, default=0.02, help="[s] (formation run's)")
    ap.add_argument("--delay-steps", type=int, default=1, metavar="D",
                    help="the link's sample delay (the paper's system; offline with a "
                    "TransportDelay of D - 1 steps)")
    ap.add_argument("--name", help="file name (default: hil_vs_offline, hil_lossN_vs_offline)")
    ap.add_argument("--rt-priority", type=int, metavar="N",
                    help="the link run at SCHED_FIFO N, memory locked (controller, robots, proxies)")
    ap.add_argument("--cpu-controller", type=int, metavar="K", help="pin the controller side")
    ap.add_argument("--cpu-robots", type=int, metavar="K", help="pin the robots")
    ap.add_argument("--spin", type=float, default=0.0, metavar="S",
                    help="[s] bounded busy-waits of both sides (formation run/hil robot --spin)")
    ap.add_argument("--profile", help="an emulated network between the sides: wired, wifi, "
                    "bad-wifi (formation hil proxy --profile)")
    ap.add_argument("--latency-budget", type=float, metavar="S",
                    help="[s] instead of --delay-steps: D from it (docs/hil.md, 'Choosing d')")
    ap.add_argument("--key", metavar="FILE", help="authenticate both sides with this key")
    ap.add_argument("--native", action="store_true", help="the native C FMUs: the paper's "
                    "system (build/ssp/paper-native.ssp) and the offline one with the "
                    "TransportDelay (built when missing or stale)")
    ap.add_argument("--busy", type=int, default=0, metavar="N",
                    help="N busy loops at normal priority during the link run (a load made "
                    "for the measurement)")
    a = ap.parse_args(argv)
    from ...build.targets import delayed_paper
    path = delayed_paper(0, "build", "native" if a.native else "python") \
        if a.system == "paper" else a.system
    if a.latency_budget is not None:             # d at the system's step
        from ...ssp.reader import read_system
        from .controller import delay_for
        a.delay_steps = delay_for(a.latency_budget, read_system(path).experiment.step_size)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    name = a.name or (f"hil_{a.profile}_d{a.delay_steps}_vs_offline" if a.profile else
                      f"hil_loss{round(a.loss * 100)}_vs_offline" if a.loss else
                      "hil_vs_offline")
    offline, hil, link, summary = compare(path, a.stop_time, a.loss, a.seed, a.hold_time,
                                          a.max_age, work=out, rt_priority=a.rt_priority,
                                          cpu_controller=a.cpu_controller,
                                          cpu_robots=a.cpu_robots, spin=a.spin,
                                          delay_steps=a.delay_steps,
                                          offline_path=delayed_system(
                                              a.delay_steps, native=a.native)
                                          if a.delay_steps > 1 else None,
                                          profile=a.profile, key_file=a.key, busy=a.busy)
    summary["system"] = Path(path).name
    for i in range(1, len(link.peers) + 1):
        (out / f"robot{i}.csv").unlink()
    r = summary["link"]
    title = ("paper scenario, offline and through the link at 1 kHz"
             + (f", {a.profile}, d = {a.delay_steps}" if a.profile else "")
             + (f", {a.loss:.0%} datagrams lost each way" if a.loss else "")
             + f", max age {a.max_age * 1e3:g} ms"
             + (f", SCHED_FIFO {a.rt_priority}" if a.rt_priority is not None else "")
             + f"\n(points late {r['points_late']}/{r['points']}, held or stopped "
             + f"{sum(rb['points']['holding'] + rb['points']['safe_stop'] for rb in r['robots'])})")
    plot(offline, link.aligned, link.pairs, out / f"{name}.png", title)
    (out / f"{name}.json").write_text(json.dumps(summary, indent=2) + "\n")
    d = summary["difference"]
    print(f"wrote {out / name}.png and .json; exact until t = {summary['exact_until_time']:.3f} s "
          f"(bit identical before: {summary['bit_identical_before']}); max |difference| of the "
          "errors: " + ", ".join(f"{f} rho {v['max_abs_diff_rho_error']:.2e} m, phi "
                                 f"{v['max_abs_diff_phi_error']:.2e} rad" for f, v in d.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
