"""The authenticated robot link with processes (docs/hil.md, "Authentication"; issue 17):
``formation hil robot --key`` against forgers and replayed captures, and a run through an
emulated network.  The helpers (runs, keys, the background controller, the logs) are
tests/test_netlink.py's and tests/test_netlink_restarts.py's, loaded by path (pytest imports
test files by path); every child is bounded in time and stopped by the test, every socket on
127.0.0.1, no timing asserted."""
import importlib.util
import time
from pathlib import Path

import numpy as np
import pytest

from formation_fmu.hil.netlink import launch
from formation_fmu.hil.netlink import protocol as P
from formation_fmu.hil.netlink.timing import udp_receive_errors
from formation_fmu.ssp.reader import read_system


_SPEC = importlib.util.spec_from_file_location(
    "_auth_live_restarts", Path(__file__).with_name("test_netlink_restarts.py"))
_R = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(_R)                       # it loads tests/test_netlink.py (its _T)
_check_rules, _run, _robot_log, _trace = _R._check_rules, _R._run, _R._robot_log, _R._trace
_key, _controller = _R._key, _R._controller


@pytest.fixture(scope="module")
def paper(paper_ssp):
    return read_system(paper_ssp)


def test_an_authenticated_link_through_an_emulated_wifi_keeps_the_rules(paper_ssp, tmp_path):
    """compare() through a wifi proxy per robot (3 +- 2 ms, 1 % loss), both sides with a key,
    d = 25: the link's rules hold point by point, nothing but the network's faults counted (no
    datagram failed the authentication), the figures' summary says authenticated."""
    from formation_fmu.hil.netlink.auth import keygen
    from formation_fmu.hil.netlink.compare import compare
    key = keygen(tmp_path / "k.key")
    offline, hil, link, s = compare(paper_ssp, 1.0, work=tmp_path, delay_steps=25,
                                    offline_path=None, profile="wifi", key_file=key)
    assert s["authenticated"] and s["profile"] == "wifi" and link.report()["authenticated"]
    _check_rules(hil, link)
    for rb in link.report()["robots"]:
        assert rb["faults"]["bad_tag"] == rb["faults"]["unauthenticated"] == 0, rb["faults"]
        assert rb["accepted"] > 0



def test_a_forger_after_the_controller_died_never_moves_the_robot(paper_ssp, tmp_path,
                                                                  monkeypatch):
    """An authenticated robot whose controller was SIGKILLed: a forger then sends it HELLOs and
    5 N.m commands under a wrong key, and without a tag, for 0.3 s: never answered, every
    datagram counted (bad_tag, old_session, unauthenticated), zero torque at every tick after
    the timeout, no transition but the timeout (before, a forger held 2 N.m for 546 ticks)."""
    import socket
    from formation_fmu.hil.netlink import auth as A
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    path, _ = _key(tmp_path, True)
    log, trace = tmp_path / "r.json", tmp_path / "r.csv"
    forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    forger.bind(("127.0.0.1", 0))
    try:
        with launch.children() as kids:
            robot = launch.robot(paper_ssp, 1, "--key", str(path), "--timeout", "0.05",
                                 "--log", str(log), "--trace", str(trace))
            kids.append(robot)
            with _controller(paper_ssp, robot, tmp_path, 0.3, key=path):
                pass
            robot.wait_for("timeout: no command", 10)
            host, port = robot.url[len("udp://"):].rsplit(":", 1)
            wrong = bytes(32)
            ks = A.session_key(wrong, 1, 0xF00, 1, 1, 1)
            for seq in range(1, 301):
                t = seq * 1e-3
                for data in (P.encode(P.COMMAND, 1, 0xF00, seq, 1, t, (0.0, 0.0), flags=P.HELLO,
                                      nonce=1, key=wrong),
                             P.encode(P.COMMAND, 1, 0xF00, seq, 1, t, (5.0, 5.0), nonce=1,
                                      key=ks),
                             P.encode(P.COMMAND, 1, 0xF01, seq, 1, t, (5.0, 5.0),
                                      flags=P.HELLO if seq % 2 else 0)):
                    forger.sendto(data, (host, int(port)))
                time.sleep(1e-3)
            time.sleep(0.1)
            assert launch.stop(robot) == 0
        forger.setblocking(False)
        with pytest.raises(BlockingIOError):             # no HELLO of the forger answered
            forger.recv(2048)
    finally:
        forger.close()
    rep = _robot_log(log)
    c = rep["faults"]
    assert c["bad_tag"] > 0 and c["old_session"] > 0 and c["unauthenticated"] > 0, c
    events = [t["event"] for t in rep["transitions"]]
    i = next(j for j, e in enumerate(events) if e.startswith("timeout"))
    assert events[i + 1:] == [], events                 # nothing after the timeout
    tr = _trace(trace)
    stopped = np.flatnonzero(tr["flags"].astype(int) & P.TIMEOUT)
    assert len(stopped) > 0                              # it kept ticking, stopped
    after = np.arange(stopped[0], len(tr))
    assert np.all(tr["tau_l"][after] == 0.0) and np.all(tr["tau_r"][after] == 0.0)
    assert np.all(tr["flags"][after].astype(int) & P.TIMEOUT)


class _Relay:
    """A UDP relay between the controller side and one robot that keeps a copy of every
    datagram towards the robot (a capture to replay), in a thread; its own address."""

    def __init__(self, robot_url):
        import socket
        import threading
        host, port = robot_url[len("udp://"):].rsplit(":", 1)
        self.robot = (host, int(port))
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.url = "udp://127.0.0.1:%d" % self.front.getsockname()[1]
        self.captured, self.controller, self.done = [], None, False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        import select
        while not self.done:
            for s in select.select([self.front, self.back], [], [], 0.05)[0]:
                try:
                    data, addr = s.recvfrom(2048)
                    if s is self.front:
                        self.controller = addr
                        self.captured.append(data)
                        self.back.sendto(data, self.robot)
                    elif self.controller is not None:
                        self.front.sendto(data, self.controller)
                except OSError:                 # the controller's socket closed: ICMP
                    pass

    def replay(self, datagrams):
        for data in datagrams:
            self.back.sendto(data, self.robot)
            time.sleep(2e-4)

    def close(self):
        self.done = True
        self.thread.join(10)
        self.front.close()
        self.back.close()


def test_replayed_captures_never_start_an_authenticated_robot(paper, paper_ssp, tmp_path):
    """Two authenticated runs through a relay that captures every datagram towards the robot;
    the first run's capture (HELLOs, commands, END) sent again after it ended, and again after
    the second: the robot starts exactly twice (the two runs), the replays are counted
    (old_session, bad_tag), no tick runs while it is idle between and after the runs."""
    path, key = _key(tmp_path, True)
    log, trace = tmp_path / "r.json", tmp_path / "r.csv"
    with launch.children() as kids:
        robot = launch.robot(paper_ssp, 1, "--key", str(path), "--log", str(log),
                             "--trace", str(trace))
        kids.append(robot)
        relay = _Relay(robot.url)
        try:
            _run(paper, [relay.url], 0.3, key=key)
            robot.wait_for("ended: END", 10)
            first = list(relay.captured)
            drops = udp_receive_errors()
            relay.replay(first)                             # within the robot's idle time
            robot.lines.clear()                   # the next wait sees the second run's lines
            _run(paper, [relay.url], 0.3, key=key)
            robot.wait_for(r"ended: END", 10)
            relay.replay(first)
            time.sleep(0.2)
            drops = udp_receive_errors() - drops if drops is not None else 0
        finally:
            relay.close()
        assert launch.stop(robot) == 0
    rep = _robot_log(log)
    starts = [t for t in rep["transitions"] if "first command" in t["event"]]
    assert len(starts) == 2, rep["transitions"]                 # the two runs, no replay
    assert len([t for t in rep["transitions"] if t["event"].startswith("ended")]) == 2
    c = rep["faults"]
    commands = sum(1 for d in first if not d[28] & P.HELLO)     # each replayed twice, refused
    assert c["old_session"] + c["bad_tag"] >= 2 * commands - drops, (c, commands, drops)
    tr = _trace(trace)                                 # one END tick per run, nothing after
    assert np.count_nonzero(tr["flags"].astype(int) & P.END) == 2
    assert tr["flags"][-1] == P.END
