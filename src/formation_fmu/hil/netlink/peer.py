"""One robot's link state on the controller side: its socket, what it sent and took, its
counts and its one-way latency (:class:`Peer`)."""
import math
import select
import socket
import time
from collections import deque

import numpy as np

from . import auth as A
from . import protocol as P
from .plan import LinkError
from .inbox import SO_TIMESTAMPNS, age_ns
from .timing import udp_socket

#: Transitions kept per robot in full: the first ones and the last ones (all are counted).
TRANSITIONS_KEPT = 1000
#: Points whose timings (and datagrams whose one-way latency) are collected before they go
#: to the run's statistics (:class:`.stats.Samples`) at once.
TIMING_BLOCK = 4096
#: The link's modes per robot (docs/hil.md, "Faults, hold and safe stop").
MODES = ("connected", "holding", "safe_stop")
#: Fault classes the controller side counts: each drops the datagram, and a datagram
#: received is either accepted or in exactly one of them.  "lost" is no class of datagrams:
#: the robot's sequence numbers that never arrived (the gaps, less the datagrams that
#: arrived malformed, :data:`MALFORMED`: those are counted in their class).  With a key
#: (:mod:`.auth`): ``unauthenticated`` (no AUTH flag), ``bad_tag`` (the tag does not verify
#: under this exchange's key: a forgery, or an old session's datagram; also any tagged
#: datagram to a controller side without a key).
FAULTS = P.DECODE_FAULTS + ("foreign_source", "foreign_id", "unauthenticated", "bad_tag",
                            "duplicate", "out_of_order", "stale", "lost")
#: Session keys of robot sessions kept (verified ones; a restarted robot is a new one).
RX_KEYS_MAX = 4
#: [s] of wall time between HELLOs to a robot in safe stop on an authenticated link: a
#: robot that restarted knows no session key until it answered one.
HELLO_EVERY = 0.02
#: The classes of a datagram that arrived from the robot's address but malformed.
MALFORMED = P.DECODE_FAULTS + ("foreign_id",)
#: Accepted states waiting for their point, at most (the oldest then goes: ``overflow``).
QUEUE_MAX = 1024


class Peer:
    """One robot's link state on the controller side."""

    def __init__(self, spec, bind, n_points, column):
        self.spec = spec
        self.id = spec.robot_id
        try:
            self.addr = socket.getaddrinfo(spec.address[0], spec.address[1], socket.AF_INET,
                                           socket.SOCK_DGRAM)[0][4]
            self.sock = udp_socket((bind, 0))
        except OSError as exc:
            raise LinkError(f"robot {self.id} ({spec.url}): {exc}") from None
        self.seq = 0
        self.track = P.SeqTracker()
        self.counts = dict.fromkeys(FAULTS, 0)
        self.received = self.accepted = self.sent = self.send_errors = self.recv_errors = 0
        self.n_used = self.skipped = self.overflow = 0  # accepted: used, superseded, pushed out
        self.dropped = 0             # commands not sent: their tick had passed on the robot
        self.phase_min = self.phase_prev = math.inf   # [s] earliest arrival after S0 + k h
        self.S0, self.t0 = None, 0.0  # the link's (its first command's wall time, t_0)
        self._arrival = None          # [s] perf_counter: the datagram being handled arrived
        try:                          # the kernel stamps each datagram's arrival
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self._stamps = socket.CMSG_SPACE(16)
        except (TypeError, OSError):
            self._stamps = 0
        self.state = None            # newest accepted Message
        self.queue = deque()         # accepted, not yet used (t ascending; QUEUE_MAX)
        self.current = None          # the state of this point
        self.state_rx_ns = 0
        self.used = None             # the Message last set as inputs
        self.fresh = False           # inputs of this point fresh
        self.fresh_wall = 0.0
        self.good = (0.0, 0.0)
        self.mode = "connected"
        self.first_transitions = []          # the first TRANSITIONS_KEPT, then the last ones
        self.last_transitions = deque(maxlen=TRANSITIONS_KEPT)
        self.n_transitions = 0
        self.sessions = 1
        self.points = [0] * len(MODES)        # points per mode (a running count)
        self.column = column                  # its first column among the link's
        # preallocated (a growing list copies itself now and then: a pause in a step)
        from .stats import Samples
        self.one_way = Samples(2 * n_points + 1000)
        self.one_way_block = np.zeros(TIMING_BLOCK, np.int64)
        self.n_one_way = 0                    # in the block
        self.key = None                       # the pre-shared key (the Link's), or None
        self.nonce = 0                        # the controller's nonce (the Link's)
        self.tx_key = None                    # K_s of the robot session followed
        self.rx_keys = {}                     # (robot session, its nonce) -> K_s, verified
        self.hello_wall = -1.0
        self.other_version = None             # a datagram of another version: its fault

    @property
    def lost(self):
        """The robot's sequence numbers never received (:data:`FAULTS`)."""
        return max(0, self.track.lost - sum(self.counts[k] for k in MALFORMED))

    @property
    def transitions(self):
        """The mode changes kept: every one up to :data:`TRANSITIONS_KEPT`, else the first
        and the last :data:`TRANSITIONS_KEPT` (``n_transitions`` counts them all)."""
        return self.first_transitions + list(self.last_transitions)

    def add_transition(self, entry):
        self.n_transitions += 1
        if len(self.first_transitions) < TRANSITIONS_KEPT:
            self.first_transitions.append(entry)
        else:
            self.last_transitions.append(entry)

    def one_way_ns(self, rx_ns, sent_ns):
        """Keep one datagram's one-way latency [ns] (to the statistics a block at a time,
        :meth:`flush_one_way`, outside the receive)."""
        if self.n_one_way == TIMING_BLOCK:
            self.flush_one_way()
        self.one_way_block[self.n_one_way] = rx_ns - sent_ns
        self.n_one_way += 1

    def flush_one_way(self):
        if self.n_one_way:
            self.one_way.add(self.one_way_block[:self.n_one_way])
            self.n_one_way = 0

    def one_way_stats(self):
        """:func:`.stats.describe_ns` of every one-way latency so far."""
        self.flush_one_way()
        return self.one_way.describe()

    def command(self, step, t, now, hold_time, S0, echo, tick_t=None, half=0.0):
        """Send the command of the point *t* (dated *tick_t*, the tick it is for; default
        *t*): the controller's torque (the inputs of the point before were fresh), the last
        such torque held for *hold_time* [s] of wall time since the last fresh state, else
        zero with SAFE_STOP.  Returns ``(tau, mode)``.

        With *half* (half a step; given when the point is behind the wall clock) a command
        that can no longer arrive in time is not sent but counted (``dropped``): the robot
        sent a state of its tick *tick_t* or later (newer than ``tick_t - half``), so it has
        chosen that tick's command already and would count it late (docs/hil.md, "Behind
        the wall clock")."""
        if self.fresh:                # still the previous point's: the inputs tau came from
            tau = (step.get(self.spec.torque[0]), step.get(self.spec.torque[1]))
            self.good = tau
            mode, flags = "connected", 0
        elif now - self.fresh_wall <= hold_time:
            tau, mode, flags = self.good, "holding", 0
        else:
            tau, mode, flags = (0.0, 0.0), "safe_stop", P.SAFE_STOP
        if mode != self.mode:
            self._transition(t, now, mode, hold_time, S0, echo)
        if mode == "safe_stop" and self.key is not None and now - self.hello_wall >= HELLO_EVERY:
            self.hello_wall = now                 # a restarted robot answers it (docs/hil.md)
            self.send(P.HELLO, t, (0.0, 0.0), time.monotonic_ns())
        if tick_t is None:
            self.send(flags, t, tau, time.monotonic_ns())
        elif half and self.state is not None and self.state.t > tick_t - half:
            self.dropped += 1
        else:
            self.send(flags, tick_t, tau, time.monotonic_ns())
        self.points[MODES.index(mode)] += 1
        return tau, mode

    def _transition(self, t, now, mode, hold_time, S0, echo):
        age = (t - self.current.t) if self.current is not None else math.nan
        why = {"connected": "fresh state again",
               "holding": f"no fresh state (newest {age * 1e3:.1f} ms old): holding the last "
                          "torque",
               "safe_stop": f"no fresh state for {now - self.fresh_wall:.4f} s > hold time "
                            f"{hold_time:g} s: zero torque"}[mode]
        entry = {"robot": self.id, "t": t, "wall": now - S0, "from": self.mode, "to": mode,
                 "why": why}
        self.add_transition(entry)
        self.mode = mode
        if echo is not None:
            echo(f"link: robot {self.id} ({self.spec.component}) t = {t:.3f} s, wall "
                 f"{entry['wall']:.3f} s: {mode}: {why}")

    def send(self, kind_flags, t, tau, now_ns):
        self.seq += 1
        used = self.used
        msg = P.encode(P.COMMAND, self.id, self.session, self.seq, now_ns, t, P.clip(tau),
                       echo_seq=used.seq if used else 0, echo_ns=used.sent_ns if used else 0,
                       flags=kind_flags, nonce=self.nonce,
                       key=self.key if kind_flags & P.HELLO else self.tx_key)
        try:
            self.sock.sendto(msg, self.addr)
            self.sent += 1
        except OSError:               # buffer full, no route: the robot sees a gap
            self.send_errors += 1


    def drain(self, t, max_age, h, echo, buf, mv):
        """Read every datagram waiting (:meth:`handle`); *buf*, *mv*: a receive buffer shared
        by the peers.  *t* [s] the point, *max_age* [s], *h* [s] the step."""
        sock, handle, stamps = self.sock, self.handle, self._stamps
        limit = t - max_age - 1e-9 * h
        while True:
            try:
                if stamps:           # with the kernel's arrival stamp (the robots' phase)
                    n, anc, _, addr = sock.recvmsg_into([buf], stamps)
                else:
                    n, addr = sock.recvfrom_into(buf)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:          # e.g. ICMP port unreachable reported on the socket
                self.recv_errors += 1
                if self.recv_errors % 1000 == 0:
                    return           # never spin on a socket that keeps failing
                continue
            age = age_ns(anc) if stamps else None
            self._arrival = time.perf_counter() - (age or 0) * 1e-9
            handle(mv[:n], addr, time.monotonic_ns(), t, limit, echo)

    def handle(self, data, addr, rx, t, limit, echo=None):
        """One datagram (*data* from *addr*, received at *rx* [ns, CLOCK_MONOTONIC]) at the
        point *t* [s]: a state newer than *limit* [s] is accepted and queued, anything else
        counted in exactly one class of :data:`FAULTS`."""
        counts = self.counts
        self.received += 1
        if addr != self.addr:
            counts["foreign_source"] += 1
            return
        try:
            m = P.decode(data)
        except P.ProtocolError as exc:
            counts[exc.fault] += 1
            if exc.fault == "bad_version":
                self.other_version = str(exc)       # for the connect error
            return
        if m.robot_id != self.id:
            counts["foreign_id"] += 1
            return
        if m.kind != P.STATE:
            counts["bad_kind"] += 1
            return
        key = None
        if self.key is not None or m.flags & P.AUTH:
            key = authentic(self, m, data)
            if key is None:
                return
        track = self.track
        if m.session != track.session and m.t < limit:
            counts["stale"] += 1         # an old session's leftover: not a restart
            return
        new_session = m.session != track.session and track.session is not None
        verdict = track.classify(m.session, m.seq)
        if verdict != "new":
            counts[verdict] += 1
            return
        if m.t < limit:
            counts["stale"] += 1
            return
        if new_session:
            self.sessions += 1
            if echo is not None:
                echo(f"link: robot {self.id} ({self.spec.component}) t = {t:.3f} s: new robot "
                     f"session {m.session:#010x} (the robot restarted)")
        self.accepted += 1
        if key is not None:
            self.tx_key = key                 # the commands go to this robot session
        self.state, self.state_rx_ns = m, rx
        if self.S0 is not None and self._arrival is not None:
            phase = self._arrival - self.S0 - (m.t - self.t0)   # after its point's S0 + k h
            if phase < self.phase_min:
                self.phase_min = phase
        queue = self.queue
        if len(queue) >= QUEUE_MAX:
            queue.popleft()
            self.overflow += 1
        queue.append(m)
        self.one_way_ns(rx, m.sent_ns)     # both clocks < 2**63 (decode): fits in int64

    def why_silent(self):
        """What this robot's datagrams said that was wrong, for a connect error ('' if none)."""
        c = self.counts
        if c["bad_version"]:
            return f" (it sent {c['bad_version']} datagram(s) refused: {self.other_version})"
        if c["unauthenticated"]:
            return " (it answered without authentication: start it with --key FILE)"
        if c["bad_tag"]:
            return (" (its answers' tags do not verify: another key" +
                    (", or it has one and this side not: --key FILE" if self.key is None else "")
                    + ")")
        return ""


def authentic(self, m, data):
    """K_s of the exchange the state *m* of :class:`Peer` *self* (datagram *data*) verifies under, or None (counted:
    ``unauthenticated``, ``bad_tag``)."""
    if self.key is None or not m.flags & P.AUTH:
        self.counts["bad_tag" if self.key is None else "unauthenticated"] += 1
        return None
    ident = (m.session, m.nonce)
    key = self.rx_keys.get(ident)
    if key is None:
        key = A.session_key(self.key, self.id, self.session, self.nonce, m.session, m.nonce)
    if not A.verify(key, data):
        self.counts["bad_tag"] += 1
        return None
    if ident not in self.rx_keys:
        if len(self.rx_keys) >= RX_KEYS_MAX:
            del self.rx_keys[next(iter(self.rx_keys))]
        self.rx_keys[ident] = key
    return key


def connect(peers, t0, timeout, drain):
    """HELLO every peer (every 20 ms, simulated time *t0*) until each answered with a valid
    state (*drain(peer)* reads its socket); LinkError naming those that did not within
    *timeout* [s]."""
    clock = time.perf_counter
    end = clock() + timeout
    waiting = list(peers)
    next_hello = 0.0
    while waiting:
        now = clock()
        if now >= end:
            names = ", ".join(f"robot {p.id} at {p.spec.url}{p.why_silent()}" for p in waiting)
            keyed = peers[0].key is not None
            raise LinkError(f"no answer within {timeout:g} s from {names} "
                            "(is `formation hil robot` running there"
                            + (", with the same --key?)" if keyed else
                               ", without --key? a robot with a key answers only an "
                               "authenticated controller)"))
        if now >= next_hello:
            for p in waiting:
                p.send(P.HELLO, t0, (0.0, 0.0), time.monotonic_ns())
            next_hello = now + 0.02
        select.select([p.sock for p in waiting], [], [], max(0.0, min(end, next_hello) - now))
        for p in waiting:
            drain(p)
        waiting = [p for p in waiting if p.state is None]
    for p in peers:
        p.fresh_wall = clock()
