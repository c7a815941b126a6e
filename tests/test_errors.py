"""The error model: one base exception with its exit code, one handler, the docs' table.

docs/running.md ("The errors") lists every error class of the package with its
exit status; these tests hold the table, the classes and the command line's one
handler (:func:`formation_fmu.cli.run_command`) together.
"""
import importlib
import inspect
import pkgutil
import re
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import formation_fmu
from formation_fmu.cli import run_command
from formation_fmu.errors import BuildError, FormationError, InputError

ROOT = Path(__file__).resolve().parents[1]
RUNNING = ROOT / "docs" / "running.md"
#: core is bundled into the FMUs and imports the standard library only (docs/running.md).
STDLIB_ONLY = ("formation_fmu.core.",)


def _package_exceptions():
    found = {}
    for info in pkgutil.walk_packages(formation_fmu.__path__, "formation_fmu."):
        module = importlib.import_module(info.name)
        for obj in vars(module).values():
            if (inspect.isclass(obj) and issubclass(obj, Exception)
                    and obj.__module__ == module.__name__):
                found[f"{module.__name__[len('formation_fmu.'):]}.{obj.__name__}"] = obj
    return found


EXCEPTIONS = _package_exceptions()


def _docs_table():
    text = RUNNING.read_text()
    section = text.split("### The errors", 1)[1].split("The messages as they are", 1)[0]
    rows = re.findall(r"^\| `([\w.]+)` \| ([^|]+) \|", section, re.M)
    assert rows, "docs/running.md: no table under 'The errors'"
    return {name: code.strip() for name, code in rows}


def _resolve(doc_name):
    """``ssp.SSPError`` (as the docs name it, maybe through a package) -> the class."""
    module, _, name = doc_name.rpartition(".")
    return getattr(importlib.import_module(f"formation_fmu.{module}"), name)


def test_every_package_exception_is_a_formation_error():
    outside = sorted(n for n, cls in EXCEPTIONS.items()
                     if not issubclass(cls, FormationError)
                     and not f"formation_fmu.{n}".startswith(STDLIB_ONLY))
    assert outside == [], f"exceptions without the common base: {outside}"


def test_the_docs_table_lists_every_error_with_its_exit_code():
    table = _docs_table()
    documented = {_resolve(name): code for name, code in table.items()}
    classes = {cls for cls in EXCEPTIONS.values() if issubclass(cls, FormationError)}
    assert set(documented) == classes, (
        f"missing in docs/running.md: {sorted(c.__name__ for c in classes - set(documented))}; "
        f"not in the code: {sorted(c.__name__ for c in set(documented) - classes)}")
    for cls, code in documented.items():
        if code == "128 + signal":
            assert cls.__init__ is not FormationError.__init__   # sets it from the signal
        else:
            assert cls.exit_code == int(code), f"{cls.__name__}: docs say {code}, code {cls.exit_code}"


def test_signal_errors_carry_128_plus_the_signal():
    from formation_fmu.cosim import Interrupted
    from formation_fmu.pipeline.jobs import Stopped
    assert Interrupted(1.5, signal.SIGTERM).exit_code == 143
    assert Interrupted(1.5).exit_code == 130
    assert Stopped(signal.SIGINT, []).exit_code == 130


@pytest.mark.parametrize("exc, code, line", [
    (InputError("c.toml: followers[0].rho_d = -1.0 must be > 0"), 2,
     "formation cmd: c.toml: followers[0].rho_d = -1.0 must be > 0"),
    (BuildError("RobotPlant: pythonfmu copied no binaries"), 1,
     "formation cmd: build failed: RobotPlant: pythonfmu copied no binaries"),
    (FormationError("two\nlines"), 1, "formation cmd: two lines"),
    (PermissionError(13, "Permission denied", "out/x"), 2, "formation cmd: out/x: Permission denied"),
])
def test_the_one_handler_prints_one_line_and_returns_the_code(capsys, exc, code, line):
    def command():
        raise exc
    assert run_command("cmd", command) == code
    err = capsys.readouterr().err
    assert err == line + "\n"


def test_a_stopped_run_prints_its_summary_before_the_line(capsys):
    from formation_fmu.cosim import FMUError

    class Summary:
        rows = 7

        def format(self):
            return "run summary"

    exc = FMUError("follower1", "fmi2DoStep", "discard", 0.5)
    exc.summary = Summary()

    def command():
        raise exc
    assert run_command("run", command) == 1
    out, err = capsys.readouterr()
    assert out == "run summary\n"
    assert err == ("formation run: follower1: fmi2DoStep returned status discard at t = 0.5 s "
                   "(7 rows kept)\n")


def _formation(*args, cwd):
    return subprocess.run([sys.executable, "-m", "formation_fmu.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_the_same_ssp_error_exits_alike_from_every_command(tmp_path):
    """An SSPError exited 1 from write-ssp and 2 from run and export-container."""
    bad = tmp_path / "bad.ssd"
    bad.write_text("<not-ssp/>")
    runs = {cmd: _formation(*args, cwd=tmp_path) for cmd, args in {
        "run": ("run", str(bad), "--no-progress"),
        "export-container": ("export-container", str(bad), "--out", str(tmp_path / "c.fmu")),
    }.items()}
    for cmd in ("run", "export-container"):
        p = runs[cmd]
        assert p.returncode == 2, (cmd, p.stderr)
        assert p.stderr.startswith(f"formation {cmd}: {bad}"), p.stderr
        assert len(p.stderr.splitlines()) == 1 and "Traceback" not in p.stderr


def test_write_ssp_refuses_an_unknown_scenario_with_exit_2(tmp_path):
    p = _formation("write-ssp", "no_such_scenario", str(tmp_path / "out"), cwd=tmp_path)
    assert p.returncode == 2
    assert p.stderr.startswith("formation write-ssp: unknown scenario 'no_such_scenario'; known: ")
    assert not (tmp_path / "out").exists()
