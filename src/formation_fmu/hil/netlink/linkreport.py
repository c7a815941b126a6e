"""The controller side's report of a link run: per robot counts, modes, transitions and
one-way latency, the step latency (:func:`report`), and its lines for the terminal."""
from .peer import MODES


def report(link):
    """Plain data of *link* (a :class:`.controller.Link`)."""
    robots = []
    for p in link.peers:
        counts = dict(p.counts)
        counts["lost"] = p.lost
        robots.append({
            "robot_id": p.id, "url": p.spec.url, "component": p.spec.component,
            "received": p.received, "accepted": p.accepted, "used": p.n_used,
            "skipped": p.skipped, "overflow": p.overflow, "sent": p.sent,
            "commands_dropped": p.dropped,
            "send_errors": p.send_errors, "recv_errors": p.recv_errors, "seq_first": p.track.first,
            "seq_last": p.track.last, "seq_sent": p.seq,
            "faults": counts, "transitions": p.transitions,
            "transitions_count": p.n_transitions, "sessions": p.sessions,
            "points": dict(zip(MODES, p.points)),
            "one_way_us": p.one_way_stats()})
    return {"hold_time": link.hold_time, "max_age": link.max_age, "step_size": link.h,
            "delay_steps": link.d, "authenticated": link.key is not None,
            "points": link.k + 1, "points_missed_deadline": link.missed,
            "points_late": link.late, "max_lateness": link.max_lateness,
            "window_shift": link.shift,
            "robots": robots, "latency": link.times.describe()}


def format_report(r, n_robots):
    """A few lines for the terminal: faults and modes per robot, the step latency."""
    from .stats import format_us
    lines = [f"  link: {n_robots} robot(s), "
             f"{'authenticated' if r.get('authenticated') else 'not authenticated (loopback)'}, "
             f"delay {r['delay_steps']} step(s), hold time "
             f"{r['hold_time']:g} s, max age "
             f"{r['max_age']:g} s; points {r['points']}, went on at the deadline "
             f"{r['points_missed_deadline']}, late {r['points_late']} (max "
             f"{r['max_lateness'] * 1e3:.3f} ms)"]
    for rb in r["robots"]:
        faults = ", ".join(f"{k} {v}" for k, v in rb["faults"].items() if v) or "none"
        modes = ", ".join(f"{k} {v}" for k, v in rb["points"].items())
        lines.append(f"  robot {rb['robot_id']} ({rb['component']}, {rb['url']}): "
                     f"received {rb['received']}, used {rb['accepted']}; faults: {faults}; "
                     f"points {modes}; transitions {rb['transitions_count']}"
                     + (f"; commands too late to send {rb['commands_dropped']}"
                        if rb.get("commands_dropped") else ""))
    if "step" in r["latency"]:
        lines.append("  controller step (receive, set, doStep, get, send): "
                     + format_us(r["latency"]["step"]))
    return "\n".join(lines)
