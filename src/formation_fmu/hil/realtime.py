"""The real-time configuration of a hardware-in-the-loop rig: FIFO priority, one CPU, locked memory.

A paced run on a shared machine is late when the process waits for a core
(docs/performance.md, "Robot link").  A rig gives its loop processes

* a real-time priority: ``SCHED_FIFO`` at *priority* 1 .. 99 (``chrt -f``); such a
  process runs as soon as it is runnable, ahead of every normal process;
* one CPU (``taskset -c``): no migration between cores, a warm cache;
* locked memory (``mlockall(MCL_CURRENT | MCL_FUTURE)``): no page fault in the loop;
* CPUs kept out of deep idle states: a latency request of 0 us held on
  ``/dev/cpu_dma_latency`` (Linux PM QoS, as ``cyclictest`` does) for as long as the
  priority is held.  On a virtual machine an idle CPU halts and its next wake-up and
  the step after it are slow (the controller step's p99 on native FMUs 264 -> 209 us,
  docs/performance.md); with the request the idle loop polls instead.

:func:`apply` asks for each and reads back what is in effect; what the system
refuses (no root, no ``CAP_SYS_NICE`` or ``RLIMIT_RTPRIO``, a CPU outside the
process's set, no ``CAP_IPC_LOCK``) is a one-line notice, never an error and never
silent: the run goes on at normal priority.  ``SCHED_RESET_ON_FORK`` is set with
the priority, so a child process (a robot started by a benchmark, a build) starts
at normal priority.  :class:`RealTime` restores the previous configuration at its
end (a benchmark that measures both in one process).

Every wait of the loops on a real-time priority is bounded: the controller side
spins at most :data:`formation_fmu.hil.netlink.timing.SPIN` before a deadline, the
robot side at most its ``spin`` (docs/hil.md); a FIFO process that never slept
would hold its core.  The kernel's real-time throttling
(``/proc/sys/kernel/sched_rt_runtime_us``, 950 ms of every second by default)
leaves normal processes 5 % even then.

Examples
--------
>>> check(None, None) == (None, None)
True
"""
import ctypes
import os

MCL_CURRENT, MCL_FUTURE = 1, 2

#: The Linux PM QoS device: a process holding it open with an int32 request caps the
#: CPUs' idle-state exit latency at that many microseconds for as long as it is open.
CPU_LATENCY = "/dev/cpu_dma_latency"
_latency_fd = None      # this process's request (0 us), or None


def _hold_cpu_latency():
    """Request 0 us on :data:`CPU_LATENCY` (kept until :func:`_release_cpu_latency`).

    Returns the notice if the system refused, else None.
    """
    global _latency_fd
    if _latency_fd is not None:
        return None
    try:
        fd = os.open(CPU_LATENCY, os.O_WRONLY)
        try:
            os.write(fd, (0).to_bytes(4, "little", signed=True))
        except OSError:
            os.close(fd)
            raise
    except OSError as exc:
        return (f"CPUs not kept out of deep idle states ({CPU_LATENCY}: "
                f"{exc.strerror or exc}; needs root): wake-ups may be slow")
    _latency_fd = fd
    return None


def _release_cpu_latency():
    global _latency_fd
    if _latency_fd is not None:
        os.close(_latency_fd)
        _latency_fd = None


def check(priority, cpu):
    """*priority* and *cpu*, checked (None: not asked for).

    Raises
    ------
    ValueError
        naming the option and the value (a priority outside 1 .. 99, a CPU that is
        not a number >= 0 below ``os.cpu_count()``).
    """
    if priority is not None:
        lo, hi = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        if isinstance(priority, bool) or not isinstance(priority, int) or not lo <= priority <= hi:
            raise ValueError(f"--rt-priority {priority!r}: a SCHED_FIFO priority is an integer "
                             f"in {lo} .. {hi}")
    if cpu is not None:
        n = os.cpu_count() or 1
        if isinstance(cpu, bool) or not isinstance(cpu, int) or not 0 <= cpu < n:
            raise ValueError(f"--cpu {cpu!r}: a CPU number in 0 .. {n - 1} (this machine has "
                             f"{n})")
    return priority, cpu


def _libc():
    import ctypes.util      # subprocess with it: not for the commands that only parse options
    return ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)


def _mlockall():
    """``mlockall(MCL_CURRENT | MCL_FUTURE)``: 0, or the errno of the refusal."""
    libc = _libc()
    return 0 if libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0 else ctypes.get_errno()


def _munlockall():
    _libc().munlockall()


def current():
    """What is in effect for this process: ``{"policy", "priority", "cpus", "memory_locked",
    "idle_latency_held"}`` (the last: this process holds a 0 us request on
    :data:`CPU_LATENCY`)."""
    policy = os.sched_getscheduler(0) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
    name = {os.SCHED_FIFO: "SCHED_FIFO", os.SCHED_RR: "SCHED_RR"}.get(policy, "SCHED_OTHER")
    locked = None
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmLck:"):
                    locked = int(line.split()[1]) > 0
    except OSError:
        pass
    return {"policy": name, "priority": os.sched_getparam(0).sched_priority,
            "cpus": sorted(os.sched_getaffinity(0)), "memory_locked": locked,
            "idle_latency_held": _latency_fd is not None}


def apply(priority=None, cpu=None, lock_memory=None):
    """Ask for the configuration; return what is in effect and a notice per refusal.

    Parameters
    ----------
    priority : int or None
        SCHED_FIFO priority 1 .. 99 (None: the policy is not touched).
    cpu : int or None
        The one CPU to run on (None: not touched).
    lock_memory : bool or None
        ``mlockall``; None: when a priority is asked for.

    Returns
    -------
    dict
        :func:`current` plus ``"asked"`` (the three requests) and ``"notices"``
        (one line per request the system refused; empty when all held).

    Raises
    ------
    ValueError
        a bad *priority* or *cpu* (:func:`check`).
    """
    check(priority, cpu)
    if lock_memory is None:
        lock_memory = priority is not None
    notices = []
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except OSError as exc:
            notices.append(f"--cpu {cpu} not applied ({exc.strerror or exc}; the process "
                           f"may run on CPUs {sorted(os.sched_getaffinity(0))})")
    if lock_memory:
        err = _mlockall()
        if err:
            notices.append(f"memory not locked (mlockall: {os.strerror(err)}; needs root or "
                           "CAP_IPC_LOCK, or a larger `ulimit -l`): page faults may delay steps")
    if priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0),
                                  os.sched_param(priority))
        except OSError as exc:
            notices.append(f"--rt-priority {priority} not applied ({exc.strerror or exc}; needs "
                           "root, CAP_SYS_NICE or an rtprio limit in /etc/security/limits.conf): "
                           "running at normal priority")
        else:
            refused = _hold_cpu_latency()
            if refused:
                notices.append(refused)
    return {**current(), "asked": {"priority": priority, "cpu": cpu, "lock_memory": lock_memory},
            "notices": notices}


def describe(state):
    """One line: ``real-time: SCHED_FIFO 50, CPU 1, memory locked`` (or what held)."""
    if state["policy"] == "SCHED_OTHER":
        pol = "normal priority"
    else:
        pol = f"{state['policy']} {state['priority']}"
    cpus = state["cpus"]
    where = f"CPU {cpus[0]}" if len(cpus) == 1 else f"CPUs {','.join(map(str, cpus))}"
    mem = {True: "memory locked", False: "memory not locked", None: "memory lock unknown"}[
        state["memory_locked"]]
    idle = ", CPUs kept out of deep idle" if state.get("idle_latency_held") else ""
    return f"real-time: {pol}, {where}, {mem}{idle}"


class RealTime:
    """:func:`apply` on entry, the previous policy, priority, CPUs and memory lock on exit.

    Parameters
    ----------
    priority, cpu, lock_memory
        As for :func:`apply`; all None: nothing is touched.
    echo : callable or None
        Called with each notice, prefixed by *who*.
    who : str

    Attributes
    ----------
    state : dict
        What :func:`apply` returned (None when nothing was asked for).
    """

    def __init__(self, priority=None, cpu=None, lock_memory=None, echo=None, who="formation"):
        check(priority, cpu)
        self.asked = (priority, cpu, lock_memory)
        self.echo, self.who = echo, who
        self.state = None

    def __enter__(self):
        priority, cpu, lock = self.asked
        if priority is None and cpu is None and not lock:
            return self
        self._policy = os.sched_getscheduler(0)
        self._param = os.sched_getparam(0)
        self._cpus = os.sched_getaffinity(0)
        self.state = apply(priority, cpu, lock)
        if self.echo is not None:
            for n in self.state["notices"]:
                self.echo(f"{self.who}: {n}")
        return self

    def __exit__(self, *exc):
        if self.state is None:
            return False
        try:
            os.sched_setscheduler(0, self._policy, self._param)
        except OSError:
            pass
        try:
            os.sched_setaffinity(0, self._cpus)
        except OSError:
            pass
        if self.state["asked"]["lock_memory"]:
            _munlockall()
        if self.state["asked"]["priority"] is not None:
            _release_cpu_latency()
        return False
