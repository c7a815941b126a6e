"""Scenario descriptions: which FMU instances, their parameters, connections, experiment.

A :class:`Scenario` is the project's own, tool-independent description of a
co-simulation.  The SSP writer (:mod:`formation_fmu.ssp.writer`) turns one into
``SystemStructure.ssd`` and ``.ssv`` parameter sets.

The classes are plain frozen dataclasses; the scenario files (TOML) are read
into them by :mod:`formation_fmu.scenarios.reader`, and the shipped ones are
:mod:`formation_fmu.scenarios.shipped` (the paper's system is ``paper.toml``).

"""
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping, Tuple, Union

from ..core.params import PAPER_F_MAX, PAPER_GAINS, PIONEER
from ..core.plant import DEFAULT_H_D

Value = Union[float, int, bool, str]


def _frozen(mapping):
    return MappingProxyType(dict(mapping))


@dataclass(frozen=True)
class ComponentSpec:
    """One FMU instance.

    Parameters
    ----------
    name : str
        Instance name (SSD ``Component/@name``), e.g. ``"follower1"``.
    model : str
        FMU model name; the SSD source is ``resources/<model>.fmu``.
    parameters : mapping
        Parameter (or input start) values by FMU variable name, SI units.
        Written in this order to the component's .ssv file.
    """
    name: str
    model: str
    parameters: Mapping[str, Value] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "parameters", _frozen(self.parameters))


@dataclass(frozen=True)
class ConnectionSpec:
    """A connection ``start_element.start_connector -> end_element.end_connector``."""
    start_element: str
    start_connector: str
    end_element: str
    end_connector: str



@dataclass(frozen=True)
class ExperimentSpec:
    """Default experiment: start and stop time [s] and communication step [s]."""
    start_time: float = 0.0
    stop_time: float = 20.0
    step_size: float = 1e-3


@dataclass(frozen=True)
class Scenario:
    """A whole co-simulation: components, connections and the default experiment.

    Parameters
    ----------
    name : str
        Name of the system and of its parameter set (``ssv:ParameterSet/@name``).
    components : tuple of ComponentSpec
    connections : tuple of ConnectionSpec
    experiment : ExperimentSpec
    description : str
    """
    name: str
    components: Tuple[ComponentSpec, ...]
    connections: Tuple[ConnectionSpec, ...]
    experiment: ExperimentSpec = ExperimentSpec()
    description: str = ""

    def __post_init__(self):
        object.__setattr__(self, "components", tuple(self.components))
        object.__setattr__(self, "connections", tuple(self.connections))
        names = {}
        for c in self.components:
            names[c.name] = names.get(c.name, 0) + 1
        dup = sorted(n for n, count in names.items() if count > 1)
        if dup:
            raise ValueError(f"scenario {self.name!r}: duplicate component names {dup}")
        for con in self.connections:
            for element in (con.start_element, con.end_element):
                if element not in names:
                    raise ValueError(f"scenario {self.name!r}: connection {con} names "
                                     f"unknown component {element!r}")

    def component(self, name):
        """The component called *name* (KeyError if there is none)."""
        index = self.__dict__.get("_index")
        if index is None:
            index = {c.name: c for c in self.components}
            object.__setattr__(self, "_index", index)
        return index[name]


#: Leader outputs and the controller inputs they feed.
LEADER_TO_CONTROLLER = (("x", "x_l"), ("y", "y_l"), ("theta", "theta_l"), ("v", "v_l"),
                        ("omega", "omega_l"), ("v_dot", "v_dot_l"), ("omega_dot", "omega_dot_l"))
#: Follower (plant) outputs and the controller inputs they feed.
FOLLOWER_TO_CONTROLLER = (("x", "x_f"), ("y", "y_f"), ("theta", "theta_f"), ("v", "v_f"),
                          ("omega", "omega_f"))
#: Controller outputs and the plant inputs they feed.
CONTROLLER_TO_FOLLOWER = (("tau_l", "tau_l"), ("tau_r", "tau_r"))


def _robot():
    return {"m": PIONEER.m, "I": PIONEER.I, "r": PIONEER.r, "b": PIONEER.b, "d": PIONEER.d}


def follower(name, x0, y0, theta0, seed, f_max=PAPER_F_MAX, h_d=DEFAULT_H_D):
    """A RobotPlant instance at pose (x0, y0, theta0) with disturbance bound *f_max*.

    *h_d* is the disturbance's sample period [s]: the disturbance is a function
    of (seed, time), independent of the communication step.
    """
    return ComponentSpec(name, "RobotPlant", {
        **_robot(), "x0": float(x0), "y0": float(y0), "theta0": float(theta0),
        "f_m1": float(f_max), "f_m2": float(f_max), "seed": int(seed), "h_d": float(h_d)})


def controller(name, rho_d, phi_d, gains=PAPER_GAINS):
    """A FormationController instance holding (rho_d, phi_d) with the given gains."""
    return ComponentSpec(name, "FormationController", {
        "rho_d": float(rho_d), "phi_d": float(phi_d), **gains._asdict(), **_robot()})


def leader_follower_connections(leader_name, pairs):
    """Connections of a leader and (follower, controller) pairs as in the paper."""
    cons = []
    for fol, ctl in pairs:
        cons += [ConnectionSpec(leader_name, a, ctl, b) for a, b in LEADER_TO_CONTROLLER]
        cons += [ConnectionSpec(fol, a, ctl, b) for a, b in FOLLOWER_TO_CONTROLLER]
        cons += [ConnectionSpec(ctl, a, fol, b) for a, b in CONTROLLER_TO_FOLLOWER]
    return tuple(cons)


def with_transport_delay(scenario, steps):
    """*scenario* with a TransportDelay of *steps* communication steps between each
    controller's torque outputs and its plant's torque inputs (``<plant>_delay``): offline
    what the robot link computes with the sample delay ``d = steps + 1`` (docs/hil.md,
    'Timing').  *steps* 0: the scenario itself."""
    if steps == 0:
        return scenario
    torque = {a for a, _ in CONTROLLER_TO_FOLLOWER}
    comps, cons, delays = list(scenario.components), [], {}
    for con in scenario.connections:
        if con.start_connector in torque and con.end_connector in torque and \
                scenario.component(con.end_element).model == "RobotPlant":
            name = f"{con.end_element}_delay"
            if name not in delays:
                delays[name] = ComponentSpec(name, "TransportDelay", {"steps": int(steps)})
                comps.append(delays[name])
            cons += [ConnectionSpec(con.start_element, con.start_connector, name,
                                    f"{con.start_connector}_in"),
                     ConnectionSpec(name, con.start_connector, con.end_element,
                                    con.end_connector)]
        else:
            cons.append(con)
    return Scenario(f"{scenario.name}_delay{steps}", tuple(comps), tuple(cons),
                    scenario.experiment, scenario.description)
