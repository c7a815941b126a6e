"""The main job, ``formation run paper``, and a run of any system with its report.

:func:`run_paper` reads top to bottom: build what is missing, read the system
once, run it, compute the formation metrics, write the report.  Each step is
one call into its own layer (:mod:`formation_fmu.build.python_fmus`,
:mod:`formation_fmu.ssp`, :mod:`formation_fmu.cosim`,
:mod:`formation_fmu.analysis.metrics`, :mod:`formation_fmu.analysis.report`); nothing here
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

from ..cosim.output import row_count
from ..cosim.rowfile import MemoryRows
from ..cosim import FMUError, HookError, Interrupted, OutputError, Simulation
from ..analysis.metrics import formation_pairs, measurable, scan_rows
from ..analysis.report import FIGURE_FILES, SUMMARY_FILE, summary_dict, write_report, write_summary
from ..errors import FormationError, os_problem
from ..signals import by_signal, exit_code, signal_name, signum_of
from ..ssp.reader import read_system


class Stopped(FormationError):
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
        super().__init__(f"interrupted{by_signal(signum)} while writing the report, after the "
                         "run; kept " + ", ".join(str(p) for p in self.kept),
                         exit_code=exit_code(signum))


class ReportError(FormationError):
    """summary.json or a figure could not be written, after a complete run.

    Attributes
    ----------
    kept : list of Path
        The run's files that are complete (the output file, summary.json if
        it was written, the figures before the failing one).
    exit_code : int
        1: the environment failed, not the input.
    """

    exit_code = 1

    def __init__(self, exc, kept):
        self.kept = list(kept)
        super().__init__(f"{os_problem(exc)} (writing the report, after the run); kept "
                         + ", ".join(str(p) for p in self.kept))


def run_paper(out_dir="results/paper", build_dir="build", progress=None, echo=print,
              real_time=None, output_format="csv", **options):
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
    output_format : {"csv", "npy"}
        ``results.csv`` or ``results.npy`` (see :func:`run_system`).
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
    from ..build.python_fmus import ensure_built     # pythonfmu: only where the FMUs are built
    ssp = ensure_built(build_dir, echo=echo)
    system = read_system(ssp)
    return run_system(system, out_dir, progress=progress, echo=echo, real_time=real_time,
                      output_format=output_format, **options)


def run_system(system, out_dir, csv_path=None, progress=None, echo=print, real_time=None,
               output_format="csv", **options):
    """Run *system* and write its report to *out_dir*: the main job after the build.

    Parameters
    ----------
    system : formation_fmu.ssp.model.System
    out_dir : path
    csv_path : path, optional
        The run's output file (default: ``out_dir/results.csv``, or
        ``results.npy`` for *output_format* ``"npy"``).
    output_format : {"csv", "npy"}
        The output file's format (:mod:`formation_fmu.cosim.sinks`).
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
                          real_time=real_time, output_format=output_format)


def output_file(out_dir, path=None, output_format="csv"):
    """The run's output file: *path*, else ``out_dir/results.csv`` (``results.npy``)."""
    return Path(path) if path else Path(out_dir) / f"results.{output_format}"


def start_output(out_dir, path=None, output_format="csv"):
    """Before a run: an earlier run's report in *out_dir* removed; returns the output file
    (:func:`output_file`) and the run's keyword for it (``{"csv_path": file}`` or
    ``{"npy_path": file}``)."""
    out = Path(out_dir)
    for name in (SUMMARY_FILE, *FIGURE_FILES):
        (out / name).unlink(missing_ok=True)
    target = output_file(out, path, output_format)
    return target, ({"csv_path": target} if output_format == "csv" else {"npy_path": target})


def write_failure_summary(out_dir, summary):
    """summary.json of a run that failed, if it can be written (the run's own failure is
    the one to report, not this one's)."""
    try:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        write_summary(out_dir, summary)
    except OSError:
        pass


#: Rows of a run up to this many bytes (rows x columns x 8) are kept in memory besides the
#: output file, and the report takes them from there instead of reading the file back
#: (the same blocks: :class:`formation_fmu.cosim.rowfile.MemoryRows`); beyond it the report
#: reads the file block by block.  The paper's 20 s run is 8 MB; at most twice the bound is
#: held at once (the chunks and the array made of them), whatever the run's length.
KEEP_BYTES = 16 * 2**20


def run_and_report(sim, out_dir, csv_path=None, progress=None, echo=print, real_time=None,
                   on_step=None, pairs=None, output_format="csv", figures=True):
    """Run *sim* and write its report: the stages after loading, each stopped cleanly.

    Parameters
    ----------
    sim : formation_fmu.cosim.Simulation
    out_dir, csv_path, progress, echo, real_time, output_format
        See :func:`run_system`.
    on_step : callable, optional
        The run's hook (:func:`formation_fmu.cosim.simulate`).
    pairs : callable, optional
        ``pairs(time)`` -> the formation pairs with their desired values at
        the rows at *time* (default: the system's, see :func:`report_run`).
    figures : bool
        Draw the report's figures (default); summary.json and the table either way.

    The rows go to the output file; the report reads back what it needs from
    there, block by block (:func:`formation_fmu.analysis.metrics.scan_rows`), so
    memory stays bounded however long the run; a run of up to :data:`KEEP_BYTES`
    keeps its rows in memory too, and the report takes the same blocks from there.
    The returned result's ``rows`` is the file.

    Returns
    -------
    (RunResult, dict)

    Raises
    ------
    FMUError, HookError, Interrupted, OutputError
        From the run; the output file holds its rows and summary.json its
        summary with the ``failure``.
    ReportError
        summary.json or a figure could not be written.
    Stopped
        Ctrl-C or SIGTERM while the report was written.
    """
    out = Path(out_dir)
    path, files = start_output(out, csv_path, output_format)
    try:
        keep = row_count(sim) * (1 + len(sim.recorded)) * 8 <= KEEP_BYTES
        result = sim.run(progress=progress, real_time=real_time, on_step=on_step, keep=keep,
                         **files)
    except (FMUError, HookError, Interrupted, OutputError) as exc:
        if exc.summary is not None:
            write_failure_summary(out, summary_dict(exc.summary, {}))
        raise
    try:
        if echo is not None:
            echo(result.summary.format())
        return result, report_run(sim, result, out, echo=echo, pairs=pairs, figures=figures)
    except OSError as exc:
        raise ReportError(exc, kept_files(path, out)) from None
    except KeyboardInterrupt as exc:
        signum = signum_of(exc)
        if not (out / SUMMARY_FILE).exists():
            summary = summary_dict(result.summary, {})
            summary["failure"] = (f"interrupted by {signal_name(signum)} after the run, before "
                                  "the report was complete")
            write_summary(out, summary)
        raise Stopped(signum, kept_files(path, out)) from None


def kept_files(path, out):
    """The run's files that exist: its output file, summary.json, the figures."""
    return [p for p in (path, out / SUMMARY_FILE, *(out / f for f in FIGURE_FILES))
            if p.exists()]


def report_run(sim, result, out_dir, echo=print, pairs=None, system=None, figures=True):
    """The formation metrics of a finished run and its report (figures, summary.json, table).

    Parameters
    ----------
    sim : formation_fmu.cosim.Simulation
        The run's system and the parameter values it used.
    result : formation_fmu.cosim.RunResult
        Its rows are read back from ``result.rows`` (the output file) when
        there is one, else taken from ``result.data``; rows the run kept in memory
        besides the file are taken from there, block for block as the file gives them.
    out_dir : path
    echo : callable or None
    pairs : callable, optional
        ``pairs(time)`` -> the formation pairs at the rows at *time*.
        Default: :func:`formation_fmu.analysis.metrics.formation_pairs` of the system,
        with the values of ``rho_d`` and ``phi_d`` the run started with.
    system : formation_fmu.ssp.model.System, optional
        The system whose controllers' connections give the pairs (default
        ``sim.system``; a robot-link run's whole system, its plants included).
    figures : bool
        Draw the figures (default).

    Returns
    -------
    dict
        The content of summary.json.
    """
    base = formation_pairs(system if system is not None else sim.system, sim.value)
    if result.rows is None:
        rows = result.data
    else:
        rows = MemoryRows(result.data) if result.kept else result.rows
    metrics, plot = {}, None
    if measurable(rows, base):
        metrics, plot = scan_rows(rows, base, pairs)
    drawn = (pairs or (lambda time: base))(plot["time"]) if plot is not None else base
    return write_report(out_dir, result, drawn, metrics, echo=echo, plot_data=plot,
                        figures=figures)
