"""The robot link's message: a fixed-layout, versioned UDP datagram (docs/hil.md, "The message").

Two kinds of message cross the link, one per datagram, every field little-endian:

==========  =====  =====  ============  =================================================
offset      size   type   field         meaning
==========  =====  =====  ============  =================================================
0           4      bytes  magic         ``b"FMNL"``
4           1      u8     version       :data:`VERSION` (1)
5           1      u8     kind          1 state (robot -> controller), 2 command (controller -> robot)
6           2      u16    robot_id      the robot (1 .. 65535)
8           4      u32    session       sender's session: random, fixed for one sender process
12          4      u32    seq           1, 2, ... per sender and session
16          8      u64    sent_ns       sender's clock (CLOCK_MONOTONIC) at sending [ns]
24          4      u32    echo_seq      seq of the newest message used from the peer (0: none)
28          2      u16    flags         see :data:`FLAGS`
30          2      u16    count         number of values: 7 (state), 2 (command)
32          8      u64    echo_ns       that message's ``sent_ns``, as received [ns]
40          8      f64    t             simulation time the values refer to [s]
48          8 x n  f64    values        state: x [m], y [m], theta [rad], v [m/s], omega [rad/s],
                                        v_dot [m/s2], omega_dot [rad/s2];
                                        command: tau_l [N.m], tau_r [N.m]
48 + 8n     4      u32    crc           CRC-32 (zlib, IEEE 802.3) of bytes 0 .. 47 + 8n
==========  =====  =====  ============  =================================================

A state is 108 bytes, a command 68.  :func:`decode` checks, in this order:
length >= 4 and magic, version, kind and count, exact length, CRC, finite
values; each failure is a :class:`ProtocolError` whose ``fault`` names the
class counted by both sides (:data:`DECODE_FAULTS`).

Examples
--------
>>> m = encode(COMMAND, robot_id=1, session=7, seq=1, sent_ns=5, t=0.0, values=(0.5, -0.5))
>>> len(m), decode(m).values
(68, (0.5, -0.5))
>>> decode(m[:40])
Traceback (most recent call last):
...
formation_fmu.hil.netlink.protocol.ProtocolError: truncated: 40 bytes, a command is 68
"""
import math
import struct
import zlib
from typing import NamedTuple, Tuple

from ...errors import InputError

MAGIC = b"FMNL"
VERSION = 1
STATE, COMMAND = 1, 2
#: Values of each kind, in message order, with their units.
VALUES = {STATE: (("x", "m"), ("y", "m"), ("theta", "rad"), ("v", "m/s"), ("omega", "rad/s"),
                  ("v_dot", "m/s2"), ("omega_dot", "rad/s2")),
          COMMAND: (("tau_l", "N.m"), ("tau_r", "N.m"))}
KIND_NAMES = {STATE: "state", COMMAND: "command"}

#: Flag bits.  Command: HELLO asks the robot for its state without starting it,
#: SAFE_STOP marks the zero torque of the controller's safe stop, END ends the
#: run (the robot applies zero torque).  State: TIMEOUT says the robot applies
#: zero torque because no command arrived within its own timeout.
HELLO, SAFE_STOP, END, TIMEOUT = 1, 2, 4, 8
FLAGS = {"hello": HELLO, "safe_stop": SAFE_STOP, "end": END, "timeout": TIMEOUT}

HEADER = struct.Struct("<4sBBHIIQIHHQd")
CRC = struct.Struct("<I")
_BODY = {k: struct.Struct(HEADER.format + "%dd" % len(v)) for k, v in VALUES.items()}
#: Datagram size of each kind [bytes].
SIZE = {k: s.size + CRC.size for k, s in _BODY.items()}
#: Receive buffer: larger than any valid message, so an oversized one is seen as such.
MAX_DATAGRAM = 2048
#: Fault classes found by :func:`decode`.
DECODE_FAULTS = ("truncated", "oversized", "bad_magic", "bad_version", "bad_kind", "bad_crc",
                 "non_finite")


class ProtocolError(InputError, ValueError):
    """A datagram that is not a valid message; ``fault`` is one of :data:`DECODE_FAULTS`."""

    def __init__(self, fault, text):
        self.fault = fault
        super().__init__(f"{fault}: {text}")


class Message(NamedTuple):
    """A decoded message (field meanings: the table in the module documentation)."""
    kind: int
    robot_id: int
    session: int
    seq: int
    sent_ns: int
    echo_seq: int
    flags: int
    echo_ns: int
    t: float
    values: Tuple[float, ...]


def encode(kind, robot_id, session, seq, sent_ns, t, values, echo_seq=0, echo_ns=0, flags=0):
    """One datagram of *kind* (:data:`STATE` or :data:`COMMAND`), CRC appended.

    Raises
    ------
    struct.error
        a field out of its range (e.g. ``robot_id`` > 65535, a negative ``seq``).
    ValueError
        the wrong number of values for *kind*.
    """
    body = _BODY[kind]
    if len(values) != len(VALUES[kind]):
        raise ValueError(f"a {KIND_NAMES[kind]} carries {len(VALUES[kind])} values, "
                         f"got {len(values)}")
    buf = bytearray(SIZE[kind])
    body.pack_into(buf, 0, MAGIC, VERSION, kind, robot_id, session, seq, sent_ns, echo_seq,
                   flags, len(values), echo_ns, t, *values)
    CRC.pack_into(buf, body.size, zlib.crc32(memoryview(buf)[:body.size]))
    return bytes(buf)


def decode(data):
    """The :class:`Message` in *data* (bytes-like), or :class:`ProtocolError` naming the fault."""
    n = len(data)
    if n < 4:
        raise ProtocolError("truncated", f"{n} bytes, shorter than the magic number")
    if bytes(data[:4]) != MAGIC:
        raise ProtocolError("bad_magic", f"magic {bytes(data[:4])!r}, expected {MAGIC!r}")
    if n < 6:
        raise ProtocolError("truncated", f"{n} bytes, shorter than the header")
    if data[4] != VERSION:
        raise ProtocolError("bad_version", f"version {data[4]}, this side speaks {VERSION}")
    kind = data[5]
    if kind not in _BODY:
        raise ProtocolError("bad_kind", f"kind {kind} unknown (1 state, 2 command)")
    size = SIZE[kind]
    if n < size:
        raise ProtocolError("truncated", f"{n} bytes, a {KIND_NAMES[kind]} is {size}")
    if n > size:
        raise ProtocolError("oversized", f"{n} bytes, a {KIND_NAMES[kind]} is {size}")
    body = _BODY[kind]
    fields = body.unpack_from(data)
    (crc,) = CRC.unpack_from(data, body.size)
    if zlib.crc32(memoryview(data)[:body.size]) != crc:
        raise ProtocolError("bad_crc", f"CRC-32 {crc:#010x} does not match the content")
    if fields[9] != len(VALUES[kind]):
        raise ProtocolError("bad_kind", f"count {fields[9]} for a {KIND_NAMES[kind]} "
                            f"(expected {len(VALUES[kind])})")
    values = fields[12:]
    if not all(map(math.isfinite, values)) or not math.isfinite(fields[11]):
        raise ProtocolError("non_finite", f"t = {fields[11]!r}, values {values!r}")
    return Message(kind, fields[3], fields[4], fields[5], fields[6], fields[7], fields[8],
                   fields[10], fields[11], values)


def parse_address(text, what="address"):
    """``udp://HOST:PORT`` (or ``HOST:PORT``) -> ``(host, port)``; ValueError naming *text*."""
    from urllib.parse import urlsplit
    raw = text if "://" in text else "udp://" + text
    try:
        u = urlsplit(raw)
        port = u.port
    except ValueError as exc:
        raise ValueError(f"{what} {text!r}: {exc}") from None
    if u.scheme != "udp" or not u.hostname or port is None or u.path not in ("", "/") \
            or u.query:
        raise ValueError(f"{what} {text!r}: expected udp://HOST:PORT (e.g. udp://127.0.0.1:47001)")
    return u.hostname, port, u.fragment or None


def is_loopback(host):
    """True for 127.0.0.0/8, ::1 and 'localhost'."""
    import ipaddress
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class SeqTracker:
    """Sequence numbers of one peer: duplicates, out-of-order arrivals and losses.

    A message is *new* when its seq is above every seq seen; an older seq seen
    before is a *duplicate* (the last 64 are remembered), any other older one is
    *out of order*.  Only new messages may be used.  ``lost`` counts the seq
    numbers between the first and the newest that never arrived (in any form);
    a new session (the peer restarted) starts over and keeps the losses so far.

    Examples
    --------
    >>> s = SeqTracker()
    >>> [s.classify(1, q) for q in (1, 2, 4, 4, 3, 7)]
    ['new', 'new', 'new', 'duplicate', 'out_of_order', 'new']
    >>> s.lost
    2
    """

    WINDOW = 64

    def __init__(self):
        self.session = None
        self.first = self.last = 0
        self.mask = 0
        self.distinct = 0
        self._lost_before = 0

    def classify(self, session, seq):
        """``"new"``, ``"duplicate"`` or ``"out_of_order"`` for *seq* of *session*; records it."""
        if session != self.session:
            self._lost_before = self.lost
            self.session, self.first, self.last, self.mask, self.distinct = session, seq, seq, 1, 1
            return "new"
        if seq > self.last:
            self.mask = ((self.mask << (seq - self.last)) | 1) & ((1 << self.WINDOW) - 1)
            self.last = seq
            self.distinct += 1
            return "new"
        back = self.last - seq
        if back < self.WINDOW:
            if self.mask >> back & 1:
                return "duplicate"
            self.mask |= 1 << back
        if seq >= self.first:
            self.distinct += 1
        return "out_of_order"

    @property
    def lost(self):
        """Seq numbers never seen, up to the newest (over every session)."""
        here = (self.last - self.first + 1 - self.distinct) if self.session is not None else 0
        return self._lost_before + here
