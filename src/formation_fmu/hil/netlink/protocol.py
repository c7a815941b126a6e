"""The robot link's message: a fixed-layout, versioned UDP datagram (docs/hil.md, "The message").

Two kinds of message cross the link, one per datagram, every field little-endian:

==========  =====  =====  ============  =================================================
offset      size   type   field         meaning
==========  =====  =====  ============  =================================================
0           4      bytes  magic         ``b"FMNL"``
4           1      u8     version       :data:`VERSION` (2; 1 had no nonce and no tag)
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
48          8      u64    nonce         the sender's nonce of the session (:mod:`.auth`)
56          8 x n  f64    values        state: x [m], y [m], theta [rad], v [m/s], omega [rad/s],
                                        v_dot [m/s2], omega_dot [rad/s2];
                                        command: tau_l [N.m], tau_r [N.m]
56 + 8n     4      u32    crc           CRC-32 (zlib, IEEE 802.3) of bytes 0 .. 55 + 8n
60 + 8n     16     bytes  tag           flag AUTH: HMAC-SHA256 of bytes 0 .. 59 + 8n, its first
                                        16 bytes (:mod:`.auth`); else 16 zero bytes
==========  =====  =====  ============  =================================================

A state is 132 bytes, a command 92.  :func:`decode` checks, in this order:
length >= 4 and magic, version, kind and count, exact length, CRC, finite
values, then every field's range (:data:`RANGES`: ``robot_id``, ``session`` and
``seq`` not 0, ``sent_ns`` and ``echo_ns`` below 2**63, only the kind's flag bits,
``|t|`` and every ``|value|`` at most 1e9, a tag of zeros without AUTH); each failure is a :class:`ProtocolError`
whose ``fault`` names the class counted by both sides (:data:`DECODE_FAULTS`).  A message
that decodes has every field in range: a receiver may subtract two clocks (ns) in a
signed 64-bit integer, and no value is beyond 1e9.  :func:`encode` refuses what
:func:`decode` would (ValueError), so whatever one side sends the other can take.

Examples
--------
>>> m = encode(COMMAND, robot_id=1, session=7, seq=1, sent_ns=5, t=0.0, values=(0.5, -0.5))
>>> len(m), decode(m).values
(92, (0.5, -0.5))
>>> decode(m[:40])
Traceback (most recent call last):
...
formation_fmu.hil.netlink.protocol.ProtocolError: truncated: 40 bytes, a command is 92
"""
import math
import struct
import zlib
from typing import NamedTuple, Tuple

from ...errors import InputError

MAGIC = b"FMNL"
VERSION = 2
STATE, COMMAND = 1, 2
#: Values of each kind, in message order, with their units.
VALUES = {STATE: (("x", "m"), ("y", "m"), ("theta", "rad"), ("v", "m/s"), ("omega", "rad/s"),
                  ("v_dot", "m/s2"), ("omega_dot", "rad/s2")),
          COMMAND: (("tau_l", "N.m"), ("tau_r", "N.m"))}
KIND_NAMES = {STATE: "state", COMMAND: "command"}

#: Flag bits.  Command: HELLO asks the robot for its state without starting it,
#: SAFE_STOP marks the zero torque of the controller's safe stop, END ends the
#: run (the robot applies zero torque).  State: TIMEOUT says the robot applies
#: zero torque because no command arrived within its own timeout.  Both: AUTH says
#: the datagram carries a tag (:mod:`.auth`).
HELLO, SAFE_STOP, END, TIMEOUT, AUTH = 1, 2, 4, 8, 16
FLAGS = {"hello": HELLO, "safe_stop": SAFE_STOP, "end": END, "timeout": TIMEOUT, "auth": AUTH}
#: The flag bits each kind may carry (a state flags END once the robot took the END).
KIND_FLAGS = {STATE: TIMEOUT | END | AUTH, COMMAND: HELLO | SAFE_STOP | END | AUTH}
#: [bytes] the tag at the end of every datagram (zeros without AUTH).
TAG_SIZE = 16
_NO_TAG = bytes(TAG_SIZE)
#: The largest clock value [ns] of ``sent_ns`` and ``echo_ns``: a signed 64-bit integer's,
#: so a difference of two fits in one (CLOCK_MONOTONIC reaches it after 292 years).
MAX_NS = (1 << 63) - 1
#: The largest ``|t|`` [s] and ``|value|`` (SI units) a message may carry.
MAX_VALUE = 1e9
#: [N.m] the largest torque a robot applies (``formation hil robot --torque-limit``,
#: :class:`.robot.RobotSide`): over 4 times the largest torque of the paper's run (1.16 N.m);
#: a command's torque beyond it is applied clamped to it (docs/hil.md).
TORQUE_LIMIT = 5.0
#: Every integer and float field's range as :func:`decode` checks it (docs/hil.md).
RANGES = {"robot_id": (1, 65535), "session": (1, 2**32 - 1), "seq": (1, 2**32 - 1),
          "sent_ns": (0, MAX_NS), "echo_seq": (0, 2**32 - 1), "echo_ns": (0, MAX_NS),
          "t": (-MAX_VALUE, MAX_VALUE), "nonce": (0, 2**64 - 1),
          "values": (-MAX_VALUE, MAX_VALUE)}

HEADER = struct.Struct("<4sBBHIIQIHHQdQ")
CRC = struct.Struct("<I")
_BODY = {k: struct.Struct(HEADER.format + "%dd" % len(v)) for k, v in VALUES.items()}
#: Datagram size of each kind [bytes].
SIZE = {k: s.size + CRC.size + TAG_SIZE for k, s in _BODY.items()}
#: Receive buffer: larger than any valid message, so an oversized one is seen as such.
MAX_DATAGRAM = 2048
#: Fault classes found by :func:`decode`.
DECODE_FAULTS = ("truncated", "oversized", "bad_magic", "bad_version", "bad_kind", "bad_crc",
                 "non_finite", "out_of_range")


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
    nonce: int = 0
    tag: bytes = _NO_TAG


def encode(kind, robot_id, session, seq, sent_ns, t, values, echo_seq=0, echo_ns=0, flags=0,
           check=True, nonce=0, key=None, tag=None):
    """One datagram of *kind* (:data:`STATE` or :data:`COMMAND`), CRC and tag appended (*check*
    False: without the range checks, for a test's or a fuzzer's bad message).

    With *key* (bytes) the flag AUTH is set and the tag is :func:`sign` under it; *tag*
    (16 bytes) writes that tag as it is (a test's forgery); else the tag is zeros.

    Raises
    ------
    struct.error
        a field beyond its type (e.g. ``robot_id`` > 65535, a negative ``seq``).
    ValueError
        the wrong number of values for *kind*; a field out of its range (:data:`RANGES`),
        a flag the kind does not have, a value not finite; AUTH without a key or tag.
    """
    body = _BODY[kind]
    if len(values) != len(VALUES[kind]):
        raise ValueError(f"a {KIND_NAMES[kind]} carries {len(VALUES[kind])} values, "
                         f"got {len(values)}")
    if key is not None:
        flags |= AUTH
    elif check and flags & AUTH and tag is None:
        raise ValueError(f"{KIND_NAMES[kind]}: flag AUTH without a key")
    bad = check and _out_of_range(kind, robot_id, session, seq, sent_ns, echo_seq, flags,
                                  echo_ns, t, values)
    if bad:
        raise ValueError(f"{KIND_NAMES[kind]}: {bad}")
    buf = bytearray(SIZE[kind])
    body.pack_into(buf, 0, MAGIC, VERSION, kind, robot_id, session, seq, sent_ns, echo_seq,
                   flags, len(values), echo_ns, t, nonce, *values)
    end = body.size + CRC.size
    CRC.pack_into(buf, body.size, zlib.crc32(memoryview(buf)[:body.size]))
    if key is not None:
        buf[end:] = sign(key, memoryview(buf)[:end])
    elif tag is not None:
        buf[end:] = tag
    return bytes(buf)


def sign(key, data):
    """The tag of *data* (bytes-like: a datagram up to its tag) under *key*: the first
    :data:`TAG_SIZE` bytes of HMAC-SHA256 (:mod:`.auth`)."""
    return _hmac_digest(key, data, "sha256")[:TAG_SIZE]


def _hmac_digest(key, data, digest):
    """:func:`hmac.digest`, imported at the first tag and then called directly (this name is
    rebound to it): ``hmac`` loads OpenSSL, about 10 ms of a process that only parses
    ``formation``'s options (:data:`TORQUE_LIMIT` is read from here) and never signs."""
    global _hmac_digest
    from hmac import digest as _hmac_digest
    return _hmac_digest(key, data, digest)


def decode(data):
    """The :class:`Message` in *data* (bytes-like), or :class:`ProtocolError` naming the fault.
    The tag is not checked here (that needs the key: :func:`.auth.verify`)."""
    n = len(data)
    if n < 4:
        raise ProtocolError("truncated", f"{n} bytes, shorter than the magic number")
    if bytes(data[:4]) != MAGIC:
        raise ProtocolError("bad_magic", f"magic {bytes(data[:4])!r}, expected {MAGIC!r}")
    if n < 6:
        raise ProtocolError("truncated", f"{n} bytes, shorter than the header")
    if data[4] != VERSION:
        raise ProtocolError("bad_version", f"message version {data[4]}, this side speaks "
                            f"version {VERSION}" + (" (version 1: no authentication; update "
                                                    "that side)" if data[4] == 1 else ""))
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
    values = fields[13:]
    if not all(map(math.isfinite, values)) or not math.isfinite(fields[11]):
        raise ProtocolError("non_finite", f"t = {fields[11]!r}, values {values!r}")
    tag = bytes(data[size - TAG_SIZE:])
    if not (fields[3] and fields[4] and fields[5] and (fields[6] | fields[10]) <= MAX_NS
            and not fields[8] & ~KIND_FLAGS[kind] and abs(fields[11]) <= MAX_VALUE
            and max(map(abs, values)) <= MAX_VALUE             # in one test when all is well
            and (fields[8] & AUTH or tag == _NO_TAG)):
        raise ProtocolError("out_of_range", _out_of_range(
            kind, fields[3], fields[4], fields[5], fields[6], fields[7], fields[8], fields[10],
            fields[11], values) or "a tag without the flag AUTH (16 zero bytes expected)")
    return Message(kind, fields[3], fields[4], fields[5], fields[6], fields[7], fields[8],
                   fields[10], fields[11], values, fields[12], tag)


def clip(values):
    """*values* within +-:data:`MAX_VALUE` (NaN as 0.0): what a sender sends of a value a
    message cannot carry (a diverged plant, a controller's torque beyond 1e9 N.m that the
    robot clamps anyway).  The same tuple when every value is in range (the common case).

    >>> clip((1.0, -2e9, float("nan")))
    (1.0, -1000000000.0, 0.0)
    """
    if max(map(abs, values)) <= MAX_VALUE and all(map(math.isfinite, values)):
        return values
    return tuple(0.0 if v != v else math.copysign(min(abs(v), MAX_VALUE), v) for v in values)


def _out_of_range(kind, robot_id, session, seq, sent_ns, echo_seq, flags, echo_ns, t, values):
    """What is out of range (:data:`RANGES`, :data:`KIND_FLAGS`), or None; finite values."""
    if robot_id and session and seq and (sent_ns | echo_ns) <= MAX_NS \
            and not flags & ~KIND_FLAGS[kind] and abs(t) <= MAX_VALUE \
            and max(map(abs, values)) <= MAX_VALUE and all(map(math.isfinite, values)):
        return None
    if not all(map(math.isfinite, values)) or not math.isfinite(t):
        return f"t = {t!r}, values {values!r}: not finite"
    if not robot_id or not session or not seq:
        name = "robot_id" if not robot_id else "session" if not session else "seq"
        return f"{name} 0 (reserved: 1 .. {RANGES[name][1]})"
    if not (0 <= sent_ns <= MAX_NS and 0 <= echo_ns <= MAX_NS):
        return f"sent_ns {sent_ns}, echo_ns {echo_ns}: a clock in 0 .. 2**63 - 1 ns"
    if flags & ~KIND_FLAGS[kind]:
        return f"flags {flags:#06x}: a {KIND_NAMES[kind]} has only {KIND_FLAGS[kind]:#06x}"
    return f"t = {t!r} or a value of {values!r} beyond +-{MAX_VALUE:g}"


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
            jump = seq - self.last       # a jump of 2**32 shifts nothing 4e9 bits (500 MB)
            self.mask = ((self.mask << jump) | 1) & ((1 << self.WINDOW) - 1) \
                if jump < self.WINDOW else 1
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
