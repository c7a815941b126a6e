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
import time


from . import protocol as P
from .peer import FAULTS, MODES, TIMING_BLOCK, TRANSITIONS_KEPT, Peer, connect  # noqa: F401
from .columns import LinkColumns
from .plan import COMMAND_NAMES, STATE_NAMES, LinkError, RobotSpec, is_robot, plan  # noqa: F401
from .steptimes import ENTRY, LATENCIES, READY, SENT, WAKE, StepTimes  # noqa: F401
from ...cosim.pacing import Pacer
from .timing import new_session, quiet_gc
from .auth import check_key, new_nonce

_is_robot = is_robot                 # its old name
#: The link's columns per robot (``component.NAME``): the state used, the command sent,
#: the mode (0 connected, 1 holding, 2 safe stop), the state's age [s].
COLUMNS = STATE_NAMES + ("tau_l", "tau_r", "link_mode", "state_age")
#: The largest sample delay d [steps] (a robot queues at most 1,024 commands).
MAX_DELAY_STEPS = 1000
#: Points over which the robots' phase is taken (:func:`follow_phase`): the window
#: follows it within 2 blocks (a clock that drifts, a robot restarted).
PHASE_BLOCK = 256
_TAU, _MODE, _AGE = COLUMNS.index("tau_l"), COLUMNS.index("link_mode"), COLUMNS.index("state_age")


class Link(LinkColumns):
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
    key : bytes, optional
        The pre-shared key (:func:`.auth.load_key`): every datagram authenticated
        (:mod:`.auth`); required when *bind* or a robot is beyond the loopback.

    Memory.  As the runner's extra columns (``names``, :meth:`open`, :meth:`fill`:
    :mod:`formation_fmu.cosim.output`) the link keeps its columns of the rows not
    yet handed to the run's sinks only (one chunk); the report's figures are
    running counts (points per mode, faults), the first and last
    :data:`TRANSITIONS_KEPT` transitions per robot and bounded latency statistics
    (:class:`.stats.Samples`): nothing grows with the run but the history asked for.
    """

    def __init__(self, specs, start_time, stop_time, step_size, hold_time=0.02, max_age=0.002,
                 bind="127.0.0.1", connect_timeout=10.0, echo=print, spin=0.0, every=1,
                 history=True, delay_steps=1, key=None):
        _check_options(start_time, stop_time, step_size, hold_time, max_age, connect_timeout,
                       spin, delay_steps)
        check_key(key, [bind, *(s.address[0] for s in specs)])
        self.key = key
        self.d = delay_steps
        self.t0, self.h = start_time, step_size
        self.n = int(round((stop_time - start_time) / step_size))
        self.hold_time, self.max_age = float(hold_time), float(max_age)
        self.connect_timeout = connect_timeout
        self.spin = float(spin)
        self.echo = echo
        self.session = new_session()
        self.nonce = new_nonce()
        self.buf = bytearray(P.MAX_DATAGRAM)
        self.mv = memoryview(self.buf)
        self.peers = []
        try:
            for i, s in enumerate(specs):
                p = Peer(s, bind, self.n + 1, i * len(COLUMNS))
                p.session, p.nonce, p.key = self.session, self.nonce, key
                self.peers.append(p)
        except LinkError:
            self.close()
            raise
        self.every = int(every)
        LinkColumns.__init__(self, [f"{p.spec.component}.{c}" for p in self.peers
                                    for c in COLUMNS], self.n, self.every)
        self.history = bool(history)
        self.times = StepTimes(self.n + 1, history)
        self.missed = 0                           # points that went on at the deadline
        self.late = 0                             # points entered after their deadline
        self.max_lateness = 0.0
        self.S0 = None
        self.shift = 0.0                          # [s] the window's shift: the robots' phase
        self.batch = self.d // 4 if self.d >= 8 else 1   # points per wake-up (d >= 8)
        self.k = -1
        self.t_point = start_time

    def __repr__(self):
        return "the robot link (" + ", ".join(f"{p.spec.component} = {p.spec.url}"
                                          for p in self.peers) + ")"

    # -- timings ---------------------------------------------------------------------------
    wake_ns = property(lambda self: self.times.column(WAKE), doc="[ns] the wait for point k ended")
    ready_ns = property(lambda self: self.times.column(READY), doc="[ns] point k's inputs set")
    entry_ns = property(lambda self: self.times.column(ENTRY), doc="[ns] point k's hook entered")
    sent_ns = property(lambda self: self.times.column(SENT), doc="[ns] point k's commands sent")

    # -- before the run ------------------------------------------------------------------
    def connect(self):
        """HELLO every robot (every 20 ms) until each answered with a valid state
        (:func:`.peer.connect`; LinkError naming those that did not within
        ``connect_timeout``)."""
        self.t_point = self.t0
        connect(self.peers, self.t0, self.connect_timeout,
                lambda p: p.drain(self.t0, self.max_age, self.h, self.echo, self.buf, self.mv))

    # -- the hook --------------------------------------------------------------------------
    def __call__(self, step):
        clock_ns = time.perf_counter_ns
        entry = clock_ns()
        k, t = step.index, step.time
        self.k = k
        raw = self.times.begin(k, entry)
        rec = self._slot(k)
        self.rec = rec
        peers = self.peers
        if k == 0:                       # the robots start at the first command, sent
            self.tau0 = [(step.get(p.spec.torque[0]), step.get(p.spec.torque[1]))
                         for p in peers]          # with the second: after the first doStep
        elif k == 1:
            self.S0 = entry * 1e-9
            self.pacer = Pacer(1.0, self.t0 + 0.5 * self.h)   # t_k's target S0 + (k - 1/2) h
            self.pacer.wall0 = self.pacer.wall_end = self.S0
            for p in peers:                   # the robots' phase: arrivals after S0 + k h
                p.S0, p.t0 = self.S0, self.t0
            rec0 = self._slot(0)
            for p, tau in zip(peers, self.tau0):
                p.good = tau
                for j in range(self.d):      # the ticks before the first computed torque's:
                    p.send(0, self.t0 + j * self.h, tau, time.monotonic_ns())   # the initial
                if rec0 is not None:
                    c = p.column + _TAU
                    rec0[c], rec0[c + 1] = tau
                    rec0[p.column + _MODE] = 0
                p.points[0] += 1
        if k and not step.last:
            now = entry * 1e-9         # behind the wall clock: entered after the deadline
            behind = now > self.S0 + (k + 0.5 * self.d) * self.h + self.shift
            for p in peers:
                self._command(p, step, t, now, behind)
        sent = clock_ns()
        raw[1] = sent
        if k:
            self.times.step_done(k, entry, sent)
            for p in peers:               # one-way latencies to the statistics, outside a step
                if p.n_one_way >= TIMING_BLOCK // 2:
                    p.flush_one_way()
        self.t_point = t
        drained = self._wait(k, t) if k else False
        if k and self.d > 1 and k % PHASE_BLOCK == 0:
            follow_phase(self)
        raw[2] = clock_ns()
        limit = t - self.max_age - 1e-9 * self.h
        due = t + 1e-9 * self.h
        for p in peers:
            if not drained:
                p.drain(t, self.max_age, self.h, self.echo, self.buf, self.mv)
            q, m = p.queue, p.current
            while q and q[0].t <= due:        # the newest state for t_k (a late point goes
                if m is not None and m is not p.used:    # through the queued states one by
                    p.skipped += 1                       # one); a newer one waits for its
                m = q.popleft()                          # point: no state is used early
            p.current = m
            p.fresh = m is not None and m.t >= limit
            if p.fresh:
                p.fresh_wall = raw[2] * 1e-9
            if p.fresh and m is not p.used:
                values = m.values
                for i, name in p.spec.feeds:
                    step.set(name, values[i])
                p.used = m
                p.n_used += 1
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

    def _command(self, p, step, t, now, behind=False):
        """Send robot *p* its command for *t*: the controller's torque, held, or zero; a
        point *behind* the wall clock does not send one the robot can no longer use."""
        tau, mode = p.command(step, t, now, self.hold_time, self.S0, self.echo,
                              self.t0 + (self.k - 1 + self.d) * self.h,
                              0.5 * self.h if behind else 0.0)
        rec, i = self.rec, MODES.index(mode)
        if rec is not None:
            c = p.column + _TAU
            rec[c], rec[c + 1] = tau
            rec[p.column + _MODE] = i

    def _wait(self, k, t):
        """:func:`wait_for_states` of this link."""
        return wait_for_states(self, k, t)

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
        return self.times.latencies()

    def report(self):
        """Plain data: per robot counts, transitions and one-way latency; the step latency
        (:func:`.linkreport.report`)."""
        from .linkreport import report
        return report(self)

    def format(self):
        """A few lines for the terminal (:func:`.linkreport.format_report`)."""
        from .linkreport import format_report
        return format_report(self.report(), len(self.peers))


def wait_for_states(self, k, t):
    """Until every robot's newest state is for *t* (or later), within the point's window
    (:class:`Link` *self* at its point *k*).  True when it returned with every socket
    read (nothing to drain again now).  With ``batch`` b >= 2 (d >= 8) it first sleeps,
    woken by no datagram, until the states of points k .. k + b - 1 are due (docs/hil.md,
    "Batched waits"), then waits woken by the states as for d < 8."""
    clock = time.perf_counter
    h = self.h
    earliest = self.S0 + (k - 0.5) * h     # = the pacer's target of t_k
    deadline = self.S0 + (k + 0.5 * self.d) * h + self.shift
    now = clock()
    if now > deadline:
        self.late += 1
        self.max_lateness = max(self.max_lateness, now - deadline)
        return False
    want = t - 1e-9 * h
    peers = self.peers
    socks = [p.sock for p in peers]
    due = self.S0 + k * h                # the robots send the states of t_k then
    spin_from, spin_to = ((due - self.spin, min(deadline, due + self.spin)) if self.spin
                          else (0.0, 0.0))  # no spin: sleep until the deadline
    readable = peers                     # at first every socket is read
    slept = self.batch < 2 or bool(self.spin)
    while True:
        for p in readable:
            p.drain(t, self.max_age, self.h, self.echo, self.buf, self.mv)
        if all(p.state is not None and p.state.t >= want for p in peers):
            break
        now = clock()
        if now >= deadline:
            self.missed += 1
            return False
        if not slept:             # batched: asleep (no wake-up per datagram) until the
            slept = True          # states of this point and the next batch - 1 are due
            wake = min(deadline, due + self.shift + (self.batch - 0.5) * h)
            if wake > now:
                time.sleep(wake - now)
            readable = peers
            continue
        if now < spin_from:       # sleep until the spin window, woken by any datagram
            r = select.select(socks, [], [], spin_from - now)[0]
        elif now >= spin_to:      # past the window: sleep until the deadline
            r = select.select(socks, [], [], deadline - now)[0]
        else:                     # inside [due - spin, due + spin]: poll (at most 2 spin)
            r = socks
        readable = [p for p in peers if p.sock in r]   # only those a datagram woke
    if clock() < earliest:       # a robot ahead of the wall clock: keep the pace, as the
        self.pacer.wait(t)       # runner's real-time runs do (S0 + (k - 1/2) h)
        return False
    return True


def follow_phase(self):
    """The window's shift of :class:`Link` *self* (d >= 2): the latest of the robots' phases, each the earliest
    its states of a point arrived (the kernel's stamp) after ``S0 + k h`` over the last one or two blocks
    of :data:`PHASE_BLOCK` points; at most ``(d - 1) h / 2`` (d = 1: none)."""
    phase = 0.0
    for p in self.peers:
        seen = min(p.phase_prev, p.phase_min)
        if seen < math.inf and seen > phase:
            phase = seen
        p.phase_prev, p.phase_min = p.phase_min, math.inf
    self.shift = min(phase, 0.5 * (self.d - 1) * self.h)


def _check_options(start_time, stop_time, step_size, hold_time, max_age, connect_timeout,
                   spin, delay_steps):
    """ValueError naming the first of :class:`Link`'s options that cannot be used."""
    if isinstance(delay_steps, bool) or not isinstance(delay_steps, int) or \
            not 1 <= delay_steps <= MAX_DELAY_STEPS:
        raise ValueError(f"--delay-steps {delay_steps!r}: a whole number of steps in 1 .. "
                         f"{MAX_DELAY_STEPS} (docs/hil.md, 'Timing')")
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
    if not max(abs(start_time), abs(stop_time)) <= P.MAX_VALUE:
        raise ValueError(f"t = {start_time!r} .. {stop_time!r} s: the link's messages carry "
                         f"times within +-{P.MAX_VALUE:g} s (docs/hil.md)")


def delay_for(budget, h):
    """The sample delay d [steps] for a round-trip latency *budget* [s] at the step *h* [s]:
    the smallest d >= 1 with ``d h >= budget`` (docs/hil.md, 'Timing': a state may come
    ``d h / 2`` after its tick, its command ``d h / 2`` before the tick it is for).

    >>> delay_for(0.0, 1e-3), delay_for(0.0149, 1e-3), delay_for(0.015, 1e-3)
    (1, 15, 15)
    """
    if isinstance(budget, bool) or not isinstance(budget, (int, float)) or \
            not 0 <= budget < math.inf:
        raise ValueError(f"--latency-budget {budget!r}: a finite number of seconds >= 0")
    d = max(1, math.ceil(budget / h - 1e-9))
    if d > MAX_DELAY_STEPS:
        raise ValueError(f"--latency-budget {budget!r}: {d} steps of {h:g} s, more than "
                         f"{MAX_DELAY_STEPS}")
    return d


def run(system, robots, *, stop_time=None, step_size=None, algorithm="jacobi",
        output_interval=None, outputs=None, parameters=None, hold_time=0.02, max_age=0.002,
        bind="127.0.0.1", connect_timeout=10.0, csv_path=None, npy_path=None, keep=True,
        echo=print, on_step=None, spin=0.0, delay_steps=None, latency_budget=None, key=None,
        on_link=None):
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
    hold_time, max_age, bind, connect_timeout, spin, delay_steps, key
        See :class:`Link` (*delay_steps* default 1).
    latency_budget : float, optional
        [s] instead of *delay_steps*: the round trip to tolerate; d from it
        (:func:`delay_for`).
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
    on_link : callable, optional
        Called with the :class:`Link` once made, before any robot is contacted (the
        live view reads its robots through it: :mod:`formation_fmu.view.linkstate`).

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
    formation_fmu.cosim.FMUError, formation_fmu.cosim.hook.HookError, formation_fmu.cosim.Interrupted,
    formation_fmu.cosim.OutputError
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
    if latency_budget is not None:
        if delay_steps is not None:
            raise ValueError("--delay-steps and --latency-budget: give one of them")
        delay_steps = delay_for(latency_budget, sim.h)
    link = Link(specs, sim.start, sim.stop, sim.h, hold_time=hold_time, max_age=max_age,
                bind=bind, connect_timeout=connect_timeout, echo=echo, spin=spin,
                every=sim.every, history=keep,
                delay_steps=1 if delay_steps is None else delay_steps, key=key)
    link.simulation = sim             # its parameter values (sim.value), for the metrics
    done = False
    try:
        if on_link is not None:
            on_link(link)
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
