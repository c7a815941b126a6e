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
import os as _os
import sys as _sys

from ._version import __version__  # noqa: F401

#: Set at the package's import, unless the user set it or numpy is already imported (and
#: inherited by the processes it starts): numpy's OpenBLAS starts a worker thread per core
#: when numpy is imported, and each busy-waits 2^28 cycles (OpenBLAS's default, about 0.1 s)
#: for work before it sleeps, some 60 ms of CPU of every process that imports numpy and
#: never multiplies a matrix, as the runner does not.  With 2^20 (about 0.4 ms) an idle
#: thread sleeps almost at once and back-to-back BLAS calls still find it awake.  The
#: threads, their number and every result stay as they are (docs/performance.md, "Whole
#: processes"); ``OPENBLAS_THREAD_TIMEOUT=28`` in the environment keeps OpenBLAS's default.
OPENBLAS_QUIET = ("OPENBLAS_THREAD_TIMEOUT", "20")
if "numpy" not in _sys.modules:
    _os.environ.setdefault(*OPENBLAS_QUIET)

__all__ = ["simulate"]


def __getattr__(name):
    # the runner imports numpy and fmpy: load it only when asked for
    if name == "simulate":
        from .cosim import simulate
        return simulate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
