"""Fixed-step co-simulation runner for SSP 1.0 systems of FMI 2.0 and 3.0 co-simulation FMUs.

An FMI 2.0 FMU's shared library is loaded and instantiated by the runner's own ctypes
loader (:mod:`formation_fmu.cosim.loader`, the library fmpy's :class:`fmpy.fmi2.FMU2Slave`
would load, with fmpy's types; fmpy's ``FMU2Slave`` where the compiled extension is
missing), an FMI 3.0 FMU's by :class:`fmpy.fmi3.FMU3Slave` (seen in FMI 2.0's terms by
:mod:`formation_fmu.cosim.fmi3`); the stepping loop then calls the raw
``fmi2DoStep``, ``fmi2GetReal`` and ``fmi2SetReal`` functions with value
reference and value arrays allocated once, so that a step costs one ``doStep``,
one ``get`` and one ``set`` call per FMU (per variable type in use) and a
couple of numpy copies for the whole system.

``simulate(system, ...)`` runs a system (a :class:`formation_fmu.ssp.model.System`
or a path) and returns the rows; ``Simulation(system, ...).run(...)`` gives the
rows and the :class:`RunSummary`.  Algorithms: ``jacobi`` (default) and
``gauss-seidel`` (:mod:`.algorithms`).  Failures: :class:`SetupError` (bad
system or options, nothing run), :class:`FMUError` (an FMU failed; rows kept),
:class:`OutputError` (an output file could not be written; complete rows kept),
:class:`formation_fmu.cosim.hook.HookError`, :class:`Interrupted` (Ctrl-C).

Modules, in the order a run uses them
-------------------------------------
errors
    SetupError, FMUError, Interrupted, the FMI status codes.
parameters
    ``component.variable`` names, parameter values, the time grid.
instances
    Unit (one FMU file) and Instance (one component: its library, life cycle).
loader
    The FMI 2.0 library loaded with ctypes, the FMUs' messages, the extracted folders.
graph
    Strongly connected components, stepping order, feedthrough passes.
simulation
    Simulation (planning: checks, buffer layout, order) and simulate.
run
    Run: the FMI life cycle around the stepping loop, the summary.
exchange
    The typed output/input buffers and the preallocated get/set calls.
algorithms
    The Jacobi and Gauss-Seidel steppers (``run_chunk(k0, k1)``).
compiled
    The same ``run_chunk`` in C (the optional ``_steploop`` extension); ``loop=``.
output
    The chunk buffer of rows and its sinks; the progress bar.
sinks
    The CSV file, the .npy file, the rows kept in memory.
rowfile
    An output file read back, block by block.
pacing
    Real-time pacing and the on_step hook (formation_fmu.cosim.hook) inside a run.
interrupt
    Ctrl-C as a flag checked between steps.
summary
    RunSummary and RunResult.
"""
from .hook import HookError
from .errors import STATUS, FMUError, Interrupted, OutputError, SetupError
from .graph import stepping_order, strongly_connected_components
from .parameters import GRID_TOLERANCE
from .simulation import ALGORITHMS, Simulation, simulate
from .summary import RunResult, RunSummary

__all__ = ["simulate", "Simulation", "RunResult", "RunSummary", "SetupError", "FMUError",
           "Interrupted", "OutputError", "HookError", "ALGORITHMS", "STATUS", "GRID_TOLERANCE",
           "strongly_connected_components", "stepping_order"]
