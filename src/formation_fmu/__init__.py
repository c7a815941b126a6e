"""formation-fmu: formation control of mobile robots with disturbances, as FMUs.

Layout
------
The layers and every module's job: docs/architecture.md.

core/
    The mathematics (plant, formation geometry, sliding surface, control law),
    plain functions on floats; bundled into every FMU.
build
    Builds the FMUs of ``fmu_sources/`` with pythonfmu and completes their
    modelDescription.xml (units, dependencies, documentation); packs the .ssp.
ssp/
    SSP 1.0: the system structure written, packed and read.
cosim/
    The co-simulation runner (a package); ``formation_fmu.simulate`` is its entry point.
metrics, report
    Formation metrics of a run; its figures and summary.json.
pipeline
    The main job (``formation run paper``): build, read, run, metrics, report.
"""
from ._version import __version__  # noqa: F401

__all__ = ["simulate"]


def __getattr__(name):
    # the runner imports numpy and fmpy: load it only when asked for
    if name == "simulate":
        from .cosim import simulate
        return simulate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
