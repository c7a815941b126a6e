"""What a live viewer costs the controller step (docs/performance.md, "The live view").

The paper's scenario through the robot link at 1 kHz in real time (two ``formation hil
robot`` processes on 127.0.0.1, the controller side in this process, normal priority, as
``formation run --robots``), for --seconds (30) of simulated time.  Each round makes two
runs, one after the other (the order alternates between rounds):

no view     the link run as ``formation run --robots`` makes it
view        the same with ``--view``: the view's hook, its publisher thread and its
            server; a real viewer, Debian's chromium headless (playwright, launched
            before the run and idle on about:blank), opens the page as the robots are
            contacted (it is connected a few seconds later) and leaves it at two thirds
            of the run

Measured: the controller step of every point (``Link.latencies()['step']``: from the end
of the wait for the states of point k to the commands of point k+1 sent, the view's hook
included) and the view's hook alone (timed around its call), each point marked by
whether a viewer was connected then (the server's count, read by a hook after the
view's).  Per run the p50, p99 and p99.9 of: the run without the view; the view run's
points without a viewer; its points with one.  Over the rounds: the median and the
range (min .. max) of each p99.

    python benchmarks/bench_view.py                   # 3 rounds of 30 s
    python benchmarks/bench_view.py --rounds 5 --seconds 20 --out /tmp/view.json \\
        --figure docs/performance_view.png
"""
import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

VIEWER = r"""
import sys
from playwright.sync_api import sync_playwright
flags = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]
with sync_playwright() as p:
    b = p.chromium.launch(executable_path=sys.argv[1], args=flags, headless=True)
    page = b.new_page(viewport={"width": 1260, "height": 720})
    print("ready", flush=True)
    for line in sys.stdin:
        cmd, _, arg = line.strip().partition(" ")
        if cmd == "open":
            page.goto(arg)
            page.wait_for_function("() => window.formationView.ready", timeout=60000)
            print("open", flush=True)
        elif cmd == "close":
            page.goto("about:blank")
            print("closed", flush=True)
        elif cmd == "quit":
            break
    b.close()
"""


class Viewer:
    """A chromium page in its own process, opened and closed on command."""

    def __init__(self, chromium):
        self.proc = subprocess.Popen([sys.executable, "-c", VIEWER, chromium], text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self._expect("ready", 120)

    def _expect(self, word, timeout):
        timer = threading.Timer(timeout, self.proc.kill)
        timer.start()
        try:
            line = self.proc.stdout.readline().strip()
        finally:
            timer.cancel()
        if line != word:
            raise RuntimeError(f"viewer: expected {word!r}, got {line!r}")

    def command(self, text, answer):
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()
        self._expect(answer, 120)

    def quit(self):
        try:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.close()
            self.proc.wait(30)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait(30)


def one_run(system, ssp, seconds, with_view, viewer):
    """One link run: the step latencies [ns] and, per step, whether a viewer was connected."""
    from formation_fmu.hil.netlink import launch
    from formation_fmu.hil.netlink.controller import run
    n = int(round(seconds / 1e-3)) + 1
    connected = np.zeros(n, np.int8)
    view = None
    if with_view:
        from formation_fmu.view.live import LiveView
        view = LiveView(system, echo=None)
    state = {"view": view}

    def probe(step):
        server = state["view"].server if state["view"] is not None else None
        connected[step.index] = server.connections if server is not None else 0

    hook_ns = np.zeros(n, np.int64)
    clock = time.perf_counter_ns

    def hooks(step):
        a = clock()
        view.hook(step)
        hook_ns[step.index] = clock() - a
        probe(step)
    schedule = []
    try:
        with launch.children() as kids:
            kids += [launch.robot(ssp, i, duration=seconds + 120) for i in (1, 2)]

            def on_link(link):
                view.attach_link(link)
                for at, cmd, answer in ((0.0, f"open {view.server.url}", "open"),
                                        (2 * seconds / 3, "close", "closed")):
                    t = threading.Timer(at + 0.5, viewer.command, (cmd, answer))
                    t.daemon = True
                    t.start()
                    schedule.append(t)
            load0 = os.getloadavg()
            res, link = run(system, [k.url for k in kids], stop_time=seconds, echo=None,
                            on_step=hooks if with_view else probe,
                            **({"on_link": on_link} if with_view else {}))
            for t in schedule:
                t.join(150)
    finally:
        if view is not None:
            view.close()
    step = link.latencies()["step"]
    rep = link.report()
    return {"view": with_view, "steps": len(step), "load_average_before": load0,
            "load_average_after": os.getloadavg(), "points_late": rep["points_late"],
            "updates": view.publisher.updates if view is not None else 0,
            "served": view.server.served if view is not None else 0,
            "step_ns": step, "connected": connected[:len(step)] > 0,
            "hook_ns": hook_ns[:len(step)]}


def percentiles(ns):
    if len(ns) == 0:
        return None
    p = np.percentile(ns, [50, 99, 99.9]) / 1e3
    return {"n": int(len(ns)), "p50": float(p[0]), "p99": float(p[1]), "p99.9": float(p[2])}


def summarize(runs):
    """Per run the three sets' percentiles [us]; over the runs, median and range of p99."""
    rows = []
    for r in runs:
        s, c = r["step_ns"], r["connected"]
        row = {"view": r["view"], "load_average_before": r["load_average_before"],
               "points_late": r["points_late"], "updates": r["updates"]}
        if r["view"]:
            row["view, no viewer"] = percentiles(s[~c])
            row["view, viewer connected"] = percentiles(s[c])
            row["view hook alone, no viewer"] = percentiles(r["hook_ns"][~c])
            row["view hook alone, viewer connected"] = percentiles(r["hook_ns"][c])
        else:
            row["no view"] = percentiles(s)
        rows.append(row)
    agg = {}
    for name in ("no view", "view, no viewer", "view, viewer connected",
                 "view hook alone, no viewer", "view hook alone, viewer connected"):
        p99 = [row[name]["p99"] for row in rows if row.get(name)]
        if p99:
            agg[name] = {"p99_median": float(np.median(p99)), "p99_min": float(min(p99)),
                         "p99_max": float(max(p99)), "runs": len(p99),
                         "p50_median": float(np.median([row[name]["p50"] for row in rows
                                                        if row.get(name)]))}
    return rows, agg


def figure(rows, agg, path, seconds):
    """The p99 of every run (dots) and their median (bar): the step, and the view's hook."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), gridspec_kw={"width_ratios": [3, 2]})
    for ax, names, unit, scale in (
            (axes[0], [n for n in agg if not n.startswith("view hook")], "ms", 1e-3),
            (axes[1], [n for n in agg if n.startswith("view hook")], "us", 1.0)):
        for i, name in enumerate(names):
            vals = [row[name]["p99"] * scale for row in rows if row.get(name)]
            ax.scatter([i] * len(vals), vals, color="C0", zorder=3)
            ax.hlines(agg[name]["p99_median"] * scale, i - 0.25, i + 0.25, color="C3", lw=2,
                      zorder=4)
        ax.set_xticks(range(len(names)), [n.replace("view hook alone, ", "hook, ")
                                          for n in names], fontsize=8)
        ax.set_xlim(-0.6, len(names) - 0.4)
        ax.set_ylim(bottom=0)
        ax.grid(axis="y", alpha=0.3)
        ax.set_ylabel(f"p99 [{unit}]")
    axes[0].set_title("controller step (robot link, 1 kHz)", fontsize=9)
    axes[1].set_title("the view's on_step hook alone", fontsize=9)
    loads = [row["load_average_before"][0] for row in rows]
    fig.suptitle(f"{len(rows)} runs of {seconds:g} s: p99 per run (dots), median (bar); "
                 f"load average {min(loads):.0f} .. {max(loads):.0f} on 2 CPUs", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated = wall time [s]")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--ssp", default="build/ssp/paper.ssp")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--out", help="write the figures (JSON) here")
    ap.add_argument("--figure", help="draw the p99s (PNG) here")
    ap.add_argument("--replot", metavar="JSON", help="only draw --figure from a --out file")
    args = ap.parse_args(argv)
    if args.replot:
        saved = json.loads(Path(args.replot).read_text())
        figure(saved["runs"], saved["summary"], args.figure, saved["seconds"])
        return
    from formation_fmu.ssp.reader import read_system
    system = read_system(args.ssp)
    viewer = Viewer(args.chromium)
    runs = []
    try:
        for r in range(args.rounds):
            for with_view in ((True, False) if r % 2 == 0 else (False, True)):
                t = time.perf_counter()
                runs.append(one_run(system, Path(args.ssp), args.seconds, with_view, viewer))
                x = runs[-1]
                print(f"round {r + 1}, {'view' if with_view else 'no view'}: "
                      f"{time.perf_counter() - t:.1f} s wall, {x['steps']} steps, "
                      f"{int(x['connected'].sum())} with a viewer, {x['updates']} updates, "
                      f"load {x['load_average_before'][0]:.1f}", flush=True)
    finally:
        viewer.quit()
    rows, agg = summarize(runs)
    for name, a in agg.items():
        print(f"{name:<34} p99 median {a['p99_median']:8.1f} us (range {a['p99_min']:.1f} .. "
              f"{a['p99_max']:.1f}, {a['runs']} runs); p50 median {a['p50_median']:.1f} us")
    if args.out:
        Path(args.out).write_text(json.dumps({"seconds": args.seconds, "rounds": args.rounds,
                                              "runs": rows, "summary": agg}, indent=1))
    if args.figure:
        figure(rows, agg, args.figure, args.seconds)


if __name__ == "__main__":
    main()
