"""``formation run``: one path for every target, with or without robots.

The steps, for ``paper``, a scenario file or name and an SSP system alike:

1. :func:`formation_fmu.build.targets.resolve_target`: what the argument names
   (FMUs and .ssp built or written when needed);
2. :func:`formation_fmu.ssp.reader.read_system`: the system, read once;
3. :func:`results_folder`: where the results go (one rule, ``_hil`` added for a
   robot-link run);
4. the run: :func:`formation_fmu.pipeline.jobs.run_and_report` (the runner), or
   with ``--robots`` the robot link (:func:`formation_fmu.hil.netlink.controller.run`)
   and :func:`formation_fmu.pipeline.jobs.report_run`; a scenario file's schedule
   is the run's ``on_step`` hook either way.

Every error is a :class:`formation_fmu.errors.FormationError` raised to the
command line's one handler (:func:`formation_fmu.cli.run_command`), which prints
it and the summary of the run it stopped and exits with its code.
"""
from pathlib import Path

from ..build.targets import resolve_target
from ..errors import InputError
from ..paths import folder_name
from .jobs import (ReportError, kept_files, report_run, run_and_report, start_output,
                   write_failure_summary)

#: The options of ``formation run`` that go to the runner as they are.
RUN_OPTIONS = ("stop_time", "step_size", "algorithm", "output_interval", "outputs")


def results_folder(name, suffix="", echo=print):
    """``results/<name><suffix>`` for a system's name read from a file, made safe (and said so).

    Examples
    --------
    >>> results_folder("paper", "_hil")
    PosixPath('results/paper_hil')
    >>> results_folder("/etc", echo=None)
    PosixPath('results/_etc')
    """
    safe = folder_name(name or "")
    if safe != name and echo is not None:
        echo(f"note: the system's name {name!r} is not a safe folder name; the results go to "
             f"results/{safe}{suffix}/")
    return Path("results") / f"{safe}{suffix}"


def _figures(args):
    """Whether the run's report draws its figures (not with ``--no-figures``)."""
    return not getattr(args, "no_figures", False)


def _written(out, fmt, summary, figures=True):
    return (f"wrote {out}/ (results.{fmt}, summary.json"
            + (", fig1_trajectories.png, fig2_errors.png" if summary["followers"] and figures
               else "") + ")")


def command(args):
    """``formation run PATH|FILE.toml|NAME|paper [--robots URL,...]``: exit 0, else raises.

    Raises
    ------
    formation_fmu.errors.FormationError
        Bad input (2), a failed FMU, hook, build, link or output file (1; the
        rows computed before are kept and counted), a stop signal (130, 143).
    """
    fmt = getattr(args, "output_format", "csv")
    if args.csv and fmt != "csv":
        raise InputError(f"--csv {args.csv}: --format {fmt} writes OUT/results.{fmt}; use --out")
    robots = getattr(args, "robots", None)
    check_view(args)
    if robots and args.real_time is not None and args.real_time != 1.0:
        raise InputError(f"--real-time {args.real_time:g}: with --robots the link paces the run "
                         "at the wall clock (factor 1); robots do not run faster")
    build_dir = Path(args.build_dir)
    if getattr(args, "key", None) is not None and not robots:
        raise InputError(f"--key {args.key}: only with --robots (it authenticates the robot link)")
    target = resolve_target(args.path, build_dir, echo=None if robots else print)
    if target.main_job and args.csv:
        raise InputError("--csv: the main job writes OUT/results.csv; use --out")
    from ..ssp.reader import read_system
    system = read_system(target.path, fmu_search=(build_dir / "fmus",))
    for note in system.notes:
        print(f"note: {note}")
    sf = target.scenario_file
    out = Path(args.out) if args.out else results_folder(system.name, "_hil" if robots else "")
    options = {k: getattr(args, k) for k in RUN_OPTIONS if getattr(args, k, None) is not None}
    if sf is not None:
        options.setdefault("algorithm", sf.algorithm)
    schedule = None
    if sf is not None and sf.schedule:
        from ..scenarios.schedule import ScheduleHook, not_reached
        note = not_reached(sf.schedule, options.get("stop_time", system.experiment.stop_time),
                           sf.path or sf.scenario.name)
        if note is not None:
            print(note)
        schedule = ScheduleHook(sf)
    csv = Path(args.csv) if args.csv else None
    view = _live_view(args, system, schedule)
    try:
        if robots:
            summary = _run_linked(args, system, out, csv, fmt, options, schedule, view)
        else:
            summary = _run_offline(args, system, out, csv, fmt, options, schedule, view)
    finally:
        if view is not None:
            view.close()
    print(_written(out, fmt, summary, _figures(args)))
    return 0


def _live_view(args, system, schedule):
    """``--view [PORT]``: the run's live view (:class:`formation_fmu.view.live.LiveView`), or None."""
    if getattr(args, "view", None) is None:
        return None
    from ..view.live import LiveView
    return LiveView(system, args.view_bind, args.view,
                    factor=1.0 if getattr(args, "robots", None) else args.real_time,
                    pairs=lambda value: _pairs(schedule, system, value),
                    echo=lambda line: print(line, flush=True))


def check_view(args):
    """The view's address checked before anything runs (exit 2 for a bad one)."""
    if getattr(args, "view", None) is not None:
        from ..view.server import check_bind
        check_bind(args.view_bind, args.view, args.view_remote)


def _hooks(schedule, view):
    """The run's ``on_step`` hook: the schedule's, the view's, both or none."""
    if view is None:
        return schedule
    if schedule is None:
        return view.hook

    def both(step):
        schedule(step)
        view.hook(step)
    both.__qualname__ = f"{schedule!r} + {view.hook!r}"
    return both


def _pairs(schedule, system, value):
    """The formation pairs at a time, the schedule's changes applied (None: the system's)."""
    if schedule is None:
        return None
    from ..analysis.metrics import formation_pairs
    base = formation_pairs(system, value)
    return lambda time: schedule.pairs(base, time)


def _run_offline(args, system, out, csv, fmt, options, schedule, view=None):
    """The runner's run of *system* and its report; the content of summary.json."""
    from ..cosim import Simulation
    sim = Simulation(system, **options)
    if view is not None:
        view.start(sim.value)
    _, summary = run_and_report(sim, out, csv_path=csv,
                                progress=False if args.no_progress or view else None,
                                real_time=args.real_time, on_step=_hooks(schedule, view),
                                pairs=_pairs(schedule, system, sim.value), output_format=fmt,
                                figures=_figures(args))
    return summary


def _run_linked(args, system, out, csv, fmt, options, schedule, view=None):
    """The robot link's run of *system* (its plants are the robots) and its report.

    The rows go to the output file as the run goes; ``summary.json`` adds the
    key ``link`` (with ``real_time``: the rig's real-time configuration).
    After a failure or an interrupt the file holds every row computed and
    ``summary.json`` the run's summary with its ``failure`` and the link's report.
    """
    from ..analysis.report import summary_dict, write_summary
    from ..cosim import FMUError, HookError, Interrupted, OutputError
    from ..hil.netlink.controller import run
    from ..hil.netlink.verdict import VerdictError, line as verdict_line, verdict

    def with_link(summary, link):
        summary["link"] = link.report()
        if getattr(args, "realtime_state", None) is not None:
            summary["link"]["real_time"] = args.realtime_state
        return summary

    urls = [u.strip() for u in args.robots.split(",") if u.strip()]
    from ..hil.netlink.auth import load_key
    key = load_key(args.key) if getattr(args, "key", None) is not None else None
    target, files = start_output(out, csv, fmt)
    try:
        result, link = run(system, urls, hold_time=args.hold_time, max_age=args.max_age,
                           bind=args.bind, connect_timeout=args.connect_timeout, keep=False,
                           on_step=_hooks(schedule, view), spin=args.spin,
                           delay_steps=getattr(args, "delay_steps", None),
                           latency_budget=getattr(args, "latency_budget", None), key=key,
                           **({"on_link": view.attach_link} if view is not None else {}),
                           **options, **files)
    except (FMUError, HookError, Interrupted, OutputError) as exc:
        link = getattr(exc, "link", None)
        if exc.summary is not None:
            summary = summary_dict(exc.summary, {})
            write_failure_summary(out, with_link(summary, link) if link is not None else summary)
        exc.reports = [link.format()] if link is not None else []
        raise
    except ValueError as exc:       # the link's own checks of its options and addresses
        if isinstance(exc, InputError):
            raise
        raise InputError(str(exc)) from exc
    print(result.summary.format())
    print(link.format())
    try:
        summary = report_run(link.simulation, result, out,
                             pairs=_pairs(schedule, system, link.simulation.value), system=system,
                             figures=_figures(args))
        summary = with_link(summary, link)
        summary["link"]["verdict"] = judged = verdict(summary)
        write_summary(out, summary)
    except OSError as exc:
        raise ReportError(exc, kept_files(target, out)) from None
    failed = verdict_line(judged)
    print(f"  {failed}" if failed else "  verdict: every robot met the requirement, in hold or "
          f"safe stop at most {judged['max_degraded']:.0%} of the points")
    if failed:
        print(_written(out, fmt, summary, _figures(args)))
        raise VerdictError(failed)
    return summary
