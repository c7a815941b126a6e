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

What it takes is :class:`.inbox.Inbox`'s: every datagram in exactly one class, the
torques clamped to ``torque_limit`` (counted), at most :data:`.inbox.PENDING_MAX`
commands waiting.  A tick whose own command (dated by the tick, within half a step) had
not arrived applies the previous one (``ticks_held``); a command that arrives after its
tick is never applied out of order (``commands_late``: skipped for the newer one).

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
import time
from collections import deque

from . import protocol as P
from .inbox import SO_TIMESTAMPNS, Inbox, advance_grid, age_ns as _age_ns  # noqa: F401 (their old place)
from .plant import FmuPlant  # noqa: F401 (its old place)
from .peer import TRANSITIONS_KEPT
from .auth import check_key
from .timing import new_session, quiet_gc, udp_socket

#: The most the ticks' grid moves earlier per tick, in steps (:func:`.inbox.advance_grid`):
#: 1 % of h, so a 5 ms correction takes 500 ticks, each tick 10 us earlier than the last.
GRID_RATE = 0.01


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
        [s] before each tick spent spinning on the clock instead of sleeping
        (0 .. h/2; bounded: at most *spin* per tick).
    torque_limit : float
        [N.m] the largest torque applied (> 0, finite; default :data:`.protocol.TORQUE_LIMIT`).
    key : bytes, optional
        The pre-shared key (:func:`.auth.load_key`): every datagram authenticated
        (:mod:`.auth`; required beyond the loopback, docs/hil.md).
    """

    def __init__(self, robot_id, plant, bind=("127.0.0.1", 0), step_size=1e-3, timeout=0.05,
                 echo=print, spin=0.0, torque_limit=P.TORQUE_LIMIT, key=None):
        if not 1 <= robot_id <= 65535:
            raise ValueError(f"robot id {robot_id!r} must be in 1 .. 65535")
        for name, v in (("step size", step_size), ("timeout", timeout),
                        ("torque limit", torque_limit)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or \
                    not (v > 0 and math.isfinite(v)):
                raise ValueError(f"{name} {v!r} must be a finite number > 0")
        if isinstance(spin, bool) or not isinstance(spin, (int, float)) or \
                not 0 <= spin <= 0.5 * step_size:
            raise ValueError(f"spin {spin!r} s must be a number in 0 .. half the step size "
                             f"{0.5 * step_size:g} s")
        self.spin, self.torque_limit = float(spin), float(torque_limit)
        self.id, self.plant, self.h, self.timeout = robot_id, plant, step_size, timeout
        self.echo = echo
        check_key(key, [bind[0]])
        self.key = key
        self.sock = udp_socket(bind)
        self.address = self.sock.getsockname()
        try:                             # the kernel stamps each datagram's arrival
            self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self._stamps = socket.CMSG_SPACE(16)
        except (TypeError, OSError):
            self._stamps = 0
        self.start_delay = None          # [s] from its arrival to the robot taking it
        self.grid_advanced = 0.0         # [s] the ticks' grid moved earlier (Inbox.advance_grid)
        self.session = new_session()
        self.seq = 0
        self.buf = bytearray(P.MAX_DATAGRAM)
        self.sent = self.send_errors = 0
        self.transitions = []            # the first TRANSITIONS_KEPT, then the last ones:
        self.last_transitions = deque(maxlen=TRANSITIONS_KEPT)   # a forger cycling sessions
        self.n_transitions = 0                                   # cannot grow them
        self.ticks = self.late = self.ticks_held = self.commands_late = 0
        self.max_lateness = 0.0
        self.trace = deque(maxlen=600_000)
        self.stop_requested = False
        self._once = False
        self.cmd = None                  # the command applied (Message)
        self.running = False
        self.mode = "idle"
        self.wall0 = None
        self.inbox = Inbox(self)

    # -- messages ---------------------------------------------------------------------
    def _send_state(self, t, flags, handshake=None):
        """A state at *t*; with a key tagged under *handshake* (a HELLO's answer) or the
        followed session's ``(nonce, K_s)``."""
        hs = handshake or (self.inbox.auth.current if self.key is not None else None)
        if self.key is not None and hs is None:
            return                       # no session to tag it for (never while running)
        self.seq += 1
        pending = self.inbox.pending
        cmd = pending[-1] if pending else self.cmd
        msg = P.encode(P.STATE, self.id, self.session, self.seq, time.monotonic_ns(), t,
                       P.clip(self.plant.state()), echo_seq=cmd.seq if cmd else 0,
                       echo_ns=cmd.sent_ns if cmd else 0, flags=flags,
                       nonce=hs[0] if hs else 0, key=hs[1] if hs else None)
        try:
            self.sock.sendto(msg, self.inbox.peer)
            self.sent += 1
        except OSError:          # no route, buffer full: the controller sees a gap
            self.send_errors += 1

    def _drain(self, now):
        """Take every waiting datagram; return the first command that starts an idle robot."""
        return self.inbox.drain(self.sock, self.buf, self._stamps, now)

    def _t(self):
        return self.t_base + (self.j - self.j_base) * self.h

    def _log(self, text):
        t = self._t() if self.running else None
        wall = time.perf_counter() - self.wall0 if self.wall0 is not None else 0.0
        entry = {"t": t, "wall": wall, "event": text}
        self.n_transitions += 1          # the first and the last TRANSITIONS_KEPT are kept
        (self.transitions if len(self.transitions) < TRANSITIONS_KEPT
         else self.last_transitions).append(entry)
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
        self.running, self.inbox.ended = True, False
        self.a0 = time.perf_counter()
        self.j = self.j_start = self.j_base = 0
        self.t_base = m.t
        peer = self.inbox.peer
        self._set_mode("commanded", f"first command from {peer[0]}:{peer[1]}")

    def _take_time(self):
        """Take the controller's time (:meth:`.inbox.Inbox.take_time`): from the next tick
        on, its command's time; at the start of a run the ticks' grid from its arrival."""
        t, arrival = self.inbox.take_time()
        self.j_base, self.t_base = self.j, t
        if arrival is not None and 0.0 <= self.a0 - arrival < 0.5:
            self.start_delay = self.a0 - arrival
            self.a0 = arrival

    def _tick(self, now):
        """One tick; False when the run is over (*once*)."""
        due = self.a0 + (self.j - self.j_start) * self.h
        if now - due > 0.5 * self.h:
            self.late += 1
            self.max_lateness = max(self.max_lateness, now - due)
        self._drain(now)
        inbox = self.inbox
        if inbox.rebase and inbox.pending:
            self._take_time()
        step = advance_grid(inbox, GRID_RATE * self.h)
        if step:                         # a little earlier each tick: no burst of ticks
            self.a0 -= step
            self.grid_advanced += step
        self.ticks += 1
        flags = 0
        t = self._t()
        if inbox.ended:
            tau = (0.0, 0.0)
            self._set_mode("ended", "END from the controller: zero torque")
            flags = P.END
        elif now - inbox.cmd_wall > self.timeout:
            tau = (0.0, 0.0)
            self._set_mode("timeout", f"no command for {now - inbox.cmd_wall:.4f} s "
                           f"(timeout {self.timeout:g} s): zero torque")
            flags = P.TIMEOUT
        else:
            self._due_command(t)
            tau = self.cmd.values
            self._set_mode("commanded", "commands again")
        self._send_state(t, flags)
        self.plant.apply(*tau)
        self.trace.append((t, tau[0], tau[1], self.cmd.seq, self.cmd.t, flags))
        self.plant.advance(self.h)
        self.j += 1
        if inbox.ended or flags:
            if self._once:
                return False
            if inbox.ended:
                self.running = False        # idle: wait for the next controller
                inbox.end_session()
        return True

    def _due_command(self, t):
        """The command of the tick at *t* (dated within half a step of it) becomes the one
        applied; without one the previous is held (``ticks_held``).  A command dated
        before that, found only now, came after its tick: never applied out of order
        (``commands_late``)."""
        pending, half = self.inbox.pending, 0.5 * self.h
        own = False
        while pending and pending[0].t <= t + half:
            m = pending.popleft()
            if m.t < t - half and m is not self.cmd:
                self.commands_late += 1
            else:
                self.cmd, own = m, True
        if not own:
            self.ticks_held += 1

    def _wait(self, target):
        """Until *target*, asleep: the tick reads the socket (an arriving command wakes
        nobody: one wake-up per tick, the least CPU per tick, and a cheaper ``sendto`` for
        the sender; the round trip is measured to the kernel's arrival stamp all the same);
        with :attr:`spin` sleep until *spin* before and spin on the clock for the rest
        (bounded: at most *spin* <= h/2 per tick, never a loop that holds the CPU)."""
        clock = time.perf_counter
        left = target - clock() - self.spin
        if left > 0:
            time.sleep(left)
        if self.spin:
            while clock() < target:
                pass

    def serve(self, duration=None, once=False):
        """:meth:`run` (no cyclic garbage collection meanwhile), then close the socket."""
        try:
            with quiet_gc():
                return self.run(duration, once)
        finally:
            self.sock.close()

    def report(self):
        """Counts, transitions, round-trip statistics and tick lateness, as plain data."""
        return report(self)

    def write_trace(self, path):
        """CSV of every tick kept: t [s], tau_l, tau_r [N.m] applied, command seq, flags."""
        write_trace(self.trace, path)

def report(robot):
    """:meth:`RobotSide.report` of *robot*."""
    from .stats import describe_ns
    r, inbox = robot, robot.inbox
    return {"robot_id": r.id, "address": f"udp://{r.address[0]}:{r.address[1]}",
            "session": r.session, "authenticated": r.key is not None,
            "start_delay": r.start_delay, "grid_advanced": r.grid_advanced, "ticks": r.ticks, "ticks_late": r.late,
            "ticks_held": r.ticks_held, "commands_late": r.commands_late,
            "torque_limit": r.torque_limit, "max_lateness": r.max_lateness, **inbox.report(),
            "sent": r.sent, "send_errors": r.send_errors, "seq_sent": r.seq,
            "transitions": r.transitions + list(r.last_transitions),
            "transitions_count": r.n_transitions,
            "round_trip": describe_ns(inbox.rtt_ns, inbox.rtt_count)}


def dump(report, path):
    """Write a report (plain data) as JSON."""
    with open(path, "w") as f:
        json.dump(report, f, indent=2)
        f.write("\n")


def write_trace(trace, path):
    """*trace* rows (t, tau_l, tau_r, command seq, command t, flags) as CSV at *path*."""
    with open(path, "w") as f:
        f.write("t,tau_l,tau_r,command_seq,command_t,flags\n")
        for row in trace:
            f.write("%r,%r,%r,%d,%r,%d\n" % row)
