"""The main job, ``formation run paper``, and a run of any system with its report.

:func:`run_paper` reads top to bottom: build what is missing, read the system
once, run it, compute the formation metrics, write the report.  Each step is
one call into its own layer (:mod:`formation_fmu.build`,
:mod:`formation_fmu.ssp`, :mod:`formation_fmu.cosim`,
:mod:`formation_fmu.metrics`, :mod:`formation_fmu.report`); nothing here
computes, draws or builds by itself.

Stopping (Ctrl-C, SIGTERM) at any stage keeps what exists: before the run
nothing is written; during the run the runner stops at the next step, frees
every FMU and keeps the rows (:class:`formation_fmu.cosim.Interrupted`), and
summary.json records the failure; while the report is written, the files
already complete stay and :class:`Stopped` lists them.  The report files of
an earlier run in the same folder are removed before the run, so that what
is left after a stop belongs to this run.
"""
from pathlib import Path

from .build import ensure_built
from .cosim import FMUError, HookError, Interrupted, Simulation
from .metrics import formation_metrics, formation_pairs, measurable
from .report import FIGURE_FILES, SUMMARY_FILE, summary_dict, write_report, write_summary
from .signals import by_signal, exit_code, signal_name, signum_of
from .ssp.reader import read_system


class Stopped(Exception):
    """Ctrl-C or SIGTERM after the run, while its report was written.

    Attributes
    ----------
    signum : int
    exit_code : int
        ``128 + signum`` (130, 143).
    kept : list of Path
        The run's files that are complete (CSV, summary.json, figures).
    """

    def __init__(self, signum, kept):
        self.signum, self.kept = int(signum), list(kept)
        self.exit_code = exit_code(signum)
        super().__init__(f"interrupted{by_signal(signum)} while writing the report, after the "
                         "run; kept " + ", ".join(str(p) for p in self.kept))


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
        From the runner; the CSV holds the rows computed before a failure,
        summary.json the run's summary with the ``failure``.
    Stopped
        Ctrl-C or SIGTERM while the report was written (see :func:`run_and_report`).
    """
    sim = Simulation(system, **options)
    return run_and_report(sim, out_dir, csv_path=csv_path, progress=progress, echo=echo,
                          real_time=real_time)


def run_and_report(sim, out_dir, csv_path=None, progress=None, echo=print, real_time=None,
                   on_step=None, pairs=None):
    """Run *sim* and write its report: the stages after loading, each stopped cleanly.

    Parameters
    ----------
    sim : formation_fmu.cosim.Simulation
    out_dir, csv_path, progress, echo, real_time
        See :func:`run_system`.
    on_step : callable, optional
        The run's hook (:func:`formation_fmu.cosim.simulate`).
    pairs : callable, optional
        ``pairs(result)`` -> the formation pairs of the report (default: the
        system's, see :func:`report_run`).

    Returns
    -------
    (RunResult, dict)

    Raises
    ------
    FMUError, HookError, Interrupted
        From the run; the CSV holds its rows and summary.json its summary
        with the ``failure``.
    Stopped
        Ctrl-C or SIGTERM while the report was written.
    """
    out = Path(out_dir)
    csv = Path(csv_path) if csv_path else out / "results.csv"
    for name in (SUMMARY_FILE, *FIGURE_FILES):       # an earlier run's report
        (out / name).unlink(missing_ok=True)
    try:
        result = sim.run(csv_path=csv, progress=progress, real_time=real_time, on_step=on_step)
    except (FMUError, HookError, Interrupted) as exc:
        if exc.summary is not None:
            out.mkdir(parents=True, exist_ok=True)
            write_summary(out, summary_dict(exc.summary, {}))
        raise
    try:
        if echo is not None:
            echo(result.summary.format())
        return result, report_run(sim, result, out, echo=echo,
                                  pairs=pairs(result) if pairs is not None else None)
    except KeyboardInterrupt as exc:
        signum = signum_of(exc)
        if not (out / SUMMARY_FILE).exists():
            summary = summary_dict(result.summary, {})
            summary["failure"] = (f"interrupted by {signal_name(signum)} after the run, before "
                                  "the report was complete")
            write_summary(out, summary)
        kept = [p for p in (csv, out / SUMMARY_FILE, *(out / f for f in FIGURE_FILES))
                if p.exists()]
        raise Stopped(signum, kept) from None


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


def stop_status(exc):
    """``formation run``'s exit code and one-line message for a run that did not finish.

    Parameters
    ----------
    exc : FMUError, HookError, Interrupted, Stopped or KeyboardInterrupt
        A KeyboardInterrupt (or :class:`formation_fmu.signals.Stop`) that
        reaches the command came before the run: nothing was written.

    Returns
    -------
    (int, str)
        1 for a failed FMU or hook, ``128 + signum`` for a stop signal.
    """
    if isinstance(exc, Stopped):
        return exc.exit_code, str(exc)
    if isinstance(exc, (FMUError, HookError, Interrupted)):
        rows = len(exc.result) if exc.result is not None else 0
        code = exc.exit_code if isinstance(exc, Interrupted) else 1
        return code, f"{exc} ({rows} rows kept)"
    signum = signum_of(exc)
    return (exit_code(signum),
            f"interrupted{by_signal(signum)} before the run began; nothing written")
