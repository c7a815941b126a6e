"""The robot link's options of ``formation run`` and the real-time options of a rig's commands.

Apart from :mod:`formation_fmu.hil.netlink.cli` (the ``formation hil`` commands) so that
``formation run`` parses its options without loading that module.
"""
import sys


def add_realtime_options(p, who):
    """``--rt-priority N`` and ``--cpu K``: the real-time configuration of a rig
    (:mod:`formation_fmu.hil.realtime`, docs/hil.md "Real-time configuration")."""
    p.add_argument("--rt-priority", type=int, metavar="N",
                   help=f"run {who} at real-time priority SCHED_FIFO N (1 .. 99, as `chrt -f N`) "
                   "with its memory locked; when the system refuses: a one-line notice and "
                   "normal priority (docs/hil.md)")
    p.add_argument("--cpu", type=int, metavar="K",
                   help=f"pin {who} to CPU K (as `taskset -c K`); a notice when refused")


def realtime_context(args, who):
    """The :class:`formation_fmu.hil.realtime.RealTime` the options ask for (ValueError: bad);
    its notices are lines on stderr."""
    from ..realtime import RealTime
    return RealTime(getattr(args, "rt_priority", None), getattr(args, "cpu", None),
                    echo=lambda line: print(line, file=sys.stderr, flush=True), who=who)


def add_run_options(p):
    """The link's options of ``formation run``."""
    p.add_argument("--robots", metavar="URL[,URL...]",
                   help="run the controllers against robots on the network instead of the "
                   "system's plants: udp://127.0.0.1:PORT per robot (ids 1, 2, ... in order; "
                   "#component to choose the plant replaced), paced at the wall clock "
                   "(docs/hil.md)")
    p.add_argument("--hold-time", type=float, default=0.02,
                   help="[s] hold the last torque this long without fresh state, then zero "
                   "(default 0.02)")
    p.add_argument("--max-age", type=float, default=0.002,
                   help="[s] a state older than this (simulated time) is stale (default 0.002)")
    p.add_argument("--bind", default="127.0.0.1",
                   help="local address of the controller side (default 127.0.0.1; another "
                   "only to reach robots off this machine, docs/hil.md)")
    delay = p.add_mutually_exclusive_group()
    delay.add_argument("--delay-steps", type=int, metavar="D",
                       help="with --robots: a robot applies the torque computed from its state "
                       "of tick k at tick k + D (1 .. 1000; default 1: the paper's system, "
                       "every message within half a step); offline the same with "
                       "`formation write-ssp --transport-delay D-1` (docs/hil.md, 'Timing')")
    delay.add_argument("--latency-budget", type=float, metavar="S",
                       help="[s] with --robots, instead of --delay-steps: the round trip to "
                       "tolerate; D is the smallest with D h >= S (docs/hil.md)")
    p.add_argument("--key", metavar="FILE",
                   help="with --robots: authenticate every datagram with this pre-shared key "
                   "(`formation hil keygen FILE`, mode 0600; the robots' --key the same file); "
                   "required when --bind or a robot is beyond 127.0.0.1 (docs/hil.md)")
    p.add_argument("--connect-timeout", type=float, default=10.0,
                   help="[s] wait this long for every robot to answer (default 10)")
    p.add_argument("--spin", type=float, default=0.0, metavar="S",
                   help="[s] with --robots: poll the sockets from S before to S after the time "
                   "the robots' states are due instead of sleeping (0 .. h/4; default 0; "
                   "e.g. 2e-4 on a rig, with --rt-priority)")
    add_realtime_options(p, "the paced run (--robots or --real-time)")
