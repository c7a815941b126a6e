"""What a command's ``PATH|FILE.toml|NAME|paper`` names: the system to read, built when needed.

``formation run``, ``formation run --robots`` and ``formation hil robot``
take the same argument; this module is the one place that says what it is.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from .python_fmus import ensure_built


def fmu_folder(build_dir="build", echo=None):
    """``<build_dir>/fmus``, with the three FMUs built there when missing or stale."""
    ensure_built(build_dir, echo=echo)
    return Path(build_dir) / "fmus"


def is_main_job(text):
    """Whether *text* names the main job: ``paper`` where no such file or folder exists."""
    return text == "paper" and not Path(text).exists()


@dataclass(frozen=True)
class Target:
    """A resolved ``PATH|FILE.toml|NAME|paper``.

    Attributes
    ----------
    path : Path or str
        The system to read (an .ssp, folder or .ssd).
    scenario_file : formation_fmu.scenarios.reader.ScenarioFile or None
        The scenario file it was written from (its schedule and algorithm apply).
    main_job : bool
        ``paper``: the paper's system of ``<build_dir>/ssp/paper.ssp``.
    """

    path: object
    scenario_file: Optional[object] = None
    main_job: bool = False


def resolve_target(text, build_dir="build", echo=None):
    """The :class:`Target` *text* names.

    ``paper`` (no such file): the FMUs and ``<build_dir>/ssp/paper.ssp``,
    built when missing or stale; a scenario file or a shipped scenario's name:
    its .ssp written to ``<build_dir>/ssp/<name>.ssp`` with the FMUs of
    ``<build_dir>/fmus``; anything else: the path itself (read by the SSP reader).

    Raises
    ------
    formation_fmu.scenarios.reader.ScenarioFileError
        A scenario file that is not valid.
    formation_fmu.errors.BuildError
        The FMUs could not be built.
    """
    if is_main_job(text):
        return Target(ensure_built(build_dir, echo=echo), None, True)
    from ..scenarios.reader import resolve
    sf = resolve(text)
    if sf is None:
        return Target(text)
    from ..ssp.archive import build_ssp
    return Target(build_ssp(sf.scenario, Path(build_dir) / "ssp", fmu_folder(build_dir, echo)),
                  sf)
