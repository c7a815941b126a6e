"""A UDP proxy between the controller side and one robot that injects faults.

The controller is pointed at the proxy (``--robots udp://127.0.0.1:PROXY``),
the proxy forwards to the robot and back.  Each direction has its own
:class:`Faults`; for every datagram one uniform draw of a seeded generator picks
at most one fault (probabilities add up, in the order of :data:`KINDS`), so a
run with a given seed and the same packet sequence injects the same faults.
Besides the random ones: bursts (``burst_every`` N datagrams, the first
``burst_len`` of each N dropped) and silent windows (every datagram in both
directions dropped from ``a`` to ``b`` seconds after the controller's first
command that is not a HELLO, i.e. after the run started: a silent peer that
comes back).

What each fault does to a datagram (and what the receiver should count):

==============  ===================================================  ==================
fault           the datagram                                         receiver counts
==============  ===================================================  ==================
loss, burst,    dropped                                              lost
silent
duplicate       sent twice                                           duplicate
reorder         held until the next one has been forwarded           out_of_order
late            delayed by ``late_delay`` s, order kept among late   stale or
                ones                                                 out_of_order
truncate        cut to 1 .. size-1 bytes                             truncated
oversize        1 .. 64 random bytes appended                        oversized
bad_version     version byte + 1                                     bad_version
bad_magic       first byte changed                                   bad_magic
garbage         replaced by 4 .. 200 random bytes (not the magic)    bad_magic
corrupt         one byte of the values changed                       bad_crc
foreign_id      robot id + 1, CRC recomputed                         foreign_id
stranger        also sent from another socket                        foreign_source
==============  ===================================================  ==================

The report lists, per direction and fault, how many datagrams and their
sequence numbers (bytes 12..15 of the original).
"""
import heapq
import math
import random
import select
import struct
import time
import zlib
from dataclasses import dataclass, field, fields

from . import protocol as P
from .timing import udp_socket

KINDS = ("loss", "duplicate", "reorder", "late", "truncate", "oversize", "bad_version",
         "bad_magic", "garbage", "corrupt", "foreign_id", "stranger")
_SEQ = struct.Struct("<I")


@dataclass
class Faults:
    """Fault probabilities (per datagram) of one direction, and bursts."""
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    late: float = 0.0
    truncate: float = 0.0
    oversize: float = 0.0
    bad_version: float = 0.0
    bad_magic: float = 0.0
    garbage: float = 0.0
    corrupt: float = 0.0
    foreign_id: float = 0.0
    stranger: float = 0.0
    late_delay: float = 0.02
    burst_every: int = 0
    burst_len: int = 0
    #: A network's one-way latency [s]: each datagram delayed by a draw of mean *latency*
    #: and standard deviation *jitter* (normal, cut at 0; ``lognormal`` with those moments),
    #: successive draws correlated by *correlation* (an AR(1) process: a queue fills and
    #: drains over many datagrams), the order kept (a datagram never passes the one before
    #: it: ``reorder`` does that).
    latency: float = 0.0
    jitter: float = 0.0
    distribution: str = "normal"
    correlation: float = 0.99
    #: Loss in bursts (Gilbert-Elliott): each datagram starts a burst with probability
    #: *burst_p*; a burst loses every datagram and ends after each with 1 / *burst_mean*.
    burst_p: float = 0.0
    burst_mean: float = 1.0

    def __post_init__(self):
        total = 0.0
        for k in KINDS:
            v = getattr(self, k)
            if not (0.0 <= v <= 1.0):
                raise ValueError(f"fault {k} = {v!r}: a probability in 0 .. 1")
            total += v
        if total > 1.0 + 1e-12:
            raise ValueError(f"fault probabilities add up to {total:g} > 1")
        if not (self.late_delay >= 0 and math.isfinite(self.late_delay)):
            raise ValueError(f"late_delay = {self.late_delay!r}: seconds >= 0")
        for name in ("latency", "jitter"):
            v = getattr(self, name)
            if not (0 <= v <= 10 and math.isfinite(v)):
                raise ValueError(f"{name} = {v!r}: seconds in 0 .. 10")
        if not 0 <= self.correlation < 1:
            raise ValueError(f"correlation = {self.correlation!r}: in 0 .. 1 (1 excluded)")
        if self.distribution not in ("normal", "lognormal"):
            raise ValueError(f"distribution = {self.distribution!r}: normal or lognormal")
        if not 0 <= self.burst_p <= 1 or not 1 <= self.burst_mean <= 1e6:
            raise ValueError(f"burst_p = {self.burst_p!r} (0 .. 1), burst_mean = "
                             f"{self.burst_mean!r} (1 .. 1e6 datagrams)")
        if self.burst_every < 0 or self.burst_len < 0 or (
                self.burst_len and self.burst_len >= self.burst_every):
            raise ValueError(f"burst {self.burst_len} of every {self.burst_every}: need "
                             "0 <= burst_len < burst_every")

    @classmethod
    def parse(cls, text):
        """``"loss=0.01,duplicate=0.02,burst_every=500,burst_len=20"`` -> Faults."""
        kw = {}
        names = {f.name: f.type for f in fields(cls)}
        for item in filter(None, (s.strip() for s in (text or "").split(","))):
            k, eq, v = item.partition("=")
            if not eq or k not in names:
                raise ValueError(f"fault {item!r}: expected NAME=VALUE with NAME one of "
                                 f"{', '.join(names)}")
            try:
                kw[k] = v if names[k] in (str, "str") else \
                    int(v) if names[k] in (int, "int") else float(v)
            except ValueError:
                raise ValueError(f"fault {item!r}: {v!r} is not a number") from None
        return cls(**kw)


#: Named networks (``formation hil proxy --profile``), each direction alike; *silent*: the
#: outages [s] after the run's first command.  docs/hil.md, "Emulated networks".
PROFILES = {
    "wired": {"faults": {"latency": 0.0002, "jitter": 0.00005}, "silent": []},
    "wifi": {"faults": {"latency": 0.003, "jitter": 0.002, "loss": 0.01, "reorder": 0.001},
             "silent": []},
    "bad-wifi": {"faults": {"latency": 0.010, "jitter": 0.005, "burst_p": 0.0053,
                            "burst_mean": 10.0},      # 5 % lost, in bursts of 10 on average
                 "silent": [(5.0, 5.2)]},             # and a 200 ms outage
}


def profile(name, extra=""):
    """``(Faults, silent windows)`` of profile *name* (:data:`PROFILES`) with the faults of
    *extra* (``"loss=0.1,..."``) added or overriding; ValueError naming an unknown one."""
    if name not in PROFILES:
        raise ValueError(f"--profile {name!r}: one of {', '.join(PROFILES)}")
    base = PROFILES[name]
    kw = dict(base["faults"])
    kw.update({k: getattr(Faults.parse(extra), k) for k in
               (item.partition("=")[0].strip() for item in extra.split(",") if item.strip())})
    return Faults(**kw), list(base["silent"])


def _draw(f, z):
    """The latency [s] of *f* at the standard normal *z*: normal cut at 0, or lognormal of the
    same mean and deviation."""
    if f.distribution == "lognormal" and f.latency > 0:
        s2 = math.log(1.0 + (f.jitter / f.latency) ** 2)
        return math.exp(math.log(f.latency) - s2 / 2 + math.sqrt(s2) * z)
    return max(0.0, f.latency + f.jitter * z)


@dataclass
class _Direction:
    faults: Faults
    rng: random.Random
    count: int = 0
    held: list = field(default_factory=list)
    late_until: float = 0.0
    last_out: float = 0.0                # when the last delayed datagram goes (order kept)
    z: float = 0.0                       # the latency's AR(1) state
    in_burst: bool = False
    injected: dict = field(default_factory=dict)

    def note(self, kind, data):
        seq = _SEQ.unpack_from(data, 12)[0] if len(data) >= 16 else None
        self.injected.setdefault(kind, []).append(seq)


class FaultProxy:
    """Forward datagrams between a controller and a robot, injecting faults.

    Parameters
    ----------
    target : (str, int)
        The robot's address.
    listen : (str, int)
        Where the controller sends (127.0.0.1, port 0: any free port).
    to_robot, to_controller : Faults
    silent : list of (float, float)
        Windows [s] after the run's first command when nothing passes.
    seed : int
    """

    def __init__(self, target, listen=("127.0.0.1", 0), to_robot=None, to_controller=None,
                 silent=(), seed=1):
        self.target = target
        self.front = udp_socket(listen)
        self.back = udp_socket((listen[0], 0))
        self.stranger = udp_socket((listen[0], 0))
        self.address = self.front.getsockname()
        rng = random.Random(seed)
        self.dirs = {"to_robot": _Direction(to_robot or Faults(), random.Random(rng.random())),
                     "to_controller": _Direction(to_controller or Faults(),
                                                 random.Random(rng.random()))}
        self.silent = [tuple(w) for w in silent]
        self.controller = None
        self.t_first = None
        self.forwarded = {"to_robot": 0, "to_controller": 0}
        self.forward_errors = {"to_robot": 0, "to_controller": 0}
        self.queue = []
        self._n = 0
        self.stop_requested = False

    def _out(self, when, sock, data, addr):
        self._n += 1
        heapq.heappush(self.queue, (when, self._n, sock, data, addr))

    def _handle(self, name, data, now):
        d = self.dirs[name]
        sock, addr = ((self.back, self.target) if name == "to_robot"
                      else (self.front, self.controller))
        if addr is None:
            return
        d.count += 1
        if self.t_first is not None and any(a <= now - self.t_first < b for a, b in self.silent):
            d.note("silent", data)
            return
        f = d.faults
        if f.burst_every and (d.count - 1) % f.burst_every < f.burst_len:
            d.note("burst", data)
            return
        if f.burst_p:                    # Gilbert-Elliott: in a burst every datagram is lost
            if d.in_burst:
                d.in_burst = d.rng.random() >= 1.0 / f.burst_mean
            else:
                d.in_burst = d.rng.random() < f.burst_p
            if d.in_burst:
                d.note("burst", data)
                return
        u, kind, acc = d.rng.random(), None, 0.0
        for k in KINDS:
            acc += getattr(f, k)
            if u < acc:
                kind = k
                break
        rng = d.rng
        if kind == "loss":
            d.note(kind, data)
            return
        if kind is not None and kind not in ("duplicate", "reorder", "late", "stranger"):
            d.note(kind, data)
            data = self._damage(kind, data, rng)
        if kind == "reorder":
            d.note(kind, data)
            d.held.append(data)
            return
        if kind == "late":
            d.note(kind, data)
            d.late_until = max(d.late_until, now + f.late_delay)
            self._out(d.late_until, sock, data, addr)
            return
        if f.latency or f.jitter:        # the network's latency, the order kept
            d.z = f.correlation * d.z + math.sqrt(1 - f.correlation ** 2) * d.rng.gauss(0, 1)
            when = max(now + _draw(f, d.z), d.last_out)
            d.last_out = when
            self._out(when, sock, data, addr)
            if kind == "duplicate":
                d.note(kind, data)
                self._out(when, sock, data, addr)
            for held in d.held:          # a reordered one: right after this one
                self._out(when, sock, held, addr)
            d.held.clear()
            return
        self._send(name, sock, data, addr)
        if kind == "duplicate":
            d.note(kind, data)
            self._send(name, sock, data, addr)
        if kind == "stranger":
            d.note(kind, data)
            try:
                self.stranger.sendto(data, addr)
            except OSError:
                pass
        if d.held:
            for held in d.held:
                self._send(name, sock, held, addr)
            d.held.clear()

    @staticmethod
    def _starts(data):
        """A command that is not a HELLO: the controller's run has started."""
        return len(data) >= 30 and data[5] == P.COMMAND and not \
            int.from_bytes(data[28:30], "little") & P.HELLO

    @staticmethod
    def _damage(kind, data, rng):
        b = bytearray(data)
        if kind == "truncate":
            return bytes(b[:rng.randint(1, len(b) - 1)])
        if kind == "oversize":
            return bytes(b) + rng.randbytes(rng.randint(1, 64))
        if kind == "bad_version":
            b[4] = (b[4] + 1) % 256
        elif kind == "bad_magic":
            b[0] ^= 0x20
        elif kind == "garbage":
            g = bytearray(rng.randbytes(rng.randint(4, 200)))
            if g[0] == P.MAGIC[0]:
                g[0] ^= 0x01
            return bytes(g)
        elif kind == "corrupt":
            i = rng.randint(P.HEADER.size, len(b) - P.CRC.size - P.TAG_SIZE - 1)   # a value
            b[i] ^= 1 << rng.randint(0, 7)
        elif kind == "foreign_id":
            rid = int.from_bytes(b[6:8], "little") % 65535 + 1
            b[6:8] = rid.to_bytes(2, "little")
            crc = len(b) - P.TAG_SIZE - P.CRC.size       # a valid CRC (a tag no longer fits)
            b[crc:crc + P.CRC.size] = P.CRC.pack(zlib.crc32(bytes(b[:crc])))
        return bytes(b)

    def _send(self, name, sock, data, addr):
        try:
            sock.sendto(data, addr)
            self.forwarded[name] += 1
        except OSError:                  # not sent: counted, the receiver sees a gap
            self.forward_errors[name] += 1

    def run(self, duration=None):
        """Forward until :attr:`stop_requested` or *duration* [s] of wall time; return :meth:`report`."""
        clock = time.perf_counter
        end = clock() + duration if duration is not None else math.inf
        buf = bytearray(65536)
        while not self.stop_requested:
            now = clock()
            if now >= end:
                break
            while self.queue and self.queue[0][0] <= now:
                _, _, sock, data, addr = heapq.heappop(self.queue)
                try:
                    sock.sendto(data, addr)
                except OSError:
                    self.forward_errors["to_robot" if sock is self.back
                                        else "to_controller"] += 1
            wait = min(end - now, 0.05, (self.queue[0][0] - now) if self.queue else 0.05)
            r, _, _ = select.select([self.front, self.back], [], [], max(wait, 0.0))
            now = clock()
            for s in r:
                while True:
                    try:
                        n, addr = s.recvfrom_into(buf)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        continue
                    data = bytes(buf[:n])
                    if s is self.front:
                        if self.t_first is None and self._starts(data):
                            self.t_first = now
                        self.controller = addr
                        self._handle("to_robot", data, now)
                    elif addr == self.target:
                        self._handle("to_controller", data, now)
        return self.report()

    def report(self):
        """Per direction: datagrams seen and forwarded, and each fault's sequence numbers."""
        return {name: {"datagrams": d.count, "forwarded": self.forwarded[name],
                       "forward_errors": self.forward_errors[name],
                       "injected": {k: len(v) for k, v in d.injected.items()},
                       "seqs": d.injected}
                for name, d in self.dirs.items()}

    def close(self):
        for s in (self.front, self.back, self.stranger):
            s.close()
