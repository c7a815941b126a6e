"""Restarts and the robot's states on the link (docs/hil.md, "The robot's states"; issue 17):
a controller SIGKILLed and started again, a second controller while the first lives, a robot
restarted, a robot that stops by itself, a late command after the END; with and without the
authentication.  The helpers (runs, records, logs) are tests/test_netlink.py's, loaded by
path (pytest imports test files by path); every child is bounded in time and stopped by the
test, every socket on 127.0.0.1, no timing asserted but the robot's own printed wait."""
import importlib.util
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from formation_fmu.hil.netlink import launch
from formation_fmu.hil.netlink import protocol as P
from formation_fmu.hil.netlink.controller import LinkError
from formation_fmu.ssp.reader import read_system


def _load(name):
    spec = importlib.util.spec_from_file_location(f"_restarts_{name}",
                                                  Path(__file__).with_name(f"{name}.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_T = _load("test_netlink")
_check_rules, _run, _robot_log, _trace = _T._check_rules, _T._run, _T._robot_log, _T._trace


@pytest.fixture(scope="module")
def paper(paper_ssp):
    return read_system(paper_ssp)


@contextmanager
def _controller(paper_ssp, robot, tmp_path, after=0.0, key=None):
    """``formation run --robots URL`` in the background from the robot's first command on
    (*after* [s] more), SIGKILLed when the block ends (with ``--key`` *key*)."""
    ctl = subprocess.Popen([sys.executable, "-m", "formation_fmu.cli", "run", str(paper_ssp),
                            "--robots", robot.url, "--stop-time", "30", "--out",
                            str(tmp_path / "out"), *(["--key", str(key)] if key else [])],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        robot.wait_for("first command", 30)
        time.sleep(after)
        yield ctl
    finally:
        ctl.send_signal(signal.SIGKILL)
        ctl.wait(10)


def _key(tmp_path, keyed, name="k.key"):
    """(key file or None, its bytes or None)."""
    from formation_fmu.hil.netlink.auth import keygen, load_key
    if not keyed:
        return None, None
    path = keygen(tmp_path / name)
    return path, load_key(path)


@pytest.mark.parametrize("keyed", [False, True], ids=["no key", "authenticated"])
def test_a_controller_killed_and_started_again_reacquires_its_robot(paper, paper_ssp, tmp_path,
                                                                    monkeypatch, keyed):
    """SIGKILL the controller mid-run, start another: once the robot's own timeout passed it
    answers the new controller's HELLO and follows its session (it ignored it before: "no
    answer within 5 s", exit 1); with a key the same, through a new nonce exchange."""
    monkeypatch.setenv("TMPDIR", str(tmp_path))    # what the killed controller leaves stays here
    log = tmp_path / "r.json"
    path, key = _key(tmp_path, keyed)
    with launch.children() as kids:
        robot = launch.robot(paper_ssp, 1, "--log", str(log),
                             *(["--key", str(path)] if keyed else []))
        kids.append(robot)
        with _controller(paper_ssp, robot, tmp_path, 0.3, key=path):
            pass
        res, link = _run(paper, [robot.url], 0.5, connect_timeout=5.0, key=key)  # no LinkError
        robot.wait_for("ended: END", 10)
        assert launch.stop(robot) == 0
    rb = link.report()["robots"][0]
    assert rb["accepted"] > 0 and rb["points"]["connected"] > 0, rb
    events = [t["event"] for t in _robot_log(log)["transitions"]]
    assert any(e.startswith("timeout") for e in events), events
    assert any(e.startswith("new controller session") for e in events), events
    assert events.index(next(e for e in events if e.startswith("new controller"))) < \
        events.index(next(e for e in events if e.startswith("ended"))), events


def test_a_second_controller_while_the_first_lives_is_refused(paper, paper_ssp, tmp_path,
                                                              monkeypatch):
    """A second controller's HELLO while the first one's commands come (within the robot's
    timeout, here 5 s): never answered, counted (foreign_session) and logged once; the
    second controller's connect fails naming the robot."""
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    log = tmp_path / "r.json"
    with launch.children() as kids:
        robot = launch.robot(paper_ssp, 1, "--log", str(log), "--timeout", "5")
        kids.append(robot)
        with _controller(paper_ssp, robot, tmp_path):
            with pytest.raises(LinkError, match="no answer within 0.5 s from robot 1"):
                _run(paper, [robot.url], 0.5, connect_timeout=0.5)
        assert launch.stop(robot) == 0
    rep = _robot_log(log)
    assert rep["faults"]["foreign_session"] >= 1, rep["faults"]
    refused = [t for t in rep["transitions"] if t["event"].startswith("refused controller")]
    assert len(refused) == 1, rep["transitions"]


@pytest.mark.parametrize("keyed", [False, True], ids=["no key", "authenticated"])
def test_robot_that_restarts_is_taken_again(paper, paper_ssp, tmp_path, monkeypatch, keyed):
    """A robot process killed and started again on its port: hold, safe stop, a new session
    (with a key: the HELLOs the controller sends in safe stop give the new robot process its
    nonce exchange)."""
    import threading
    monkeypatch.setenv("TMPDIR", str(tmp_path))    # what the killed robot leaves stays here
    path, key = _key(tmp_path, keyed)
    opts = ["--key", str(path)] if keyed else []
    with launch.children() as kids:
        kids.append(launch.robot(paper_ssp, 1, *opts))
        url = kids[0].url
        port = url.rsplit(":", 1)[1]

        def restart():
            kids[0].wait_for("first command", 60)
            time.sleep(0.3)
            kids[0].proc.kill()
            kids.append(launch.robot(paper_ssp, 1, *opts, port=int(port)))   # 1 to 4 s

        timer = threading.Thread(target=restart)
        timer.start()
        try:
            res, link = _run(paper, [url], 8.0, connect_timeout=10.0, key=key)
        finally:
            timer.join()
    rb = link.report()["robots"][0]
    assert rb["sessions"] == 2, (rb, kids[-1].lines[-3:])
    modes = [t["to"] for t in rb["transitions"]]      # (a late point may hold at the end)
    assert "safe_stop" in modes and "connected" in modes[modes.index("safe_stop"):]
    _check_rules(res.data, link)


def test_robot_stops_by_itself_when_the_controller_dies(paper_ssp, tmp_path, monkeypatch):
    """SIGKILL the controller process: the robot commands zero torque after its timeout."""
    monkeypatch.setenv("TMPDIR", str(tmp_path))    # what the killed controller leaves stays here
    log, trace = tmp_path / "r.json", tmp_path / "r.csv"
    with launch.children() as kids:
        robot = launch.robot(paper_ssp, 1, "--once", "--timeout", "0.05", "--log", str(log),
                             "--trace", str(trace))
        kids.append(robot)
        with _controller(paper_ssp, robot, tmp_path, 0.5):
            pass
        assert robot.wait(10) == 0                     # --once: exits at the timeout
    rep = _robot_log(log)
    events = [t for t in rep["transitions"] if t["event"].startswith("timeout")]
    assert len(events) == 1
    waited = float(events[0]["event"].split("no command for ")[1].split(" s")[0])
    # noticed at the first tick past the timeout: late by at most the robot's worst lateness
    assert 0.05 <= waited <= 0.05 + 1e-3 + rep["max_lateness"] + 1e-3, (waited, rep)   # 0.1 ms
    tr = _trace(trace)
    assert tr["flags"][-1] == P.TIMEOUT and tr["tau_l"][-1] == tr["tau_r"][-1] == 0.0
    assert rep["accepted"] > 1 and rep["transitions"][0]["event"].startswith("commanded")
    # (torques it applied may all be zero: on a loaded machine every command may have come
    # after its tick, and a late command is never applied)


class _StillPlant:
    """A robot that does not move: state zero, torques kept (the robot side's logic only)."""

    def __init__(self):
        self.applied = []

    def state(self):
        return (0.0,) * len(P.VALUES[P.STATE])

    def apply(self, tau_l, tau_r):
        self.applied.append((tau_l, tau_r))

    def advance(self, h):
        pass


def test_a_late_command_after_the_end_does_not_start_the_robot_again():
    """Commands 1..3, END 5, then 4 (delayed in the network): the robot stops at END and stays
    idle; 4 is counted out of order, not taken as the start of a new run (it used to be:
    the old torque applied again until the robot's timeout)."""
    import socket
    from formation_fmu.hil.netlink.robot import RobotSide
    plant = _StillPlant()
    robot = RobotSide(1, plant, echo=None)
    ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    ctl.bind(("127.0.0.1", 0))

    def send(seq, flags=0, tau=(1.0, 2.0)):
        ctl.sendto(P.encode(P.COMMAND, 1, 77, seq, time.monotonic_ns(), (seq - 1) * 1e-3, tau,
                            flags=flags), robot.address)
        time.sleep(0.01)                  # delivered (loopback)

    try:
        send(1)
        first = robot._drain(time.perf_counter())
        assert first is not None and first.seq == 1
        robot._start(first)
        for seq in (2, 3):
            assert robot._tick(time.perf_counter())
            send(seq)
        send(5, P.END, (0.0, 0.0))
        while robot.running:
            assert robot._tick(time.perf_counter())
        assert robot.mode == "ended" and plant.applied[-1] == (0.0, 0.0)
        send(4)                             # the delayed one
        assert robot._drain(time.perf_counter()) is None and not robot.running
        assert robot.inbox.counts["out_of_order"] == 1 and robot.inbox.lost == 0
    finally:
        ctl.close()
        robot.sock.close()
