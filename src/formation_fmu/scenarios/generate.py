"""Scenario files written by program: formations of *n* followers as TOML text.

:func:`wedge_toml` makes the shipped ``wedge50.toml`` and the scale benchmark's
wedges; :func:`chain_toml` the load-time benchmark's chains and the size tests'.
"""
import math


def wedge_toml(n, name=None, stop_time=20.0, rho_d=2.0):
    """TOML text of a wedge of *n* followers: two wings of chains behind the leader.

    Follower ``2k - 1`` is on the right wing and follower ``2k`` on the left,
    each *rho_d* behind and beside the robot ahead of it on its wing
    (``phi_d = +-pi/4``), starting a little off its place.  The shipped
    ``wedge50.toml`` is ``wedge_toml(50)``; the scale benchmark uses 2 to 50.

    Examples
    --------
    >>> from formation_fmu.scenarios.reader import loads
    >>> [f.follows for f in loads(wedge_toml(4)).followers]
    ['leader', 'leader', 'follower1', 'follower2']
    """
    name = name or f"wedge{n}"
    q = math.pi / 4
    lines = [f"# A wedge of {n} followers in two wings (written by "
             f"formation_fmu.scenarios.generate.wedge_toml({n})).",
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
    >>> from formation_fmu.scenarios.reader import loads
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
