"""What a command's ``PATH|FILE.toml|NAME|paper`` names: the system to read, built when needed.

``formation run``, ``formation run --robots`` and ``formation hil robot``
take the same argument; this module is the one place that says what it is.  Also the
folder of each FMU kind in a build directory, built there (:func:`kind_folder`; the kinds:
:data:`formation_fmu.paths.KINDS`) and the paper's system with the robot link's sample delay
offline (:func:`delayed_paper`), as ``formation write-ssp``, the delay study and
the link's comparison write it.
"""
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

from ..paths import KINDS


def fmu_folder(build_dir="build", echo=None):
    """``<build_dir>/fmus``, with the three FMUs built there when missing or stale."""
    from .python_fmus import ensure_built   # pythonfmu (15-40 ms): not for a run of an .ssp file
    ensure_built(build_dir, echo=echo)
    return Path(build_dir) / KINDS["python"].folder


def kind_folder(kind="python", build_dir="build", echo=None):
    """``<build_dir>/<folder of kind>`` (:data:`KINDS`), its three FMUs built there when
    missing or stale."""
    if kind == "python":
        return fmu_folder(build_dir, echo)
    from .native_fmus import ensure_native
    return ensure_native(build_dir, echo, fmi=KINDS[kind].fmi)


def ensure_kind_model(model, fmu_dir, kind="python", echo=None):
    """``<fmu_dir>/<model>.fmu`` of *kind*, built when missing or stale: a model of
    ``EXTRA_MODELS`` (the TransportDelay), which a system builds when it needs it."""
    if kind == "python":
        from .python_fmus import ensure_model
        return ensure_model(model, fmu_dir)
    from .native_fmus import ensure_native_model
    return ensure_native_model(model, fmu_dir, echo, fmi=KINDS[kind].fmi)


def delayed_paper(steps, build_dir="build", kind="python", echo=None):
    """``<build_dir>/ssp/paper_delay<steps><suffix>.ssp``: the paper's system with a
    TransportDelay of *steps* communication steps between each controller and its plant
    (:func:`formation_fmu.scenarios.model.with_transport_delay`; the robot link's
    ``--delay-steps`` less one; *steps* 0: ``paper<suffix>.ssp``), on the FMUs of *kind*
    (:data:`KINDS`), built when missing or stale."""
    from ..scenarios.model import with_transport_delay
    from ..scenarios.shipped import PAPER
    from ..ssp.archive import build_ssp
    if kind not in KINDS:
        raise ValueError(f"FMU kind {kind!r}; known: {', '.join(KINDS)}")
    fmus = kind_folder(kind, build_dir, echo)
    if steps:
        ensure_kind_model("TransportDelay", fmus, kind, echo)
    scenario = with_transport_delay(PAPER, steps)
    return build_ssp(scenario, Path(build_dir) / "ssp", fmus, name=scenario.name + KINDS[kind].suffix)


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
        from .python_fmus import ensure_built
        return Target(ensure_built(build_dir, echo=echo), None, True)
    from ..scenarios import resolve
    sf = resolve(text)
    if sf is None:
        return Target(text)
    from ..ssp.archive import build_ssp
    return Target(build_ssp(sf.scenario, Path(build_dir) / "ssp", fmu_folder(build_dir, echo)),
                  sf)
