"""The live view and the replay (formation_fmu.view, docs/running.md 'Watching a run').

Without a browser: the history's bound, the samples against the report's errors, the
hook's cost and the update rate with a stuck and a vanished viewer, the address rule and
the command line's errors.  In Debian's chromium, headless, driven by playwright (the
``slow`` tests): the page of a live run, of a robot-link run whose robot is killed, and of
a replay with its slider.  Every server binds 127.0.0.1 on a port of its own choosing
(port 0) and is stopped; every child process is stopped.
"""
import http.client
import json
import os
import re
import shutil
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from formation_fmu.analysis.metrics import Pair, formation_errors
from formation_fmu.view.live import MAX_RATE, LiveSource, Publisher
from formation_fmu.view.model import History, Layout
from formation_fmu.view.replay import load
from formation_fmu.view.server import ViewServer

PAIRS = [Pair("follower1", "controller1", "leader", 2.0, 0.7853981633974483),
         Pair("follower2", "controller2", "leader", 2.0, -0.7853981633974483)]
CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update",
                  "--disable-sync"]
#: [ms] what the page is given to show a condition (a loaded 2-core machine).
WAIT_MS = 90_000


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "formation_fmu.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


# -- without a browser -------------------------------------------------------------------

def test_history_stays_bounded_and_streams_every_sample():
    h = History(limit=100)
    seen, at = [], (h.epoch, h.position())
    for i in range(1000):
        h.append({"t": i})
        got = h.since(*at)
        if got is None:                  # thinned: the viewer takes the whole history again
            seen, at = list(h.samples), (h.epoch, h.position())
        else:
            seen += got[0]
            at = (h.epoch, got[1])
        assert len(h.samples) <= 100
    assert seen == h.samples
    assert h.samples[0] == {"t": 0} and h.samples[-1] == {"t": 999}
    assert h.epoch > 0 and h.count == 1000


@pytest.fixture(scope="module")
def finished(paper_ssp, tmp_path_factory):
    """A short offline run of the paper's system, its rows as CSV and as .npy."""
    out = {}
    for fmt in ("csv", "npy"):
        d = tmp_path_factory.mktemp(f"run_{fmt}")
        r = _cli("run", paper_ssp, "--stop-time", "1.5", "--out", d, "--format", fmt,
                 "--no-progress")
        assert r.returncode == 0, r.stderr
        out[fmt] = d
    return out


def test_replay_samples_are_the_rows_and_the_reports_errors(finished):
    data = np.genfromtxt(finished["csv"] / "results.csv", delimiter=",", names=True,
                         deletechars="")
    layout, samples, summary = load(finished["csv"], limit=200)
    assert layout.bodies == ["leader", "follower1", "follower2"] and layout.robots == []
    assert len(samples) == 200 and samples[0]["t"] == data["time"][0] \
        and samples[-1]["t"] == pytest.approx(data["time"][-1])
    rows = np.searchsorted(data["time"], [s["t"] for s in samples])
    pairs = [Pair(f, m["controller"], m["leader"], m["rho_d"], m["phi_d"])
             for f, m in summary["followers"].items()]
    for j, pair in enumerate(pairs):
        e_rho, e_phi = formation_errors(data, pair)
        np.testing.assert_allclose([s["e"][j][0] for s in samples], e_rho[rows], atol=1e-5)
        np.testing.assert_allclose([s["e"][j][1] for s in samples], e_phi[rows], atol=1e-5)
    for i, b in enumerate(layout.bodies):
        for c, v in enumerate(("x", "y", "theta")):
            np.testing.assert_allclose([s["p"][i][c] for s in samples], data[f"{b}.{v}"][rows],
                                       atol=1e-5)
    _, from_npy, _ = load(finished["npy"], limit=200)
    assert from_npy == samples


class FakeStep:
    """What the hook reads of a Step, counting the reads."""

    def __init__(self, names):
        self.values = {n: 0.0 for n in names}
        self.time, self.index, self.last, self.gets = 0.0, 0, False, 0

    def get(self, name):
        self.gets += 1
        return self.values[name]


def _ws_handshake(port):
    """A raw viewer: the WebSocket handshake sent, nothing ever read (a tiny receive buffer)."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 2048)
    s.connect(("127.0.0.1", port))
    s.sendall(f"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n".encode() + b"Upgrade: websocket\r\n"
              b"Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
              b"Sec-WebSocket-Version: 13\r\n\r\n")
    return s


def test_hook_copies_only_when_asked_and_viewers_cost_it_nothing():
    from websockets.sync.client import connect
    layout = Layout(PAIRS)
    src = LiveSource(layout)
    step = FakeStep(src.names)
    pub = Publisher(src).start()
    server = ViewServer(pub).start()
    got, stop = [], threading.Event()
    stuck = vanished = None
    try:
        stuck = _ws_handshake(server.port)
        vanished = _ws_handshake(server.port)
        with connect(f"ws://127.0.0.1:{server.port}/ws", open_timeout=30) as ws:
            first = json.loads(ws.recv(timeout=30))
            assert first["type"] == "init" and [b["name"] for b in first["bodies"]] == \
                layout.bodies

            def read():
                while not stop.is_set():
                    try:
                        got.append(json.loads(ws.recv(timeout=0.5)))
                    except TimeoutError:
                        pass
            reader = threading.Thread(target=read)
            reader.start()
            vanished.close()
            t0 = time.perf_counter()
            k, end = 0, t0 + 3.0
            while time.perf_counter() < end:      # 1 kHz of points for 3 s
                k += 1
                step.time, step.index = k * 1e-3, k
                for n in src.names:
                    step.values[n] = k * 1e-3
                src(step)
                while time.perf_counter() < t0 + k * 1e-3:
                    pass
            elapsed = time.perf_counter() - t0
            stop.set()
            reader.join(10)
        updates = pub.updates
        assert updates <= MAX_RATE * elapsed + 2, (updates, elapsed)
        assert updates >= 10, updates                       # it went on, stuck viewer or not
        assert step.gets <= (updates + 2) * len(src.names)     # copies only when asked:
        assert updates + 2 < k // 10                          # not at every point
        assert len(got) >= 5 and all(m["type"] == "update" for m in got)
        ts = [s["t"] for m in got for s in m["samples"]]
        assert ts == sorted(ts) and ts[-1] > 1.0        # the numbers follow the points
    finally:
        stop.set()
        t = time.monotonic()
        pub.stop()
        server.stop()                                  # the stuck viewer is cut off
        assert time.monotonic() - t < 15
        for s in (stuck, vanished):
            if s is not None:
                s.close()


def test_page_files_and_not_found():
    import urllib.request
    from urllib.error import HTTPError
    pub = Publisher(LiveSource(Layout(PAIRS)))
    with ViewServer(pub) as server:
        with urllib.request.urlopen(server.url, timeout=30) as r:
            page = r.read().decode()
            assert r.headers["Content-Type"].startswith("text/html")
        assert '<script src="view.js"></script>' in page and "http" not in page.lower()
        with urllib.request.urlopen(server.url + "view.js", timeout=30) as r:
            js = r.read().decode()
        assert "new WebSocket" in js and not re.search(r"https?://(?!\" \+)", js)
        with pytest.raises(HTTPError) as e:
            urllib.request.urlopen(server.url + "etc/passwd", timeout=30)
        assert e.value.code == 404


def test_other_sites_and_hosts_are_refused():
    """Another site's page (Origin) cannot open the WebSocket; a request for another host
    name (DNS rebinding) is refused: 403, no data."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect
    pub = Publisher(LiveSource(Layout(PAIRS)))
    with ViewServer(pub) as server:
        url = f"ws://127.0.0.1:{server.port}/ws"
        with pytest.raises(InvalidStatus) as e:
            connect(url, origin="http://evil.example", open_timeout=30)
        assert e.value.response.status_code == 403
        for host in (f"evil.example:{server.port}", "127.0.0.1:1"):
            c = http.client.HTTPConnection("127.0.0.1", server.port, timeout=30)
            c.putrequest("GET", "/", skip_host=True)
            c.putheader("Host", host)
            c.endheaders()
            r = c.getresponse()
            assert r.status == 403 and b"<html" not in r.read()
            c.close()
        with connect(url, origin=f"http://localhost:{server.port}", open_timeout=30) as ws:
            assert json.loads(ws.recv(timeout=30))["type"] == "init"


@pytest.mark.parametrize("args, message", [
    (["run", "paper", "--view", "8765", "--view-bind", "0.0.0.0"], "not a loopback address"),
    (["run", "paper", "--view", "70000"], "a port 0 .. 65535"),
    (["view", "/nonexistent/results"], "no such folder"),
    (["view", ".", "--view-bind", "10.1.2.3"], "not a loopback address"),
])
def test_bad_view_options_exit_2(args, message):
    r = _cli(*args, timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_view_of_a_port_taken_exits_1(finished):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen()
    try:
        r = _cli("view", finished["csv"], "--port", s.getsockname()[1], timeout=60)
    finally:
        s.close()
    assert r.returncode == 1 and "cannot serve" in r.stderr, r.stderr


# -- in a real browser -------------------------------------------------------------------

class Formation:
    """``formation ARGS`` as a child process, its output lines collected by a thread; always
    stopped (SIGTERM, then SIGKILL)."""

    URL = re.compile(r"view: (http://127\.0\.0\.1:\d+/)")

    def __init__(self, *args):
        self.args = [sys.executable, "-m", "formation_fmu.cli", *map(str, args)]
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, bufsize=1)
        self.lines, self.cond = [], threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            with self.cond:
                self.lines.append(line.rstrip("\n"))
                self.cond.notify_all()

    def url(self, timeout=180.0):
        end = time.monotonic() + timeout
        with self.cond:
            while True:
                for line in self.lines:
                    m = self.URL.search(line)
                    if m:
                        return m.group(1)
                if time.monotonic() > end or self.proc.poll() is not None:
                    raise AssertionError(f"no view address (exit {self.proc.poll()}): "
                                         f"{self.lines[-8:]}")
                self.cond.wait(0.5)

    def wait(self, timeout):
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"still running after {timeout} s: {self.lines[-8:]}") from None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(20)


@pytest.fixture(scope="module")
def browser():
    exe = shutil.which("chromium") or "/usr/bin/chromium"
    if not os.access(exe, os.X_OK):
        pytest.skip("no browser: Debian's chromium is not installed (scripts/setup-env.sh "
                    "installs it when run as root)")
    from playwright.sync_api import sync_playwright
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=CHROMIUM_FLAGS, headless=True)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser):
    pg = browser.new_page(viewport={"width": 1260, "height": 720})
    pg.set_default_timeout(WAIT_MS)
    yield pg
    pg.close()


def _drawn_pixels(page):
    """``(t, drawn)``: the time of the sample drawn and every pose drawn: its name, pose,
    and the canvas colour at its centre as #rrggbb (read at once: no draw in between)."""
    t, drawn = page.evaluate("""() => {
        const g = document.getElementById('paths').getContext('2d');
        const v = window.formationView;
        return [v.samples[v.cursor].t, v.drawn.map((d) => {
            const p = g.getImageData(Math.round(d.px), Math.round(d.py), 1, 1).data;
            const hex = '#' + [p[0], p[1], p[2]].map((c) => c.toString(16).padStart(2, '0')).join('');
            return {name: d.name, x: d.x, y: d.y, theta: d.theta, color: d.color, pixel: hex};
        })];
    }""")
    return t, drawn


def _row(data, t):
    i = int(np.argmin(np.abs(data["time"] - t)))
    assert abs(data["time"][i] - t) < 1e-6, (t, data["time"][i])
    return data[i]


@pytest.mark.slow
def test_live_page_draws_every_body_and_follows_the_run(paper_ssp, tmp_path, page):
    out = tmp_path / "out"
    with Formation("run", paper_ssp, "--stop-time", "15", "--real-time", "1", "--view", "0",
                   "--out", out, "--no-progress") as run:
        page.goto(run.url())
        page.wait_for_function("() => window.formationView.ready && "
                               "window.formationView.samples.length > 3")
        bodies = page.evaluate("() => window.formationView.layout.bodies.map((b) => b.name)")
        assert bodies == ["leader", "follower1", "follower2"]
        t1 = page.evaluate("() => window.formationView.samples.at(-1).t")
        page.wait_for_function(f"() => window.formationView.samples.at(-1).t > {t1} + 1.0 "
                               "&& window.formationView.cursor === "
                               "window.formationView.samples.length - 1")
        seen = page.evaluate("""() => { const v = window.formationView;
            return {t: v.samples[v.cursor].t, shown: document.getElementById('t').textContent,
                    rtf: document.getElementById('rtf').textContent}; }""")
        assert seen["shown"] == f"{seen['t']:.3f} s" and seen["t"] > t1 + 1.0
        assert re.match(r"\d+\.\d{3} \(target 1", seen["rtf"]), seen["rtf"]
        t, drawn = _drawn_pixels(page)
        assert [d["name"] for d in drawn] == bodies
        for d in drawn:
            assert d["pixel"] == d["color"], d              # the pose is on the canvas
        assert run.wait(300) == 0, run.lines[-8:]
    data = np.genfromtxt(out / "results.csv", delimiter=",", names=True, deletechars="")
    row = _row(data, t)
    for d in drawn:                             # what the page drew is what the run computed
        for v in ("x", "y", "theta"):
            assert d[v] == pytest.approx(row[f"{d['name']}.{v}"], abs=2e-5), (d, v)


@pytest.mark.slow
def test_robot_killed_mid_run_turns_to_safe_stop_on_the_page(paper_ssp, tmp_path, page):
    from formation_fmu.hil.netlink import launch
    out = tmp_path / "out"
    with launch.children() as kids:
        kids += [launch.robot(paper_ssp, i) for i in (1, 2)]
        with Formation("run", paper_ssp, "--robots", f"{kids[0].url},{kids[1].url}",
                       "--stop-time", "14", "--view", "0", "--out", out,
                       "--no-progress") as run:
            page.goto(run.url())
            page.wait_for_function("() => window.formationView.robots.length === 2 && "
                                   "window.formationView.robots.every((r) => r.mode === 0) && "
                                   "window.formationView.samples.length > 3")
            robots = page.evaluate("() => window.formationView.layout.robots")
            kids[1].proc.kill()                            # robot 2, mid-run
            page.wait_for_function("() => { const r = window.formationView.robots; "
                                   "return r[1].mode === 2 && r[1].label === 'safe stop'; }")
            row = page.locator("#robots tbody tr").nth(1)
            assert row.get_attribute("class") == "mode-2"
            assert row.locator("td.label").text_content() == "safe stop"
            page.wait_for_function("() => window.formationView.robots[0].label === 'connected'"
                                   " && window.formationView.robots[1].mode === 2")
            _, drawn = _drawn_pixels(page)
            assert [d["name"] for d in drawn] == ["leader", *robots]
            assert all(d["pixel"] == d["color"] for d in drawn), drawn
            assert run.wait(300) == 3, run.lines[-8:]      # the verdict: robot 2 failed
            assert any(ln.startswith("formation run: verdict failed: ") and
                       f"({robots[1]}): " in ln for ln in run.lines), run.lines[-8:]
    report = json.loads((out / "summary.json").read_text())["link"]
    assert {r["component"]: r["ok"] for r in report["verdict"]["robots"]}[robots[1]] is False
    link = report["robots"]
    by_url = {r["url"]: r for r in link}
    assert by_url[kids[1].url]["component"] == robots[1]
    assert by_url[kids[1].url]["points"]["safe_stop"] > 0            # the link's own account
    assert by_url[kids[0].url]["points"]["safe_stop"] < by_url[kids[1].url]["points"]["safe_stop"]


@pytest.mark.slow
def test_replay_slider_moves_the_poses(finished, page):
    folder = finished["npy"]
    data = np.load(folder / "results.npy")
    with Formation("view", folder, "--port", "0", "--duration", "600") as view:
        page.goto(view.url())
        page.wait_for_function("() => window.formationView.ready && "
                               "window.formationView.mode === 'replay'")
        n = page.evaluate("() => window.formationView.samples.length")
        assert n == min(len(data), 4000)
        poses = {}
        for where in (n - 1, 0, n // 2):
            page.locator("#slider").fill(str(where))
            page.wait_for_function(f"() => window.formationView.cursor === {where}")
            t, drawn = _drawn_pixels(page)
            assert t == page.evaluate(f"() => window.formationView.samples[{where}].t")
            assert page.locator("#slidertime").text_content() == f"{t:.3f} s"
            assert [d["name"] for d in drawn] == ["leader", "follower1", "follower2"]
            row = _row(data, t)
            for d in drawn:
                assert d["pixel"] == d["color"], d
                for v in ("x", "y", "theta"):
                    assert d[v] == pytest.approx(row[f"{d['name']}.{v}"], abs=2e-5)
            poses[where] = [(d["x"], d["y"]) for d in drawn]
        assert poses[0] != poses[n - 1] != poses[n // 2]        # the slider moved them
