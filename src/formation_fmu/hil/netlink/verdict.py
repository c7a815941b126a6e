"""The honest verdict of a robot-link run: ``formation run --robots`` exits 3 (not 0) when a
robot's formation requirement was not met or it spent more than :data:`MAX_DEGRADED` of the
run's points in hold or safe stop (docs/hil.md, "The verdict")."""
from ...errors import FormationError

#: The largest share of a run's points a robot may spend holding or in safe stop.
MAX_DEGRADED = 0.05
#: The exit status of a run whose verdict failed (docs/running.md).
VERDICT_FAILED = 3


class VerdictError(FormationError):
    """The run ended, its files are written, but a robot failed (exit 3): one line naming
    each robot that failed and why."""

    exit_code = VERDICT_FAILED


def verdict(summary, max_degraded=MAX_DEGRADED):
    """``{"ok": bool, "max_degraded": share, "robots": [{robot, component, ok, reasons}]}`` of
    a robot-link run's *summary* (its ``link`` report and ``followers`` metrics)."""
    robots = []
    followers = summary.get("followers") or {}
    for rb in summary["link"]["robots"]:
        points = rb["points"]
        total = sum(points.values()) or 1
        degraded = (points.get("holding", 0) + points.get("safe_stop", 0)) / total
        reasons = []
        if degraded > max_degraded:
            reasons.append(f"{degraded:.1%} of the points in hold or safe stop (more than "
                           f"{max_degraded:.0%})")
        m = followers.get(rb["component"])
        if m is not None and m.get("requirement_met") is False:     # None: ends before 12 s
            reasons.append(f"the formation requirement not met (max |rho_d - rho| "
                           f"{m['max_rho_error']:.3g} m, max |phi_d - phi| "
                           f"{m['max_phi_error']:.3g} rad for t >= 12 s; the band 0.01)")
        robots.append({"robot": rb["robot_id"], "component": rb["component"],
                       "degraded_share": degraded, "ok": not reasons, "reasons": reasons})
    return {"ok": all(r["ok"] for r in robots), "max_degraded": max_degraded,
            "robots": robots}


def line(v):
    """The one line of a failed verdict *v* (None when it passed)."""
    bad = [r for r in v["robots"] if not r["ok"]]
    if not bad:
        return None
    return "verdict failed: " + "; ".join(
        f"robot {r['robot']} ({r['component']}): {', '.join(r['reasons'])}" for r in bad)
