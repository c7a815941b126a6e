"""The view's one look into the robot link (:class:`formation_fmu.hil.netlink.controller.Link`).

:func:`link_state` is the only place the view reads the link: every robot's newest pose,
its mode and its fault counts, and the link's own pacing counts.  It is called by the
run's hook (:class:`.live.LiveSource`) at most :data:`.live.MAX_RATE` times a second,
between two steps, and only reads attributes.
"""
import time

from ..hil.netlink.peer import MODES
from ..hil.netlink.protocol import TIMEOUT

#: What the page names each link mode (``MODES`` order), and the robot's own timeout.
MODE_LABELS = ("connected", "hold", "safe stop")


def link_state(link):
    """Plain data of *link* now.

    Returns
    -------
    dict
        ``robots``: per robot ``component``, ``pose`` (x, y, theta of the state the
        point used, else the newest; None before any), ``mode`` (index in
        :data:`formation_fmu.hil.netlink.peer.MODES`), ``timeout`` (the robot's newest
        state says it applies zero torque because no command reached it in its own
        timeout), ``silent`` [s] since its last valid state, ``faults`` (count per class,
        ``lost`` included); ``late``, ``missed``, ``max_lateness`` [s]: the link's
        points entered after their deadline, those that went on at the deadline without
        every state, and the largest lateness.
    """
    now = time.monotonic_ns()
    robots = []
    for p in link.peers:
        m = p.current if p.current is not None else p.state
        faults = dict(p.counts)
        faults["lost"] = p.track.lost
        robots.append({
            "component": p.spec.component,
            "pose": tuple(m.values[:3]) if m is not None else None,
            "mode": MODES.index(p.mode),
            "timeout": bool(p.state is not None and p.state.flags & TIMEOUT),
            "silent": (now - p.state_rx_ns) * 1e-9 if p.state_rx_ns else None,
            "faults": faults})
    return {"robots": robots, "late": link.late, "missed": link.missed,
            "max_lateness": link.max_lateness}


def robots_of(link):
    """The components *link* puts on the network, in its order."""
    return [p.spec.component for p in link.peers]
