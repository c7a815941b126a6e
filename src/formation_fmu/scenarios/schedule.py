"""A scenario file's schedule: its entries checked, the note on those a run does not reach,
and :class:`ScheduleHook`, the ``on_step`` hook that applies them during a run
(docs/scenarios.md, "How the schedule is applied").
"""
from dataclasses import dataclass
from typing import Tuple

from ..core.trajectory import PROFILES
from .values import type_name, variables

#: Keys of a ``[[schedule]]`` entry.
SCHEDULE_KEYS = ("time", "set", "ramp")
#: The leader's inputs: read by its ``input`` profile only.
LEADER_INPUTS = ("v_in", "omega_in")


@dataclass(frozen=True)
class ScheduleEntry:
    """One scheduled change.

    Attributes
    ----------
    time : float
        [s] when the change starts (applied at the first communication point >= time).
    values : tuple of (str, str, float)
        ``(component.variable, kind, value)``; kind is ``"tunable"`` (set with
        :meth:`formation_fmu.cosim.hook.Step.tune`) or ``"input"`` (an unconnected
        input, set with :meth:`formation_fmu.cosim.hook.Step.set`; it keeps the value).
    ramp : float
        [s] 0: a step change; > 0: the value goes linearly from the one in force
        to the new one over this time.
    where : str
        The entry's key path (``schedule[0]``), for messages.
    """
    time: float
    values: Tuple[Tuple[str, str, float], ...]
    ramp: float = 0.0
    where: str = ""


def read_schedule(ck, raw, scenario, followers, start, stop):
    """The ``[[schedule]]`` entries *raw*, checked with the Checker *ck*, in time order.

    A key names a follower's ``rho_d``/``phi_d`` (its controller's) or any
    ``component.variable`` that is a tunable parameter or an unconnected input
    that acts: the leader's ``v_in``/``omega_in`` only with ``profile = "input"``
    (every other profile ignores them).
    """
    if not isinstance(raw, list):
        ck.fail("schedule", raw, f"an array of tables ([[schedule]]) expected, got "
                f"{type_name(raw)}")
    ctl_of = {f.name: f.controller for f in followers}
    connected = {(c.end_element, c.end_connector) for c in scenario.connections}
    models = {c.name: c.model for c in scenario.components}
    profile = _profile_name(scenario)
    entries = []
    for i, e in enumerate(raw):
        w = f"schedule[{i}]"
        ck.table(e, w, SCHEDULE_KEYS, required=("time", "set"))
        t = ck.number(e["time"], f"{w}.time")
        if not start <= t <= stop:
            ck.fail(f"{w}.time", t, f"outside the run ({start!r} to {stop!r} s)")
        ramp = ck.number(e.get("ramp", 0.0), f"{w}.ramp")
        if ramp < 0.0:
            ck.fail(f"{w}.ramp", ramp, "must be >= 0")
        sets = e["set"]
        if not isinstance(sets, dict) or not sets:
            ck.fail(f"{w}.set", sets, "a non-empty table of \"robot.variable\" = value expected")
        values = []
        for key, value in sets.items():
            kw = f'{w}.set."{key}"'
            comp, _, var = key.partition(".")
            if comp in ctl_of and var in ("rho_d", "phi_d"):
                comp = ctl_of[comp]
            if comp not in models:
                ck.fail(kw, value, f"no robot or component {comp!r} "
                        f"(components: {', '.join(models)})")
            v = variables(models[comp]).get(var)
            if v is None or v.kind not in ("tunable", "input"):
                kinds = "no such variable" if v is None else f"a {v.kind}"
                ck.fail(kw, value, f"{comp}.{var} is {kinds}: only tunable parameters and "
                        "unconnected inputs can be scheduled")
            if v.kind == "input" and (comp, var) in connected:
                ck.fail(kw, value, f"{comp}.{var} is a connected input (its connection sets it "
                        "at every step)")
            if models[comp] == "LeaderTrajectory" and var in LEADER_INPUTS \
                    and profile.get(comp) != "input":
                ck.fail(kw, value, f"{comp}.{var} acts only with {comp}.profile = 'input' (this "
                        f"leader's profile is {profile.get(comp)!r})")
            values.append((f"{comp}.{var}", v.kind, ck.variable(v, value, kw)))
        entries.append(ScheduleEntry(t, tuple(values), ramp, w))
    return tuple(sorted(entries, key=lambda en: en.time))


def _profile_name(scenario):
    """``{leader component: its profile's name}`` of the scenario's LeaderTrajectory components."""
    names = {code: name for name, code in PROFILES.items()}
    return {c.name: names.get(c.parameters.get("profile", 0), "line")
            for c in scenario.components if c.model == "LeaderTrajectory"}


def not_reached(schedule, stop, path):
    """The note on the entries of *schedule* after the run's *stop* time (one line), or None.

    Examples
    --------
    >>> e = [ScheduleEntry(0.5, (), 0.0, "schedule[1]"), ScheduleEntry(0.8, (), 0.0, "schedule[2]")]
    >>> not_reached(e, 0.1, "s.toml")
    'note: s.toml: schedule[1], schedule[2] (t = 0.5, 0.8 s) are after the stop time 0.1 s: not applied'
    >>> not_reached(e, 1.0, "s.toml") is None
    True
    """
    late = [e for e in schedule if e.time > stop]
    if not late:
        return None
    verb = "is" if len(late) == 1 else "are"
    return (f"note: {path}: {', '.join(e.where for e in late)} (t = "
            f"{', '.join(f'{e.time:g}' for e in late)} s) {verb} after the stop time {stop:g} s: "
            "not applied")


class ScheduleHook:
    """``on_step`` hook (:mod:`formation_fmu.cosim.hook`) that applies a scenario's schedule.

    A step change at time T is applied at the first communication point
    ``t_k >= T - h/2`` (it holds from the step that starts there); a ramp moves
    the value linearly from the one in force at T to the new one at T + ramp,
    set again at every point in between.  Tunable parameters go through
    :meth:`~formation_fmu.cosim.hook.Step.tune`, unconnected inputs through
    :meth:`~formation_fmu.cosim.hook.Step.set` (they keep the value).

    Parameters
    ----------
    scenario_file : ScenarioFile
    extra : sequence of ScheduleEntry, optional
        Further changes (e.g. an ablation's constant disturbance at t = 0).
    """

    def __init__(self, scenario_file, extra=()):
        self.entries = sorted(tuple(scenario_file.schedule) + tuple(extra), key=lambda e: e.time)
        self.current = {}
        for e in self.entries:
            for name, _, _ in e.values:
                self.current.setdefault(name, scenario_file.initial_value(name))
        self.half = 0.5 * scenario_file.scenario.experiment.step_size
        self.next = 0
        self.ramps = []          # (entry, {name: from value}) in progress
        self.log = []            # (t, name, value) as applied
        self.__qualname__ = f"schedule of {scenario_file.scenario.name}"

    def __call__(self, step):
        t = step.time
        while self.next < len(self.entries) and self.entries[self.next].time <= t + self.half:
            e = self.entries[self.next]
            self.next += 1
            if e.ramp > 0.0:
                self.ramps.append((e, {n: self.current[n] for n, _, _ in e.values}))
            else:
                for name, kind, value in e.values:
                    self._apply(step, name, kind, value)
        if self.ramps:
            still = []
            for e, start in self.ramps:
                frac = min(1.0, (t - e.time) / e.ramp)
                for name, kind, value in e.values:
                    self._apply(step, name, kind, start[name] + frac * (value - start[name]))
                if frac < 1.0:
                    still.append((e, start))
            self.ramps = still

    def _apply(self, step, name, kind, value):
        if kind == "tunable":
            step.tune(name, value)
        else:
            step.set(name, value)
        self.current[name] = value
        self.log.append((step.time, name, value))

    def series(self, name, time, initial):
        """The value of *name* at each of *time* [s] as applied by this hook (*initial* before)."""
        import numpy as np
        t = np.asarray(time, dtype=float)
        out = np.full(t.shape, float(initial))
        for when, n, value in self.log:
            if n == name:
                out[t >= when - self.half] = value
        return out

    def pairs(self, pairs, time):
        """*pairs* (:class:`formation_fmu.analysis.metrics.Pair`) with the desired values in time."""
        from dataclasses import replace
        out = []
        for p in pairs:
            kw = {}
            for var in ("rho_d", "phi_d"):
                name = f"{p.controller}.{var}"
                if any(n == name for _, n, _ in self.log):
                    series = self.series(name, time, getattr(p, var))
                    kw[var], kw[f"{var}_t"] = float(series[-1]), series
            out.append(replace(p, **kw) if kw else p)
        return out
