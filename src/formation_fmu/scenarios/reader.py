"""Scenario files: a formation of any size described in TOML, read and checked.

A scenario file describes a leader, any number of followers (each following
the leader or another follower: columns, wedges, trees), the plants' and the
controllers' parameters (they may differ: model mismatch), the disturbance,
the experiment and scheduled changes of tunable parameters or free inputs.
:func:`load` reads one with the standard library's :mod:`tomllib`, checks
every key and value, and returns a :class:`ScenarioFile` whose ``scenario``
is the project's :class:`~formation_fmu.scenarios.model.Scenario` (the SSP writer's
input).  The format is documented in ``docs/scenarios.md``; the built-in
scenarios are files of this package (:func:`builtin`, :data:`BUILTIN`).

Every error is one :class:`ScenarioFileError` line naming the file, the key
path (``followers[3].phi_d``, indices from 0) and the value.

Examples
--------
>>> sf = loads('''
... name = "pair"
... [experiment]
... stop_time = 5.0
... [leader]
... profile = "line"
... [[followers]]
... rho_d = 2.0
... phi_d = 0.7853981633974483
... x0 = -1.0
... y0 = -1.0
... ''')
>>> [c.name for c in sf.scenario.components]
['leader', 'follower1', 'controller1']
>>> sf.scenario.component("controller1").parameters["rho_d"]
2.0
>>> loads('name = "x"\\n[leader]\\nprofile = "line"\\n[[followers]]\\nrho_d = 2.0\\n'
...       'phi_d = nan\\nx0 = 0.0\\ny0 = 0.0\\n', "f.toml")
Traceback (most recent call last):
...
formation_fmu.scenarios.reader.ScenarioFileError: f.toml: followers[0].phi_d = nan: not a finite number
"""
import math
import re
import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Optional, Tuple

from ..inputs import InputFileError, exists, read_regular, shown
from ..core.params import INTEGER_MAX, INTEGER_MIN, PAPER_F_MAX, PAPER_GAINS, PIONEER, ParameterError
from ..core.plant import DEFAULT_H_D
from ..core.trajectory import PROFILES
from ..errors import InputError
from .model import (ComponentSpec, ExperimentSpec, Scenario,
                       leader_follower_connections)

#: Names of the coupling algorithms (as :data:`formation_fmu.cosim.ALGORITHMS`).
ALGORITHMS = ("jacobi", "gauss-seidel")
#: Keys of ``[disturbance]`` (and of a follower's own ``disturbance`` table).
DISTURBANCE_KEYS = ("f_m1", "f_m2", "sigma1", "sigma2", "seed", "h_d")
#: Pose keys of a follower (the plant's initial pose).
POSE_KEYS = ("x0", "y0", "theta0")
#: Tolerance on (stop - start) / step being a whole number.
GRID_TOLERANCE = 1e-9
#: Largest scenario file read [bytes] (a 1,000-follower file with tables of its own is
#: about 0.5 MiB).
MAX_FILE_BYTES = 2 * 2**20
#: Most followers of a scenario (2,001 FMU instances).
MAX_FOLLOWERS = 1000
#: Deepest nesting of arrays and tables in a scenario file (the format needs 3).
MAX_DEPTH = 32
#: Longest ``description`` [characters] (it goes into the .ssd).
MAX_DESCRIPTION = 10_000
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
#: Characters XML 1.0 cannot hold (its Char production; TOML has no surrogates).
_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")


class ScenarioFileError(InputError, ValueError):
    """A scenario file that cannot be used: ``FILE: key.path = value: reason``."""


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


@dataclass(frozen=True)
class Follower:
    """A follower as the file gives it (after defaults)."""
    name: str
    controller: str
    follows: str
    rho_d: float
    phi_d: float


@dataclass(frozen=True)
class ScenarioFile:
    """A checked scenario file.

    Attributes
    ----------
    scenario : Scenario
        Components, connections and experiment (what the SSP writer takes).
    algorithm : str
        ``"jacobi"`` or ``"gauss-seidel"``.
    schedule : tuple of ScheduleEntry
        In time order.
    followers : tuple of Follower
    path : Path or None
    data : dict
        The parsed TOML (a sweep changes it and checks it again).
    """
    scenario: Scenario
    algorithm: str = "jacobi"
    schedule: Tuple[ScheduleEntry, ...] = ()
    followers: Tuple[Follower, ...] = ()
    path: Optional[Path] = None
    data: dict = field(default_factory=dict, repr=False, compare=False)

    def initial_value(self, name):
        """The value of ``component.variable`` before any scheduled change."""
        comp, _, var = name.partition(".")
        c = self.scenario.component(comp)
        if var in c.parameters:
            return float(c.parameters[var])
        return float(_variables(c.model)[var].start)


# -- the models' interfaces (from fmu_sources, with the FMUs' own range checks) -------------


@lru_cache(maxsize=None)
def _variables_cached(model):
    from ..ssp.writer import source_variables
    return {v.name: v for v in source_variables(model)}


def _variables(model):
    return _variables_cached(model)


def _settable(model, kinds=("parameter", "tunable")):
    return {n: v for n, v in _variables(model).items() if v.kind in kinds}


# -- checking values -----------------------------------------------------------------------


class _Checker:
    def __init__(self, file):
        self.file = file

    def fail(self, where, value, reason):
        head = f"{where} = {_show(value)}: " if where else ""
        raise ScenarioFileError(f"{shown(self.file)}: {head}{reason}")

    def table(self, value, where, keys, required=()):
        if not isinstance(value, dict):
            self.fail(where, value, f"a table expected, got {_type_name(value)}")
        for k in value:
            if k not in keys:
                path = f"{where}.{k}" if where else k
                self.fail(path, value[k], f"unknown key (known here: {', '.join(keys)})")
        for k in required:
            if k not in value:
                self.fail("", None, f"{where + '.' if where else ''}{k}: missing (required)")
        return value

    def number(self, value, where):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(where, value, f"a number expected, got {_type_name(value)}")
        value = float(value)
        if not math.isfinite(value):
            self.fail(where, value, "not a finite number")
        return value

    def integer(self, value, where):
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(where, value, f"an integer expected, got {_type_name(value)}")
        if not INTEGER_MIN <= value <= INTEGER_MAX:       # it would wrap in the FMU
            self.fail(where, value, f"outside the FMI 2.0 Integer range [{INTEGER_MIN}, "
                      f"{INTEGER_MAX}] (32 bits)")
        return value

    def string(self, value, where):
        if not isinstance(value, str):
            self.fail(where, value, f"a string expected, got {_type_name(value)}")
        return value

    def name(self, value, where):
        self.string(value, where)
        if not _NAME.match(value):
            self.fail(where, value, "a name of letters, digits and '_' expected "
                      "(it names an FMU instance and a file)")
        return value

    def variable(self, var, value, where):
        """*value* for FMU variable *var* (a core.fmi.V): type, finiteness, the FMU's check."""
        if var.type == "Integer":
            v = self.integer(value, where)
        else:
            v = self.number(value, where)
        if var.check is not None:
            try:
                var.check(var.name, v)
            except ParameterError as exc:
                reason = str(exc)
                prefix = f"{var.name} = {v!r} "
                self.fail(where, value, reason[len(prefix):] if reason.startswith(prefix)
                          else reason)
        return v


def _type_name(value):
    return {bool: "a boolean", str: "a string", int: "an integer", float: "a number",
            dict: "a table", list: "an array"}.get(type(value), type(value).__name__)


def _show(value):
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, str):
        text = repr(value)
        return text if len(text) <= 60 else text[:56] + "...'"
    if isinstance(value, dict):
        return "{...}"
    if isinstance(value, list) and any(isinstance(v, (dict, list)) for v in value):
        return "[...]"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


# -- reading -------------------------------------------------------------------------------

_TOP = ("name", "description", "experiment", "leader", "followers", "plant", "controller",
        "disturbance", "schedule")
_EXPERIMENT = ("start_time", "stop_time", "step_size", "algorithm")
_FOLLOWER = ("name", "follows", "rho_d", "phi_d") + POSE_KEYS + ("seed", "plant", "controller",
                                                                 "disturbance")
_SCHEDULE = ("time", "set", "ramp")


def load(path):
    """Read and check the scenario file *path*.

    Only a regular file is read (a device, a FIFO or a link to one is refused at
    once), and at most :data:`MAX_FILE_BYTES` of it.

    Raises
    ------
    ScenarioFileError
        One line: the file, the key path, the value and what is wrong.
    """
    p = Path(path)
    try:
        text = read_regular(p, MAX_FILE_BYTES).decode("utf-8")
    except InputFileError as exc:
        raise ScenarioFileError(f"{shown(p)}: {exc.reason}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioFileError(f"{shown(p)}: not UTF-8 text ({exc.reason} at byte "
                                f"{exc.start})") from None
    return loads(text, p)


def loads(text, path="<string>"):
    """Check the scenario in TOML *text*; *path* names it in messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioFileError(f"{shown(path)}: not valid TOML: {exc}") from None
    except RecursionError:             # tomllib recurses once per level of nesting
        raise ScenarioFileError(f"{shown(path)}: arrays or tables nested more than "
                                f"{MAX_DEPTH} deep (the limit of a scenario file)") from None
    return from_data(data, path)


def _nesting(ck, data):
    """ScenarioFileError where *data* nests arrays and tables more than MAX_DEPTH deep
    (walked without recursion: the checks, messages and copies after it do recurse)."""
    todo = [(data, "", 0)]
    while todo:
        value, where, depth = todo.pop()
        if depth > MAX_DEPTH:
            ck.fail(where, value, f"arrays or tables nested more than {MAX_DEPTH} deep (the "
                    "limit of a scenario file)")
        if isinstance(value, dict):
            todo += [(v, f"{where}.{k}" if where else str(k), depth + 1)
                     for k, v in value.items()]
        elif isinstance(value, list):
            todo += [(v, f"{where}[{i}]", depth + 1) for i, v in enumerate(value)]


def from_data(data, path="<data>"):
    """Check parsed scenario *data* (the TOML's dict) and build the :class:`ScenarioFile`."""
    ck = _Checker(path)
    _nesting(ck, data)
    ck.table(data, "", _TOP)
    if "leader" not in data:
        ck.fail("", None, "leader: missing (a [leader] table is required)")
    name = ck.name(data.get("name", Path(str(path)).stem if path else "scenario"), "name")
    description = ck.string(data.get("description", ""), "description")
    if len(description) > MAX_DESCRIPTION:
        ck.fail("description", description, f"{len(description)} characters, more than "
                f"{MAX_DESCRIPTION} (the limit of a description)")
    bad = _NOT_XML.search(description)
    if bad:
        ck.fail("description", description, f"holds the character U+{ord(bad.group()):04X}, "
                "which an SSP file (XML 1.0) cannot hold (tabs and line breaks it can)")

    exp = ck.table(data.get("experiment", {}), "experiment", _EXPERIMENT)
    start = ck.number(exp.get("start_time", 0.0), "experiment.start_time")
    stop = ck.number(exp.get("stop_time", 20.0), "experiment.stop_time")
    step = ck.number(exp.get("step_size", 1e-3), "experiment.step_size")
    if not step > 0.0:
        ck.fail("experiment.step_size", step, "must be > 0")
    if not stop > start:
        ck.fail("experiment.stop_time", stop, f"must be after experiment.start_time = {start!r}")
    n = (stop - start) / step
    if abs(n - round(n)) > GRID_TOLERANCE * max(1.0, n):
        ck.fail("experiment.stop_time", stop, f"(stop_time - start_time) / step_size = {n!r} "
                "is not a whole number of steps")
    algorithm = ck.string(exp.get("algorithm", "jacobi"), "experiment.algorithm")
    if algorithm not in ALGORITHMS:
        ck.fail("experiment.algorithm", algorithm, f"unknown; use one of {', '.join(ALGORITHMS)}")

    leader = _leader(ck, data["leader"])
    plant_vars = _settable("RobotPlant")
    ctl_vars = _settable("FormationController")
    plant_keys = tuple(k for k in plant_vars if k not in POSE_KEYS + DISTURBANCE_KEYS)
    ctl_keys = tuple(k for k in ctl_vars if k not in ("rho_d", "phi_d"))
    plant = _values(ck, data.get("plant", {}), "plant", plant_keys, plant_vars)
    ctl = _values(ck, data.get("controller", {}), "controller", ctl_keys, ctl_vars)
    dist = _values(ck, data.get("disturbance", {}), "disturbance", DISTURBANCE_KEYS, plant_vars)

    raw = data.get("followers", [])
    if not isinstance(raw, list):
        ck.fail("followers", raw, f"an array of tables ([[followers]]) expected, got "
                f"{_type_name(raw)}")
    if len(raw) > MAX_FOLLOWERS:
        ck.fail("followers", raw, f"{len(raw)} followers, more than the {MAX_FOLLOWERS} a "
                "scenario may have")
    followers, plants, controllers = [], [], []
    seen = {"leader": "leader"}
    for i, f in enumerate(raw):
        w = f"followers[{i}]"
        ck.table(f, w, _FOLLOWER, required=("rho_d", "phi_d", "x0", "y0"))
        fname = ck.name(f.get("name", f"follower{i + 1}"), f"{w}.name")
        if fname in seen:
            ck.fail(f"{w}.name", fname, f"the name is already taken by {seen[fname]}")
        cname = (f"controller{fname[len('follower'):]}" if fname.startswith("follower")
                 else f"{fname}_controller")
        if cname in seen:
            ck.fail(f"{w}.name", fname, f"its controller's name {cname!r} is already taken by "
                    f"{seen[cname]}")
        seen[fname] = w
        seen[cname] = f"the controller of {w}"
        follows = ck.name(f.get("follows", "leader"), f"{w}.follows")
        rho_d = ck.variable(ctl_vars["rho_d"], f["rho_d"], f"{w}.rho_d")
        phi_d = ck.variable(ctl_vars["phi_d"], f["phi_d"], f"{w}.phi_d")
        pose = {k: ck.variable(plant_vars[k], f.get(k, 0.0), f"{w}.{k}") for k in POSE_KEYS}
        own_plant = _values(ck, f.get("plant", {}), f"{w}.plant", plant_keys, plant_vars)
        own_ctl = _values(ck, f.get("controller", {}), f"{w}.controller", ctl_keys, ctl_vars)
        own_dist = _values(ck, f.get("disturbance", {}), f"{w}.disturbance", DISTURBANCE_KEYS,
                           plant_vars)
        if "seed" in f:
            own_dist["seed"] = ck.variable(plant_vars["seed"], f["seed"], f"{w}.seed")
        pd = {**dist, **own_dist}
        # the seed: the follower's own, else [disturbance].seed (default 0) + its number
        seed = own_dist["seed"] if "seed" in own_dist else dist.get("seed", 0) + i + 1
        if seed > INTEGER_MAX:
            ck.fail("disturbance.seed", dist["seed"], f"{w} would get the seed {seed} (the "
                    f"seed + {i + 1}), outside the FMI 2.0 Integer range (32 bits)")
        params = {k: getattr(PIONEER, k) for k in PIONEER._fields}
        params.update({**plant, **own_plant})
        params.update(pose)
        params["f_m1"] = pd.get("f_m1", PAPER_F_MAX)
        params["f_m2"] = pd.get("f_m2", PAPER_F_MAX)
        for k in ("sigma1", "sigma2"):
            if k in pd:
                params[k] = pd[k]
        params["seed"] = seed
        params["h_d"] = pd.get("h_d", DEFAULT_H_D)
        cp = {"rho_d": rho_d, "phi_d": phi_d, **PAPER_GAINS._asdict()}
        cp.update({k: getattr(PIONEER, k) for k in PIONEER._fields})
        cp.update({**ctl, **own_ctl})
        plants.append(ComponentSpec(fname, "RobotPlant", params))
        controllers.append(ComponentSpec(cname, "FormationController", cp))
        followers.append(Follower(fname, cname, follows, rho_d, phi_d))
    _check_graph(ck, followers)

    connections = []
    for fol in followers:
        connections.extend(leader_follower_connections(fol.follows,
                                                       ((fol.name, fol.controller),)))
    try:
        scenario = Scenario(name=name, description=description,
                            components=(leader,) + tuple(plants) + tuple(controllers),
                            connections=connections,
                            experiment=ExperimentSpec(start, stop, step))
    except ValueError as exc:
        ck.fail("", None, str(exc))
    schedule = _schedule(ck, data.get("schedule", []), scenario, followers, start, stop)
    return ScenarioFile(scenario, algorithm, schedule, tuple(followers),
                        Path(path) if isinstance(path, (str, Path)) else None, data)


def _values(ck, table, where, keys, variables):
    ck.table(table, where, keys)
    return {k: ck.variable(variables[k], v, f"{where}.{k}") for k, v in table.items()}


def _leader(ck, table):
    variables = _settable("LeaderTrajectory", ("parameter", "tunable", "input"))
    keys = tuple(variables)
    ck.table(table, "leader", keys)
    profile = table.get("profile", "line")
    if not isinstance(profile, str) or profile not in PROFILES:
        ck.fail("leader.profile", profile, f"unknown profile; use one of {', '.join(PROFILES)}")
    params = {"profile": PROFILES[profile]}
    for k in ("x0", "y0", "theta0", "v_ref"):
        params[k] = ck.variable(variables[k], table.get(k, variables[k].start), f"leader.{k}")
    for k, v in table.items():
        if k not in params:
            params[k] = ck.variable(variables[k], v, f"leader.{k}")
    if profile == "input" and "v_in" not in table:
        params["v_in"] = params["v_ref"]
    return ComponentSpec("leader", "LeaderTrajectory", params)


def _check_graph(ck, followers):
    """Every ``follows`` names the leader or a follower; no robot follows itself; no cycle.

    Linear in the followers: each is walked once, towards the leader, until the walk
    reaches one known to lead there.
    """
    index = {f.name: i for i, f in enumerate(followers)}
    for i, f in enumerate(followers):
        if f.follows == f.name:
            ck.fail(f"followers[{i}].follows", f.follows, "a follower cannot follow itself")
        if f.follows != "leader" and f.follows not in index:
            ck.fail(f"followers[{i}].follows", f.follows,
                    "no such robot (the leader is 'leader'; followers: "
                    f"{_names(index)})")
    reaches = {"leader"}                  # robots known to lead to the leader
    for i, f in enumerate(followers):
        walk, at = {}, f.name             # {robot: its place in this walk}
        while at not in reaches:
            if at in walk:
                loop = list(walk)[walk[at]:] + [at]
                ck.fail(f"followers[{i}].follows", f.follows,
                        f"a cycle of followers that never reaches the leader: "
                        f"{_chain(loop)}")
            walk[at] = len(walk)
            at = followers[index[at]].follows
        reaches.update(walk)


def _names(index, most=8):
    """The followers' names for a message, at most *most* of them."""
    names = list(index)
    if len(names) <= most:
        return ", ".join(names) or "none"
    return f"{', '.join(names[:most])}, ... ({len(names) - most} more)"


def _chain(loop, head=4, tail=2):
    """``a -> b -> c``, with the middle of a long loop left out: ``... (N more) ...``."""
    if len(loop) <= head + tail + 1:
        return " -> ".join(loop)
    return " -> ".join(loop[:head] + [f"... ({len(loop) - head - tail} more)"] + loop[-tail:])


def _schedule(ck, raw, scenario, followers, start, stop):
    if not isinstance(raw, list):
        ck.fail("schedule", raw, f"an array of tables ([[schedule]]) expected, got "
                f"{_type_name(raw)}")
    ctl_of = {f.name: f.controller for f in followers}
    connected = {(c.end_element, c.end_connector) for c in scenario.connections}
    models = {c.name: c.model for c in scenario.components}
    entries = []
    for i, e in enumerate(raw):
        w = f"schedule[{i}]"
        ck.table(e, w, _SCHEDULE, required=("time", "set"))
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
            v = _variables(models[comp]).get(var)
            if v is None or v.kind not in ("tunable", "input"):
                kinds = "no such variable" if v is None else f"a {v.kind}"
                ck.fail(kw, value, f"{comp}.{var} is {kinds}: only tunable parameters and "
                        "unconnected inputs can be scheduled")
            if v.kind == "input" and (comp, var) in connected:
                ck.fail(kw, value, f"{comp}.{var} is a connected input (its connection sets it "
                        "at every step)")
            values.append((f"{comp}.{var}", v.kind, ck.variable(v, value, kw)))
        entries.append(ScheduleEntry(t, tuple(values), ramp, w))
    return tuple(sorted(entries, key=lambda en: en.time))


# -- the schedule as an on_step hook ---------------------------------------------------------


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


# -- the built-in scenarios ----------------------------------------------------------------


def builtin_dir():
    """The folder of the scenario files shipped with the package."""
    return Path(str(resources.files("formation_fmu") / "scenarios"))


def builtin_names():
    """Names of the shipped scenario files (without ``.toml``), sorted."""
    return sorted(p.stem for p in builtin_dir().glob("*.toml"))


def builtin(name):
    """The shipped scenario *name* (``paper``, ``column``, ``wedge6``, ...), checked."""
    if name not in builtin_names():
        raise ScenarioFileError(f"no built-in scenario {name!r}; known: "
                                f"{', '.join(builtin_names())}")
    return load(builtin_dir() / f"{name}.toml")


def resolve(spec):
    """A scenario given as a path to a .toml file or as a built-in name; None if neither."""
    p = Path(spec)
    if p.suffix == ".toml":
        return load(p)
    if not exists(p) and spec in builtin_names():
        return builtin(spec)
    return None


def wedge_toml(n, name=None, stop_time=20.0, rho_d=2.0):
    """TOML text of a wedge of *n* followers: two wings of chains behind the leader.

    Follower ``2k - 1`` is on the right wing and follower ``2k`` on the left,
    each *rho_d* behind and beside the robot ahead of it on its wing
    (``phi_d = +-pi/4``), starting a little off its place.  The shipped
    ``wedge50.toml`` is ``wedge_toml(50)``; the scale benchmark uses 2 to 50.

    Examples
    --------
    >>> [f.follows for f in loads(wedge_toml(4)).followers]
    ['leader', 'leader', 'follower1', 'follower2']
    """
    name = name or f"wedge{n}"
    q = math.pi / 4
    lines = [f"# A wedge of {n} followers in two wings (written by "
             f"formation_fmu.scenarios.reader.wedge_toml({n})).",
             f'name = "{name}"',
             f'description = "Wedge of {n} followers in two wings, each robot {rho_d!r} m '
             'behind and beside the one ahead"', "",
             "[experiment]", f"stop_time = {float(stop_time)!r}", "step_size = 0.001", "",
             "[leader]", 'profile = "line"', "v_ref = 1.0"]
    for i in range(1, n + 1):
        side = 1.0 if i % 2 else -1.0           # right wing: phi_d = +pi/4, y < 0
        rank = (i + 1) // 2
        ahead = "leader" if rank == 1 else f"follower{i - 2}"
        off = rho_d * math.cos(q) * rank
        lines += ["", "[[followers]]", f'name = "follower{i}"', f'follows = "{ahead}"',
                  f"rho_d = {float(rho_d)!r}", f"phi_d = {side * q!r}",
                  f"x0 = {round(-off + 0.3, 6)!r}", f"y0 = {round(-side * off + side * 0.2, 6)!r}"]
    return "\n".join(lines) + "\n"


def chain_toml(n, name=None, stop_time=20.0, rho_d=1.5):
    """TOML text of a chain (a column) of *n* followers, each *rho_d* straight behind the
    robot ahead of it (the load-time benchmark and the size tests use it).

    Examples
    --------
    >>> [f.follows for f in loads(chain_toml(3)).followers]
    ['leader', 'follower1', 'follower2']
    """
    lines = [f'name = "{name or f"chain{n}"}"', "", "[experiment]",
             f"stop_time = {float(stop_time)!r}", "step_size = 0.001", "",
             "[leader]", 'profile = "line"']
    for i in range(1, n + 1):
        ahead = "leader" if i == 1 else f"follower{i - 1}"
        lines += ["", "[[followers]]", f'follows = "{ahead}"', f"rho_d = {float(rho_d)!r}",
                  "phi_d = 0.0", f"x0 = {-rho_d * i + 0.2!r}", "y0 = 0.1"]
    return "\n".join(lines) + "\n"
