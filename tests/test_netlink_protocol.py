"""The robot link's message format (formation_fmu.hil.netlink.protocol): layout, validation, sequence
numbers, addresses; the byte table of docs/hil.md is the one the code uses."""
import hashlib
import hmac
import math
import re
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest

from formation_fmu.hil.netlink import protocol as P
from formation_fmu.hil.netlink.proxy import Faults

DOC = Path(__file__).resolve().parents[1] / "docs" / "hil.md"
STATE = dict(robot_id=3, session=0xDEADBEEF, seq=41, sent_ns=123456789012, t=1.25,
             values=(1.0, -0.5, 0.25, 1.5, -0.125, 0.5, -2.0), echo_seq=17, echo_ns=99, flags=P.TIMEOUT)


def test_state_and_command_round_trip():
    m = P.decode(P.encode(P.STATE, **STATE))
    assert m == P.Message(P.STATE, 3, 0xDEADBEEF, 41, 123456789012, 17, P.TIMEOUT, 99, 1.25,
                          STATE["values"], 0, bytes(16))
    c = P.decode(P.encode(P.COMMAND, 2, 5, 1, 7, 0.001, (0.1, -0.2), flags=P.SAFE_STOP))
    assert (c.kind, c.values, c.flags) == (P.COMMAND, (0.1, -0.2), P.SAFE_STOP)
    assert (P.SIZE[P.STATE], P.SIZE[P.COMMAND]) == (132, 92)
    a = P.decode(P.encode(P.COMMAND, 2, 5, 1, 7, 0.0, (0.1, -0.2), nonce=2**64 - 1, key=bytes(32)))
    assert a.flags == P.AUTH and a.nonce == 2**64 - 1 and a.tag != bytes(16)


def _doc_table():
    """Rows (offset, size, type, field) of the byte table in docs/hil.md."""
    text = DOC.read_text()
    block = text[text.index("<!-- message table -->"):text.index("<!-- end message table -->")]
    rows = []
    for line in block.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 4 and re.fullmatch(r"\d+( \+ 8 x count)?", cells[0]):
            off = int(cells[0]) if cells[0].isdigit() else cells[0]
            rows.append((off, cells[1], cells[2], cells[3].strip("`")))
    return rows


def test_the_documented_byte_table_is_the_layout():
    """A driver written from the table alone gets every field at the right place."""
    rows = _doc_table()
    fmt = {"u8": "B", "u16": "H", "u32": "I", "u64": "Q", "f64": "d", "4 bytes": "4s"}
    head = [r for r in rows if r[3] not in ("values", "crc", "tag")]
    assert "<" + "".join(fmt[r[2]] for r in head) == P.HEADER.format
    offset = 0
    for off, size, _, name in head:
        assert off == offset, name
        offset += int(size)
    assert offset == P.HEADER.size == 56
    names = [r[3] for r in head]
    assert names == ["magic", "version", "kind", "robot_id", "session", "seq", "sent_ns",
                     "echo_seq", "flags", "count", "echo_ns", "t", "nonce"]
    assert [r[:2] + r[3:] for r in rows[len(head):]] == [
        (56, "8 x count", "values"), ("56 + 8 x count", "4", "crc"),
        ("60 + 8 x count", "16", "tag")]
    # the message built from the table's order is what encode writes, untagged and tagged
    body = struct.pack("<4sBBHIIQIHHQdQ7d", b"FMNL", 2, 1, 3, 0xDEADBEEF, 41, 123456789012, 17,
                       P.TIMEOUT, 7, 99, 1.25, 0, *STATE["values"])
    body += struct.pack("<I", zlib.crc32(body))
    assert P.encode(P.STATE, **STATE) == body + bytes(16)
    key = bytes(range(32))
    body = struct.pack("<4sBBHIIQIHHQdQ7d", b"FMNL", 2, 1, 3, 0xDEADBEEF, 41, 123456789012, 17,
                       P.TIMEOUT | P.AUTH, 7, 99, 1.25, 12345, *STATE["values"])
    body += struct.pack("<I", zlib.crc32(body))
    tag = hmac.new(key, body, hashlib.sha256).digest()[:16]
    assert P.encode(P.STATE, **STATE, nonce=12345, key=key) == body + tag


def _corrupt(kind):
    good = P.encode(P.STATE, **STATE)
    b = bytearray(good)
    if kind == "bad_magic":
        b[1] = ord("X")
    elif kind == "bad_version":
        b[4] = 3
    elif kind == "bad_kind":
        b[5] = 9
    elif kind == "bad_crc":
        b[60] ^= 0x10
    elif kind == "count":
        struct.pack_into("<H", b, 30, 4)
        b[-20:-16] = struct.pack("<I", zlib.crc32(bytes(b[:-20])))
    elif kind == "tag_without_auth":
        b[-1] = 1
    return bytes(b)


def _nan_state():
    return P.encode(P.STATE, **{**STATE, "values": (1.0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)},
                    check=False)


@pytest.mark.parametrize("data, fault", [
    (b"", "truncated"), (b"FMN", "truncated"), (b"FMNL\x01", "truncated"),
    (P.encode(P.STATE, **STATE)[:131], "truncated"), (P.encode(P.STATE, **STATE)[:48], "truncated"),
    (P.encode(P.STATE, **STATE)[:108], "truncated"),          # a version-1 state's length
    (P.encode(P.STATE, **STATE) + b"\0", "oversized"), (b"x" * 2048, "bad_magic"),
    (_corrupt("bad_magic"), "bad_magic"), (_corrupt("bad_version"), "bad_version"),
    (_corrupt("bad_kind"), "bad_kind"), (_corrupt("count"), "bad_kind"),
    (_corrupt("bad_crc"), "bad_crc"), (_nan_state(), "non_finite"),
    (_corrupt("tag_without_auth"), "out_of_range"),
    (P.encode(P.COMMAND, 1, 1, 1, 0, math.inf, (0.0, 0.0), check=False), "non_finite"),
])
def test_every_bad_datagram_is_one_named_fault(data, fault):
    with pytest.raises(P.ProtocolError) as info:
        P.decode(data)
    assert info.value.fault == fault and fault in P.DECODE_FAULTS


def test_the_old_version_is_refused_naming_both_versions():
    """A version-1 datagram (formation-fmu before the authentication): bad_version, the message
    naming version 1 and version 2."""
    v1 = struct.pack("<4sBBHIIQIHHQd2d", b"FMNL", 1, 2, 1, 5, 1, 7, 0, 1, 2, 0, 0.0, 0.0, 0.0)
    v1 += struct.pack("<I", zlib.crc32(v1))
    with pytest.raises(P.ProtocolError) as info:
        P.decode(v1)
    assert info.value.fault == "bad_version"
    assert "message version 1, this side speaks version 2" in str(info.value)


@pytest.mark.parametrize("kw", [dict(robot_id=70000), dict(seq=-1), dict(values=(1.0,))])
def test_encode_refuses_values_out_of_range(kw):
    with pytest.raises((struct.error, ValueError)):
        P.encode(P.STATE, **{**STATE, **kw})


@pytest.mark.parametrize("arrivals, verdicts, lost", [
    ([(1, 1), (1, 2), (1, 3)], ["new"] * 3, 0),
    ([(1, 1), (1, 3), (1, 2)], ["new", "new", "out_of_order"], 0),
    ([(1, 5), (1, 5), (1, 4), (1, 4)], ["new", "duplicate", "out_of_order", "duplicate"], 0),
    ([(1, 1), (1, 10)], ["new", "new"], 8),
    ([(1, 1), (1, 200), (1, 100)], ["new", "new", "out_of_order"], 197),
    ([(1, 1), (1, 4), (2, 1), (2, 2)], ["new", "new", "new", "new"], 2),   # a restart
])
def test_sequence_numbers(arrivals, verdicts, lost):
    s = P.SeqTracker()
    assert [s.classify(sess, q) for sess, q in arrivals] == verdicts
    assert s.lost == lost


@pytest.mark.parametrize("text, expected", [
    ("udp://127.0.0.1:47001", ("127.0.0.1", 47001, None)),
    ("127.0.0.1:5", ("127.0.0.1", 5, None)),
    ("udp://127.0.0.1:47002#follower2", ("127.0.0.1", 47002, "follower2")),
])
def test_addresses(text, expected):
    assert P.parse_address(text) == expected


@pytest.mark.parametrize("text", ["tcp://127.0.0.1:1", "udp://127.0.0.1", "udp://:5",
                                  "udp://127.0.0.1:99999", "udp://127.0.0.1:5/x"])
def test_bad_addresses_name_the_text(text):
    with pytest.raises(ValueError, match=re.escape(repr(text))):
        P.parse_address(text)


@pytest.mark.parametrize("host, loop", [("127.0.0.1", True), ("127.3.2.1", True),
                                        ("localhost", True), ("::1", True),
                                        ("10.0.0.2", False), ("0.0.0.0", False)])
def test_loopback(host, loop):
    assert P.is_loopback(host) is loop


@pytest.mark.parametrize("text, message", [
    ("loss=2", "probability"), ("loss=0.6,duplicate=0.6", "add up"), ("lose=0.1", "NAME"),
    ("loss=x", "not a number"), ("burst_every=10,burst_len=10", "burst_len"),
])
def test_proxy_fault_specs_are_checked(text, message):
    with pytest.raises(ValueError, match=message):
        Faults.parse(text)


# -- the emulated networks (formation hil proxy --profile) -----------------------------------
def _through(name, n=20000):
    """Datagrams at 1 kHz through a proxy of profile *name* towards the robot, no sockets
    used: ``(delays [s] of those forwarded, share lost, the faults noted)``."""
    from formation_fmu.hil.netlink.proxy import FaultProxy, profile
    faults, silent = profile(name)
    proxy = FaultProxy(("127.0.0.1", 9), to_robot=faults, silent=silent, seed=7)
    proxy.controller = ("127.0.0.1", 10)
    try:
        proxy.t_first = 0.0
        for k in range(n):
            data = P.encode(P.COMMAND, 1, 5, k + 1, 1, k * 1e-3, (0.0, 0.0))
            proxy._handle("to_robot", data, k * 1e-3)
        out = sorted(proxy.queue)
        seqs = [struct.unpack_from("<I", d, 12)[0] for _, _, _, d, _ in out]
        delays = [when - (q - 1) * 1e-3 for (when, *_), q in zip(out, seqs)]
        return delays, seqs, 1 - len(out) / n, proxy.dirs["to_robot"].injected
    finally:
        proxy.close()


@pytest.mark.parametrize("name, latency, jitter, lost", [
    ("wired", 0.0002, 0.00005, (0.0, 0.0)), ("wifi", 0.003, 0.002, (0.005, 0.015)),
    ("bad-wifi", 0.010, 0.005, (0.045, 0.085))])     # 5 % in bursts and 1 % outage
def test_each_profile_delivers_its_latency_loss_and_order(name, latency, jitter, lost):
    delays, seqs, share, injected = _through(name)
    d = np.array(delays)
    assert abs(d.mean() - latency) < 0.25 * latency + 0.3 * jitter, (d.mean(), latency)
    assert 0.4 * jitter < d.std() < 1.6 * jitter + 1e-5, (d.std(), jitter)
    assert d.min() >= 0.0
    assert lost[0] <= share <= lost[1], share
    reordered = sum(1 for a, b in zip(seqs, seqs[1:]) if b < a)
    assert reordered <= len(injected.get("reorder", [])), reordered   # only those held back
    if name == "bad-wifi":                     # bursts, not single losses; the outage
        burst = sorted(injected["burst"])
        runs = 1 + sum(1 for a, b in zip(burst, burst[1:]) if b != a + 1)
        assert len(burst) / runs > 4, len(burst) / runs
        assert len(injected["silent"]) == 200    # 5.0 .. 5.2 s at 1 kHz


def test_profiles_are_checked():
    from formation_fmu.hil.netlink.proxy import profile
    with pytest.raises(ValueError, match="one of wired, wifi, bad-wifi"):
        profile("lte")
    with pytest.raises(ValueError, match="latency"):
        Faults.parse("latency=-1")
    with pytest.raises(ValueError, match="normal or lognormal"):
        Faults.parse("distribution=pareto")
    assert profile("wifi", "loss=0.2")[0].loss == 0.2
