"""``formation hil robot``, ``formation hil proxy`` and ``formation hil keygen`` (``formation run
--robots``'s options: :mod:`formation_fmu.hil.netlink.options`)."""
import math
import signal
from pathlib import Path

from .options import add_realtime_options, realtime_context
from .protocol import TORQUE_LIMIT


DEFAULT_PORT = 47000          #: robot N listens on DEFAULT_PORT + N unless --port is given


def add_parsers(hil):
    """``formation hil robot|proxy|keygen``: the commands of *hil*, the ``formation hil`` parser."""
    hs = hil.add_subparsers(dest="hil_command", required=True)
    p = hs.add_parser("robot", help="one simulated robot: a RobotPlant FMU behind a UDP port")
    p.add_argument("--id", type=int, required=True, help="robot id (1 .. 65535)")
    p.add_argument("--port", type=int, help=f"UDP port (default {DEFAULT_PORT} + id)")
    p.add_argument("--bind", default="127.0.0.1",
                   help="local address (default 127.0.0.1; another only when the controller "
                   "runs on another machine, docs/hil.md)")
    p.add_argument("--system", default="paper",
                   help="the system whose plant this robot is (.ssp, folder, .ssd, or 'paper', "
                   "a scenario file; built when missing; default paper)")
    p.add_argument("--component", help="the plant component (default: the id-th robot plant)")
    p.add_argument("--build-dir", default="build", help="where 'paper' and scenario files are "
                   "built (default: build)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a plant parameter (repeatable), e.g. --set x0=1.5")
    p.add_argument("--key", metavar="FILE",
                   help="authenticate every datagram with this pre-shared key (`formation hil "
                   "keygen FILE`, mode 0600; the controller's --key the same file); required "
                   "with a --bind beyond 127.0.0.1 (docs/hil.md, 'Authentication')")
    p.add_argument("--step-size", type=float, help="[s] one tick (default: the system's)")
    p.add_argument("--timeout", type=float, default=0.05,
                   help="[s] zero torque when no command arrived for this long (default 0.05)")
    p.add_argument("--torque-limit", type=float, default=TORQUE_LIMIT, metavar="N.m",
                   help="[N.m] a commanded torque beyond this is applied clamped to it, and "
                   f"counted (default {TORQUE_LIMIT:g}; docs/hil.md)")
    p.add_argument("--duration", type=float, help="[s] stop after this wall time (default: "
                   "until Ctrl-C or SIGTERM)")
    p.add_argument("--once", action="store_true",
                   help="exit at the controller's END or at the first command timeout")
    p.add_argument("--spin", type=float, default=0.0, metavar="S",
                   help="[s] busy-wait the last S before each tick instead of sleeping "
                   "(0 .. h/2, bounded per tick; default 0, e.g. 2e-4 on a rig)")
    add_realtime_options(p, "the robot")
    p.add_argument("--log", help="write the robot's report (JSON) here at exit")
    p.add_argument("--trace", help="write every tick (CSV: t, torques applied, command, "
                   "flags) here at exit")
    p.set_defaults(func=robot_command)
    add_proxy_parser(hs)
    p = hs.add_parser("keygen", help="write a new pre-shared key for authenticated links: 32 "
                      "random bytes, mode 0600 (docs/hil.md, 'Authentication')")
    p.add_argument("file", metavar="FILE", help="the key file to create (never overwritten)")
    p.set_defaults(func=keygen_command)


def keygen_command(args):
    """``formation hil keygen FILE``: exit 0, 2 when FILE exists or cannot be created."""
    from .auth import KEY_SIZE, keygen
    keygen(args.file)
    print(f"wrote {args.file} ({KEY_SIZE} random bytes, mode 0600): give it to every robot "
          "(`formation hil robot --key FILE`) and to `formation run --robots ... --key FILE`; "
          "keep it secret", flush=True)
    return 0


def _value(text):
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def _plants(text, build_dir):
    """``({plant: (fmu, parameters, start time, step size)}, where, keep)`` of a system or
    scenario; *keep* must live as long as the FMUs are used (an .ssp's extracted folder).

    A scenario file's plants come from the file itself (nothing is written, so
    several robots can start at once); a system's from its components."""
    from ...scenarios import resolve
    from ...scenarios.reader import ScenarioFileError
    from .controller import _is_robot
    if not (text == "paper" and not Path(text).exists()):
        try:
            sf = resolve(text)
        except ScenarioFileError as exc:
            raise ValueError(str(exc)) from None
        if sf is not None:
            from ...build.targets import fmu_folder
            fmus = fmu_folder(build_dir)
            exp = sf.scenario.experiment
            return {c.name: (fmus / f"{c.model}.fmu", dict(c.parameters), exp.start_time,
                             exp.step_size)
                    for c in sf.scenario.components if c.model == "RobotPlant"}, text, None
    from ...build.targets import resolve_target
    path = resolve_target(text, build_dir).path
    from ...ssp.reader import read_system
    system = read_system(path, fmu_search=(Path(build_dir) / "fmus",))
    exp = system.experiment
    return {n: (c.fmu, dict(c.parameters), exp.start_time or 0.0, exp.step_size)
            for n, c in system.components.items() if _is_robot(c)}, path, system


def robot_command(args):
    """``formation hil robot``: exit 0 when stopped, 1 when the plant failed, 2 bad input
    (each an error of :mod:`formation_fmu.errors`, printed by :func:`formation_fmu.cli.run_command`)."""
    from ...build.python_fmus import BuildError
    from ...cosim import SetupError
    from ...errors import FormationError, InputError
    from ...ssp.errors import SSPError
    from . import protocol as P
    from .auth import load_key
    from .robot import FmuPlant, RobotSide, dump

    if not 1 <= args.id <= 65535:
        raise InputError(f"--id {args.id}: must be in 1 .. 65535")
    port = args.port if args.port is not None else DEFAULT_PORT + args.id
    if not 0 <= port <= 65535:
        raise InputError(f"--port {port}: must be in 0 .. 65535")
    if args.key is None and not P.is_loopback(args.bind):
        raise InputError(f"--bind {args.bind}: beyond the loopback a robot needs --key FILE "
                         "(`formation hil keygen FILE`; docs/hil.md, 'Authentication')")
    key = load_key(args.key) if args.key is not None else None     # KeyFileError: exit 2
    try:
        rt = realtime_context(args, "formation hil robot")
    except ValueError as exc:
        raise InputError(str(exc)) from None
    overrides = {}
    for item in args.set:
        name, eq, value = item.partition("=")
        if not eq or not name:
            raise InputError(f"--set {item!r}: expected NAME=VALUE")
        overrides[name] = _value(value)
    try:
        plants, path, keep = _plants(args.system, args.build_dir)
    except BuildError as exc:
        raise BuildError(f"{exc} (robots started together: run `formation build` first)") \
            from None
    except (SSPError, SetupError, OSError, ValueError) as exc:
        raise InputError(str(exc)) from None
    name = args.component
    if name is None:
        if args.id > len(plants):
            raise InputError(f"--id {args.id}: {path} has {len(plants)} robot plant(s) "
                         f"({', '.join(plants) or 'none'}); give --component")
        name = list(plants)[args.id - 1]
    elif name not in plants:
        raise InputError(f"--component {name!r}: not a robot plant of {path} "
                     f"(plants: {', '.join(plants) or 'none'})")
    fmu, parameters, start, step = plants[name]
    h = args.step_size if args.step_size is not None else step
    if h is None:
        raise InputError(f"{path}: no step size; give --step-size")
    for option, v in (("--step-size" if args.step_size is not None else f"{path}: step size", h),
                      ("--timeout", args.timeout), ("--torque-limit", args.torque_limit)):
        if not (math.isfinite(v) and v > 0):
            raise InputError(f"{option} {v!r}: must be a finite number > 0")
    if not (math.isfinite(args.spin) and 0 <= args.spin <= 0.5 * h):
        raise InputError(f"--spin {args.spin!r}: seconds in 0 .. half the step size {0.5 * h:g} s")
    if not P.is_loopback(args.bind):
        print(f"robot {args.id}: listening on {args.bind}, reachable from other machines "
              "(asked for with --bind)", flush=True)
    params = {**parameters, **overrides}
    try:
        plant = FmuPlant(fmu, params, name=name, start_time=start)
    except (ValueError, RuntimeError, OSError) as exc:    # the FMU's file name, never the
        raise InputError(f"{path}: {exc}") from None       # folder it was extracted to
    try:
        robot = RobotSide(args.id, plant, (args.bind, port), h, args.timeout, spin=args.spin,
                          torque_limit=args.torque_limit, key=key,
                          echo=lambda line: print(line, flush=True))   # each line as it happens
    except (ValueError, OSError) as exc:
        plant.close()
        raise InputError(f"udp://{args.bind}:{port}: {exc}") from None

    def stop(signum, frame):
        robot.stop_requested = True

    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    host, bound = robot.address
    print(f"robot {args.id} ({name}): listening on udp://{host}:{bound}, step {h:g} s, "
          f"timeout {args.timeout:g} s, "
          + ("authenticated (--key)" if key is not None else "not authenticated"), flush=True)
    failure = None
    try:
        with rt:
            if rt.state is not None:
                from ..realtime import describe
                print(f"robot {args.id}: {describe(rt.state)}", flush=True)
            report = robot.serve(args.duration, args.once)
        if rt.state is not None:
            report["real_time"] = rt.state
    except RuntimeError as exc:
        report, failure = robot.report(), FormationError(f"{name}: {exc}")
    finally:
        for s, h_ in previous.items():
            signal.signal(s, h_)
        plant.close()
        del keep                      # the .ssp's extracted FMUs may go now
    from .stats import format_us
    faults = ", ".join(f"{k} {v}" for k, v in report["faults"].items() if v) or "none"
    print(f"robot {args.id}: ticks {report['ticks']} (late {report['ticks_late']}, max "
          f"{report['max_lateness'] * 1e3:.3f} ms; held {report['ticks_held']}), commands "
          f"{report['accepted']}/{report['received']} (late {report['commands_late']}, "
          f"clamped {report['clamped']}), faults: {faults}; round trip "
          f"{format_us(report['round_trip'])}"
          + (f"; started {report['start_delay'] * 1e3:.3f} ms after the first command arrived"
             if report.get("start_delay") is not None else "")
          + (f"; grid moved {report['grid_advanced'] * 1e3:.3f} ms earlier"
             if report.get("grid_advanced") else ""), flush=True)
    if args.log:
        dump(report, args.log)
    if args.trace:
        robot.write_trace(args.trace)
    if failure is not None:           # the report is printed and written first
        raise failure
    return 0


def _window(text):
    a, sep, b = text.partition("-")
    try:
        a, b = float(a), float(b)
    except ValueError:
        raise ValueError(f"--silent {text!r}: expected FROM-TO in seconds, e.g. 1.0-1.5") from None
    if not (0 <= a < b):
        raise ValueError(f"--silent {text!r}: need 0 <= FROM < TO")
    return a, b


def add_proxy_parser(sub):
    """``formation hil proxy``."""
    p = sub.add_parser("proxy", help="a UDP proxy between the controller side and one robot "
                       "that injects faults (loss, bursts, duplicates, ...)")
    p.add_argument("--robot", required=True, metavar="URL", help="the robot: udp://HOST:PORT")
    p.add_argument("--listen", default="udp://127.0.0.1:0", metavar="URL",
                   help="where the controller sends (default udp://127.0.0.1:0: a free port, "
                   "printed)")
    p.add_argument("--to-robot", default="", metavar="FAULTS",
                   help="faults towards the robot, e.g. loss=0.1,duplicate=0.01 "
                   "(names: loss, duplicate, reorder, late, truncate, oversize, bad_version, "
                   "bad_magic, garbage, corrupt, foreign_id, stranger; late_delay, burst_every, "
                   "burst_len)")
    p.add_argument("--to-controller", default="", metavar="FAULTS",
                   help="faults towards the controller (same names)")
    p.add_argument("--silent", action="append", default=[], metavar="FROM-TO",
                   help="[s] after the run's first command: nothing passes (repeatable)")
    p.add_argument("--profile", metavar="NAME",
                   help="a named network for both directions: wired (0.2 +- 0.05 ms), wifi "
                   "(3 +- 2 ms, 1 %% loss, 0.1 %% reordered), bad-wifi (10 +- 5 ms, 5 %% "
                   "lost in bursts, a 200 ms outage at 5 s); --to-robot/--to-controller "
                   "add to it (docs/hil.md, 'Emulated networks')")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--duration", type=float, help="[s] stop after this wall time")
    p.add_argument("--report", help="write what was injected (JSON) here at exit")
    add_realtime_options(p, "the proxy")
    p.set_defaults(func=proxy_command)


def proxy_command(args):
    """``formation hil proxy``: exit 0 when stopped, 2 bad input."""
    import json
    import socket

    from . import protocol as P
    from .proxy import FaultProxy, Faults
    try:
        host, port, _ = P.parse_address(args.robot, "--robot")
        lhost, lport, _ = P.parse_address(args.listen, "--listen")
        for h in (host, lhost):
            if not P.is_loopback(h):
                raise ValueError(f"{h}: the proxy is for rehearsals on this machine "
                                 "(127.0.0.1 only)")
        silent = [_window(w) for w in args.silent]
        if args.profile is not None:
            from .proxy import profile
            (to_robot, silent_p), (to_ctl, _) = (profile(args.profile, args.to_robot),
                                                 profile(args.profile, args.to_controller))
            silent += silent_p
        else:
            to_robot, to_ctl = Faults.parse(args.to_robot), Faults.parse(args.to_controller)
        proxy = FaultProxy((socket.gethostbyname(host), port), (lhost, lport), to_robot,
                           to_ctl, silent, args.seed)
        rt = realtime_context(args, "formation hil proxy")
    except (ValueError, OSError) as exc:
        from ...errors import InputError
        raise InputError(str(exc)) from None

    def stop(signum, frame):
        proxy.stop_requested = True

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, stop)
    h, p = proxy.address
    print(f"proxy: listening on udp://{h}:{p}, forwarding to udp://{host}:{port}", flush=True)
    try:
        with rt:                      # the proxy only sleeps in select: nothing spins
            report = proxy.run(args.duration)
    finally:
        proxy.close()
    print("proxy: " + "; ".join(f"{n}: {r['datagrams']} datagrams, injected "
                                f"{r['injected'] or 'nothing'}" for n, r in report.items()),
          flush=True)
    if args.report:
        with open(args.report, "w") as f:
            json.dump(report, f, indent=2)
    return 0
