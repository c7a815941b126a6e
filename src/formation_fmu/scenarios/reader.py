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
formation_fmu.scenarios.values.ScenarioFileError: f.toml: followers[0].phi_d = nan: not a finite number
"""
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Optional, Tuple

from ..core.params import INTEGER_MAX, PAPER_F_MAX, PAPER_GAINS, PIONEER
from ..core.plant import DEFAULT_H_D
from ..core.trajectory import PROFILES
from ..inputs import InputFileError, read_regular, shown
from ..timegrid import steps
from .generate import chain_toml, wedge_toml  # noqa: F401  (the reader's names since 0.1)
from .model import ComponentSpec, ExperimentSpec, Scenario, leader_follower_connections
from .schedule import ScheduleEntry, ScheduleHook, read_schedule  # noqa: F401  (likewise)
from .values import Checker, ScenarioFileError, settable, type_name, variables

#: Names of the coupling algorithms (as :data:`formation_fmu.cosim.ALGORITHMS`).
ALGORITHMS = ("jacobi", "gauss-seidel")
#: Keys of ``[disturbance]`` (and of a follower's own ``disturbance`` table).
DISTURBANCE_KEYS = ("f_m1", "f_m2", "sigma1", "sigma2", "seed", "h_d")
#: Pose keys of a follower (the plant's initial pose).
POSE_KEYS = ("x0", "y0", "theta0")
#: Largest scenario file read [bytes] (a 1,000-follower file with tables of its own is
#: about 0.5 MiB).
MAX_FILE_BYTES = 2 * 2**20
#: Most followers of a scenario (2,001 FMU instances).
MAX_FOLLOWERS = 1000
#: Deepest nesting of arrays and tables in a scenario file (the format needs 3).
MAX_DEPTH = 32
#: Longest ``description`` [characters] (it goes into the .ssd).
MAX_DESCRIPTION = 10_000
#: Characters XML 1.0 cannot hold (its Char production; TOML has no surrogates).
_NOT_XML = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ufffe\uffff]")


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
        return float(variables(c.model)[var].start)


# -- reading -------------------------------------------------------------------------------

_TOP = ("name", "description", "experiment", "leader", "followers", "plant", "controller",
        "disturbance", "schedule")
_EXPERIMENT = ("start_time", "stop_time", "step_size", "algorithm")
_FOLLOWER = ("name", "follows", "rho_d", "phi_d") + POSE_KEYS + ("seed", "plant", "controller",
                                                                 "disturbance")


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
    ck = Checker(path)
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
    try:
        steps(start, stop, step)
    except ValueError as exc:
        ck.fail("experiment.stop_time", stop, f"no whole number of steps a run can take: {exc}")
    algorithm = ck.string(exp.get("algorithm", "jacobi"), "experiment.algorithm")
    if algorithm not in ALGORITHMS:
        ck.fail("experiment.algorithm", algorithm, f"unknown; use one of {', '.join(ALGORITHMS)}")

    leader = _leader(ck, data["leader"])
    plant_vars = settable("RobotPlant")
    ctl_vars = settable("FormationController")
    plant_keys = tuple(k for k in plant_vars if k not in POSE_KEYS + DISTURBANCE_KEYS)
    ctl_keys = tuple(k for k in ctl_vars if k not in ("rho_d", "phi_d"))
    plant = _values(ck, data.get("plant", {}), "plant", plant_keys, plant_vars)
    ctl = _values(ck, data.get("controller", {}), "controller", ctl_keys, ctl_vars)
    dist = _values(ck, data.get("disturbance", {}), "disturbance", DISTURBANCE_KEYS, plant_vars)

    raw = data.get("followers", [])
    if not isinstance(raw, list):
        ck.fail("followers", raw, f"an array of tables ([[followers]]) expected, got "
                f"{type_name(raw)}")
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
    schedule = read_schedule(ck, data.get("schedule", []), scenario, followers, start, stop)
    return ScenarioFile(scenario, algorithm, schedule, tuple(followers),
                        Path(path) if isinstance(path, (str, Path)) else None, data)


def _values(ck, table, where, keys, variables):
    ck.table(table, where, keys)
    return {k: ck.variable(variables[k], v, f"{where}.{k}") for k, v in table.items()}


def _leader(ck, table):
    variables = settable("LeaderTrajectory", ("parameter", "tunable", "input"))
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


