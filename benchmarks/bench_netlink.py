"""Latency budget of the robot link (docs/performance.md, "Robot link").

The paper's scenario through the link at 1 kHz in real time for --seconds (60)
of simulated time: two ``formation hil robot`` processes on 127.0.0.1, the
controller side (leader and two controllers in the runner, the link hook) in
this process.  Measured per step on the controller side with perf_counter_ns:

step        from the end of the wait for the states of point k to the commands of
            point k+1 sent: receive (drain, validate), set the inputs, doStep,
            get the outputs, send; the controller side's latency
receive_set the link's part before the runner: drain, validate, choose, Step.set
runner      set, doStep of the three FMUs, get, record (the runner's part)
send        reading the torques, encoding, sendto (two robots)

and on each robot side the round trip: from sending a state to receiving the
command that echoes it (its own clock).  Median, p99, p99.9 and max of each,
the points that were late or went on at the deadline, and the machine's load.

    python benchmarks/bench_netlink.py                # 60 s
    python benchmarks/bench_netlink.py --seconds 10 --out /tmp/netlink.json
"""
import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated = wall time [s]")
    ap.add_argument("--out", help="write the figures (JSON) here")
    a = ap.parse_args(argv)
    from formation_fmu.build import ensure_built
    from formation_fmu.netlink import launch
    from formation_fmu.netlink.controller import run
    from formation_fmu.netlink.stats import describe_ns, format_us
    from formation_fmu.ssp.reader import read_system
    ssp = ensure_built("build", echo=None)
    system = read_system(ssp)
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp, launch.children() as kids:
        logs = [Path(tmp) / f"robot{i}.json" for i in (1, 2)]
        kids += [launch.robot(ssp, i, "--log", str(log), duration=a.seconds + 120)
                 for i, log in zip((1, 2), logs)]
        t = time.perf_counter()
        res, link = run(system, [k.url for k in kids], stop_time=a.seconds, echo=None)
        wall = time.perf_counter() - t
        for k in kids:
            launch.stop(k)
        robots = [json.loads(log.read_text()) for log in logs]
    lat = {name: describe_ns(v) for name, v in link.latencies().items()}
    rep = link.report()
    out = {"seconds": a.seconds, "wall_time": wall, "load_average_before": load0,
           "load_average_after": os.getloadavg(), "cpus": os.cpu_count(),
           "controller": lat, "points": rep["points"], "points_late": rep["points_late"],
           "points_missed_deadline": rep["points_missed_deadline"],
           "max_lateness": rep["max_lateness"],
           "robots": [{"round_trip": r["round_trip"], "ticks": r["ticks"],
                       "ticks_late": r["ticks_late"], "max_lateness": r["max_lateness"]}
                      for r in robots],
           "link": [{k: rb[k] for k in ("faults", "points", "one_way_us")}
                    for rb in rep["robots"]]}
    print(f"robot link, paper scenario, {a.seconds:g} s at 1 kHz (wall {wall:.1f} s), load "
          f"average {load0[0]:.1f} before, {out['load_average_after'][0]:.1f} after, "
          f"{os.cpu_count()} CPUs")
    for name, d in lat.items():
        print(f"  controller {name:<12} {format_us(d)}")
    for i, r in enumerate(robots, 1):
        print(f"  robot {i} round trip    {format_us(r['round_trip'])}; ticks late "
              f"{r['ticks_late']}/{r['ticks']}")
    print(f"  points late {rep['points_late']}/{rep['points']}, went on at the deadline "
          f"{rep['points_missed_deadline']}, max lateness {rep['max_lateness'] * 1e3:.1f} ms")
    if a.out:
        Path(a.out).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
