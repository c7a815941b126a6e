"""docs/hil/view_live.png: the live view of a robot-link run, robot 2 killed mid-run.

Two ``formation hil robot`` processes on 127.0.0.1 (followers 1 and 2 of the paper),
``formation run SSP --robots ... --view 0`` for --stop-time seconds, Debian's chromium
headless (playwright) on the page; robot 2 is killed (SIGKILL) at --kill-at seconds of
simulated time, the page is taken at --shot-at (once the page shows robot 2 in safe
stop).  Everything is stopped at the end.

    python docs/make_view_screenshot.py                 # build/ssp/paper.ssp (formation build)
    python docs/make_view_screenshot.py --out /tmp/view.png
"""
import argparse
import re
import subprocess
import sys
import threading
from pathlib import Path

from formation_fmu.hil.netlink import launch

HERE = Path(__file__).resolve().parent
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ssp", default="build/ssp/paper.ssp")
    ap.add_argument("--stop-time", type=float, default=16.0)
    ap.add_argument("--kill-at", type=float, default=9.0)
    ap.add_argument("--shot-at", type=float, default=12.0)
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--out", default=str(HERE / "hil" / "view_live.png"))
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright
    import tempfile
    with tempfile.TemporaryDirectory() as tmp, launch.children() as kids:
        kids += [launch.robot(args.ssp, i, duration=args.stop_time + 120) for i in (1, 2)]
        run = subprocess.Popen([sys.executable, "-m", "formation_fmu.cli", "run", args.ssp,
                                "--robots", f"{kids[0].url},{kids[1].url}", "--stop-time",
                                str(args.stop_time), "--view", "0", "--out", tmp,
                                "--no-progress"], stdout=subprocess.PIPE, text=True)
        lines = []
        try:
            for line in run.stdout:
                lines.append(line)
                m = re.search(r"view: (http://\S+)", line)
                if m:
                    url = m.group(1)
                    break
            else:
                raise SystemExit(f"no view address: {lines[-5:]}")
            threading.Thread(target=lambda: lines.extend(run.stdout), daemon=True).start()
            with sync_playwright() as p:
                b = p.chromium.launch(executable_path=args.chromium, args=FLAGS, headless=True)
                page = b.new_page(viewport={"width": 1250, "height": 760})
                page.set_default_timeout(120_000)
                page.goto(url)
                page.wait_for_function(f"() => window.formationView.ready && window.formationView"
                                       f".samples.length && window.formationView.samples.at(-1)"
                                       f".t >= {args.kill_at}")
                kids[1].proc.kill()
                page.wait_for_function(f"() => window.formationView.robots[1].mode === 2 && "
                                       f"window.formationView.samples.at(-1).t >= {args.shot_at}")
                page.screenshot(path=args.out)
                b.close()
            print(f"wrote {args.out}")
        finally:
            run.wait(args.stop_time + 120)
    return 0


if __name__ == "__main__":
    sys.exit(main())
