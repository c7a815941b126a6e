"""The controller side of the link: robots on the network instead of plants in the system.

:func:`plan` takes a system (the paper's .ssp, a scenario) and the robots'
addresses and returns the system without the robot plants it replaces, plus one
:class:`RobotSpec` per robot saying which controller inputs its state feeds and
which outputs give its torques.  :class:`Link` is an ``on_step`` hook of the
project's runner (:func:`formation_fmu.simulate`): the runner stays generic
and steps the leader and the controllers; at every communication point ``t_k``
the link

1. sends each robot the torque command for ``t_k`` (the controller's output,
   computed from the state received at ``t_(k-1)``), held or zero as below;
2. waits until a state for ``t_k`` has arrived from every robot, or until the
   point's deadline ``S0 + (k + 1/2) h`` (``S0``: the wall time of the first
   command), never proceeding before ``S0 + (k - 1/2) h``: the run is paced to
   the wall clock at one point per step;
3. validates every datagram (:func:`.protocol.decode`, the sender's address and
   robot id, the session and sequence numbers, the age) and sets the newest
   fresh state as the controller's inputs for the step from ``t_k``.

Fault handling, per robot.  A state is *fresh* at ``t_k`` when ``t_k - t_state
<= max_age``; a message older than that is *stale* and dropped, as are
duplicates and out-of-order sequence numbers (:class:`.protocol.SeqTracker`),
malformed datagrams, other robots' ids and other senders.  The command at
``t_k`` is the controller's torque when the inputs of ``t_(k-1)`` were fresh
(mode *connected*); otherwise the last such torque is held (mode *holding*)
while less than ``hold_time`` [s] of wall time has passed since the last fresh
state, and zero torque (mode *safe_stop*, flag SAFE_STOP) follows until a fresh
state arrives.  Each change of mode is logged with its time.  At the stop time
every robot gets END (zero torque).

The state at ``t_k`` reaches the controller's step from ``t_k`` and its torque
the robot's step from ``t_(k+1)``: the same exchange as a Jacobi run with the
plants inside the system (docs/architecture.md), so with every message in time
the link computes what the offline run computes.
"""
import math
import select
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from typing import List, Tuple

import numpy as np

from ...errors import FormationError
from . import protocol as P
from .timing import SPIN, new_session, quiet_gc, udp_socket

STATE_NAMES = tuple(n for n, _ in P.VALUES[P.STATE])
COMMAND_NAMES = tuple(n for n, _ in P.VALUES[P.COMMAND])
MODES = ("connected", "holding", "safe_stop")
#: The link's columns per robot (``component.NAME``): the state used, the command sent,
#: the mode (0 connected, 1 holding, 2 safe stop), the state's age [s].
COLUMNS = STATE_NAMES + ("tau_l", "tau_r", "link_mode", "state_age")
_TAU, _MODE, _AGE = COLUMNS.index("tau_l"), COLUMNS.index("link_mode"), COLUMNS.index("state_age")
#: Transitions kept per robot in full: the first ones and the last ones (all are counted).
TRANSITIONS_KEPT = 1000
#: Points whose timings (and datagrams whose one-way latency) are collected before they go
#: to the run's statistics (:class:`.stats.Samples`) at once.
TIMING_BLOCK = 4096
#: The controller's latencies per step (:meth:`Link.latencies`).
LATENCIES = ("step", "receive_set", "runner", "send")
#: Fault classes the controller side counts (every one drops the datagram but "lost").
FAULTS = P.DECODE_FAULTS + ("foreign_source", "foreign_id", "duplicate", "out_of_order",
                            "stale", "lost")


class LinkError(FormationError, RuntimeError):
    """The link could not be set up or a robot did not answer (the run did not start)."""


@dataclass
class RobotSpec:
    """One robot of the link.

    Attributes
    ----------
    url : str
        ``udp://HOST:PORT`` as given.
    address : (str, int)
    robot_id : int
        1-based position in the robot list (``formation hil robot --id``).
    component : str
        The plant component it replaces.
    feeds : list of (int, str)
        ``(index into the state values, "component.input")`` for each connection
        the plant's outputs had.
    torque : (str, str)
        The outputs that were connected to the plant's ``tau_l`` and ``tau_r``.
    """
    url: str
    address: Tuple[str, int]
    robot_id: int
    component: str
    feeds: List[Tuple[int, str]] = field(default_factory=list)
    torque: Tuple[str, str] = ("", "")


def _is_robot(comp):
    names = {c.name: c.kind for c in comp.connectors}
    return all(names.get(n) == "output" for n in STATE_NAMES) and all(
        names.get(n) == "input" for n in COMMAND_NAMES)


def plan(system, urls, bind="127.0.0.1"):
    """The system without the plants the robots replace, and the robots.

    Parameters
    ----------
    system : formation_fmu.ssp.model.System
    urls : list of str
        ``udp://HOST:PORT`` (optionally ``#component``), robot ids 1, 2, ... in
        this order.  Without ``#component`` the i-th robot replaces the i-th
        plant in SSD order (a component with outputs x, y, theta, v, omega and
        inputs tau_l, tau_r); plants left over stay simulated in the system.
    bind : str
        The controller side's local address; a robot address that is not on
        the loopback needs a *bind* that is not either (docs/hil.md).

    Returns
    -------
    (System, list of RobotSpec)

    Raises
    ------
    ValueError
        a bad URL, an unknown or duplicate component, a plant connection the
        link cannot carry; the message names it.
    """
    from ...ssp.model import System
    if not urls:
        raise ValueError("--robots: no robot address given")
    plants = [name for name, comp in system.components.items() if _is_robot(comp)]
    specs, used = [], set()
    for i, url in enumerate(urls, start=1):
        host, port, comp = P.parse_address(url, "--robots")
        if P.is_loopback(host) != P.is_loopback(bind) and bind not in ("0.0.0.0", "::"):
            raise ValueError(f"--robots {url}: the controller side is bound to {bind}; a robot "
                             f"at {host} needs --bind with an address of the interface towards "
                             "it (docs/hil.md, 'Addresses')")
        if comp is None:
            free = [p for p in plants if p not in used]
            if not free:
                raise ValueError(f"--robots {url}: robot {i}, but the system has only "
                                 f"{len(plants)} robot plant(s) ({', '.join(plants) or 'none'})")
            comp = free[0]
        elif comp not in system.components or not _is_robot(system.components[comp]):
            raise ValueError(f"--robots {url}: {comp!r} is not a robot plant of the system "
                             f"(plants: {', '.join(plants) or 'none'})")
        if comp in used:
            raise ValueError(f"--robots {url}: {comp} is already replaced by another robot")
        used.add(comp)
        specs.append(RobotSpec(url, (host, port), i, comp))
    kept = []
    by_comp = {s.component: s for s in specs}
    for con in system.connections:
        src, dst = by_comp.get(con.start_element), by_comp.get(con.end_element)
        where = (f"connection {con.start_element}.{con.start_connector} -> "
                 f"{con.end_element}.{con.end_connector}")
        if src is not None and dst is not None:
            raise ValueError(f"{where}: connects two robots; the link carries robot <-> "
                             "controller only")
        if src is not None:
            if con.start_connector not in STATE_NAMES:
                raise ValueError(f"{where}: the link carries {', '.join(STATE_NAMES)} from a "
                                 f"robot, not {con.start_connector}")
            src.feeds.append((STATE_NAMES.index(con.start_connector),
                              f"{con.end_element}.{con.end_connector}"))
        elif dst is not None:
            if con.end_connector not in COMMAND_NAMES:
                raise ValueError(f"{where}: the link carries {', '.join(COMMAND_NAMES)} to a "
                                 f"robot, not {con.end_connector}")
            t = list(dst.torque)
            t[COMMAND_NAMES.index(con.end_connector)] = f"{con.start_element}.{con.start_connector}"
            dst.torque = tuple(t)
        else:
            kept.append(con)
    for s in specs:
        missing = [n for n, src in zip(COMMAND_NAMES, s.torque) if not src]
        if missing:
            raise ValueError(f"{s.component}: input(s) {', '.join(missing)} not connected; "
                             "the robot's torques must come from the system")
    comps = {n: c for n, c in system.components.items() if n not in by_comp}
    reduced = System(system.name, comps, kept, system.experiment, system.path, system.workdir)
    return reduced, specs


class _Peer:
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
        self.received = self.accepted = self.sent = self.send_errors = 0
        self.state = None            # newest accepted Message
        self.queue = deque(maxlen=64)  # accepted, not yet used (t ascending)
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

    def send(self, kind_flags, t, tau, now_ns):
        self.seq += 1
        used = self.used
        msg = P.encode(P.COMMAND, self.id, self.session, self.seq, now_ns, t, tau,
                       echo_seq=used.seq if used else 0, echo_ns=used.sent_ns if used else 0,
                       flags=kind_flags)
        try:
            self.sock.sendto(msg, self.addr)
            self.sent += 1
        except OSError:               # buffer full, no route: the robot sees a gap
            self.send_errors += 1


class Link:
    """The ``on_step`` hook that puts robots on the network in the loop (module documentation).

    Parameters
    ----------
    specs : list of RobotSpec
        From :func:`plan`.
    start_time, stop_time, step_size : float
        [s] of the run (the runner's).
    hold_time : float
        [s] of wall time the last good torque is held without a fresh state.
    max_age : float
        [s] of simulated time a state may be older than the point using it.
    bind : str
        Local address of the controller side's sockets.
    connect_timeout : float
        [s] to wait for every robot's answer before the run.
    echo : callable or None
        Called with one line per mode change and at the end.
    spin : float
        [s] polling the sockets instead of sleeping from *spin* before to *spin* after the
        time the states of a point are due (``S0 + k h``): no wake-up latency for the
        states (0 .. h/4; bounded: at most ``2 spin`` per point; default 0, sleep).
    every : int
        The run records a row every *every* points (and the last one): the rows the
        link's columns are kept for (``Simulation.every``).
    history : bool
        Keep every point's timings (``wake_ns``, ``entry_ns``, ``ready_ns``,
        ``sent_ns``, :meth:`latencies`; 32 bytes a point); without, memory does
        not grow with the run (the report's statistics are bounded either way).

    Memory.  As the runner's extra columns (``names``, :meth:`open`, :meth:`fill`:
    :mod:`formation_fmu.cosim.output`) the link keeps its columns of the rows not
    yet handed to the run's sinks only (one chunk); the report's figures are
    running counts (points per mode, faults), the first and last
    :data:`TRANSITIONS_KEPT` transitions per robot and bounded latency statistics
    (:class:`.stats.Samples`): nothing grows with the run but the history asked for.
    """

    def __init__(self, specs, start_time, stop_time, step_size, hold_time=0.02, max_age=0.002,
                 bind="127.0.0.1", connect_timeout=10.0, echo=print, spin=0.0, every=1,
                 history=True):
        for name, v in (("hold_time", hold_time), ("max_age", max_age),
                        ("connect_timeout", connect_timeout), ("spin", spin)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0 or (v == 0 and name == "connect_timeout"):
                raise ValueError(f"--{name.replace('_', '-')} = {v!r}: must be a finite number "
                                 f"of seconds >= 0{' (> 0)' if name == 'connect_timeout' else ''}")
        if spin > 0.25 * step_size:     # at most half of each step polling, plus the step:
            raise ValueError(f"--spin = {spin!r}: at most a quarter of the step size "
                             f"({0.25 * step_size:g} s): a real-time process that polls "
                             "more meets the kernel's real-time throttling (stalls of "
                             "50 ms, docs/hil.md)")
        self.t0, self.h = start_time, step_size
        self.n = int(round((stop_time - start_time) / step_size))
        self.hold_time, self.max_age = float(hold_time), float(max_age)
        self.connect_timeout = connect_timeout
        self.spin = float(spin)
        self.echo = echo
        self.session = new_session()
        self.buf = bytearray(P.MAX_DATAGRAM)
        self.mv = memoryview(self.buf)
        self.peers = []
        try:
            for i, s in enumerate(specs):
                p = _Peer(s, bind, self.n + 1, i * len(COLUMNS))
                p.session = self.session
                self.peers.append(p)
        except LinkError:
            self.close()
            raise
        from .stats import Samples
        self.every = int(every)
        self.names = [f"{p.spec.component}.{c}" for p in self.peers for c in COLUMNS]
        self.ring = None                          # the columns of the rows not handed over
        self.history = bool(history)
        n = self.n + 1
        # per point: hook entered, commands sent, wait ended, inputs set (hook returns)
        self.raw = np.zeros((TIMING_BLOCK, 4), np.int64)     # the last TIMING_BLOCK points
        self.raw_blocks = []                                 # earlier ones (history)
        self.lat = np.zeros((TIMING_BLOCK, len(LATENCIES)), np.int64)
        self.n_lat = 0
        self.latency = {name: Samples(n) for name in LATENCIES}
        self.missed = 0                           # points that went on at the deadline
        self.late = 0                             # points entered after their deadline
        self.max_lateness = 0.0
        self.S0 = None
        self.k = -1
        self.t_point = start_time

    def __repr__(self):
        return "the robot link (" + ", ".join(f"{p.spec.component} = {p.spec.url}"
                                          for p in self.peers) + ")"

    # -- the runner's extra columns (formation_fmu.cosim.output) ------------------------
    def open(self, capacity):
        """Hold the link's columns of *capacity* rows (the runner's row buffer)."""
        self.ring = np.full((capacity, len(self.names)), np.nan)

    def fill(self, block, row):
        """Write the link's columns of rows ``row ..`` into *block*; forget them."""
        ring = self.ring
        slots = np.arange(row, row + len(block)) % len(ring)
        block[:] = ring[slots]
        ring[slots] = np.nan

    def _slot(self, k):
        """The ring row of point *k*'s row, or None (a point without a row, no ring)."""
        if self.ring is None:
            return None
        every = self.every
        if k % every == 0:
            row = k // every
        elif k == self.n:
            row = k // every + 1
        else:
            return None
        return self.ring[row % len(self.ring)]

    # -- timings ---------------------------------------------------------------------------
    def _timing(self, col):
        if not self.history:
            raise RuntimeError("the link keeps every point's timings only with history=True "
                               "(run(..., keep=True)); report()['latency'] has their statistics")
        k = self.k
        parts = self.raw_blocks + [self.raw[:k % TIMING_BLOCK + 1]] if k >= 0 else []
        return (np.concatenate(parts)[:, col] if parts else np.zeros(0, np.int64))

    wake_ns = property(lambda self: self._timing(2), doc="[ns] the wait for point k ended")
    ready_ns = property(lambda self: self._timing(3), doc="[ns] point k's inputs set")
    entry_ns = property(lambda self: self._timing(0), doc="[ns] point k's hook entered")
    sent_ns = property(lambda self: self._timing(1), doc="[ns] point k's commands sent")

    def _latency(self, k, entry, sent):
        """Point k - 1's latencies (:meth:`latencies`), now that point k's commands are sent."""
        prev = self.raw[(k - 1) % TIMING_BLOCK]
        wake, ready = int(prev[2]), int(prev[3])
        self.lat[self.n_lat] = (sent - wake, ready - wake, entry - ready, sent - entry)
        self.n_lat += 1
        if self.n_lat == TIMING_BLOCK:     # here, between the commands and the wait:
            self._flush_latency()          # the statistics' work is not inside a step
        for p in self.peers:
            if p.n_one_way >= TIMING_BLOCK // 2:
                p.flush_one_way()

    def _flush_latency(self):
        for i, name in enumerate(LATENCIES):
            self.latency[name].add(self.lat[:self.n_lat, i])
        self.n_lat = 0

    # -- before the run ------------------------------------------------------------------
    def connect(self):
        """HELLO every robot (every 20 ms) until each answered with a valid state.

        Raises
        ------
        LinkError
            naming the robots that did not answer within ``connect_timeout``.
        """
        clock = time.perf_counter
        end = clock() + self.connect_timeout
        self.t_point = self.t0
        waiting = list(self.peers)
        next_hello = 0.0
        while waiting:
            now = clock()
            if now >= end:
                names = ", ".join(f"robot {p.id} at {p.spec.url}" for p in waiting)
                raise LinkError(f"no answer within {self.connect_timeout:g} s from {names} "
                                "(is `formation hil robot` running there?)")
            if now >= next_hello:
                for p in waiting:
                    p.send(P.HELLO, self.t0, (0.0, 0.0), time.monotonic_ns())
                next_hello = now + 0.02
            select.select([p.sock for p in waiting], [], [], max(0.0, min(end, next_hello) - now))
            for p in waiting:
                self._drain(p, self.t0)
            waiting = [p for p in waiting if p.state is None]
        for p in self.peers:
            p.fresh_wall = clock()

    # -- the hook --------------------------------------------------------------------------
    def __call__(self, step):
        clock_ns = time.perf_counter_ns
        entry = clock_ns()
        k, t = step.index, step.time
        self.k = k
        i = k % TIMING_BLOCK
        if i == 0 and k and self.history:
            self.raw_blocks.append(self.raw.copy())
        raw = self.raw[i]
        raw[:] = (entry, 0, 0, 0)
        rec = self._slot(k)
        self.rec = rec
        peers = self.peers
        if k == 0:                       # the robots start at the first command, sent
            self.tau0 = [(step.get(p.spec.torque[0]), step.get(p.spec.torque[1]))
                         for p in peers]          # with the second: after the first doStep
        elif k == 1:
            self.S0 = entry * 1e-9
            rec0 = self._slot(0)
            for p, tau in zip(peers, self.tau0):
                p.good = tau
                p.send(0, self.t0, tau, time.monotonic_ns())
                if rec0 is not None:
                    c = p.column + _TAU
                    rec0[c], rec0[c + 1] = tau
                    rec0[p.column + _MODE] = 0
                p.points[0] += 1
        if k and not step.last:
            for p in peers:
                self._command(p, step, t, entry * 1e-9)
        sent = clock_ns()
        raw[1] = sent
        if k:
            self._latency(k, entry, sent)
        self.t_point = t
        if k:
            self._wait(k, t)
        raw[2] = clock_ns()
        limit = t - self.max_age - 1e-9 * self.h
        due = t + 1e-9 * self.h
        for p in peers:
            self._drain(p, t)
            q, m = p.queue, p.current
            while q and q[0].t <= due:        # the newest state for t_k (a late point goes
                m = q.popleft()               # through the queued states one by one)
            if (m is None or m.t < limit) and q:
                m = q.popleft()               # only newer ones: the earliest
            p.current = m
            p.fresh = m is not None and m.t >= limit
            if p.fresh:
                p.fresh_wall = raw[2] * 1e-9
            if p.fresh and m is not p.used:
                values = m.values
                for i, name in p.spec.feeds:
                    step.set(name, values[i])
                p.used = m
            if m is not None and rec is not None:
                c = p.column
                rec[c:c + len(STATE_NAMES)] = m.values
                rec[c + _AGE] = t - m.t
        if step.last:
            now_ns = time.monotonic_ns()
            for p in peers:
                p.send(P.END, t, (0.0, 0.0), now_ns)
                mode = MODES.index(p.mode)
                if rec is not None:
                    c = p.column + _TAU
                    rec[c] = rec[c + 1] = 0.0
                    rec[p.column + _MODE] = mode
                p.points[mode] += 1
        raw[3] = clock_ns()

    def _command(self, p, step, t, now):
        """Send robot *p* its command for *t*: the controller's torque, held, or zero."""
        if p.fresh:                   # still the previous point's: the inputs tau came from
            tau = (step.get(p.spec.torque[0]), step.get(p.spec.torque[1]))
            p.good = tau
            mode, flags = "connected", 0
        elif now - p.fresh_wall <= self.hold_time:
            tau, mode, flags = p.good, "holding", 0
        else:
            tau, mode, flags = (0.0, 0.0), "safe_stop", P.SAFE_STOP
        if mode != p.mode:
            self._transition(p, t, now, mode)
        p.send(flags, t, tau, time.monotonic_ns())
        rec, i = self.rec, MODES.index(mode)
        if rec is not None:
            c = p.column + _TAU
            rec[c], rec[c + 1] = tau
            rec[p.column + _MODE] = i
        p.points[i] += 1

    def _transition(self, p, t, now, mode):
        age = (t - p.current.t) if p.current is not None else math.nan
        why = {"connected": "fresh state again",
               "holding": f"no fresh state (newest {age * 1e3:.1f} ms old): holding the last "
                          "torque",
               "safe_stop": f"no fresh state for {now - p.fresh_wall:.4f} s > hold time "
                            f"{self.hold_time:g} s: zero torque"}[mode]
        entry = {"robot": p.id, "t": t, "wall": now - self.S0, "from": p.mode, "to": mode,
                 "why": why}
        p.add_transition(entry)
        p.mode = mode
        if self.echo is not None:
            self.echo(f"link: robot {p.id} ({p.spec.component}) t = {t:.3f} s, wall "
                      f"{entry['wall']:.3f} s: {p.mode}: {why}")

    def _wait(self, k, t):
        """Until every robot's newest state is for *t* (or later), within the point's window."""
        clock = time.perf_counter
        h = self.h
        earliest = self.S0 + (k - 0.5) * h
        deadline = self.S0 + (k + 0.5) * h
        now = clock()
        if now > deadline:
            self.late += 1
            self.max_lateness = max(self.max_lateness, now - deadline)
            return
        want = t - 1e-9 * h
        socks = [p.sock for p in self.peers]
        due = self.S0 + k * h                # the robots send the states of t_k then
        spin_from, spin_to = ((due - self.spin, min(deadline, due + self.spin)) if self.spin
                              else (0.0, 0.0))  # no spin: sleep until the deadline
        while True:
            for p in self.peers:
                self._drain(p, t)
            if all(p.state is not None and p.state.t >= want for p in self.peers):
                break
            now = clock()
            if now >= deadline:
                self.missed += 1
                return
            if now < spin_from:       # sleep until the spin window, woken by any datagram
                select.select(socks, [], [], spin_from - now)
            elif now >= spin_to:      # past the window: sleep until the deadline
                select.select(socks, [], [], deadline - now)
            # inside the window [due - spin, due + spin]: poll again (at most 2 spin per point)
        now = clock()
        if now < earliest:           # a robot ahead of the wall clock: keep the pace
            if earliest - now > SPIN:
                time.sleep(earliest - now - SPIN)
            while clock() < earliest:
                pass

    def _drain(self, p, t):
        """Read every datagram waiting for robot *p*; keep the newest valid fresh state."""
        sock, buf, mv = p.sock, self.buf, self.mv
        counts = p.counts
        limit = t - self.max_age - 1e-9 * self.h
        while True:
            try:
                n, addr = sock.recvfrom_into(buf)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:          # e.g. ICMP port unreachable reported on the socket
                continue
            rx = time.monotonic_ns()
            p.received += 1
            if addr != p.addr:
                counts["foreign_source"] += 1
                continue
            try:
                m = P.decode(mv[:n])
            except P.ProtocolError as exc:
                counts[exc.fault] += 1
                continue
            if m.robot_id != p.id:
                counts["foreign_id"] += 1
                continue
            if m.kind != P.STATE:
                counts["bad_kind"] += 1
                continue
            if m.session != p.track.session and m.t < limit:
                counts["stale"] += 1         # an old session's leftover: not a restart
                continue
            new_session = m.session != p.track.session and p.track.session is not None
            verdict = p.track.classify(m.session, m.seq)
            if verdict != "new":
                counts[verdict] += 1
                continue
            if m.t < limit:
                counts["stale"] += 1
                continue
            if new_session:
                p.sessions += 1
            if new_session and self.echo is not None:
                self.echo(f"link: robot {p.id} ({p.spec.component}) t = {t:.3f} s: new robot "
                          f"session {m.session:#010x} (the robot restarted)")
            p.accepted += 1
            p.state, p.state_rx_ns = m, rx
            p.queue.append(m)
            p.one_way_ns(rx, m.sent_ns)

    # -- after the run -------------------------------------------------------------------
    def end(self):
        """Send END (zero torque) to every robot: after a failed or interrupted run."""
        now_ns = time.monotonic_ns()
        for p in self.peers:
            p.send(P.END, self.t_point, (0.0, 0.0), now_ns)

    def close(self):
        """Close every socket (idempotent)."""
        for p in self.peers:
            p.sock.close()

    def latencies(self):
        """Per-step controller latency [ns] from the end of the wait of point k to the
        commands of point k+1 sent (receive, set, doStep, get, send), and its parts: every
        point's (``history=True``; RuntimeError without)."""
        k = self.k
        if k < 1:
            return {}
        wake, ready, entry, sent = self.wake_ns, self.ready_ns, self.entry_ns, self.sent_ns
        return {"step": sent[1:k + 1] - wake[:k],
                "receive_set": ready[:k] - wake[:k],
                "runner": entry[1:k + 1] - ready[:k],
                "send": sent[1:k + 1] - entry[1:k + 1]}

    def report(self):
        """Plain data: per robot counts, transitions and one-way latency; the step latency."""
        robots = []
        for p in self.peers:
            counts = dict(p.counts)
            counts["lost"] = p.track.lost
            robots.append({
                "robot_id": p.id, "url": p.spec.url, "component": p.spec.component,
                "received": p.received, "accepted": p.accepted, "sent": p.sent,
                "send_errors": p.send_errors, "seq_first": p.track.first,
                "seq_last": p.track.last, "seq_sent": p.seq,
                "faults": counts, "transitions": p.transitions,
                "transitions_count": p.n_transitions, "sessions": p.sessions,
                "points": dict(zip(MODES, p.points)),
                "one_way_us": p.one_way_stats()})
        if self.n_lat:
            self._flush_latency()
        lat = ({name: s.describe() for name, s in self.latency.items()}
               if self.k >= 1 else {})
        return {"hold_time": self.hold_time, "max_age": self.max_age, "step_size": self.h,
                "points": self.k + 1, "points_missed_deadline": self.missed,
                "points_late": self.late, "max_lateness": self.max_lateness,
                "robots": robots, "latency": lat}

    def format(self):
        """A few lines for the terminal: faults and modes per robot, the step latency."""
        from .stats import format_us
        r = self.report()
        lines = [f"  link: {len(self.peers)} robot(s), hold time {self.hold_time:g} s, max age "
                 f"{self.max_age:g} s; points {r['points']}, went on at the deadline "
                 f"{r['points_missed_deadline']}, late {r['points_late']} (max "
                 f"{r['max_lateness'] * 1e3:.3f} ms)"]
        for rb in r["robots"]:
            faults = ", ".join(f"{k} {v}" for k, v in rb["faults"].items() if v) or "none"
            modes = ", ".join(f"{k} {v}" for k, v in rb["points"].items())
            lines.append(f"  robot {rb['robot_id']} ({rb['component']}, {rb['url']}): "
                         f"received {rb['received']}, used {rb['accepted']}; faults: {faults}; "
                         f"points {modes}; transitions {rb['transitions_count']}")
        if "step" in r["latency"]:
            lines.append("  controller step (receive, set, doStep, get, send): "
                         + format_us(r["latency"]["step"]))
        return "\n".join(lines)


def run(system, robots, *, stop_time=None, step_size=None, algorithm="jacobi",
        output_interval=None, outputs=None, parameters=None, hold_time=0.02, max_age=0.002,
        bind="127.0.0.1", connect_timeout=10.0, csv_path=None, npy_path=None, keep=True,
        echo=print, on_step=None, spin=0.0):
    """Run *system* with robots on the network in place of its plants.

    The rows (the system's and the link's columns) go to the output files as the run
    goes, a chunk at a time, through the runner's sinks (:mod:`formation_fmu.cosim.output`):
    the link's columns are filled into each chunk when the runner hands it over.

    Parameters
    ----------
    system : System
    robots : list of str
        ``udp://HOST:PORT`` of each robot (:func:`plan`).
    stop_time, step_size, algorithm, output_interval, outputs, parameters
        As for :class:`formation_fmu.cosim.Simulation`; outputs of a replaced
        plant are the link's columns (always recorded).
    hold_time, max_age, bind, connect_timeout, spin
        See :class:`Link`.
    csv_path, npy_path : path, optional
        The rows' CSV or .npy file, written as the run goes (every complete chunk
        kept after a failure or an interrupt).
    keep : bool
        Keep the rows in memory too (default; the result's ``data``) and every
        point's timings (:class:`Link` ``history``).  ``keep=False`` with a file:
        memory bounded however long the run; the result's ``rows`` reads the file
        back (``data`` reads all of it when first used).
    echo : callable or None
    on_step : callable, optional
        Another ``on_step`` hook (e.g. a scenario's schedule), called after the link's.

    Returns
    -------
    (formation_fmu.cosim.RunResult, Link)
        ``data`` holds the system's rows and the link's columns
        (``follower1.x`` ... as received, the commands, modes and ages).

    Raises
    ------
    ValueError
        bad robots or options (before anything ran).
    formation_fmu.cosim.SetupError
        bad options of the runner (``keep=False`` without a file, ...).
    LinkError
        a robot did not answer.
    formation_fmu.cosim.FMUError, formation_fmu.cosim.hook.HookError, formation_fmu.cosim.Interrupted, formation_fmu.cosim.OutputError
        as :func:`formation_fmu.simulate`; ``.result`` holds the rows (with the
        link's columns; None with ``keep=False``: they are in the file),
        ``.link`` the link; every robot was sent END.
    """
    from ...cosim.hook import HookError
    from ...cosim import FMUError, Interrupted, OutputError, Simulation
    from ...cosim.simulation import check_kept
    reduced, specs = plan(system, robots, bind)
    replaced = {s.component for s in specs}
    if outputs is not None:
        outputs = [o for o in ([outputs] if isinstance(outputs, str) else outputs)
                   if o.partition(".")[0] not in replaced]
    if parameters:
        bad = [k for k in parameters if k.partition(".")[0] in replaced]
        if bad:
            raise ValueError(f"parameter {bad[0]}: {bad[0].partition('.')[0]} is a robot on the "
                             "link; give its parameters to `formation hil robot --set`")
    check_kept(keep, csv_path, npy_path)         # before any robot is contacted
    sim = Simulation(reduced, stop_time=stop_time, step_size=step_size, algorithm=algorithm,
                     outputs=outputs or None, output_interval=output_interval,
                     parameters=parameters)
    link = Link(specs, sim.start, sim.stop, sim.h, hold_time=hold_time, max_age=max_age,
                bind=bind, connect_timeout=connect_timeout, echo=echo, spin=spin,
                every=sim.every, history=keep)
    link.simulation = sim             # its parameter values (sim.value), for the metrics
    done = False
    try:
        link.connect()
        try:
            def both(step):
                link(step)
                on_step(step)
            both.__qualname__ = f"{link!r} + {on_step!r}"
            hook = link if on_step is None else both
            with quiet_gc():
                res = sim.run(progress=False, on_step=hook, csv_path=csv_path,
                              npy_path=npy_path, keep=keep, columns=link)
            done = True
        except (FMUError, HookError, Interrupted, OutputError) as exc:
            exc.link = link
            raise
    finally:
        if not done:
            link.end()
        link.close()
    return res, link
