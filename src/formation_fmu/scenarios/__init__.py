"""Systems as data: the scenario model, the scenario files (TOML) and their reader."""


def resolve(spec):
    """A scenario given as a path to a .toml file or as a built-in name; None if neither.

    An existing file or folder that is not ``.toml`` is neither, and is answered without
    loading the scenario reader (a run of an .ssp file does not need it).

    Examples
    --------
    >>> resolve("paper").scenario.name
    'paper'
    >>> resolve("build/ssp/paper.ssp") is None      # a system, not a scenario
    True
    """
    from pathlib import Path

    from ..inputs import exists
    p = Path(spec)
    if p.suffix != ".toml" and exists(p):
        return None
    from .reader import builtin, builtin_names, load
    if p.suffix == ".toml":
        return load(p)
    if spec in builtin_names():
        return builtin(spec)
    return None
