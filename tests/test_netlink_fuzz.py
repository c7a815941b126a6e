"""The robot link's decoder and both sides' receive under hostile datagrams (issue 20: R1, R2,
R3, R6): every integer field of every message through its extremes, every float through
NaN, infinities and huge values, with a valid CRC so that the checks after it are reached.

The rules: :func:`protocol.decode` returns a message whose every field is in range or raises
``ProtocolError`` naming one class, never anything else; a robot (``Inbox.handle`` and its
tick) and the controller side (``Peer.handle``) never raise on a datagram, count each one
in exactly one class, keep their queues bounded, and a robot never applies a torque beyond
its limit.  No timing: the receive rules are driven directly, sockets only as addresses.
"""
import hashlib
import hmac
import math
import socket
import struct
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formation_fmu.hil.netlink import protocol as P
from formation_fmu.hil.netlink.inbox import DROPS, PENDING_MAX
from formation_fmu.hil.netlink.peer import FAULTS, QUEUE_MAX, Peer
from formation_fmu.hil.netlink.plan import RobotSpec
from formation_fmu.hil.netlink.proxy import FaultProxy, Faults
from formation_fmu.hil.netlink.robot import RobotSide

HEAD = struct.Struct("<4sBBHIIQIHHQdQ")
KEY = bytes(range(1, 33))
SETTINGS = settings(max_examples=300, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def _extremes(bits):
    top = (1 << bits) - 1
    return st.one_of(st.sampled_from([0, 1, 2, top - 1, top, top >> 1, (top >> 1) + 1]),
                     st.integers(0, top))


U8, U16, U32, U64 = (_extremes(b) for b in (8, 16, 32, 64))
FLOATS = st.one_of(st.sampled_from([0.0, -0.0, math.nan, math.inf, -math.inf, 1e300, -1e300,
                                    P.MAX_VALUE, -P.MAX_VALUE, math.nextafter(P.MAX_VALUE, 2e9),
                                    5e-324, 1e6, -1e6, 5.0, -5.0]),
                   st.floats(allow_nan=True, allow_infinity=True))


def raw(kind, robot_id, session, seq, sent_ns, echo_seq, flags, echo_ns, t, values,
        version=P.VERSION, count=None, magic=P.MAGIC, crc=True, nonce=0, tag=bytes(16),
        key=None):
    """A datagram of any field values (no range check), its CRC right unless *crc* False;
    its tag *tag*, or the right one under *key*."""
    body = HEAD.pack(magic, version, kind, robot_id, session, seq, sent_ns, echo_seq, flags,
                     len(values) if count is None else count, echo_ns, t, nonce) + \
        struct.pack("<%dd" % len(values), *values)
    body += struct.pack("<I", zlib.crc32(body) ^ (0 if crc else 1))
    return body + (hmac.new(key, body, hashlib.sha256).digest()[:16] if key else tag)


@st.composite
def datagrams(draw, kind=None, robot_id=None, session=None, key=None, nonce=None):
    """Datagrams with every field drawn through its extremes; mostly of the right version,
    kind, count and CRC (so the checks after those are reached), some not, some cut or
    grown; the nonce through its extremes, the tag zeros, random or (half of them, with
    *key*) the right one under *key* with the flag AUTH."""
    k = kind if kind is not None else draw(st.sampled_from([P.STATE, P.COMMAND, P.STATE,
                                                            P.COMMAND, 0, 3, 255]))
    n = len(P.VALUES.get(k, ())) or draw(st.integers(0, 8))
    values = tuple(draw(st.lists(FLOATS, min_size=n, max_size=n)))
    fields = dict(
        robot_id=robot_id if robot_id is not None else draw(U16),
        session=session if session is not None else draw(U32),
        seq=draw(U32), sent_ns=draw(U64), echo_seq=draw(U32), flags=draw(U16),
        echo_ns=draw(U64), t=draw(FLOATS), values=values,
        nonce=nonce if nonce is not None else draw(U64))
    odd = draw(st.integers(0, 19))
    extra = {}
    if key is not None and draw(st.booleans()):
        fields["flags"] |= P.AUTH
        extra["key"] = key
    elif draw(st.integers(0, 3)) == 0:
        extra["tag"] = draw(st.binary(min_size=16, max_size=16))
    if odd == 0:
        extra["version"] = draw(U8)
    elif odd == 1:
        extra["count"] = draw(U16)
    elif odd == 2:
        extra["crc"] = False
    elif odd == 3:
        extra["magic"] = draw(st.binary(min_size=4, max_size=4))
    data = raw(k, **fields, **extra)
    if odd == 4:
        data = data[:draw(st.integers(0, len(data) - 1))]
    elif odd == 5:
        data += draw(st.binary(min_size=1, max_size=64))
    return data


def _in_range(m):
    for name, (lo, hi) in P.RANGES.items():
        for v in (m.values if name == "values" else (getattr(m, name),)):
            assert lo <= v <= hi, (name, v)
    assert not m.flags & ~P.KIND_FLAGS[m.kind]
    assert all(math.isfinite(v) for v in m.values) and math.isfinite(m.t)


@SETTINGS
@given(datagrams())
def test_decode_takes_only_messages_in_range_and_names_every_fault(data):
    try:
        m = P.decode(data)
    except P.ProtocolError as exc:
        assert exc.fault in P.DECODE_FAULTS
        return
    _in_range(m)
    assert m.flags & P.AUTH or m.tag == bytes(16)             # a tag only with AUTH
    assert P.encode(m.kind, m.robot_id, m.session, m.seq, m.sent_ns, m.t, m.values,
                    m.echo_seq, m.echo_ns, m.flags, nonce=m.nonce,
                    tag=m.tag if m.flags & P.AUTH else None) == bytes(data)   # it re-encodes


@SETTINGS
@given(st.binary(max_size=300))
def test_decode_of_any_bytes_is_a_message_or_a_named_fault(data):
    try:
        _in_range(P.decode(data))
    except P.ProtocolError as exc:
        assert exc.fault in P.DECODE_FAULTS


@SETTINGS
@given(st.sampled_from([P.STATE, P.COMMAND]), U16, U32, U32, U64, U32, U16, U64, FLOATS,
       U64, st.booleans(), st.data())
def test_encode_refuses_exactly_what_decode_refuses(kind, rid, sess, seq, sent, eseq, flags,
                                                    ens, t, nonce, keyed, data):
    values = tuple(data.draw(st.lists(FLOATS, min_size=len(P.VALUES[kind]),
                                      max_size=len(P.VALUES[kind]))))
    key = KEY if keyed else None
    flags = flags & ~P.AUTH if not keyed else flags   # AUTH without a key: refused (below)
    try:
        out = P.encode(kind, rid, sess, seq, sent, t, values, eseq, ens, flags, nonce=nonce,
                       key=key)
    except ValueError:
        with pytest.raises(P.ProtocolError):
            P.decode(raw(kind, rid, sess, seq, sent, eseq, flags | (P.AUTH if keyed else 0),
                         ens, t, values, nonce=nonce, key=key))
        return
    m = P.decode(out)
    assert m.values == values and m.nonce == nonce and bool(m.flags & P.AUTH) is keyed
    with pytest.raises(ValueError, match="AUTH without a key"):
        P.encode(kind, 1, 1, 1, 0, 0.0, values[:0] + (0.0,) * len(values), flags=P.AUTH)


@pytest.mark.parametrize("field, value", [
    ("robot_id", 0), ("session", 0), ("seq", 0), ("sent_ns", 2**63), ("sent_ns", 2**64 - 1),
    ("echo_ns", 2**63), ("echo_ns", 2**64 - 1), ("flags", 0x20), ("flags", 0xFFFF),
    ("tag", b"\x01" + bytes(15)),                           # a tag without the flag AUTH
    ("t", 1e300), ("t", -2e9), ("values", (1e300, 0.0)), ("values", (0.0, -1.5e9)),
])
def test_each_field_out_of_range_is_refused(field, value):
    good = dict(kind=P.COMMAND, robot_id=1, session=7, seq=3, sent_ns=10, echo_seq=1,
                flags=0, echo_ns=5, t=0.5, values=(0.1, 0.2))
    with pytest.raises(P.ProtocolError) as info:
        P.decode(raw(**{**good, field: value}))
    assert info.value.fault == "out_of_range"
    assert P.decode(raw(**good)).seq == 3


def test_a_jump_of_the_sequence_number_costs_no_memory():
    """seq 1 then 2**32 - 1: the window's mask is not shifted by 4e9 bits (500 MB)."""
    s = P.SeqTracker()
    assert [s.classify(1, q) for q in (1, 2**32 - 1, 2**32 - 2)] == ["new", "new", "out_of_order"]
    assert s.mask.bit_length() <= P.SeqTracker.WINDOW


def test_clip():
    assert P.clip((1.0, 2.0)) == (1.0, 2.0)
    assert P.clip((math.inf, -math.inf, math.nan, -3e9)) == (1e9, -1e9, 0.0, -1e9)


# -- the robot side ---------------------------------------------------------------------------
class RailPlant:
    """A plant without an FMU: moves at the torque it is given; keeps every torque applied."""

    def __init__(self):
        self.s = [0.0] * 7
        self.applied = []

    def state(self):
        return tuple(self.s)

    def apply(self, tau_l, tau_r):
        self.applied.append((tau_l, tau_r))
        self.s[3] = tau_l + tau_r

    def advance(self, h):
        self.s[0] += self.s[3] * h


@pytest.fixture
def robot():
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # where its states go, unread
    sink.bind(("127.0.0.1", 0))
    r = RobotSide(1, RailPlant(), step_size=1e-3, timeout=1e9, echo=None, torque_limit=5.0)
    r.sink = sink.getsockname()
    yield r
    r.sock.close()
    sink.close()


def _check_robot(r):
    inbox = r.inbox
    assert inbox.received == inbox.accepted + inbox.hellos + sum(inbox.counts.values())
    assert set(inbox.counts) == set(DROPS)
    assert len(inbox.pending) <= PENDING_MAX
    assert all(abs(a) <= r.torque_limit and abs(b) <= r.torque_limit
               for a, b in r.plant.applied)
    assert all(math.isfinite(v) for v in r.plant.state())
    rep = r.report()                                    # plain data, every count in it
    assert rep["faults"]["lost"] >= 0 and len(inbox.rtt_ns) <= inbox.rtt_count


def _start(r, session=9):
    """An HELLO and the first command of controller *session*: the robot runs."""
    r.inbox.handle(P.encode(P.COMMAND, 1, session, 1, 1, 0.0, (0.0, 0.0), flags=P.HELLO),
                   r.sink, 0.0)
    first = r.inbox.handle(P.encode(P.COMMAND, 1, session, 2, 2, 0.0, (1.0, 1.0)), r.sink, 0.0)
    assert first is not None
    r.wall0 = 0.0
    r._start(first)


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.lists(st.one_of(datagrams(), datagrams(kind=P.COMMAND, robot_id=1),
                          datagrams(kind=P.COMMAND, robot_id=1, session=9)),
                min_size=1, max_size=60),
       st.lists(st.booleans(), min_size=60, max_size=60))
def test_a_robot_never_fails_on_a_datagram(robot, data, ticks):
    """Idle and running, every datagram counted once; a tick after any of them works."""
    r = robot
    for i, d in enumerate(data):
        if i == len(data) // 3 and not r.running:
            _start(r)
        first = r.inbox.handle(d, r.sink, 0.001 * i)
        if first is not None and not r.running:
            r.wall0 = 0.0
            r._start(first)
        if r.running and ticks[i]:
            r._tick(0.001 * i)
    _check_robot(r)


def test_r1_a_forged_echo_does_not_kill_the_robot(robot):
    """echo_seq 1, echo_ns 2**64 - 1 (killed the robot: array('q') overflow): refused; an echo
    in range but of the future or of a state never sent: no round-trip sample."""
    r = robot
    _start(r)
    r._tick(0.0)
    bad = raw(P.COMMAND, 1, 9, 3, 3, 1, 0, 2**64 - 1, 0.001, (0.0, 0.0))
    r.inbox.handle(bad, r.sink, 0.001)
    assert r.inbox.counts["out_of_range"] == 1
    for seq, echo_seq, echo_ns in ((4, 1, P.MAX_NS), (5, 2**32 - 1, 1)):
        r.inbox.handle(P.encode(P.COMMAND, 1, 9, seq, 4, 0.001, (0.0, 0.0), echo_seq, echo_ns),
                       r.sink, 0.001)
    assert all(0 <= v for v in r.inbox.rtt_ns)
    r._tick(0.001)
    _check_robot(r)


def test_r3_a_robot_clamps_every_torque_to_its_limit_and_counts_it(robot):
    r = robot
    _start(r)
    for j, tau in enumerate([(1e6, -1e6), (3.0, -7.0), (P.MAX_VALUE, 1.0), (2.0, 2.0)], 1):
        r.inbox.handle(P.encode(P.COMMAND, 1, 9, 2 + j, 10 + j, j * 1e-3, tau), r.sink, 0.0)
    r.inbox.handle(raw(P.COMMAND, 1, 9, 7, 20, 0, 0, 0, 0.005, (1e300, 0.0)), r.sink, 0.0)
    for _ in range(6):
        r._tick(0.0)
    assert r.plant.applied[:5] == [(1.0, 1.0), (5.0, -5.0), (3.0, -5.0), (5.0, 1.0), (2.0, 2.0)]
    assert r.inbox.clamped == 3 and r.inbox.counts["out_of_range"] == 1
    _check_robot(r)


def test_r6_the_queue_of_pending_commands_is_bounded(robot):
    """200k commands dated far ahead (+75 MB before): refused as early; within the window the
    queue stops at PENDING_MAX, the rest counted."""
    r = robot
    _start(r)
    for seq in range(3, 3003):
        r.inbox.handle(P.encode(P.COMMAND, 1, 9, seq, seq, 1e8, (0.0, 0.0)), r.sink, 0.0)
    assert r.inbox.counts["early"] == 3000 and len(r.inbox.pending) <= 1
    for seq in range(3003, 6003):
        r.inbox.handle(P.encode(P.COMMAND, 1, 9, seq, seq, 0.5 * (seq - 3003) * 1e-4,
                                (0.0, 0.0)), r.sink, 0.0)
    assert len(r.inbox.pending) == PENDING_MAX
    assert r.inbox.counts["queue_full"] == 3000 - PENDING_MAX + 1
    _check_robot(r)


def test_late_commands_are_never_applied_out_of_order(robot):
    """The command of tick 2 arrives after tick 2: tick 2 holds tick 1's, tick 3 takes its own;
    the late one is counted, never applied."""
    r = robot
    _start(r)
    r._tick(0.0)                                           # tick 0: the first command (1, 1)
    r.inbox.handle(P.encode(P.COMMAND, 1, 9, 3, 3, 0.001, (2.0, 2.0)), r.sink, 0.0)
    r._tick(0.0)                                           # tick 1: its own
    r._tick(0.0)                                           # tick 2: none: hold
    for seq, t, tau in ((4, 0.002, (3.0, 3.0)), (5, 0.003, (4.0, 4.0))):
        r.inbox.handle(P.encode(P.COMMAND, 1, 9, seq, seq, t, tau), r.sink, 0.0)
    r._tick(0.0)                                           # tick 3
    assert r.plant.applied == [(1.0, 1.0), (2.0, 2.0), (2.0, 2.0), (4.0, 4.0)]
    assert (r.ticks_held, r.commands_late) == (1, 1)


def _arrived(age_ns=0):
    """The ancillary data of a datagram the kernel stamped *age_ns* ago (SO_TIMESTAMPNS)."""
    from formation_fmu.hil.netlink.inbox import SO_TIMESTAMPNS
    import time
    stamp = time.time_ns() - age_ns
    return [(socket.SOL_SOCKET, SO_TIMESTAMPNS, struct.pack("@qq", *divmod(stamp, 10**9)))]


def test_a_first_command_that_came_late_does_not_shift_every_tick(robot):
    """The first command arrives 10 ms after it was sent (a proxy woken late), the next ones at
    once: the ticks' grid, begun at the first one's arrival, moves earlier by those 10 ms, at
    most 1 % of a step per tick; the ticks' times and commands are not touched (docs/hil.md,
    "Behind the wall clock")."""
    import time
    r, h = robot, 1e-3
    clock = 5 * 10**9                      # the controller's clock: this one's + 5 s
    r.inbox.handle(P.encode(P.COMMAND, 1, 9, 1, clock, 0.0, (0.0, 0.0), flags=P.HELLO),
                   r.sink, 0.0)
    first = r.inbox.handle(P.encode(P.COMMAND, 1, 9, 2, time.perf_counter_ns() + clock - 10**7,
                                    0.0, (1.0, 1.0)), r.sink, 0.0, _arrived())
    r.wall0 = 0.0
    r._start(first)
    r._tick(0.0)                            # takes the time: the grid begins at the arrival
    assert r.grid_advanced == 0.0
    begun = r.a0
    for j in range(1, 1201):                # each command arrives as it is sent
        r.inbox.handle(P.encode(P.COMMAND, 1, 9, 2 + j, time.perf_counter_ns() + clock, j * h,
                                (1.0, 1.0)), r.sink, 0.0, _arrived())
        before = r.a0
        r._tick(0.0)
        # a0 is perf_counter's time (10^4 s and more on a machine up for hours): the
        # difference of two such floats is exact to their spacing, not to 1e-12
        assert 0.0 <= before - r.a0 <= 0.01 * h + 2 * math.ulp(before)
    assert r.grid_advanced == pytest.approx(begun - r.a0)
    assert r.grid_advanced == pytest.approx(0.01, abs=2e-4)     # the stamps: microseconds
    assert r.ticks_held == 0 and r.commands_late == 0
    assert [round(row[0] / h) for row in r.trace] == list(range(1201))


# -- the controller side ----------------------------------------------------------------------
@pytest.fixture
def peer():
    p = Peer(RobotSpec("udp://127.0.0.1:9", ("127.0.0.1", 9), 1, "follower1"), "127.0.0.1",
             1000, 0)
    p.session = 5
    yield p
    p.sock.close()


@settings(max_examples=100, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.lists(st.tuples(st.one_of(datagrams(), datagrams(kind=P.STATE, robot_id=1)),
                          st.booleans()), min_size=1, max_size=80))
def test_the_controller_side_never_fails_on_a_datagram(peer, data):
    p = peer
    for i, (d, ours) in enumerate(data):
        p.handle(d, p.addr if ours else ("127.0.0.1", 10), 10**9 + i, 0.001 * i, -1.0)
    assert p.received == p.accepted + sum(v for k, v in p.counts.items() if k != "lost")
    assert set(p.counts) == set(FAULTS) and p.lost >= 0 and len(p.queue) <= QUEUE_MAX
    for m in p.queue:
        _in_range(m)
    stats = p.one_way_stats()                 # R2: sent_ns >= 2**63 overflowed int64 here
    assert stats["count"] == p.accepted if "count" in stats else True


def test_r2_a_state_from_the_far_future_of_the_clock_is_refused(peer):
    p = peer
    for sent in (2**63, 2**64 - 1):
        p.handle(raw(P.STATE, 1, 3, 1, sent, 0, 0, 0, 0.0, (0.0,) * 7), p.addr, 10**9, 0.0, -1.0)
    p.handle(raw(P.STATE, 1, 3, 2, P.MAX_NS, 0, 0, 0, 0.0, (0.0,) * 7), p.addr, 0, 0.0, -1.0)
    assert p.counts["out_of_range"] == 2 and p.accepted == 1
    assert p.one_way_block[0] == -P.MAX_NS
    p.one_way_stats()


def test_the_controller_queue_is_bounded_and_counts_what_it_drops(peer):
    p = peer
    for seq in range(1, QUEUE_MAX + 11):
        p.handle(P.encode(P.STATE, 1, 3, seq, seq, seq * 1e-3, (0.0,) * 7), p.addr, 0, 0.0,
                 -1.0)
    assert len(p.queue) == QUEUE_MAX and p.overflow == 10 and p.accepted == QUEUE_MAX + 10


def test_a_malformed_datagram_is_counted_once_not_also_lost(peer):
    """seq 2 arrives with a bad CRC: counted bad_crc, and not lost as well (it arrived)."""
    p = peer
    good = [P.encode(P.STATE, 1, 3, q, q, q * 1e-3, (0.0,) * 7) for q in (1, 2, 3, 4)]
    spoilt = bytearray(good[1])
    spoilt[60] ^= 1
    for d in (good[0], bytes(spoilt), good[3]):       # seq 3 never arrives: lost
        p.handle(d, p.addr, 0, 0.0, -1.0)
    assert p.counts["bad_crc"] == 1 and p.lost == 1 and p.track.lost == 2
    assert np.sum([p.accepted, *(v for k, v in p.counts.items() if k != "lost")]) == 3


class _Torques:
    """The controller's outputs a Peer reads its torques from (Step.get)."""

    def get(self, name):
        return {"c.tau_l": 0.5, "c.tau_r": -0.5}[name]


def test_a_command_that_can_no_longer_arrive_in_time_is_counted_not_sent(peer):
    """Behind the wall clock (docs/hil.md, "Behind the wall clock"): the robot's newest state
    is of tick 10, so the commands for ticks up to 10 come too late (the robot chose its
    command of tick 10 when it sent that state): counted ``dropped``, not sent; the one for
    tick 11 is sent.  The mode is the point's as before (connected: the state was fresh).
    At a point in its window (no *half*) every command is sent: a driver that applies the
    newest command whatever its date (docs/hil.md's loop) still gets them."""
    p, h = peer, 1e-3
    p.spec.torque = ("c.tau_l", "c.tau_r")
    p.handle(P.encode(P.STATE, 1, 3, 1, 1, 10 * h, (0.0,) * 7), p.addr, 0, 0.0, -1.0)
    p.fresh, p.fresh_wall = True, 0.0
    sent = []
    p.send = lambda flags, t, tau, now_ns: sent.append((t, tau))
    for tick in (8, 9, 10, 11, 12):
        tau, mode = p.command(_Torques(), 0.0, 0.0, 0.02, 0.0, None, tick * h, 0.5 * h)
        assert (tau, mode) == ((0.5, -0.5), "connected")
    assert p.dropped == 3 and [t for t, _ in sent] == [11 * h, 12 * h]
    assert p.points[0] == 5
    sent.clear()
    for tick in (8, 9, 10):
        p.command(_Torques(), 0.0, 0.0, 0.02, 0.0, None, tick * h, 0.0)
    assert p.dropped == 3 and [t for t, _ in sent] == [8 * h, 9 * h, 10 * h]



class _Capture:
    """A socket that keeps what is sent to it (a link's datagrams without the network)."""

    def __init__(self):
        self.datagrams = []

    def sendto(self, data, addr):
        self.datagrams.append(bytes(data))


def _link_through_lossy_proxy(peer, robot, behind_from, points=1500):
    """A controller side (*peer*, delay 1 step) and a robot side (*robot*) through a proxy
    losing 1 % of the commands (seed 2, test_netlink's "loss 1 %"), with no sockets and no
    clock: at point k the robot's newest state is of tick k - 1, from point *behind_from* on
    of tick k (the controller behind its deadline).  Returns the proxy's report."""
    p, r, h = peer, robot, 1e-3
    p.spec.torque = ("c.tau_l", "c.tau_r")
    proxy = FaultProxy(("127.0.0.1", 9), to_robot=Faults(loss=0.01), seed=2)
    for s in (proxy.front, proxy.back, proxy.stranger):
        s.close()
    proxy.back, proxy.controller = _Capture(), ("127.0.0.1", 10)
    sock, p.sock = p.sock, _Capture()
    try:
        for k in range(1, points + 1):
            behind = k >= behind_from
            p.handle(P.encode(P.STATE, 1, 3, k, k, (k if behind else k - 1) * h, (0.0,) * 7),
                     p.addr, 0, 0.0, -1.0)
            p.fresh, p.fresh_wall = True, 0.0
            p.command(_Torques(), k * h, 0.0, 0.02, 0.0, None, k * h, 0.5 * h if behind else 0.0)
            for d in p.sock.datagrams:
                proxy._handle("to_robot", d, 0.0)
            p.sock.datagrams.clear()
            for d in proxy.back.datagrams:
                first = r.inbox.handle(d, r.sink, 0.0)
                if first is not None:
                    r._start(first)
            proxy.back.datagrams.clear()
            if r.running:
                r._tick(0.0)
    finally:
        p.sock = sock
    return proxy.report()["to_robot"]


def test_the_robot_counts_lost_exactly_the_commands_lost_not_those_never_sent(peer, robot):
    """The robot counts exactly the commands the proxy lost between the first and the last it
    received; a controller that keeps up for 1,500 points sends enough for this seed's
    proxy to lose some.  Behind its deadline it sends only the commands the robot can still
    use (next test): then few, maybe none lost (test_netlink: "robot lost > 0" failed so)."""
    rep = _link_through_lossy_proxy(peer, robot, behind_from=math.inf)
    report = robot.report()
    window = range(report["seq_first"], report["seq_last"] + 1)
    lost_seqs = [s for s in rep["seqs"].get("loss", []) if s in window]
    assert peer.dropped == 0 and peer.seq == 1500 and rep["datagrams"] == 1500
    assert len(lost_seqs) > 0 and report["faults"]["lost"] == len(lost_seqs)
    assert report["accepted"] + len(lost_seqs) == len(window)


def test_commands_a_late_controller_drops_are_no_gap_for_the_robot(peer, robot):
    """(See the test before.)  Behind from point 100: 1,401 commands dropped, 99 sent with
    sequence numbers 1 .. 99, every one received: no loss counted, none lost by the proxy."""
    rep = _link_through_lossy_proxy(peer, robot, behind_from=100)
    report = robot.report()
    assert peer.dropped == 1401 and peer.seq == 99 and rep["datagrams"] == 99
    assert rep["injected"] == {} and robot.ticks == 1500
    assert (report["seq_first"], report["seq_last"], report["accepted"]) == (1, 99, 99)
    assert report["faults"]["lost"] == 0


# -- authenticated links (docs/hil.md, "Authentication") ------------------------------------
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_a_robot_with_a_key_never_fails_on_a_datagram_and_takes_only_authentic_ones(data):
    """After a nonce exchange: any datagram, HELLOs tagged under the key and commands tagged
    under the session key with every field through its extremes; each counted once, and no
    command taken that does not verify under the session key."""
    from formation_fmu.hil.netlink import auth as A
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.settimeout(5.0)
    r = RobotSide(1, RailPlant(), step_size=1e-3, timeout=1e9, echo=None, torque_limit=5.0,
                  key=KEY)
    try:
        addr = sink.getsockname()
        r.inbox.handle(P.encode(P.COMMAND, 1, 9, 1, 1, 0.0, (0.0, 0.0), flags=P.HELLO, nonce=5,
                                key=KEY), addr, 0.0)
        answer = sink.recv(2048)
        ks = A.session_key(KEY, 1, 9, 5, r.session, P.decode(answer).nonce)
        assert A.verify(ks, answer)
        first = r.inbox.handle(P.encode(P.COMMAND, 1, 9, 2, 2, 0.0, (1.0, 1.0), nonce=5, key=ks),
                               addr, 0.0)
        r.wall0 = 0.0
        r._start(first)
        draws = data.draw(st.lists(st.one_of(
            datagrams(), datagrams(kind=P.COMMAND, robot_id=1, key=KEY),
            datagrams(kind=P.COMMAND, robot_id=1, session=9, nonce=5, key=ks)),
            min_size=1, max_size=40))
        ticks = data.draw(st.lists(st.booleans(), min_size=len(draws), max_size=len(draws)))
        before = r.inbox.accepted
        for i, (d, tick) in enumerate(zip(draws, ticks)):
            r.inbox.handle(d, addr, 0.001 * i)
            if tick and r.running:
                r._tick(0.001 * i)
        authentic = sum(1 for d in draws if len(d) == P.SIZE[P.COMMAND] and A.verify(ks, d))
        assert r.inbox.accepted - before <= authentic
        _check_robot(r)
    finally:
        r.sock.close()
        sink.close()


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.lists(st.one_of(datagrams(), datagrams(kind=P.STATE, robot_id=1, key=KEY),
                          datagrams(kind=P.STATE, robot_id=1, session=3, nonce=99,
                                    key=bytes(32))),           # K_s of (5, 77, 3, 99): below
                min_size=1, max_size=60))
def test_the_controller_side_with_a_key_never_fails_and_takes_only_authentic_ones(peer, data):
    from formation_fmu.hil.netlink import auth as A
    p = peer
    p.nonce, p.key = 77, KEY
    ks = A.session_key(KEY, 1, 5, 77, 3, 99)
    for i, d in enumerate(data):                    # the third kind re-tagged under K_s
        if len(d) == P.SIZE[P.STATE] and A.verify(bytes(32), d):
            d = d[:-16] + P.sign(ks, d[:-16])
        p.handle(d, p.addr, 10**9 + i, 0.001 * i, -1.0)
        if p.accepted:
            assert p.tx_key == ks
    assert p.received == p.accepted + sum(v for k, v in p.counts.items() if k != "lost")
    for m in p.queue:
        _in_range(m)
        assert m.flags & P.AUTH and (m.session, m.nonce) == (3, 99)


# -- the verdict ------------------------------------------------------------------------------
def _summary(points, met=True):
    return {"followers": {"follower1": {"requirement_met": met, "max_rho_error": 4.6,
                                        "max_phi_error": 0.3}},
            "link": {"robots": [{"robot_id": 1, "component": "follower1", "points": points}]}}


@pytest.mark.parametrize("points, met, reasons", [
    ({"connected": 950, "holding": 30, "safe_stop": 20}, True, []),            # 5.0 %: ok
    ({"connected": 949, "holding": 31, "safe_stop": 20}, True, ["5.1% of the points"]),
    ({"connected": 30, "holding": 0, "safe_stop": 970}, False,
     ["97.0% of the points in hold or safe stop", "requirement not met (max |rho_d - rho| 4.6 m"]),
    ({"connected": 1000, "holding": 0, "safe_stop": 0}, None, []),    # ends before t = 12 s
])
def test_the_verdict_names_the_robot_and_why(points, met, reasons):
    from formation_fmu.hil.netlink.verdict import VerdictError, line, verdict
    v = verdict(_summary(points, met))
    assert v["ok"] is (not reasons) and len(v["robots"][0]["reasons"]) == len(reasons)
    text = line(v)
    assert (text is None) is (not reasons)
    for r in reasons:
        assert r in text and text.startswith("verdict failed: robot 1 (follower1): ")
    assert VerdictError("x").exit_code == 3
