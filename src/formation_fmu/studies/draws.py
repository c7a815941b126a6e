"""A sweep's parameter draws: ``--vary KEY=DIST`` parsed, the values drawn and checked.

KEY is a key path of the scenario file (``controller.p1``, ``followers[0].x0``,
``disturbance.seed``); DIST is ``uniform(a, b)``, ``normal(mu, sigma)`` or
``list(v1, v2, ...)`` (run i takes value i modulo the length).

The values follow the **declared type** of the parameter the key names
(:func:`declared_type`: the FMU variable's, from ``fmu_sources``), not the
literals: ``controller.p1=uniform(-1, 1)`` draws real numbers (p1 is Real),
``followers[0].seed=uniform(1, 10)`` whole numbers (seed is Integer: the
integers in [ceil(a), floor(b)]; ``normal`` rounded).  Every value is checked
against that type before any run (a string for a Real, 2.5 for an Integer,
an Integer outside the FMI 2.0 range, a draw that is not finite): one
:class:`SweepError` line, exit 2.  A value of the right type that the FMU
refuses (a negative gain) is that run's failure, not the sweep's.

The draws are made up front in run order from the sweep's seed, so the same
seed gives the same parameter sets.
"""
import math
import re
import tomllib
from dataclasses import dataclass

from ..core.params import INTEGER_MAX, INTEGER_MIN
from ..errors import InputError

#: ``name`` or ``name[index]``, one step of a key path.
_STEP = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?")
_DIST = re.compile(r"\s*(uniform|normal|list)\s*\((.*)\)\s*\Z", re.S)
#: Largest seed drawn for ``--runs N`` alone.
SEED_MAX = 2 ** 31 - 2
#: Most runs of one sweep.  The sweep draws its parameters a window at a time
#: (studies.windows.WindowDraws: memory flat in the number of runs), but every value is
#: drawn and checked once before the first run, about 0.3 s per 10^6 runs and key.
MAX_RUNS = 10_000_000
#: The FMU each table of a scenario file sets (a follower's own tables alike).
_TABLE_MODEL = {"plant": "RobotPlant", "disturbance": "RobotPlant",
                "controller": "FormationController", "leader": "LeaderTrajectory"}


class SweepError(InputError, ValueError):
    """Bad sweep input (a --vary, --runs, --seed or option that cannot be used): one line, exit 2."""


# -- key paths ------------------------------------------------------------------------------


def parse_path(path):
    """``"followers[0].x0"`` -> ``[("followers", 0), ("x0", None)]``."""
    steps = []
    for part in path.split("."):
        m = _STEP.fullmatch(part)
        if not m:
            raise SweepError(f"--vary {path}: {part!r} is not a key (name or name[index])")
        steps.append((m.group(1), None if m.group(2) is None else int(m.group(2))))
    return steps


def set_path(data, path, value):
    """Set key *path* of the scenario *data* (a dict, changed in place) to *value*.

    Missing tables are created (``controller.p1`` without a ``[controller]``);
    a list index must exist.
    """
    steps = parse_path(path)
    node = data
    for i, (key, index) in enumerate(steps):
        last = i == len(steps) - 1
        if not isinstance(node, dict):
            raise SweepError(f"--vary {path}: {'.'.join(k for k, _ in steps[:i])} is not a table")
        if index is None:
            if last:
                node[key] = value
                return
            node = node.setdefault(key, {})
        else:
            seq = node.get(key)
            if not isinstance(seq, list) or index >= len(seq):
                n = len(seq) if isinstance(seq, list) else 0
                raise SweepError(f"--vary {path}: {key}[{index}] does not exist "
                                 f"({key} has {n} entries)")
            if last:
                seq[index] = value
                return
            node = seq[index]


def declared_type(key):
    """``"Real"``, ``"Integer"`` or ``"String"``: what key path *key* of a scenario file holds;
    None for a key the format does not know (the scenario's check then names it).

    Examples
    --------
    >>> declared_type("controller.p1"), declared_type("followers[1].seed")
    ('Real', 'Integer')
    >>> declared_type("leader.profile"), declared_type("followers[0].plant.m")
    ('String', 'Real')
    """
    from ..scenarios.values import variables
    names = [k for k, _ in parse_path(key)]
    if names[0] == "followers" and len(names) == 2:
        var = names[1]
        if var in ("name", "follows"):
            return "String"
        model = "FormationController" if var in ("rho_d", "phi_d") else "RobotPlant"
    elif names[0] == "followers" and len(names) == 3 and names[1] in _TABLE_MODEL:
        model, var = _TABLE_MODEL[names[1]], names[2]
    elif len(names) == 2 and names[0] in _TABLE_MODEL:
        model, var = _TABLE_MODEL[names[0]], names[1]
    elif len(names) == 2 and names[0] == "experiment":
        return "String" if names[1] == "algorithm" else "Real"
    elif len(names) == 2 and names[0] == "schedule" and names[1] in ("time", "ramp"):
        return "Real"
    elif names in (["name"], ["description"]):
        return "String"
    else:
        return None
    if model == "LeaderTrajectory" and var == "profile":
        return "String"                                 # a profile's name in the file
    v = variables(model).get(var)
    return None if v is None else (v.type or "Real")


# -- distributions --------------------------------------------------------------------------


def _value(text, where):
    try:
        return tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        raise SweepError(f"{where}: {text.strip()!r} is not a value (a number, or a "
                         "string in quotes)") from None


def _number(v):
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass(frozen=True)
class Vary:
    """One ``--vary KEY=DIST``; ``text`` as given, for messages."""
    key: str
    kind: str
    args: tuple
    text: str = ""

    @classmethod
    def parse(cls, text):
        key, sep, dist = text.partition("=")
        key = key.strip()
        m = _DIST.match(dist)
        if not sep or not key or not m:
            raise SweepError(f"--vary {text}: expected KEY=uniform(a, b), KEY=normal(mu, sigma) "
                             "or KEY=list(v1, v2, ...)")
        parse_path(key)
        kind = m.group(1)
        args = tuple(_value(a, f"--vary {text}") for a in m.group(2).split(",")
                     if a.strip())
        if kind in ("uniform", "normal"):
            if len(args) != 2 or not all(_number(a) and math.isfinite(a) for a in args):
                raise SweepError(f"--vary {text}: {kind} takes two finite numbers")
            if kind == "uniform" and not args[0] <= args[1]:
                raise SweepError(f"--vary {text}: uniform(a, b) needs a <= b")
            if kind == "normal" and not args[1] >= 0:
                raise SweepError(f"--vary {text}: normal(mu, sigma) needs sigma >= 0")
        elif not args:
            raise SweepError(f"--vary {text}: list() needs at least one value")
        return cls(key, kind, args, text)

    def fail(self, reason):
        raise SweepError(f"--vary {self.text or f'{self.key}={self.kind}{self.args}'}: {reason}")

    def draw(self, rng, n):
        """*n* values (a list) from *rng*, of the key's declared type (see the module)."""
        kind = declared_type(self.key)
        if kind is None:               # a key the format does not know: refused after the draw
            kind = ("Integer" if self.kind != "list" and all(type(a) is int for a in self.args)
                    else "Real")
        if self.kind == "list":
            values = [self._fit(v, kind) for v in self.args]
            return [values[i % len(values)] for i in range(n)]
        if kind == "String":
            self.fail(f"{self.key} is a string: give its values with list(...)")
        if self.kind == "uniform":
            return self._uniform(rng, n, kind)
        mu, sigma = self.args
        drawn = rng.normal(mu, sigma, n)
        if kind == "Integer":
            drawn = [round(float(v)) if math.isfinite(v) else v for v in drawn]
        return [self._fit(v, kind, drawn=True) for v in drawn]

    def _uniform(self, rng, n, kind):
        a, b = self.args
        if kind == "Integer":
            lo, hi = math.ceil(a), math.floor(b)
            if lo > hi:
                self.fail(f"no integer in [{a}, {b}] ({self.key} is Integer)")
            if lo < INTEGER_MIN or hi > INTEGER_MAX:
                self.fail(f"[{a}, {b}] reaches outside the FMI 2.0 Integer range "
                          f"[{INTEGER_MIN}, {INTEGER_MAX}] ({self.key} is Integer)")
            return [int(v) for v in rng.integers(lo, hi + 1, n)]
        a, b = float(a), float(b)
        if math.isfinite(b - a):
            return [float(v) for v in rng.uniform(a, b, n)]
        u = rng.random(n)               # b - a overflows: mix the bounds instead
        return [min(b, max(a, float(a * (1.0 - x) + b * x))) for x in u]

    def _fit(self, v, kind, drawn=False):
        """*v* as a value of *kind*, or the one-line refusal."""
        what = "draws" if drawn else "gives"
        if kind == "String":
            if not isinstance(v, str):
                self.fail(f"{v!r} is not a string ({self.key} is a string)")
            return v
        if not _number(v):
            self.fail(f"{v!r} is not a number ({self.key} is {kind})")
        if not math.isfinite(v):
            self.fail(f"{what} {v!r}, not a finite number")
        if kind == "Integer":
            if v != int(v):
                self.fail(f"{v!r} is not an integer ({self.key} is Integer)")
            v = int(v)
            if not INTEGER_MIN <= v <= INTEGER_MAX:
                self.fail(f"{what} {v}, outside the FMI 2.0 Integer range [{INTEGER_MIN}, "
                          f"{INTEGER_MAX}] ({self.key} is Integer)")
            return v
        return float(v)


def check_runs(runs):
    """*runs* if it is a whole number in 1 .. MAX_RUNS, else SweepError."""
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise SweepError(f"--runs {runs}: need at least one run")
    if runs > MAX_RUNS:
        raise SweepError(f"--runs {runs}: more than the {MAX_RUNS} runs a sweep may have "
                         "(every run's parameters are checked before the first starts)")
    return runs


def check_seed(seed):
    """*seed* if it is a whole number >= 0 (what numpy's generator takes), else SweepError."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SweepError(f"--seed {seed}: a seed is a whole number >= 0")
    return seed


def draw_runs(data, runs, varies, seed):
    """The parameter sets of a sweep: ``[{key path: value}]``, one dict per run, in order.

    With no *varies*, every follower's ``seed`` is drawn.
    """
    import numpy as np
    check_runs(runs)
    rng = np.random.default_rng(check_seed(seed))
    if not varies:
        n = len(data.get("followers", []))
        if n == 0:
            raise SweepError("--runs alone varies the followers' seeds, and there are none")
        varies = [Vary(f"followers[{i}].seed", "uniform", (1, SEED_MAX)) for i in range(n)]
    columns = {v.key: v.draw(rng, runs) for v in varies}
    return [{k: columns[k][i] for k in columns} for i in range(runs)]


def apply_draw(data, draw):
    """A copy of scenario *data* with the drawn values set; *data* is not changed.

    The tables and lists on the drawn key paths are copies, everything else is *data*'s
    own (a sweep's run copies a few small tables, not the whole file: neither the run
    nor *data* is changed afterwards)."""
    out = dict(data)
    fresh = {id(out)}                       # the containers that are this copy's own

    def own(container, at, kind):
        item = container[at]
        if isinstance(item, kind) and id(item) not in fresh:
            item = container[at] = kind(item)
            fresh.add(id(item))
        return item
    for key, value in draw.items():
        steps, node = parse_path(key), out
        for i, (name, index) in enumerate(steps[:-1] if steps[-1][1] is None else steps):
            if not isinstance(node, dict) or name not in node:
                break                       # set_path makes the table or says what is wrong
            if index is None:
                node = own(node, name, dict)
                continue
            seq = own(node, name, list)
            if not isinstance(seq, list) or index >= len(seq):
                break
            if i < len(steps) - 1:
                node = own(seq, index, dict)
        set_path(out, key, value)
    return out
