"""The main job, ``formation run paper``, and a run of any system with its report.

:func:`run_paper` reads top to bottom: build what is missing, read the system
once, run it, compute the formation metrics, write the report.  Each step is
one call into its own layer (:mod:`formation_fmu.build`,
:mod:`formation_fmu.ssp`, :mod:`formation_fmu.cosim`,
:mod:`formation_fmu.metrics`, :mod:`formation_fmu.report`); nothing here
computes, draws or builds by itself.
"""
from pathlib import Path

from .build import ensure_built
from .cosim import Simulation
from .metrics import formation_metrics, formation_pairs, measurable
from .report import write_report
from .ssp.reader import read_system


def run_paper(out_dir="results/paper", build_dir="build", progress=None, echo=print,
              real_time=None, **options):
    """The main job: build what is missing, run the paper's scenario, write the report.

    Parameters
    ----------
    out_dir : path
        Where results.csv, the figures and summary.json go.
    build_dir : path
        Where the FMUs and the .ssp archive are (built when missing or stale).
    progress : bool, optional
        Progress bar (default: on a terminal).
    echo : callable or None
    real_time : float, optional
        Real-time factor (see :func:`formation_fmu.simulate`); default: as fast as possible.
    **options
        Passed to :class:`formation_fmu.cosim.Simulation` (``stop_time``,
        ``step_size``, ``algorithm``, ``output_interval``, ``outputs``,
        ``parameters``); default: the system's DefaultExperiment (0-20 s, 1 ms),
        Jacobi, every output at every step.

    Returns
    -------
    (RunResult, dict)
        The run and the content of summary.json.
    """
    ssp = ensure_built(build_dir, echo=echo)
    system = read_system(ssp)
    return run_system(system, out_dir, progress=progress, echo=echo, real_time=real_time,
                      **options)


def run_system(system, out_dir, csv_path=None, progress=None, echo=print, real_time=None,
               **options):
    """Run *system* and write its report to *out_dir*: the main job after the build.

    Parameters
    ----------
    system : formation_fmu.ssp.model.System
    out_dir : path
    csv_path : path, optional
        The run's CSV (default: ``out_dir/results.csv``).
    progress, echo, real_time, **options
        See :func:`run_paper`.

    Returns
    -------
    (RunResult, dict)
        The run and the content of summary.json (figures only for a
        formation system whose poses were recorded).

    Raises
    ------
    SetupError, FMUError, Interrupted
        From the runner; the CSV holds the rows computed before a failure.
    """
    out = Path(out_dir)
    sim = Simulation(system, **options)
    result = sim.run(csv_path=csv_path or out / "results.csv", progress=progress,
                     real_time=real_time)
    if echo is not None:
        echo(result.summary.format())
    return result, report_run(sim, result, out, echo=echo)


def report_run(sim, result, out_dir, echo=print, pairs=None):
    """The formation metrics of a finished run and its report (figures, summary.json, table).

    Parameters
    ----------
    sim : formation_fmu.cosim.Simulation
        The run's system and the parameter values it used.
    result : formation_fmu.cosim.RunResult
    out_dir : path
    echo : callable or None
    pairs : list of formation_fmu.metrics.Pair, optional
        Default: :func:`formation_fmu.metrics.formation_pairs` of the system,
        with the values of ``rho_d`` and ``phi_d`` the run started with.

    Returns
    -------
    dict
        The content of summary.json.
    """
    if pairs is None:
        pairs = formation_pairs(sim.system, sim.value)
    metrics = formation_metrics(result.data, pairs) if measurable(result.data, pairs) else {}
    return write_report(out_dir, result, pairs, metrics, echo=echo)
