"""The ``formation`` command line."""
import argparse
import os
import sys


def _cmd_build(args):
    from .build.python_fmus import build_all
    from .paths import KINDS
    build_all(f"{args.out}/{KINDS['python'].folder}", ssp_dir=f"{args.out}/ssp")
    if args.native:
        from .build.native_fmus import build_all_native
        for kind in (KINDS["native"], KINDS["fmi3"]):
            build_all_native(f"{args.out}/{kind.folder}", ssp_dir=f"{args.out}/ssp", fmi=kind.fmi)
    return 0


def _cmd_validate(args):
    """``formation validate PATH...``: exit 0 (no problem), 1 (problems), 2 (no such file)."""
    from pathlib import Path

    from .build.python_fmus import validate_fmu_file
    from .ssp.reader import validate_system
    status = 0
    for path in args.paths:
        p = Path(path)
        if not p.exists():
            print(f"formation validate: {path}: no such file or folder", file=sys.stderr)
            status = 2
            continue
        notes = []
        if p.suffix == ".fmu":
            problems = validate_fmu_file(p)
        else:
            problems = validate_system(p, fmu_search=(Path("build/fmus"),), notes=notes)
        for note in notes:
            print(f"note: {note}")
        if problems:
            status = max(status, 1)
            print(f"{path}: {len(problems)} problem(s)")
            for problem in problems:
                print(f"  {problem}")
        else:
            print(f"{path}: no problems")
    return status


def _cmd_write_ssp(args):
    """``formation write-ssp [FILE.toml|NAME] [DIR]``: exit 0, 1 (the build failed), 2 (bad input).

    The same for every scenario, the paper's included: ``DIR`` (default
    ``build/ssp/<name>``, ``-native`` added with ``--native``) gets
    ``SystemStructure.ssd``, one ``.ssv`` per component and ``<name>.ssp`` with
    the FMUs (built when missing).  ``formation write-ssp paper ssp`` rewrites the
    committed ``ssp/`` folder from paper.toml.
    """
    from .errors import InputError, os_problem
    from .pipeline.scenario import write_ssp
    from .scenarios import resolve
    where = list(args.where)
    if len(where) > 2:
        raise InputError(f"expected [FILE.toml|NAME] [DIR], got {' '.join(where)}")
    spec = where.pop(0) if len(where) == 2 or (where and where[0].endswith(".toml")) \
        else args.scenario
    sf = resolve(spec)
    if sf is None:
        raise InputError(f"unknown scenario {spec!r}; known: {', '.join(_builtin_names())}, "
                         "or a .toml file")
    delay = args.transport_delay
    out = where[0] if where else (f"build/ssp/{sf.scenario.name}{f'_delay{delay}' if delay else ''}"
                                  f"{'-native' if args.native else ''}")
    try:
        files, archive = write_ssp(sf, out, build_dir=args.build_dir, native=args.native,
                                   transport_delay=delay)
    except OSError as exc:
        raise InputError(f"cannot write the SSP files: {os_problem(exc)}") from exc
    print(f"wrote {archive} and its {len(files)} SSP files in {out}/")
    if sf.schedule:
        print(f"note: {sf.path}: the schedule ({len(sf.schedule)} change(s)) is not part "
              "of the SSP files (SSP 1.0 has no events); `formation run` applies it, "
              "other masters run without it (docs/scenarios.md)")
    return 0


def _builtin_names():
    from .scenarios.reader import builtin_names
    return builtin_names()


def _cmd_convergence(args):
    from .core.params import ParameterError
    from .errors import InputError
    from .studies.convergence import study
    steps = sorted({h * 1e-3 for h in args.steps}, reverse=True)
    bad = [h for h in steps if not h > 0.0 or abs(steps[0] / h - round(steps[0] / h)) > 1e-9]
    if len(steps) < 3 or bad:
        raise InputError(f"--steps {' '.join(f'{h:g}' for h in args.steps)}: need at least "
                         "three steps > 0 [ms], each dividing the largest")
    try:
        study(args.out, steps, args.stop_time, disturbance=args.disturbance == "on")
    except ParameterError as exc:           # core's own (standard library) error
        raise InputError(str(exc)) from exc
    return 0


def _cmd_run(args):
    """``formation run PATH|FILE.toml|NAME|paper``: :func:`formation_fmu.pipeline.run.command`.

    ``--rt-priority``/``--cpu`` (a paced run only) hold for the whole command
    (:mod:`formation_fmu.hil.realtime`); a refusal is a one-line notice on stderr.
    """
    from .errors import InputError
    from .pipeline.run import command
    if args.rt_priority is None and args.cpu is None:
        args.realtime_state = None
        return command(args)
    if not args.robots and args.real_time is None:
        raise InputError("--rt-priority and --cpu are for a paced run (--robots or --real-time)")
    from .hil.netlink.options import realtime_context
    from .hil.realtime import describe
    try:
        rt = realtime_context(args, "formation run")
    except ValueError as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(str(exc)) from exc
    with rt:
        if rt.state is not None:
            print(describe(rt.state), flush=True)
        args.realtime_state = rt.state
        return command(args)


def _add_view_options(p, flag, text):
    from .view import DEFAULT_PORT
    p.add_argument(flag, dest="view", type=int, nargs="?", const=DEFAULT_PORT, metavar="PORT",
                   **({"default": DEFAULT_PORT} if flag == "--port" else {}), help=text)
    p.add_argument("--view-bind", default="127.0.0.1", metavar="ADDRESS",
                   help="the view's address (default 127.0.0.1; another needs --view-remote)")
    p.add_argument("--view-remote", action="store_true",
                   help="allow a --view-bind that is not loopback (the page reachable from "
                   "other machines)")


def _cmd_view(args):
    """``formation view RESULTS_DIR``: :func:`formation_fmu.view.replay.serve`."""
    from .view.replay import serve
    return serve(args.results, args.view_bind, args.view, args.view_remote, args.duration)


def _cmd_sweep(args):
    """``formation sweep``: see :func:`formation_fmu.studies.sweep.command`."""
    from .studies.sweep import command
    return command(args)


def _cmd_ablations(args):
    """``formation ablations``: see :func:`formation_fmu.studies.ablations.command`."""
    from .studies.ablations import command
    return command(args)


def _cmd_export_container(args):
    """``formation export-container [PATH|paper]``: exit 0, 1 (the container failed), 2 (bad input)."""
    from pathlib import Path

    from .build.container import export_container
    from .errors import InputError, os_problem
    if Path(args.out).is_dir():
        raise InputError(f"--out {args.out} is a folder; give the .fmu file to write")
    if args.path == "paper":
        from .build.python_fmus import ensure_built
        path = ensure_built(args.build_dir)
    else:
        path = args.path
    try:
        out = export_container(path, args.out, name=args.name)
    except OSError as exc:
        raise InputError(f"cannot write the container: {os_problem(exc)}") from exc
    print(f"wrote {out}")
    return 0


def _args_build(p):
    p.add_argument("--out", default="build", help="output folder (default: build)")
    p.add_argument("--native", action="store_true",
                   help="also build the native C FMUs: <out>/fmus-native/*.fmu, <out>/ssp/*-native.ssp "
                   "(FMI 2.0) and <out>/fmus-fmi3/*.fmu, <out>/ssp/*-fmi3.ssp (FMI 3.0)")
    p.set_defaults(func=_cmd_build)


def _args_validate(p):
    p.add_argument("paths", nargs="+", metavar="PATH", help=".fmu, .ssp, folder or .ssd")
    p.set_defaults(func=_cmd_validate)


def _args_write_ssp(p):
    p.add_argument("where", nargs="*", metavar="[FILE.toml|NAME] [DIR]",
                   help="a scenario file or a built-in scenario's name, and the output folder "
                   "(default: build/ssp/<name>): its .ssd and .ssv files and <name>.ssp "
                   "with the FMUs, for every scenario alike")
    p.add_argument("--scenario", default="paper", help="scenario name (default: paper)")
    p.add_argument("--build-dir", default="build", help="where the FMUs a scenario file's "
                   ".ssp needs are (built when missing; default: build)")
    p.add_argument("--native", action="store_true",
                   help="the .ssp holds the native C FMUs of <build-dir>/fmus-native (built "
                   "when missing or stale); default folder build/ssp/<name>-native")
    p.add_argument("--transport-delay", type=int, default=0, metavar="D",
                   help="a TransportDelay FMU of D steps between each controller and its plant: "
                   "offline the robot link's --delay-steps D + 1 (docs/hil.md, 'Timing'); "
                   "default 0; folder build/ssp/<name>_delayD")
    p.set_defaults(func=_cmd_write_ssp)


def _args_convergence(p):
    p.add_argument("--out", default="results/convergence",
                   help="output folder (default: results/convergence)")
    p.add_argument("--steps", type=float, nargs="+", default=[10, 5, 2, 1, 0.5],
                   help="communication steps [ms] (default: 10 5 2 1 0.5; the smallest is "
                   "the 'exact' run)")
    p.add_argument("--stop-time", type=float, default=20.0, help="[s] (default: 20)")
    p.add_argument("--disturbance", choices=("on", "off"), default="on",
                   help="the paper's disturbance (default: on; it is the same signal for "
                   "every step, sampled by the plants every h_d = 1 ms)")
    p.set_defaults(func=_cmd_convergence)


def _args_run(p):
    p.add_argument("path", metavar="PATH|FILE.toml|NAME",
                   help="the system, a scenario file, a built-in scenario (paper: the main job)")
    p.add_argument("--stop-time", type=float, help="[s] (default: the DefaultExperiment's)")
    p.add_argument("--step-size", type=float, help="[s] (default: the system's)")
    p.add_argument("--algorithm", choices=("jacobi", "gauss-seidel"),
                   help="coupling (default: the scenario file's, else jacobi)")
    p.add_argument("--output-interval", type=float, help="[s] record every ... (default: every step)")
    p.add_argument("--outputs", nargs="+", metavar="COMPONENT.VARIABLE",
                   help="variables to record (default: every output)")
    p.add_argument("--csv", help="CSV file (default: OUT/results.csv; not with --format npy)")
    p.add_argument("--format", choices=("csv", "npy"), default="csv", dest="output_format",
                   help="the rows' file: csv (OUT/results.csv, default) or npy (OUT/results.npy: "
                   "a structured float64 array, numpy.load(path, mmap_mode='r')); written "
                   "as the run goes, read back by the report")
    p.add_argument("--out", help="output folder (default: results/<system name>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true",
                   help="write the rows, summary.json and the table but not the report's "
                   "figures (fig1_trajectories.png, fig2_errors.png: most of the command's "
                   "time; docs/performance.md)")
    p.add_argument("--build-dir", default="build", help="where the FMUs are built for 'paper' "
                   "and scenario files (default: build)")
    p.add_argument("--real-time", type=float, nargs="?", const=1.0, metavar="FACTOR",
                   help="pace the run to the wall clock (FACTOR 1 = real time, the default; "
                   "2 = twice as fast); the summary counts late steps (docs/hil.md)")
    from .hil.netlink.options import add_run_options
    add_run_options(p)
    _add_view_options(p, "--view", "serve the run live in the browser on 127.0.0.1:PORT "
                      "(default 8765; 0: any free port, printed): paths, poses, errors, the "
                      "link's state (docs/running.md, 'Watching a run')")
    p.set_defaults(func=_cmd_run)


def _args_view(p):
    p.add_argument("results", metavar="RESULTS_DIR")
    _add_view_options(p, "--port", "port on 127.0.0.1 (default 8765; 0: any free port, printed)")
    p.add_argument("--duration", type=float, metavar="SECONDS",
                   help="stop serving after SECONDS (default: until Ctrl-C)")
    p.set_defaults(func=_cmd_view)


def _args_sweep(p):
    p.add_argument("scenario", metavar="FILE.toml|NAME")
    p.add_argument("--runs", type=int, required=True, help="number of runs (1 to 10000000)")
    p.add_argument("--vary", action="append", metavar="KEY=DIST",
                   help="KEY=uniform(a, b) | normal(mu, sigma) | list(v1, ...), KEY a key path "
                   "of the file (controller.p1, followers[0].x0); the values follow the "
                   "declared type of the parameter, not the literals: real numbers for a Real "
                   "one (uniform(-1, 1) on controller.p1), whole numbers for an Integer one "
                   "(followers[0].seed; normal rounded), each checked before any run; "
                   "repeatable; none: the followers' disturbance seeds vary")
    p.add_argument("--seed", type=int, default=0, help="the sweep's seed (default 0)")
    p.add_argument("--workers", type=int,
                   help="worker processes of the LocalCluster (default: the CPUs this "
                   "process may use)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="an existing dask scheduler (tcp://host:port) instead of a LocalCluster")
    p.add_argument("--stop-time", type=float, help="[s] (default: the file's)")
    p.add_argument("--t-from", type=float,
                   help="[s] end of the transient for the metrics (default 12 s, or 60 %% of "
                   "a shorter run)")
    p.add_argument("--out", help="output folder (default: results/sweep-<name>)")
    p.add_argument("--resume", action="store_true",
                   help="keep the runs already in OUT/runs.parquet and run the others (the "
                        "same scenario, --runs, --seed, --vary, --stop-time)")
    p.add_argument("--build-dir", default="build")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_sweep)


def _args_ablations(p):
    p.add_argument("--groups", nargs="+", metavar="GROUP",
                   help="switching boundary mismatch disturbance circle (default: all)")
    p.add_argument("--seeds", type=int, default=4,
                   help="disturbance seeds per random case (default 4)")
    p.add_argument("--seed", type=int, default=0, help="seed that draws them (default 0)")
    p.add_argument("--workers", type=int,
                   help="worker processes of the LocalCluster (default: the CPUs this "
                   "process may use)")
    p.add_argument("--scheduler", metavar="ADDRESS")
    p.add_argument("--docs", default="docs", help="folder of results.md (default: docs)")
    p.add_argument("--build-dir", default="build")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_ablations)


def _args_export_container(p):
    p.add_argument("path", nargs="?", default="paper", metavar="PATH|paper",
                   help="the system (.ssp, folder or .ssd), or 'paper' (built when missing)")
    p.add_argument("--out", default="build/container/FormationSystem.fmu",
                   help="the FMU to write (default: build/container/FormationSystem.fmu)")
    p.add_argument("--name", default="FormationSystem", help="modelName (default: FormationSystem)")
    p.add_argument("--build-dir", default="build", help="where 'paper' is built (default: build)")
    p.set_defaults(func=_cmd_export_container)


def _args_hil(p):
    from .hil.netlink.cli import add_parsers
    add_parsers(p)


#: Every command: its name, its line of ``formation --help``, the function that adds its
#: arguments to its parser.
COMMANDS = (
    ("build", "build build/fmus/*.fmu and build/ssp/*.ssp",
     _args_build),
    ("validate", "check FMUs (fmpy's validation) and SSP systems "
     "(.ssp, folder or .ssd: schema, names, types, units, bindings)",
     _args_validate),
    ("write-ssp", "write SystemStructure.ssd and .ssv files of a scenario",
     _args_write_ssp),
    ("convergence", "convergence study in the communication step "
     "(reference model, paper scenario)",
     _args_convergence),
    ("run", "run an SSP system (.ssp, folder or .ssd), a scenario file "
     "(.toml) or a built-in scenario by name; 'paper': build what is "
     "missing, run the paper's scenario, write results/paper/",
     _args_run),
    ("view", "replay a finished run (a folder `formation run` wrote: "
     "results.csv or .npy, summary.json) in the browser, with a time slider",
     _args_view),
    ("hil", "hardware in the loop over UDP: a simulated robot, a fault-injecting proxy "
     "(docs/hil.md)",
     _args_hil),
    ("sweep", "Monte Carlo sweep of a scenario file on dask "
     "(docs/results.md): runs.parquet, sweep.json, distributions.png",
     _args_sweep),
    ("ablations", "the paper's ablations (switching term, boundary layer, "
     "model mismatch, disturbance above P, circles): docs/results.md tables, "
     "docs/results/*.png",
     _args_ablations),
    ("export-container", "the system (default: the paper's) as one "
     "FMI 2.0 co-simulation FMU (fmpy container)",
     _args_export_container),
)


def main(argv=None):
    """``formation COMMAND ...`` (*argv*: the words after ``formation``; default
    ``sys.argv[1:]``): the command's exit status (:func:`run_command`).

    Every command has its parser, but only the command given gets its arguments (and
    imports what they need): every command's when none is recognised, so that ``--help``
    and a wrong name read as always.
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(prog="formation", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    given = next((word for word in argv if not word.startswith("-")), None)
    known = given in {name for name, _, _ in COMMANDS}
    for name, text, add_arguments in COMMANDS:
        p = sub.add_parser(name, help=text)
        if name == given or not known:
            add_arguments(p)
    args = parser.parse_args(argv)
    command = " ".join(filter(None, (args.command, getattr(args, "hil_command", None))))
    return run_command(command, args.func, args)


def run_command(command, func, *args):
    """``func(*args)`` as the command *command*: its exit status, every error as one line.

    The one place where an error becomes what a user sees: a
    :class:`~formation_fmu.errors.FormationError` prints the summary of the
    run it stopped (if any) and ``formation COMMAND: message`` on stderr and
    ends with its ``exit_code``; an ``OSError`` (a file or folder the command
    cannot use) names the file and ends with 2; Ctrl-C and SIGTERM end with
    130 and 143, whatever the command was doing.
    """
    from .errors import BAD_INPUT, FormationError, os_problem
    from .signals import by_signal, exit_code, raising, signal_name, signum_of
    try:
        with raising():                 # SIGTERM raises as Ctrl-C does
            return func(*args)
    except FormationError as exc:
        summary = getattr(exc, "summary", None)
        if summary is not None:
            print(summary.format())
        for extra in getattr(exc, "reports", ()):
            print(extra)
        print(f"formation {command}: {exc.one_line()}", file=sys.stderr)
        return exc.exit_code
    except OSError as exc:
        print(f"formation {command}: {os_problem(exc)}", file=sys.stderr)
        return BAD_INPUT
    except KeyboardInterrupt as exc:    # any command: one line, no traceback
        signum = signum_of(exc)
        text = (f"interrupted{by_signal(signum)} before the run began; nothing written"
                if command == "run" else f"interrupted by {signal_name(signum)}")
        print(f"formation {command}: {text}", file=sys.stderr)
        return exit_code(signum)


def console(argv=None):
    """The ``formation`` program: :func:`main` with every temporary folder under one root.

    The root (``$TMPDIR/formation_<random>``, also ``TMPDIR`` for child
    processes) is removed when the command ends, whatever ended it: a
    library's own temporary folder is left behind when a signal lands while
    the library removes it (pythonfmu's build folder, seen after SIGTERM), and
    this removes it too.  Only for the program: a process that calls
    :func:`main` itself keeps its FMUs' extracted folders (see
    :func:`formation_fmu.cosim.loader.extracted`).
    """
    import shutil
    import signal
    import tempfile
    # the commands on dask: multiprocessing's own folder (the socket of the forkserver the
    # sweep's workers are forked from) outside the root; multiprocessing removes it at exit,
    # after the root is gone
    if {"sweep", "ablations"} & set(sys.argv[1:] if argv is None else argv):
        import multiprocessing.util     # only these commands: 10-20 ms of every other's start
        multiprocessing.util.get_temp_dir()
    root = tempfile.mkdtemp(prefix="formation_")
    tempfile.tempdir = os.environ["TMPDIR"] = root
    try:
        return main(argv)
    finally:
        from .cosim.loader import remove_extractions
        for signum in (signal.SIGINT, signal.SIGTERM):      # the clean-up is not cut short
            signal.signal(signum, signal.SIG_IGN)
        remove_extractions()
        shutil.rmtree(root, ignore_errors=True)


def program():
    """The ``formation`` console script: :func:`console`, and the process ends as soon as the
    command has: non-daemon threads joined, the ``atexit`` handlers run (the extracted FMUs
    removed, dask's and multiprocessing's clean-up), stdout and stderr flushed, then
    ``os._exit`` with the command's status.

    What this leaves out is the interpreter's finalization, every module and object freed
    one by one, which changes nothing a command wrote (its files are closed when it
    returns): 35-50 ms of a ``formation run --no-figures`` process's CPU time, about 0.6 s
    of one with its figures (docs/performance.md, "Whole processes").  As at a normal exit,
    a failed flush (a closed pipe) ends with status 120.
    A ``SystemExit`` (argparse's ``--help``, a usage error) ends the usual way.

    The collector of reference cycles runs once per 50,000 allocations instead of 700 (its
    first generation; the others as Python sets them): the start of a command allocates
    some 10^5 objects that live until it ends, and collecting them 60 times was 15 ms.
    """
    import atexit
    import gc
    import threading
    gc.set_threshold(50_000)    # a collection per 50,000 allocations, not 700: 15 ms of the start
    code = console()
    main_thread = threading.main_thread()
    for thread in threading.enumerate():
        if thread is not main_thread and not thread.daemon:
            thread.join()
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:       # noqa: BLE001  (as Python's exit: status 120)
            code = code or 120
    os._exit(0 if code is None else code if isinstance(code, int) else 1)


if __name__ == "__main__":
    program()
