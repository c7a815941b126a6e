"""The robots of a link run and the system they leave: which plant each replaces, which
controller inputs its state feeds, which outputs give its torques (:func:`plan`)."""
from dataclasses import dataclass, field
from typing import List, Tuple

from ...errors import FormationError
from . import protocol as P

STATE_NAMES = tuple(n for n, _ in P.VALUES[P.STATE])
COMMAND_NAMES = tuple(n for n, _ in P.VALUES[P.COMMAND])


class LinkError(FormationError, RuntimeError):
    """The link could not be set up or a robot did not answer (the run did not start)."""


@dataclass
class RobotSpec:
    """One robot of the link.

    Attributes
    ----------
    url : str
        ``udp://HOST:PORT`` as given.
    address : (str, int)
    robot_id : int
        1-based position in the robot list (``formation hil robot --id``).
    component : str
        The plant component it replaces.
    feeds : list of (int, str)
        ``(index into the state values, "component.input")`` for each connection
        the plant's outputs had.
    torque : (str, str)
        The outputs that were connected to the plant's ``tau_l`` and ``tau_r``.
    """
    url: str
    address: Tuple[str, int]
    robot_id: int
    component: str
    feeds: List[Tuple[int, str]] = field(default_factory=list)
    torque: Tuple[str, str] = ("", "")


def is_robot(comp):
    """Whether *comp* is a robot plant: outputs x .. omega_dot (the state), inputs tau_l, tau_r."""
    names = {c.name: c.kind for c in comp.connectors}
    return all(names.get(n) == "output" for n in STATE_NAMES) and all(
        names.get(n) == "input" for n in COMMAND_NAMES)


def plan(system, urls, bind="127.0.0.1"):
    """The system without the plants the robots replace, and the robots.

    Parameters
    ----------
    system : formation_fmu.ssp.model.System
    urls : list of str
        ``udp://HOST:PORT`` (optionally ``#component``), robot ids 1, 2, ... in
        this order.  Without ``#component`` the i-th robot replaces the i-th
        plant in SSD order (a component with outputs x, y, theta, v, omega and
        inputs tau_l, tau_r); plants left over stay simulated in the system.
    bind : str
        The controller side's local address; a robot address that is not on
        the loopback needs a *bind* that is not either (docs/hil.md).

    Returns
    -------
    (System, list of RobotSpec)

    Raises
    ------
    ValueError
        a bad URL, an unknown or duplicate component, a plant connection the
        link cannot carry; the message names it.
    """
    from ...ssp.model import System
    if not urls:
        raise ValueError("--robots: no robot address given")
    plants = [name for name, comp in system.components.items() if is_robot(comp)]
    specs, used = [], set()
    for i, url in enumerate(urls, start=1):
        host, port, comp = P.parse_address(url, "--robots")
        if P.is_loopback(host) != P.is_loopback(bind) and bind not in ("0.0.0.0", "::"):
            raise ValueError(f"--robots {url}: the controller side is bound to {bind}; a robot "
                             f"at {host} needs --bind with an address of the interface towards "
                             "it (docs/hil.md, 'Addresses')")
        if comp is None:
            free = [p for p in plants if p not in used]
            if not free:
                raise ValueError(f"--robots {url}: robot {i}, but the system has only "
                                 f"{len(plants)} robot plant(s) ({', '.join(plants) or 'none'})")
            comp = free[0]
        elif comp not in system.components or not is_robot(system.components[comp]):
            raise ValueError(f"--robots {url}: {comp!r} is not a robot plant of the system "
                             f"(plants: {', '.join(plants) or 'none'})")
        if comp in used:
            raise ValueError(f"--robots {url}: {comp} is already replaced by another robot")
        used.add(comp)
        specs.append(RobotSpec(url, (host, port), i, comp))
    kept = []
    by_comp = {s.component: s for s in specs}
    for con in system.connections:
        src, dst = by_comp.get(con.start_element), by_comp.get(con.end_element)
        where = (f"connection {con.start_element}.{con.start_connector} -> "
                 f"{con.end_element}.{con.end_connector}")
        if src is not None and dst is not None:
            raise ValueError(f"{where}: connects two robots; the link carries robot <-> "
                             "controller only")
        if src is not None:
            if con.start_connector not in STATE_NAMES:
                raise ValueError(f"{where}: the link carries {', '.join(STATE_NAMES)} from a "
                                 f"robot, not {con.start_connector}")
            src.feeds.append((STATE_NAMES.index(con.start_connector),
                              f"{con.end_element}.{con.end_connector}"))
        elif dst is not None:
            if con.end_connector not in COMMAND_NAMES:
                raise ValueError(f"{where}: the link carries {', '.join(COMMAND_NAMES)} to a "
                                 f"robot, not {con.end_connector}")
            t = list(dst.torque)
            t[COMMAND_NAMES.index(con.end_connector)] = f"{con.start_element}.{con.start_connector}"
            dst.torque = tuple(t)
        else:
            kept.append(con)
    for s in specs:
        missing = [n for n, src in zip(COMMAND_NAMES, s.torque) if not src]
        if missing:
            raise ValueError(f"{s.component}: input(s) {', '.join(missing)} not connected; "
                             "the robot's torques must come from the system")
    comps = {n: c for n, c in system.components.items() if n not in by_comp}
    reduced = System(system.name, comps, kept, system.experiment, system.path, system.workdir)
    return reduced, specs

