"""The robot link's authentication (docs/hil.md, "Authentication"; issue 17): key files, the
nonce exchange, the tag, the replay window; forgers and replays against both sides.

The receive rules are driven directly (``Inbox.handle``, ``RobotSide._tick``, ``Peer.handle``)
with the times given, so nothing depends on the machine's timing; sockets only carry the
robot's answers to the test's controller.  "The robot never moves": no torque but zero is
applied and its plant stays where it was.
"""
import importlib.util
import os
import re
import select
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from formation_fmu.hil.netlink import auth as A
from formation_fmu.hil.netlink import protocol as P
from formation_fmu.hil.netlink.peer import Peer
from formation_fmu.hil.netlink.plan import RobotSpec
from formation_fmu.hil.netlink.robot import RobotSide

KEY = bytes(range(1, 33))
WRONG = bytes(range(2, 34))
H = 1e-3


_SPEC = importlib.util.spec_from_file_location(          # its plant without an FMU
    "_auth_fuzz", Path(__file__).with_name("test_netlink_fuzz.py"))
_FUZZ = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(_FUZZ)
RailPlant = _FUZZ.RailPlant        # moves at the sum of the torques; keeps every one applied


class Controller:
    """The controller's half of the exchange, written from docs/hil.md: HELLO under the key,
    then the session key from the robot's answer."""

    def __init__(self, key, session=9, nonce=0xC0FFEE):
        self.key, self.session, self.nonce, self.seq = key, session, nonce, 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = self.sock.getsockname()
        self.ks = None

    def datagram(self, t, tau=(0.0, 0.0), flags=0, key=None):
        self.seq += 1
        return P.encode(P.COMMAND, 1, self.session, self.seq, self.seq, t, tau, flags=flags,
                        nonce=self.nonce, key=key)

    def hello(self, t=0.0):
        return self.datagram(t, flags=P.HELLO, key=self.key)

    def command(self, t, tau, flags=0):
        return self.datagram(t, tau, flags, key=self.ks)

    def answer(self, timeout=2.0):
        """The robot's answer to our HELLO (one that verifies under our exchange's key, as the
        controller side takes it): the session key from its nonce."""
        while select.select([self.sock], [], [], timeout)[0]:
            data = self.sock.recv(2048)
            m = P.decode(data)
            ks = A.session_key(self.key, 1, self.session, self.nonce, m.session, m.nonce)
            if A.verify(ks, data):
                self.ks = ks
                return m
        return None

    def drain(self):
        """Read every datagram waiting; how many there were."""
        n = 0
        while select.select([self.sock], [], [], 0.05)[0]:
            self.sock.recv(2048)
            n += 1
        return n

    def quiet(self):
        """Whether the robot sent nothing (within 50 ms)."""
        return not select.select([self.sock], [], [], 0.05)[0]

    def close(self):
        self.sock.close()


@pytest.fixture
def robot():
    r = RobotSide(1, RailPlant(), step_size=H, timeout=0.05, echo=None, key=KEY)
    r.wall0 = 0.0
    ctls = []

    def controller(key=KEY, **kw):
        c = Controller(key, **kw)
        ctls.append(c)
        return c
    r.controller = controller
    yield r
    r.sock.close()
    for c in ctls:
        c.close()


def feed(r, ctl, data, now):
    """One datagram from *ctl* at *now*; the robot starts if it is the first command."""
    first = r.inbox.handle(data, ctl.addr, now)
    if first is not None and not r.running:
        r._start(first)


def run_session(r, ctl, n, now=0.0, end=False):
    """The exchange and *n* commands of (1, 1) N.m, one per tick; END after them with *end*.
    Returns every datagram *ctl* sent (a capture)."""
    sent = [ctl.hello(now)]
    feed(r, ctl, sent[0], now)
    assert ctl.answer() is not None
    for j in range(n):
        sent.append(ctl.command(now + j * H, (1.0, 1.0)))
        feed(r, ctl, sent[-1], now + j * H)
        if r.running:
            r._tick(now + j * H)
    if end:
        sent.append(ctl.command(now + n * H, (0.0, 0.0), P.END))
        feed(r, ctl, sent[-1], now + n * H)
        while r.running:
            r._tick(now + n * H)
    return sent


def still(r, since):
    """The robot applied nothing but zero after *since* torques, and did not move."""
    return all(t == (0.0, 0.0) for t in r.plant.applied[since:])


def test_the_robot_takes_its_authenticated_controller(robot):
    r = robot
    ctl = r.controller()
    run_session(r, ctl, 5)
    assert r.running and r.plant.applied[:5] == [(1.0, 1.0)] * 5
    assert r.inbox.accepted == 5 and sum(r.inbox.counts.values()) == 0


@pytest.mark.parametrize("how", ["wrong key", "no tag", "tag of zeros with AUTH",
                                 "commands without the exchange"])
def test_a_forger_never_starts_the_robot(robot, how):
    r = robot
    forger = r.controller(WRONG if how == "wrong key" else KEY)
    for j in range(50):
        if how == "wrong key":
            data = forger.hello() if j % 5 == 0 else forger.datagram(j * H, (2.0, 2.0), key=WRONG)
        elif how == "no tag":
            data = forger.datagram(j * H, (2.0, 2.0), P.HELLO if j % 5 == 0 else 0)
        elif how == "tag of zeros with AUTH":
            data = P.encode(P.COMMAND, 1, 9, j + 1, 1, j * H, (2.0, 2.0), flags=P.AUTH,
                            tag=bytes(16))
        else:                        # tagged under a session key the robot never agreed to
            data = forger.datagram(j * H, (2.0, 2.0), key=A.session_key(KEY, 1, 9, 1, 2, 3))
        feed(r, forger, data, j * H)
        if r.running:
            r._tick(j * H)
    assert not r.running and r.plant.applied == [] and r.inbox.accepted == 0
    assert forger.quiet()                                # no HELLO of a forger answered
    c = {k: v for k, v in r.inbox.counts.items() if v}
    # a HELLO is checked under the key itself; a command finds no exchange of its session
    expected = {"wrong key": {"bad_tag": 10, "old_session": 40},
                "no tag": {"unauthenticated": 50}, "tag of zeros with AUTH": {"old_session": 50},
                "commands without the exchange": {"old_session": 50}}[how]
    assert c == expected and r.inbox.received == 50 and r.inbox.hellos == 0, c


def test_replay_within_the_session_is_never_applied(robot):
    """Every captured command of the session sent again (and in another order): duplicates and
    out of order, never applied; the robot applies each command once."""
    r = robot
    ctl = r.controller()
    sent = run_session(r, ctl, 20)
    applied = list(r.plant.applied)
    for data in sent[1:] + sent[1:][::-1]:
        feed(r, ctl, data, 0.02)
    for _ in range(5):
        r._tick(0.02)
    assert r.inbox.accepted == 20
    c = r.inbox.counts
    assert c["duplicate"] + c["out_of_order"] == 40 and c["bad_tag"] == c["old_session"] == 0
    assert r.plant.applied[:20] == applied
    assert r.cmd.seq == P.decode(sent[-1]).seq          # the newest is still the last legit


def test_replay_across_sessions_is_never_applied(robot):
    """Session 1 ran and ended; its capture (HELLO, commands, END) sent again, before and after
    a second session ran and ended: the HELLO may be answered (its tag is the key's), but no
    command of it verifies under the new exchange's key: the robot never starts for it."""
    r = robot
    first = run_session(r, r.controller(session=9, nonce=11), 10, end=True)
    assert not r.running
    second = r.controller(session=21, nonce=22)
    replayer = r.controller()
    for rnd in range(2):
        n = len(r.plant.applied)
        for data in first:
            feed(r, replayer, data, 1.0 + rnd)
            assert not r.running
        for _ in range(5):
            r._tick(1.0 + rnd)
        assert len(r.plant.applied) == n + 5 and still(r, n)
        if rnd == 0:                                   # a second session runs and ends
            run_session(r, second, 10, now=1.5, end=True)
            assert not r.running
    c = r.inbox.counts
    assert c["bad_tag"] + c["old_session"] >= 2 * (len(first) - 1), c


def test_a_forger_after_the_controller_died_never_moves_the_robot(robot):
    """The controller stops sending; the robot times out (zero torque); then a forger with the
    wrong key, one without a tag and the dead controller's own datagrams replayed: zero torque
    at every tick, the robot never moves again."""
    r = robot
    ctl = r.controller()
    sent = run_session(r, ctl, 10)
    now = 0.2                                          # 0.2 s later: past the 50 ms timeout
    r._tick(now)
    assert r.mode == "timeout"
    n, x = len(r.plant.applied), r.plant.s[0]
    wrong, plain = r.controller(WRONG, session=33), r.controller(KEY, session=34)
    for j in range(60):
        t = now + j * H
        for data in (wrong.hello(t), wrong.datagram(t, (5.0, 5.0), key=WRONG),
                     plain.datagram(t, (5.0, 5.0), P.HELLO if j % 3 == 0 else 0),
                     sent[j % len(sent)]):
            feed(r, ctl, data, t)
        r._tick(t)
    assert r.mode == "timeout" and still(r, n) and len(r.plant.applied) == n + 60
    v = r.plant.s[3]
    assert v == 0.0 and r.plant.s[0] == x              # it stands where it stopped
    assert wrong.quiet() and plain.quiet()


def test_the_controller_side_takes_only_its_exchange(tmp_path):
    """Peer: states tagged under its exchange accepted; a forger's (wrong key, no tag), an old
    session's (another controller's exchange) and replayed ones never accepted, each counted in
    one class."""
    p = Peer(RobotSpec("udp://127.0.0.1:9", ("127.0.0.1", 9), 1, "follower1"), "127.0.0.1",
             1000, 0)
    try:
        p.session, p.nonce, p.key = 5, 77, KEY
        ks = A.session_key(KEY, 1, 5, 77, 3, 99)
        old = A.session_key(KEY, 1, 4, 66, 3, 99)          # the robot with the controller before

        def state(seq, key, nonce=99, t=0.0):
            return P.encode(P.STATE, 1, 3, seq, seq, t, (0.0,) * 7, nonce=nonce, key=key)
        good = [state(q, ks, t=q * H) for q in range(1, 6)]
        for d in good:
            p.handle(d, p.addr, 0, 0.005, -1.0)
        for d in (state(6, WRONG), state(7, old), state(8, None, 0),
                  state(9, A.session_key(WRONG, 1, 5, 77, 3, 99)), *good):
            p.handle(d, p.addr, 0, 0.005, -1.0)
        c = p.counts
        assert p.accepted == 5 and p.tx_key == ks
        assert (c["bad_tag"], c["unauthenticated"], c["duplicate"]) == (3, 1, 5), c
        assert p.track.last == 5                         # no forged seq reached the window
        assert p.received == p.accepted + sum(v for k, v in c.items() if k != "lost")
    finally:
        p.sock.close()


def test_a_side_without_a_key_refuses_tagged_datagrams():
    r = RobotSide(1, RailPlant(), step_size=H, echo=None)
    try:
        r.inbox.handle(P.encode(P.COMMAND, 1, 9, 1, 1, 0.0, (1.0, 1.0), key=KEY), ("127.0.0.1", 9),
                       0.0)
        assert r.inbox.counts["bad_tag"] == 1 and not r.running
    finally:
        r.sock.close()


# -- key files ----------------------------------------------------------------------------------
def _cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "formation_fmu.cli", *args],
                          capture_output=True, text=True, timeout=timeout)


def test_keygen_writes_32_random_bytes_only_the_owner_reads(tmp_path):
    a, b = tmp_path / "a.key", tmp_path / "b.key"
    p = _cli("hil", "keygen", str(a))
    assert p.returncode == 0, p.stderr
    A.keygen(b)
    assert stat.S_IMODE(os.stat(a).st_mode) == 0o600 and len(a.read_bytes()) == 32
    assert a.read_bytes() != b.read_bytes() and A.load_key(a) == a.read_bytes()
    before = a.read_bytes()
    p = _cli("hil", "keygen", str(a))                        # never overwritten
    assert p.returncode == 2 and "exists" in p.stderr and a.read_bytes() == before


@pytest.mark.parametrize("mode, size, message", [
    (0o644, 32, "readable or writable by group or others"), (0o640, 32, "mode 0640"),
    (0o600, 31, "31 bytes, a key is 32"), (0o600, 33, "more than 32 bytes"),
])
def test_a_key_file_that_cannot_be_used_is_refused(tmp_path, mode, size, message):
    k = tmp_path / "k.key"
    k.write_bytes(bytes(size))
    k.chmod(mode)
    with pytest.raises(A.KeyFileError, match=message):
        A.load_key(k)
    assert A.KeyFileError("x").exit_code == 2


@pytest.mark.parametrize("args, message", [
    (["hil", "robot", "--id", "1", "--bind", "0.0.0.0"], "--bind 0.0.0.0: beyond the loopback"),
    (["hil", "robot", "--id", "1", "--key", "KEY644"], "readable or writable by group"),
    (["run", "SSP", "--robots", "udp://127.0.0.1:1", "--bind", "0.0.0.0"],
     "0.0.0.0 is beyond the loopback: the link needs --key"),
    (["run", "SSP", "--robots", "udp://127.0.0.1:1", "--key", "KEY644"],
     "readable or writable by group"),
    (["run", "SSP", "--key", "KEY"], "only with --robots"),
    (["hil", "keygen", "NODIR/k.key"], "No such file or directory"),
])
def test_authentication_options_exit_2(paper_ssp, tmp_path, args, message):
    good, loose = tmp_path / "k.key", tmp_path / "k644.key"
    A.keygen(good)
    loose.write_bytes(good.read_bytes())
    loose.chmod(0o644)
    subst = {"SSP": str(paper_ssp), "KEY644": str(loose), "KEY": str(good),
             "NODIR/k.key": str(tmp_path / "no" / "k.key")}
    args = [subst.get(a, a) for a in args]
    if args[:2] == ["hil", "robot"]:
        args += ["--system", str(paper_ssp), "--port", "0", "--duration", "1"]
    else:
        args += ["--out", str(tmp_path / "out")] if args[0] == "run" else []
    p = _cli(*args)
    assert p.returncode == 2 and message in p.stderr and p.stderr.count("\n") == 1, p.stderr


@pytest.mark.parametrize("robot_key, link_key, message, fault", [
    (None, KEY, "with the same --key?", "bad_tag"),
    (KEY, None, "without --key? a robot with a key answers only an authenticated",
     "unauthenticated"),
    (WRONG, KEY, "with the same --key?", "bad_tag"),
])
def test_sides_that_do_not_share_the_key_never_connect(robot_key, link_key, message, fault):
    """A robot (in a thread) and a controller side without a common key: the HELLOs are never
    answered (counted on the robot), the controller's error says what to look at."""
    import threading
    from formation_fmu.hil.netlink.controller import Link, LinkError
    r = RobotSide(1, RailPlant(), step_size=H, echo=None, key=robot_key)
    th = threading.Thread(target=r.run, kwargs={"duration": 30.0})
    th.start()
    link = None
    try:
        url = f"udp://127.0.0.1:{r.address[1]}"
        link = Link([RobotSpec(url, r.address, 1, "follower1")], 0.0, 1.0, H, echo=None,
                    connect_timeout=0.3, key=link_key)
        with pytest.raises(LinkError, match=re.escape(message)):
            link.connect()
    finally:
        r.stop_requested = True
        th.join(10)
        r.sock.close()
        if link is not None:
            link.close()
    assert r.inbox.counts[fault] >= 1 and r.inbox.hellos == 0 and not r.running


def test_the_old_version_is_refused_on_both_sides_naming_both_versions():
    """A version-1 datagram: counted bad_version; the robot logs it once per sender, the
    controller side's connect error names both versions."""
    import struct
    import zlib
    v1 = struct.pack("<4sBBHIIQIHHQd2d", b"FMNL", 1, 2, 1, 5, 1, 7, 0, 1, 2, 0, 0.0, 0.0, 0.0)
    v1 += struct.pack("<I", zlib.crc32(v1))
    lines = []
    r = RobotSide(1, RailPlant(), step_size=H, echo=lines.append)
    p = Peer(RobotSpec("udp://127.0.0.1:9", ("127.0.0.1", 9), 1, "follower1"), "127.0.0.1",
             1000, 0)
    try:
        for _ in range(3):
            r.inbox.handle(v1, ("127.0.0.1", 9), 0.0)
        assert r.inbox.counts["bad_version"] == 3 and not r.running
        assert len(lines) == 1 and "message version 1, this side speaks version 2" in lines[0]
        p.handle(v1[:4] + bytes([1, 1]) + v1[6:], p.addr, 0, 0.0, -1.0)
        assert "message version 1, this side speaks version 2" in p.why_silent()
    finally:
        r.sock.close()
        p.sock.close()


def test_a_hello_of_the_followed_session_is_no_gap_and_a_copy_is_not_answered(robot):
    """The controller in safe stop sends HELLOs in its session: they take its sequence
    numbers, so they are no loss; a replayed one is a duplicate, not answered."""
    r = robot
    ctl = r.controller()
    run_session(r, ctl, 5)
    ctl.drain()
    hello = ctl.hello(0.005)
    feed(r, ctl, hello, 0.005)
    assert ctl.drain() == 1                           # answered, its seq recorded
    feed(r, ctl, ctl.command(0.005, (1.0, 1.0)), 0.005)
    feed(r, ctl, hello, 0.006)                        # the same HELLO again
    assert ctl.quiet() and r.inbox.counts["duplicate"] == 1
    assert r.inbox.lost == 0 and r.inbox.hellos == 2
