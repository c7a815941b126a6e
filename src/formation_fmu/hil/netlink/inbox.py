"""The robot side's receive: every datagram validated and put in exactly one class
(:class:`Inbox`).

A datagram is *taken* (a command of the locked controller session, newer than any
before, its torques clamped to the robot's limit), *answered* (a HELLO), or dropped and
counted in one of :data:`DROPS`; ``received`` is their sum.  With a key (:mod:`.auth`) a
datagram is authenticated before anything else looks at its session or sequence number:
without AUTH it is ``unauthenticated``, a command of a session with no nonce exchange here
(an old one's, or one that never said HELLO) is ``old_session``, a tag that does not verify
``bad_tag``; the locked session's nonce exchange is forgotten when the robot goes idle or
follows another session, so nothing of an old session verifies again.  ``lost`` is not a class of
datagrams: it counts the sequence numbers of the controller's commands that never
arrived (the gaps, less the datagrams that did arrive but malformed: those are counted in
their class).  :meth:`Inbox.handle` takes one datagram's bytes, so the rules can be
driven without a socket (``tests/test_netlink_fuzz.py``).
"""
import math
import socket
import struct
import time
from array import array
from collections import deque

from . import auth as A
from . import protocol as P
from .timing import MAX_SAMPLES

#: Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS, not in Python's socket module): the kernel
#: stamps each datagram's arrival (CLOCK_REALTIME, struct timespec).  None elsewhere.
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35 if __import__("sys").platform.startswith(
    "linux") else None)
#: Commands waiting for their tick, at most (a longer queue: ``queue_full``).
PENDING_MAX = 1024
#: Datagrams dropped, by why.  ``foreign_id``: another robot's; ``bad_kind`` also a
#: state sent to a robot; ``foreign_session``: another controller's HELLO or command
#: while ours is alive (not timed out); ``idle_end``: an END to a robot not running;
#: ``early``: dated more than PENDING_MAX steps ahead of the robot's time;
#: ``queue_full``: PENDING_MAX commands already wait.  With a key: ``unauthenticated``
#: (no AUTH flag), ``old_session`` (no nonce exchange of its session here), ``bad_tag``
#: (the tag does not verify; also any tagged datagram to a robot without a key).
DROPS = P.DECODE_FAULTS + ("foreign_id", "unauthenticated", "old_session", "bad_tag",
                           "foreign_session", "duplicate", "out_of_order", "idle_end", "early",
                           "queue_full")
#: The classes of a datagram that arrived malformed (its sequence number is not trusted).
MALFORMED = P.DECODE_FAULTS + ("foreign_id",)


class Inbox:
    """What a robot received (module documentation).

    Parameters
    ----------
    robot : RobotSide
        Its ``id``, ``h``, ``timeout``, ``torque_limit``, ``running``, ``_t()``,
        ``_send_state`` and ``_log`` are used.
    """

    def __init__(self, robot):
        self.robot = robot
        self.counts = dict.fromkeys(DROPS, 0)
        self.received = self.accepted = self.hellos = self.clamped = self.recv_errors = 0
        self.skipped = 0                 # taken, never applied: a new session's or stale
        self.track = P.SeqTracker()
        self.ctl_session = None
        self.ended_session = None        # the controller session whose END was taken
        self.peer = None
        self.pending = deque()           # taken commands for later ticks (t ascending)
        self.cmd_wall = None             # the newest command's arrival, perf_counter [s]
        self.ended = False
        self.rebase = False
        self.starting = False            # idle -> running: arrivals of the commands kept
        self.arrived = {}                # seq -> arrival (perf_counter) while starting
        self.hello = None                # (session, t) of the last HELLO answered
        self.refused = []                # the last sessions refused (logged once each)
        self.rtt_ns = array("q")
        self.rtt_count = 0
        self.rtt_seen = 0                # highest echo_seq already counted
        key = getattr(robot, "key", None)
        self.auth = A.Exchanges(key, robot.id, robot.session) if key is not None else None
        self.noted = []                  # senders of another message version, logged once
        self.lead_min = math.inf         # [s] least (arrival - sent_ns) of a command so far
        self.lead_anchor = None          # [s] the same of the command the ticks' grid began at

    @property
    def lost(self):
        """Sequence numbers of commands that never arrived (see the module documentation)."""
        return max(0, self.track.lost - sum(self.counts[k] for k in MALFORMED))

    def alive(self, now):
        """Whether the locked controller sent a command within the timeout."""
        return self.ctl_session is not None and self.cmd_wall is not None and \
            now - self.cmd_wall <= self.robot.timeout

    def drain(self, sock, buf, stamps, now):
        """:meth:`handle` every datagram waiting in *sock* (read into *buf*; with *stamps*
        bytes of ancillary data for the kernel's arrival stamp); the first command that
        starts an idle robot, else None."""
        start, anc = None, ()
        handle = self.handle
        while True:
            try:
                if stamps:               # with the kernel's arrival time stamp
                    n, anc, _, addr = sock.recvmsg_into([buf], stamps)
                else:
                    n, addr = sock.recvfrom_into(buf)
            except (BlockingIOError, InterruptedError):
                return start
            except OSError:              # e.g. an ICMP error reported on the socket
                self.recv_errors += 1
                if self.recv_errors % 1000 == 0:
                    return start         # never spin on a socket that keeps failing
                continue
            first = handle(memoryview(buf)[:n], addr, now, anc)
            if start is None:
                start = first

    def handle(self, data, addr, now, anc=()):
        """One datagram (*data* bytes-like from *addr* at *now*, perf_counter [s]; *anc* its
        ancillary data).  Returns the command that starts an idle robot, else None."""
        self.received += 1
        robot = self.robot
        try:
            m = P.decode(data)
        except P.ProtocolError as exc:
            self.counts[exc.fault] += 1
            if exc.fault == "bad_version" and addr not in self.noted and len(self.noted) < 16:
                self.noted.append(addr)              # said once per sender (of the first 16)
                robot._log(f"refused a datagram from {addr[0]}:{addr[1]}: {exc}")
            return None
        if m.robot_id != robot.id:
            self.counts["foreign_id"] += 1
            return None
        if m.kind != P.COMMAND:
            self.counts["bad_kind"] += 1
            return None
        auth = self.auth
        fault = auth.check(m, data) if auth is not None else \
            ("bad_tag" if m.flags & P.AUTH else None)     # no key here to check it with
        if fault is not None:
            self.counts[fault] += 1
            return None
        running = robot.running
        if m.flags & P.HELLO:
            if running and m.session != self.ctl_session and self.alive(now):
                self._refuse(m, addr)                      # another controller, ours alive
                return None
            if m.session == self.ctl_session:     # our controller's (in safe stop): its seq is
                verdict = self.track.classify(m.session, m.seq)   # no gap; a copy no answer
                if verdict != "new":
                    self.counts[verdict] += 1
                    return None
            self.hellos += 1
            self.hello = (m.session, m.t)
            self.peer = addr
            robot._send_state(m.t if not running else robot._t(), 0,
                              auth.answer(m) if auth is not None else None)
            return None
        if m.flags & P.END and not running and m.session != self.ended_session:
            self.counts["idle_end"] += 1                    # a run that never started here
            return None
        start = None
        if m.session != self.ctl_session:
            if not running and m.session == self.ended_session:
                verdict = self.track.classify(m.session, m.seq)   # older than the END:
                self.counts["duplicate" if verdict == "duplicate" else "out_of_order"] += 1
                return None                      # a late datagram of the run that ended
            if running and self.alive(now):
                self._refuse(m, addr)
                return None
            if not running:
                start = m
                self.starting = True
            self._lock(m, addr)
        else:
            verdict = self.track.classify(m.session, m.seq)
            if verdict != "new":
                self.counts[verdict] += 1
                return None
        if not self._take(m, addr, now, anc):
            return None
        return start

    def end_session(self):
        """The followed session ended (END taken): idle; its nonce exchange forgotten."""
        self.ended_session, self.ctl_session = self.ctl_session, None
        if self.auth is not None:
            self.auth.forget()

    def _refuse(self, m, addr):
        """A datagram of another controller while ours is alive: counted, and the first one of
        each such session (of the last 16) logged."""
        self.counts["foreign_session"] += 1
        if m.session not in self.refused:
            if len(self.refused) >= 16:
                self.refused.pop(0)
            self.refused.append(m.session)
            self.robot._log(f"refused controller session {m.session:#010x} from "
                            f"{addr[0]}:{addr[1]}: controller {self.ctl_session:#010x} is "
                            "alive")

    def _lock(self, m, addr):
        """Follow controller session ``m.session`` from command *m* on."""
        if self.robot.running:          # a new controller: its time from the next tick on
            self.robot._log(f"new controller session {m.session:#010x} from "
                            f"{addr[0]}:{addr[1]}")
        self.rebase = True
        self.skipped += len(self.pending)
        self.pending.clear()
        self.ctl_session = m.session
        if self.auth is not None:       # only this session's exchange verifies from now on
            self.auth.follow(m)
        self.rtt_seen = 0
        self.lead_min, self.lead_anchor = math.inf, None    # another controller's clock
        self.track.classify(m.session, m.seq)

    def _take(self, m, addr, now, anc):
        robot = self.robot
        pending = self.pending
        if self.rebase:                 # the robot's time is about to be the first one's
            now_t = pending[0].t if pending else None
        else:
            now_t = robot._t() if robot.running else None
        if now_t is not None and m.t - now_t > PENDING_MAX * robot.h:
            self.counts["early"] += 1
            return False
        if len(pending) >= PENDING_MAX:
            self.counts["queue_full"] += 1
            return False
        limit = robot.torque_limit
        if max(abs(m.values[0]), abs(m.values[1])) > limit:
            self.clamped += 1
            m = m._replace(values=tuple(math.copysign(min(abs(v), limit), v)
                                        for v in m.values))
        age = age_ns(anc)
        if age is not None:              # (arrival - sent_ns): the clocks' offset + latency
            arrival = time.perf_counter() - age * 1e-9
            lead = arrival - m.sent_ns * 1e-9
            if lead < self.lead_min:
                self.lead_min = lead
            if self.starting:
                self.arrived[m.seq] = (arrival, lead)
        self.accepted += 1
        self.cmd_wall, self.peer = now, addr
        pending.append(m)
        if robot.cmd is None:
            robot.cmd = m
        if self.rtt_seen < m.echo_seq <= robot.seq and m.echo_ns:
            self.rtt_seen = m.echo_seq
            self.rtt_count += 1
            if len(self.rtt_ns) < MAX_SAMPLES:
                age = age_ns(anc)    # measured to the arrival, not to when we read it
                rtt = time.monotonic_ns() - (age or 0) - m.echo_ns
                if 0 <= rtt <= P.MAX_NS:          # our own clock's: never negative
                    self.rtt_ns.append(rtt)
        if m.flags & P.END:
            self.ended = True
        return True

    def take_time(self):
        """The command whose time the robot takes, ``(t, arrival)`` (arrival: perf_counter
        [s] at the start of a run, else None).  The start of a run (the first command
        carries the time of the HELLO this robot answered): that command, the ticks counted
        from its arrival (the kernel's stamp), the ticks due since then at once, each with
        its own command, so the plant's time is t.  Else (a robot started during a run, a
        new controller session): the oldest waiting command sent together with the newest
        (within half a step), not one that waited in the socket while this robot was
        starting (older by whole steps).  A robot woken late thus does not run behind the
        controller's points for the whole run (its states would all come after their
        deadline)."""
        self.rebase = False
        pending = self.pending
        first = pending[0]
        if not (self.starting and self.hello == (first.session, first.t)):
            newest = pending[-1]
            while newest.sent_ns - pending[0].sent_ns > 0.5 * self.robot.h * 1e9:
                pending.popleft()        # waited in the socket while the robot started
                self.skipped += 1
        arrival = None
        if self.starting:
            arrival, self.lead_anchor = self.arrived.get(pending[0].seq, (None, None))
            self.starting = False
            self.arrived.clear()
        return pending[0].t, arrival

    def report(self):
        """The counts as plain data (``faults``: every drop class and ``lost``)."""
        return {"received": self.received, "accepted": self.accepted, "hellos": self.hellos,
                "clamped": self.clamped, "skipped": self.skipped, "recv_errors": self.recv_errors,
                "faults": {**self.counts, "lost": self.lost},
                "seq_first": self.track.first, "seq_last": self.track.last}


def advance_grid(self, most):
    """[s] to move the ticks' grid of the robot of :class:`Inbox` *self* earlier now, at
    most *most*: the grid began at its first command's arrival, and a command that took
    less time to arrive since (a smaller ``arrival - sent_ns``: the same clock offset,
    less latency) shows that the first one came late; the grid then moves towards where
    the fastest one would have put it, so that a first datagram delayed (a proxy or a
    robot woken late) does not shift every tick of the run.  0 without the kernel's
    arrival stamps."""
    if self.lead_anchor is None:
        return 0.0
    step = min(self.lead_anchor - self.lead_min, most)
    if step <= 0.0:
        return 0.0
    self.lead_anchor -= step
    return step


def age_ns(ancillary):
    """[ns] since the datagram arrived, from its SO_TIMESTAMPNS stamp (CLOCK_REALTIME, so only
    differences to the real-time clock now are used), or None without a sane stamp."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= 16:
            sec, nsec = struct.unpack_from("@qq", data)
            age = time.time_ns() - (sec * 1_000_000_000 + nsec)
            return age if 0 <= age < 1_000_000_000 else None
    return None
