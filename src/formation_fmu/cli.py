"""The ``formation`` command line."""
import argparse
import os
import sys

from .hil.netlink.cli import add_parsers as add_hil_parsers
from .hil.netlink.cli import add_run_options


def _cmd_build(args):
    from .build.python_fmus import BuildError, build_all
    from .ssp import SSPError
    try:
        build_all(f"{args.out}/fmus", ssp_dir=f"{args.out}/ssp")
        if args.native:
            from .build.native_fmus import build_all_native
            build_all_native(f"{args.out}/fmus-native", ssp_dir=f"{args.out}/ssp")
    except (BuildError, SSPError, OSError) as exc:
        print(f"formation build: {exc}", file=sys.stderr)
        return 1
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
    """``formation write-ssp [FILE.toml|NAME] [DIR]``: exit 0, 1 (writing failed), 2 (bad input)."""

    from .scenarios.model import SCENARIOS
    from .scenarios.reader import ScenarioFileError, resolve
    from .ssp import SSPError
    from .ssp.writer import write_ssp_folder
    where = list(args.where)
    if len(where) > 2:
        print("formation write-ssp: expected [FILE.toml|NAME] [DIR], got "
              f"{' '.join(where)}", file=sys.stderr)
        return 2
    spec = where.pop(0) if len(where) == 2 or (where and where[0].endswith(".toml")) \
        else args.scenario
    try:
        python_scenario = spec in SCENARIOS and not args.native   # its SSP files, no FMUs
        sf = None if python_scenario else resolve(spec)
        if sf is None and not python_scenario:
            print(f"formation write-ssp: unknown scenario {spec!r}; known: "
                  f"{', '.join(_builtin_names())}, or a .toml file", file=sys.stderr)
            return 2
        if sf is None:
            for p in write_ssp_folder(SCENARIOS[spec], where[0] if where else "ssp"):
                print(f"wrote {p}")
        else:
            from .build.python_fmus import BuildError
            from .pipeline.scenario import write_ssp
            out = where[0] if where else \
                f"build/ssp/{sf.scenario.name}{'-native' if args.native else ''}"
            try:
                files, archive = write_ssp(sf, out, build_dir=args.build_dir,
                                           native=args.native)
            except BuildError as exc:
                print(f"formation write-ssp: build failed: {exc}", file=sys.stderr)
                return 1
            for p in files + [archive]:
                print(f"wrote {p}")
            if sf.schedule:
                print(f"note: {sf.path}: the schedule ({len(sf.schedule)} change(s)) is not part "
                      "of the SSP files (SSP 1.0 has no events); `formation run` applies it, "
                      "other masters run without it (docs/scenarios.md)")
    except ScenarioFileError as exc:
        return _fail("write-ssp", 2, exc)
    except SSPError as exc:
        return _fail("write-ssp", 1, exc)
    except OSError as exc:
        from .errors import os_problem
        return _fail("write-ssp", 2, f"cannot write the SSP files: {os_problem(exc)}")
    return 0


def _fail(command, code, message):
    """Print ``formation COMMAND: message`` on stderr; return the exit code *code*."""
    print(f"formation {command}: {message}", file=sys.stderr)
    return code


def _builtin_names():
    from .scenarios.reader import builtin_names
    return builtin_names()


def _cmd_convergence(args):
    from .studies.convergence import study
    from .core.params import ParameterError
    steps = sorted({h * 1e-3 for h in args.steps}, reverse=True)
    bad = [h for h in steps if not h > 0.0 or abs(steps[0] / h - round(steps[0] / h)) > 1e-9]
    if len(steps) < 3 or bad:
        print(f"formation convergence: --steps {' '.join(f'{h:g}' for h in args.steps)}: need "
              "at least three steps > 0 [ms], each dividing the largest", file=sys.stderr)
        return 2
    try:
        study(args.out, steps, args.stop_time, disturbance=args.disturbance == "on")
    except ParameterError as exc:
        print(f"formation convergence: {exc}", file=sys.stderr)
        return 2
    return 0


def _cmd_run(args):
    """``formation run PATH|FILE.toml|NAME|paper``: exit 0, 1 (an FMU failed, or a build failed), 2 (bad input).

    130 (Ctrl-C) and 143 (SIGTERM) at any stage (:mod:`formation_fmu.pipeline.jobs`).
    Errors are one line on stderr; after a failure the rows computed before
    are kept in the CSV and counted in the message.  A scenario file (or a
    built-in scenario's name) goes to :func:`formation_fmu.pipeline.scenario.command`.
    ``--rt-priority``/``--cpu`` (a paced run only) hold for the whole command
    (:mod:`formation_fmu.hil.realtime`); a refusal is a one-line notice on stderr.
    """
    from .hil.netlink.cli import realtime_context
    from .hil.realtime import describe
    if (args.rt_priority is not None or args.cpu is not None) and not args.robots \
            and args.real_time is None:
        print("formation run: --rt-priority and --cpu are for a paced run (--robots or "
              "--real-time)", file=sys.stderr)
        return 2
    try:
        rt = realtime_context(args, "formation run")
    except ValueError as exc:
        print(f"formation run: {exc}", file=sys.stderr)
        return 2
    with rt:
        if rt.state is not None:
            print(describe(rt.state), flush=True)
        args.realtime_state = rt.state
        return _run_command(args)


def _run_command(args):
    """:func:`_cmd_run` once the real-time configuration (if any) holds."""
    if getattr(args, "robots", None):
        from .hil.netlink.cli import run_linked_command
        return run_linked_command(args)
    from pathlib import Path

    from .cosim import FMUError, HookError, Interrupted, OutputError, SetupError
    from .errors import BuildError
    from .pipeline.jobs import ReportError, Stopped, run_paper, run_system, stop_status
    from .scenarios.reader import ScenarioFileError, resolve
    from .ssp import SSPError
    from .ssp.reader import read_system

    if not (args.path == "paper" and not os.path.exists(args.path)):
        try:
            sf = resolve(args.path)
        except ScenarioFileError as exc:
            print(f"formation run: {exc}", file=sys.stderr)
            return 2
        if sf is not None:
            from .pipeline.scenario import command
            return command(args, sf)

    def fail(code, message):
        print(f"formation run: {message}", file=sys.stderr)
        return code

    options = {k: getattr(args, k) for k in ("stop_time", "step_size", "algorithm",
                                             "output_interval", "outputs")
               if getattr(args, k) is not None}
    progress = False if args.no_progress else None
    real_time = getattr(args, "real_time", None)
    fmt = getattr(args, "output_format", "csv")
    if args.csv and fmt != "csv":
        return fail(2, f"--csv {args.csv}: --format {fmt} writes OUT/results.{fmt}; use --out")
    try:
        if args.path == "paper" and not Path(args.path).exists():
            out = Path(args.out or "results/paper")
            if args.csv:
                return fail(2, "--csv: the main job writes OUT/results.csv; use --out")
            result, summary = run_paper(out, build_dir=args.build_dir, progress=progress,
                                        real_time=real_time, output_format=fmt, **options)
        else:
            # a folder such as the committed ssp/ holds no FMUs: look in build/fmus too
            system = read_system(args.path, fmu_search=(Path("build/fmus"),))
            for note in system.notes:
                print(f"note: {note}")
            out = Path(args.out) if args.out else _results_folder(system.name)
            result, summary = run_system(system, out, csv_path=Path(args.csv) if args.csv else None,
                                         progress=progress, real_time=real_time,
                                         output_format=fmt, **options)
        print(f"wrote {out}/ (results.{fmt}, summary.json"
              + (", fig1_trajectories.png, fig2_errors.png" if summary["followers"] else "")
              + ")")
        return 0
    except (SetupError, SSPError) as exc:
        return fail(2, exc)
    except ReportError as exc:
        return fail(1, exc)
    except (FMUError, HookError, Interrupted, OutputError, Stopped, KeyboardInterrupt) as exc:
        if getattr(exc, "summary", None) is not None:
            print(exc.summary.format())
        return fail(*stop_status(exc))
    except BuildError as exc:
        return fail(1, f"build failed: {exc}")
    except OSError as exc:
        from .errors import os_problem
        return fail(2, os_problem(exc))


def _results_folder(name):
    """``results/<name>`` for a system's name read from a file, made safe (and said so)."""
    from pathlib import Path

    from .paths import folder_name
    safe = folder_name(name or "")
    if safe != name:
        print(f"note: the system's name {name!r} is not a safe folder name; the results go to "
              f"results/{safe}/")
    return Path("results") / safe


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

    from .build.container import ContainerError, export_container
    from .errors import BuildError, os_problem
    from .ssp import SSPError
    if Path(args.out).is_dir():
        return _fail("export-container", 2, f"--out {args.out} is a folder; give the .fmu file "
                     "to write")
    try:
        if args.path == "paper":
            from .build.python_fmus import ensure_built
            path = ensure_built(args.build_dir)
        else:
            path = args.path
        out = export_container(path, args.out, name=args.name)
    except SSPError as exc:
        return _fail("export-container", 2, exc)
    except ContainerError as exc:
        return _fail("export-container", 1, exc)
    except BuildError as exc:
        return _fail("export-container", 1, f"build failed: {exc}")
    except OSError as exc:
        return _fail("export-container", 2, f"cannot write the container: {os_problem(exc)}")
    print(f"wrote {out}")
    return 0


def main(argv=None):
    parser = argparse.ArgumentParser(prog="formation", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("build", help="build build/fmus/*.fmu and build/ssp/*.ssp")
    p.add_argument("--out", default="build", help="output folder (default: build)")
    p.add_argument("--native", action="store_true",
                   help="also build the native C FMUs: <out>/fmus-native/*.fmu, <out>/ssp/*-native.ssp")
    p.set_defaults(func=_cmd_build)
    p = sub.add_parser("validate", help="check FMUs (fmpy's validation) and SSP systems "
                       "(.ssp, folder or .ssd: schema, names, types, units, bindings)")
    p.add_argument("paths", nargs="+", metavar="PATH", help=".fmu, .ssp, folder or .ssd")
    p.set_defaults(func=_cmd_validate)
    p = sub.add_parser("write-ssp", help="write SystemStructure.ssd and .ssv files of a scenario")
    p.add_argument("where", nargs="*", metavar="[FILE.toml|NAME] [DIR]",
                   help="a scenario file or a built-in scenario's name, and the output folder "
                   "(default: ssp for the paper, else build/ssp/<name>; with a scenario file "
                   "the folder also gets <name>.ssp with the FMUs)")
    p.add_argument("--scenario", default="paper", help="scenario name (default: paper)")
    p.add_argument("--build-dir", default="build", help="where the FMUs a scenario file's "
                   ".ssp needs are (built when missing; default: build)")
    p.add_argument("--native", action="store_true",
                   help="the .ssp holds the native C FMUs of <build-dir>/fmus-native (built "
                   "when missing or stale); default folder build/ssp/<name>-native")
    p.set_defaults(func=_cmd_write_ssp)
    p = sub.add_parser("convergence", help="convergence study in the communication step "
                       "(reference model, paper scenario)")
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
    p = sub.add_parser("run", help="run an SSP system (.ssp, folder or .ssd), a scenario file "
                       "(.toml) or a built-in scenario by name; 'paper': build what is "
                       "missing, run the paper's scenario, write results/paper/")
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
    p.add_argument("--build-dir", default="build", help="where the FMUs are built for 'paper' "
                   "and scenario files (default: build)")
    p.add_argument("--real-time", type=float, nargs="?", const=1.0, metavar="FACTOR",
                   help="pace the run to the wall clock (FACTOR 1 = real time, the default; "
                   "2 = twice as fast); the summary counts late steps (docs/hil.md)")
    add_run_options(p)
    p.set_defaults(func=_cmd_run)
    add_hil_parsers(sub)
    p = sub.add_parser("sweep", help="Monte Carlo sweep of a scenario file on dask "
                       "(docs/results.md): runs.parquet, sweep.json, distributions.png")
    p.add_argument("scenario", metavar="FILE.toml|NAME")
    p.add_argument("--runs", type=int, required=True, help="number of runs")
    p.add_argument("--vary", action="append", metavar="KEY=DIST",
                   help="KEY=uniform(a, b) | normal(mu, sigma) | list(v1, ...), KEY a key path "
                   "of the file (controller.p1, followers[0].x0); repeatable; none: the "
                   "followers' disturbance seeds vary")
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
    p.add_argument("--build-dir", default="build")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=_cmd_sweep)
    p = sub.add_parser("ablations", help="the paper's ablations (switching term, boundary layer, "
                       "model mismatch, disturbance above P, circles): docs/results.md tables, "
                       "docs/results/*.png")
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
    p = sub.add_parser("export-container", help="the system (default: the paper's) as one "
                       "FMI 2.0 co-simulation FMU (fmpy container)")
    p.add_argument("path", nargs="?", default="paper", metavar="PATH|paper",
                   help="the system (.ssp, folder or .ssd), or 'paper' (built when missing)")
    p.add_argument("--out", default="build/container/FormationSystem.fmu",
                   help="the FMU to write (default: build/container/FormationSystem.fmu)")
    p.add_argument("--name", default="FormationSystem", help="modelName (default: FormationSystem)")
    p.add_argument("--build-dir", default="build", help="where 'paper' is built (default: build)")
    p.set_defaults(func=_cmd_export_container)
    args = parser.parse_args(argv)
    from .signals import exit_code, raising, signal_name, signum_of
    try:
        with raising():                 # SIGTERM raises as Ctrl-C does
            return args.func(args)
    except KeyboardInterrupt as exc:    # any command: one line, no traceback
        signum = signum_of(exc)
        print(f"formation {args.command}: interrupted by {signal_name(signum)}", file=sys.stderr)
        return exit_code(signum)


def console(argv=None):
    """The ``formation`` program: :func:`main` with every temporary folder under one root.

    The root (``$TMPDIR/formation_<random>``, also ``TMPDIR`` for child
    processes) is removed when the command ends, whatever ended it: a
    library's own temporary folder is left behind when a signal lands while
    the library removes it (pythonfmu's build folder, seen after SIGTERM), and
    this removes it too.  Only for the program: a process that calls
    :func:`main` itself keeps its FMUs' extracted folders (see
    :func:`formation_fmu.cosim.host.extracted`).
    """
    import multiprocessing.util
    import shutil
    import signal
    import tempfile
    # the commands on dask: multiprocessing's own folder (the socket of the forkserver the
    # sweep's workers are forked from) outside the root; multiprocessing removes it at exit,
    # after the root is gone
    if {"sweep", "ablations"} & set(sys.argv[1:] if argv is None else argv):
        multiprocessing.util.get_temp_dir()
    root = tempfile.mkdtemp(prefix="formation_")
    tempfile.tempdir = os.environ["TMPDIR"] = root
    try:
        return main(argv)
    finally:
        from .cosim.host import remove_extractions
        for signum in (signal.SIGINT, signal.SIGTERM):      # the clean-up is not cut short
            signal.signal(signum, signal.SIG_IGN)
        remove_extractions()
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(console())
