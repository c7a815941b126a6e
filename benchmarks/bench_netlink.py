"""Latency budget of the robot link (docs/performance.md, "Robot link").

The paper's scenario through the link at 1 kHz in real time for --seconds (60)
of simulated time: two ``formation hil robot`` processes on 127.0.0.1, the
controller side (leader and two controllers in the runner, the link hook) in
this process.  Each round runs two configurations, one after the other (the
order alternates between rounds), on the same machine in the same state:

normal      every process at normal priority, on any CPU, sleeping between steps
rt          the real-time configuration of a rig (formation_fmu.hil.realtime): the
            controller side at SCHED_FIFO --rt-priority on CPU --cpu-controller,
            both robots at the same priority on CPU --cpu-robots
            (``formation hil robot --rt-priority N --cpu K``), memory locked
rt+spin S   rt, and the bounded busy-waits: the controller polls its sockets from
            S before to S after the states are due (``formation run --spin S``), the
            robots spin the last S before each tick (``formation hil robot --spin
            S``); one configuration per --spin value (default 200 us)

Measured per step on the controller side with perf_counter_ns:

step        from the end of the wait for the states of point k to the commands of
            point k+1 sent: receive (drain, validate), set the inputs, doStep,
            get the outputs, send; the controller side's latency
receive_set the link's part before the runner: drain, validate, choose, Step.set
runner      set, doStep of the three FMUs, get, record (the runner's part)
send        reading the torques, encoding, sendto (two robots)

and on each robot side the round trip: from sending a state to receiving the
command that echoes it (its own clock).  Median, p99, p99.9 and max of each,
the points that were late or went on at the deadline, and the machine's load
average before and after each run.

    python benchmarks/bench_netlink.py                # 60 s, each configuration
    python benchmarks/bench_netlink.py --seconds 10 --out /tmp/netlink.json

Memory (``--soak S ...``): for each S, in a fresh process, what ``formation run SSP
--robots ... --stop-time S --format npy`` does (``--format``): the link run with its rows
streamed to the file (``keep=False``), then the report read back from it; two robots at
normal priority.  Its peak resident memory (VmHWM of /proc/self/status) after the run
and after the report (whose figures draw up to 50,000 rows: they grow with the run up to
that bound), the wall time.  ``--pythonpath DIR`` runs the controller side from the
package in DIR (e.g. an older checkout's ``src``: its run kept every row and wrote the CSV
at the end; no report then), to compare in one run.

    python benchmarks/bench_netlink.py --soak 10 100
"""
import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path


CONFIGURATIONS = ("normal", "rt", "rt+spin")


def one_run(system, ssp, seconds, config, args):
    """One configuration ``(name, spin)``: robots started (with its options), the run,
    their logs."""
    from formation_fmu.hil.netlink import launch
    from formation_fmu.hil.netlink.controller import run
    from formation_fmu.hil.netlink.stats import describe_ns
    from formation_fmu.hil.realtime import RealTime
    config, spin = config
    rt = config != "normal"
    opts = (["--rt-priority", str(args.rt_priority), "--cpu", str(args.cpu_robots),
             "--spin", str(spin)] if rt else [])
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp, launch.children() as kids:
        logs = [Path(tmp) / f"robot{i}.json" for i in (1, 2)]
        kids += [launch.robot(ssp, i, "--log", str(log), *opts, duration=seconds + 120)
                 for i, log in zip((1, 2), logs)]
        notices = []
        with RealTime(args.rt_priority if rt else None, args.cpu_controller if rt else None,
                      echo=notices.append, who="controller side") as ctx:
            t = time.perf_counter()
            res, link = run(system, [k.url for k in kids], stop_time=seconds, echo=None,
                            spin=spin)
            wall = time.perf_counter() - t
        for k in kids:
            launch.stop(k)
        robots = [json.loads(log.read_text()) for log in logs]
    notices += [f"robot {i}: {n}" for i, r in enumerate(robots, 1)
                for n in (r.get("real_time") or {}).get("notices", [])]
    rep = link.report()
    return {"configuration": config, "spin": spin, "seconds": seconds, "wall_time": wall,
            "load_average_before": load0, "load_average_after": os.getloadavg(),
            "controller_real_time": ctx.state,
            "robots_real_time": [r.get("real_time") for r in robots], "notices": notices,
            "controller": {name: describe_ns(v) for name, v in link.latencies().items()},
            "points": rep["points"], "points_late": rep["points_late"],
            "points_missed_deadline": rep["points_missed_deadline"],
            "max_lateness": rep["max_lateness"],
            "robots": [{"round_trip": r["round_trip"], "ticks": r["ticks"],
                        "ticks_late": r["ticks_late"], "max_lateness": r["max_lateness"]}
                       for r in robots],
            "link": [{k: rb[k] for k in ("faults", "points", "one_way_us")}
                     for rb in rep["robots"]]}


def show(r):
    from formation_fmu.hil.netlink.stats import format_us
    from formation_fmu.hil.realtime import describe
    rt = r["controller_real_time"]
    print(f"[{r['configuration']}, spin {r['spin'] * 1e6:g} us] {r['seconds']:g} s at 1 kHz "
          f"(wall {r['wall_time']:.1f} s), "
          f"load average {r['load_average_before'][0]:.1f} before, "
          f"{r['load_average_after'][0]:.1f} after; controller "
          f"{describe(rt) if rt else 'normal priority, any CPU'}")
    for n in r["notices"]:
        print(f"  notice: {n}")
    for name, d in r["controller"].items():
        print(f"  controller {name:<12} {format_us(d)}")
    for i, rb in enumerate(r["robots"], 1):
        print(f"  robot {i} round trip    {format_us(rb['round_trip'])}; ticks late "
              f"{rb['ticks_late']}/{rb['ticks']} (max {rb['max_lateness'] * 1e3:.2f} ms)")
    print(f"  points late {r['points_late']}/{r['points']}, went on at the deadline "
          f"{r['points_missed_deadline']}, max lateness {r['max_lateness'] * 1e3:.2f} ms",
          flush=True)


PEAK = """
import inspect, sys, tempfile
from formation_fmu.hil.netlink.controller import run
from formation_fmu.ssp.reader import read_system


def hwm():
    status = open("/proc/self/status").read()
    return [l.split()[1] for l in status.splitlines() if l.startswith("VmHWM")][0]


ssp, stop, fmt, out, *urls = sys.argv[1:]
system = read_system(ssp)
if "keep" in inspect.signature(run).parameters:       # streamed: as formation run does
    res, link = run(system, urls, stop_time=float(stop), echo=None, keep=False,
                    **{f"{fmt}_path": f"{out}/results.{fmt}"})
    link.report()
    print("run", hwm())
    from formation_fmu.pipeline.jobs import report_run
    report_run(link.simulation, res, out, echo=None, system=system)
    print("report", hwm())
else:                                                  # before: rows in memory, CSV at the end
    res, link = run(system, urls, stop_time=float(stop), echo=None,
                    csv_path=f"{out}/results.csv")
    link.report()
    print("run", hwm())
"""


def soak(ssp, stops, fmt="npy", pythonpath=None):
    """Peak memory of a robot-link run for each stop time (module documentation)."""
    import subprocess
    from formation_fmu.hil.netlink import launch
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = str(Path(pythonpath).resolve())
    print("| stop time [s] | points | VmHWM after the run [MB] | after the report [MB] | "
          "wall [s] | load |")
    print("|---|---|---|---|---|---|")
    for stop in stops:
        with tempfile.TemporaryDirectory() as folder, launch.children() as kids:
            kids += [launch.robot(ssp, i, duration=stop + 120) for i in (1, 2)]
            t0 = time.perf_counter()
            out = subprocess.run([sys.executable, "-c", PEAK, str(ssp), str(stop), fmt, folder,
                                  *(k.url for k in kids)], capture_output=True, text=True,
                                 env=env)
            wall = time.perf_counter() - t0
            if out.returncode != 0:
                raise SystemExit(f"stop time {stop:g}: exit {out.returncode}: {out.stderr}")
        got = dict(line.split() for line in out.stdout.splitlines()
                   if line.split()[:1] in (["run"], ["report"]))
        mb = {k: f"{int(v) / 1024:.1f}" for k, v in got.items()}
        print(f"| {stop:g} | {round(stop * 1000) + 1} | {mb['run']} | {mb.get('report', '-')} "
              f"| {wall:.1f} | {os.getloadavg()[0]:.1f} |", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated = wall time [s]")
    ap.add_argument("--rounds", type=int, default=1, help="rounds of both configurations")
    ap.add_argument("--only", choices=CONFIGURATIONS, action="append",
                    help="only this configuration (repeatable)")
    ap.add_argument("--rt-priority", type=int, default=50, help="SCHED_FIFO priority (50)")
    ap.add_argument("--cpu-controller", type=int, default=1, help="CPU of the controller (1)")
    ap.add_argument("--cpu-robots", type=int, default=0, help="CPU of both robots (0)")
    ap.add_argument("--spin", type=float, action="append",
                    help="[s] the busy-waits of an rt+spin configuration (repeatable; "
                    "default 2e-4; at most h/4)")
    ap.add_argument("--out", help="write the figures (JSON) here")
    ap.add_argument("--soak", type=float, nargs="+", metavar="S",
                    help="only the memory: peak VmHWM of formation run --robots for these "
                    "stop times [s]")
    ap.add_argument("--format", choices=("csv", "npy"), default="npy",
                    help="--soak: the output file (default npy)")
    ap.add_argument("--pythonpath", metavar="DIR",
                    help="--soak: the controller side from the package in DIR")
    ap.add_argument("--ssp", help="the system for both sides (default build/ssp/paper.ssp, "
                    "built if missing; build/ssp/paper-native.ssp: the native FMUs)")
    a = ap.parse_args(argv)
    from formation_fmu.build.python_fmus import ensure_built
    from formation_fmu.ssp.reader import read_system
    ssp = a.ssp or ensure_built("build", echo=None)
    if a.soak:
        return soak(ssp, a.soak, a.format, a.pythonpath)
    system = read_system(ssp)
    runs = []
    spins = a.spin or [2e-4]
    configs = [(c, s) for c in CONFIGURATIONS if not a.only or c in a.only
               for s in (spins if c == "rt+spin" else [0.0])]
    for i in range(a.rounds):
        order = configs[i % len(configs):] + configs[:i % len(configs)]   # rotated each round
        for config in order:
            runs.append(one_run(system, ssp, a.seconds, config, a))
            show(runs[-1])
    if a.out:
        Path(a.out).write_text(json.dumps({"cpus": os.cpu_count(), "runs": runs}, indent=2)
                               + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
