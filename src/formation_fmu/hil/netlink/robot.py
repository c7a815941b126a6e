"""The robot side of the link: one process per robot, a RobotPlant FMU standing in for the robot.

:class:`RobotSide` is what a real robot's driver does (docs/hil.md shows it in a
dozen lines), with the robot replaced by a *plant*: any object with
``state()`` (x [m], y [m], theta [rad], v [m/s], omega [rad/s]), ``apply(tau_l,
tau_r)`` [N.m] and ``advance(h)`` [s].  :class:`FmuPlant` is a RobotPlant FMU
driven through fmpy.

The loop, paced by the robot's own clock at one tick per step ``h``:

1. before the first command the robot is idle: it answers each HELLO with its
   state (stamped with the HELLO's ``t``) and starts on the first other command,
   its tick ``j`` then due at ``a0 + j h`` (``a0``: that command's arrival, the
   kernel's receive stamp where there is one, so ticks due while the robot was
   still waking up follow at once) with simulated time ``t_j = t_cmd + j h``;
2. at each tick: read every datagram waiting (validated as in
   :mod:`.protocol`; only the locked controller session's newer sequence numbers
   are taken), send the state at ``t_j``, apply the newest command whose ``t``
   is not after ``t_j`` (later ones wait for their tick), or zero
   torque when none arrived within ``timeout`` [s] of wall time (flag TIMEOUT;
   the transition is logged with its time) or after the controller's END, and
   advance the plant by ``h``;
3. a tick found past its due time is *late* (counted; due times never move).

The robot's round trip is ``now - echo_ns`` at the arrival of a command whose
``echo_seq`` names a state this robot sent: from sending a state to receiving
the command computed from it, on the robot's own clock (the arrival is the kernel's
receive time stamp, ``SO_TIMESTAMPNS``, where the system has it: a robot that reads
its socket only at its tick still measures the link, not its own tick).
"""
import json
import math
import select
import socket
import struct
import sys
import time
from array import array
from collections import deque

from . import protocol as P
from .plant import FmuPlant  # noqa: F401 (its old place)
from .timing import MAX_SAMPLES, new_session, quiet_gc, udp_socket

#: Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS, not in Python's socket module): the kernel
#: stamps each datagram's arrival (CLOCK_REALTIME, struct timespec).  None elsewhere.
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35 if sys.platform.startswith("linux")
                         else None)


class RobotSide:
    """One robot on the link (see the module documentation).

    Parameters
    ----------
    robot_id : int
        1 .. 65535; commands for another id are foreign.
    plant : object
        ``state()``, ``apply(tau_l, tau_r)``, ``advance(h)``.
    bind : (str, int)
        Local address; 127.0.0.1 unless asked otherwise (docs/hil.md).
    step_size : float
        [s] one tick.
    timeout : float
        [s] of wall time without a command after which the robot applies zero torque.
    echo : callable or None
        Called with one line per transition (default print).
    spin : float
        [s] before each tick spent spinning on the clock instead of sleeping in
        ``select`` (0 .. h/2; bounded: at most *spin* per tick).
    """

    def __init__(self, robot_id, plant, bind=("127.0.0.1", 0), step_size=1e-3, timeout=0.05,
                 echo=print, spin=0.0):
        if not 1 <= robot_id <= 65535:
            raise ValueError(f"robot id {robot_id!r} must be in 1 .. 65535")
        if not (step_size > 0 and math.isfinite(step_size)):
            raise ValueError(f"step size {step_size!r} s must be a finite number > 0")
        if not (timeout > 0 and math.isfinite(timeout)):
            raise ValueError(f"timeout {timeout!r} s must be a finite number > 0")
        if isinstance(spin, bool) or not isinstance(spin, (int, float)) or \
                not 0 <= spin <= 0.5 * step_size:
            raise ValueError(f"spin {spin!r} s must be a number in 0 .. half the step size "
                             f"{0.5 * step_size:g} s")
        self.spin = float(spin)
        self.id, self.plant, self.h, self.timeout = robot_id, plant, step_size, timeout
        self.echo = echo
        self.sock = udp_socket(bind)
        self.address = self.sock.getsockname()
        try:                             # the kernel stamps each datagram's arrival
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self._stamps = socket.CMSG_SPACE(16)
        except (TypeError, OSError):
            self._stamps = 0
        self._starting = False           # idle -> running: arrivals of the commands kept
        self._arrived = {}               # seq -> arrival (perf_counter) while starting
        self._hello = None               # (session, t) of the last HELLO answered
        self.start_delay = None          # [s] from its arrival to the robot taking it
        self.session = new_session()
        self.seq = 0
        self.buf = bytearray(P.MAX_DATAGRAM)
        self.counts = dict.fromkeys(P.DECODE_FAULTS + (
            "foreign_id", "foreign_session", "duplicate", "out_of_order", "lost"), 0)
        self.received = self.accepted = self.sent = self.hellos = self.send_errors = 0
        self.transitions = []
        self.rtt_ns = array("q")
        self.rtt_count = 0
        self.ticks = self.late = 0
        self.max_lateness = 0.0
        self.trace = deque(maxlen=600_000)
        self.stop_requested = False
        self._once = False
        self._rebase = False
        # link state
        self.peer = None
        self.ctl_session = None
        self.ended_session = None        # the controller session whose END was taken
        self.track = P.SeqTracker()
        self.cmd = None                  # the command applied (Message)
        self.pending = deque()           # accepted commands for later ticks (t ascending)
        self.cmd_wall = None             # its arrival, perf_counter [s]
        self.rtt_seen = 0                # highest echo_seq already counted
        self.running = False
        self.ended = False
        self.mode = "idle"
        self.wall0 = None

    # -- messages ---------------------------------------------------------------------
    def _send_state(self, t, flags):
        self.seq += 1
        cmd = self.pending[-1] if self.pending else self.cmd
        msg = P.encode(P.STATE, self.id, self.session, self.seq, time.monotonic_ns(), t,
                       self.plant.state(), echo_seq=cmd.seq if cmd else 0,
                       echo_ns=cmd.sent_ns if cmd else 0, flags=flags)
        try:
            self.sock.sendto(msg, self.peer)
            self.sent += 1
        except OSError:          # no route, buffer full: the controller sees a gap
            self.send_errors += 1

    def _drain(self, now):
        """Take every waiting datagram; return the first command that starts an idle robot."""
        start = None
        stamps, anc = self._stamps, ()
        while True:
            try:
                if stamps:               # with the kernel's arrival time stamp
                    n, anc, _, addr = self.sock.recvmsg_into([self.buf], stamps)
                else:
                    n, addr = self.sock.recvfrom_into(self.buf)
            except (BlockingIOError, InterruptedError):
                return start
            except OSError:
                continue
            self.received += 1
            try:
                m = P.decode(memoryview(self.buf)[:n])
            except P.ProtocolError as exc:
                self.counts[exc.fault] += 1
                continue
            if m.robot_id != self.id:
                self.counts["foreign_id"] += 1
                continue
            if m.kind != P.COMMAND:
                self.counts["bad_kind"] += 1
                continue
            if m.flags & P.HELLO:
                if not self.running or m.session == self.ctl_session:
                    self.hellos += 1
                    self._hello = (m.session, m.t)
                    self.peer = addr
                    self._send_state(m.t if not self.running else self._t(), 0)
                continue
            if m.flags & P.END and not self.running:
                continue                 # the end of a run that never started here
            if m.session != self.ctl_session:
                if not self.running and m.session == self.ended_session:
                    verdict = self.track.classify(m.session, m.seq)   # older than the END:
                    self.counts["duplicate" if verdict == "duplicate" else "out_of_order"] += 1
                    continue                     # a late datagram of the run that ended
                if self.ctl_session is not None and self.running and \
                        now - self.cmd_wall <= self.timeout:
                    self.counts["foreign_session"] += 1     # another controller, ours is alive
                    continue
                if start is None and not self.running:
                    start = m
                    self._starting = True
                self._lock(m, addr, now, anc)
                continue
            verdict = self.track.classify(m.session, m.seq)
            if verdict != "new":
                self.counts[verdict] += 1
                continue
            self._take(m, addr, now, anc)
        return start

    def _lock(self, m, addr, now, anc=()):
        """Follow controller session ``m.session`` from command *m* on."""
        if self.running:                  # a new controller: its time from the next tick on
            self._log(f"new controller session {m.session:#010x} from {addr[0]}:{addr[1]}")
        self._rebase = True
        self.pending.clear()
        self.ctl_session = m.session
        self.rtt_seen = 0
        self.track.classify(m.session, m.seq)
        self._take(m, addr, now, anc)

    def _take(self, m, addr, now, anc):
        if self._starting:
            age = _age_ns(anc)
            if age is not None:
                self._arrived[m.seq] = time.perf_counter() - age * 1e-9
        self.accepted += 1
        self.cmd_wall, self.peer = now, addr
        self.pending.append(m)
        if self.cmd is None:
            self.cmd = m
        if m.echo_seq > self.rtt_seen and m.echo_ns:
            self.rtt_seen = m.echo_seq
            self.rtt_count += 1
            if len(self.rtt_ns) < MAX_SAMPLES:
                age = _age_ns(anc)    # measured to the arrival, not to when we read it
                self.rtt_ns.append(time.monotonic_ns() - (age or 0) - m.echo_ns)
        if m.flags & P.END:
            self.ended = True

    def _t(self):
        return self.t_base + (self.j - self.j_base) * self.h

    def _log(self, text):
        t = self._t() if self.running else None
        wall = time.perf_counter() - self.wall0 if self.wall0 is not None else 0.0
        self.transitions.append({"t": t, "wall": wall, "event": text})
        if self.echo is not None:
            where = f"t = {t:.3f} s" if t is not None else "idle"
            self.echo(f"robot {self.id}: {where}, wall {wall:.3f} s: {text}")

    def _set_mode(self, mode, why):
        if mode != self.mode:
            self.mode = mode
            self._log(f"{mode}: {why}")

    # -- the loop ------------------------------------------------------------------------
    def run(self, duration=None, once=False):
        """Serve until stopped (:attr:`stop_requested`), *duration* [s] of wall time, or
        with *once*: the controller's END or the first command timeout after the start.

        Returns
        -------
        dict
            :meth:`report`.
        """
        clock = time.perf_counter
        self._once = once
        self.wall0 = clock()
        end = self.wall0 + duration if duration is not None else math.inf
        while not self.stop_requested:
            now = clock()
            if now >= end:
                break
            if not self.running:
                select.select([self.sock], [], [], min(0.05, max(0.0, end - now)))
                first = self._drain(clock())
                if first is not None:
                    self._start(first)
                continue
            if not self._tick(clock()):
                break
            self._wait(self.a0 + (self.j - self.j_start) * self.h)
        return self.report()

    def _start(self, m):
        self.running, self.ended = True, False
        self.a0 = time.perf_counter()
        self.j = self.j_start = self.j_base = 0
        self.t_base = m.t
        self._set_mode("commanded", f"first command from {self.peer[0]}:{self.peer[1]}")

    def _take_time(self):
        """Take the controller's time.  The start of a run (the first command carries
        the time of the HELLO this robot answered): that command's time, the ticks
        counted from its arrival (the kernel's stamp), the ticks due since then at once,
        each with its own command, so the plant's time is t.  Else (a robot started
        during a run, a new controller session): the oldest waiting command sent
        together with the newest (within half a step), not one that waited in the
        socket while this robot was starting (older by whole steps), from its arrival.
        A robot woken late thus does not run behind the controller's points for the
        whole run (its states would all come after their deadline)."""
        self._rebase = False
        pending = self.pending
        first = pending[0]
        if not (self._starting and self._hello == (first.session, first.t)):
            newest = pending[-1]
            while newest.sent_ns - pending[0].sent_ns > 0.5 * self.h * 1e9:
                pending.popleft()
        self.j_base, self.t_base = self.j, pending[0].t
        if self._starting:               # the ticks' grid from that command's arrival
            arrival = self._arrived.get(pending[0].seq)
            if arrival is not None and 0.0 <= self.a0 - arrival < 0.5:
                self.start_delay = self.a0 - arrival
                self.a0 = arrival
            self._starting = False
            self._arrived.clear()

    def _tick(self, now):
        """One tick; False when the run is over (*once*)."""
        due = self.a0 + (self.j - self.j_start) * self.h
        if now - due > 0.5 * self.h:
            self.late += 1
            self.max_lateness = max(self.max_lateness, now - due)
        self._drain(now)
        if self._rebase and self.pending:
            self._take_time()
        self.ticks += 1
        flags = 0
        if self.ended:
            tau = (0.0, 0.0)
            self._set_mode("ended", "END from the controller: zero torque")
            flags = P.END
        elif now - self.cmd_wall > self.timeout:
            tau = (0.0, 0.0)
            self._set_mode("timeout", f"no command for {now - self.cmd_wall:.4f} s "
                           f"(timeout {self.timeout:g} s): zero torque")
            flags = P.TIMEOUT
        else:
            t = self._t() + 1e-9 * self.h
            pending = self.pending
            while pending and pending[0].t <= t:       # the newest command due by now
                self.cmd = pending.popleft()
            tau = self.cmd.values
            self._set_mode("commanded", "commands again")
        t = self._t()
        self._send_state(t, flags)
        self.plant.apply(*tau)
        self.trace.append((t, tau[0], tau[1], self.cmd.seq, self.cmd.t, flags))
        self.plant.advance(self.h)
        self.j += 1
        if self.ended or flags:
            if self._once:
                return False
            if self.ended:
                self.running = False        # idle: wait for the next controller
                self.ended_session, self.ctl_session = self.ctl_session, None
        return True

    def _wait(self, target):
        """Until *target*: without :attr:`spin` sleep in select() and read what arrives (the
        tick may be the timer slack late, well inside the half step the link allows); with
        it sleep until *spin* before and spin on the clock (bounded: at most *spin* < h per
        tick, never a loop that holds the CPU)."""
        clock = time.perf_counter
        now = clock()
        if self.spin:                    # a rig: sleep, then spin; the tick reads the socket
            if target - now > self.spin:     # (a command is then no wake-up of this process:
                time.sleep(target - now - self.spin)   # cheaper for the sender, too)
            while clock() < target:
                pass
            return
        while now < target:
            r, _, _ = select.select([self.sock], [], [], target - now)
            if r:                        # read early, so the tick finds little to do
                self._drain(clock())
            now = clock()

    def serve(self, duration=None, once=False):
        """:meth:`run` (no cyclic garbage collection meanwhile), then close the socket."""
        try:
            with quiet_gc():
                return self.run(duration, once)
        finally:
            self.sock.close()

    def report(self):
        """Counts, transitions, round-trip statistics and tick lateness, as plain data."""
        from .stats import describe_ns
        return {"robot_id": self.id, "address": f"udp://{self.address[0]}:{self.address[1]}",
                "session": self.session, "start_delay": self.start_delay, "ticks": self.ticks,
                "ticks_late": self.late,
                "max_lateness": self.max_lateness, "received": self.received,
                "accepted": self.accepted, "sent": self.sent, "hellos": self.hellos,
                "send_errors": self.send_errors, "seq_sent": self.seq,
                "faults": {**self.counts, "lost": self.track.lost},
                "seq_first": self.track.first, "seq_last": self.track.last, "transitions": self.transitions,
                "round_trip": describe_ns(self.rtt_ns, self.rtt_count)}

    def write_trace(self, path):
        """CSV of every tick kept: t [s], tau_l, tau_r [N.m] applied, command seq, flags."""
        with open(path, "w") as f:
            f.write("t,tau_l,tau_r,command_seq,command_t,flags\n")
            for row in self.trace:
                f.write("%r,%r,%r,%d,%r,%d\n" % row)


def _age_ns(ancillary):
    """[ns] since the datagram arrived, from its SO_TIMESTAMPNS stamp (CLOCK_REALTIME, so only
    differences to the real-time clock now are used), or None without a sane stamp."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= 16:
            sec, nsec = struct.unpack_from("@qq", data)
            age = time.time_ns() - (sec * 1_000_000_000 + nsec)
            return age if 0 <= age < 1_000_000_000 else None
    return None


def dump(report, path):
    """Write a report (plain data) as JSON."""
    with open(path, "w") as f:
        json.dump(report, f, indent=2)
        f.write("\n")
