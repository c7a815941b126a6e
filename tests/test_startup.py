"""The start of a ``formation`` process (issue 21, docs/performance.md "Whole processes"): every
command parses as it always did, and a run loads what the run needs, not the other commands.
"""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from formation_fmu import cli

ROOT = Path(__file__).resolve().parents[1]

#: Modules of other commands than ``formation run`` of an .ssp (the SSP writer, the robot
#: link's commands and protocol, the view's server, the rig's real-time set-up, the studies,
#: the scenario reader) and of what a run of native FMUs with its descriptions and its system
#: cached does not use (lxml: the archive's XML is not parsed again).
NOT_IN_A_RUN = ("formation_fmu.ssp.writer", "formation_fmu.hil.netlink.cli",
                "formation_fmu.hil.netlink.protocol", "formation_fmu.hil.realtime",
                "formation_fmu.view.server", "formation_fmu.studies",
                "formation_fmu.scenarios.reader",
                "fmpy", "pythonfmu", "matplotlib", "dask", "lxml")


@pytest.mark.parametrize("name", [name for name, _, _ in cli.COMMANDS])
def test_every_command_has_its_options(name, capsys):
    """``formation NAME --help`` shows the command's own options (each command's arguments are
    added only when it is the one given)."""
    with pytest.raises(SystemExit) as exc:
        cli.main([name, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: formation {name} [-h]")
    assert "options:" in out
    parser_args = [a for a in out.split() if a.startswith("--") and a != "--help"]
    if name not in ("hil", "validate"):        # hil has commands, validate only paths
        assert parser_args, out


def test_the_command_list_and_a_wrong_name_read_as_before(capsys):
    """``formation --help`` lists every command; a wrong name is refused with the list (exit 2)."""
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name, _, _ in cli.COMMANDS:
        assert f"    {name} " in out
    with pytest.raises(SystemExit) as exc:
        cli.main(["rnu", "x.ssp"])
    assert exc.value.code == 2
    assert "invalid choice: 'rnu'" in capsys.readouterr().err


def test_a_run_loads_only_what_it_needs(paper_native_ssp, tmp_path):
    """A fresh ``formation run SSP --no-figures`` process (its descriptions from the disk cache)
    writes its CSV and never imports the modules of :data:`NOT_IN_A_RUN`."""
    code = ("import atexit, sys\n"
            "atexit.register(lambda: print('LOADED', ' '.join(sorted(sys.modules))))\n"
            "from formation_fmu.cli import program\n"
            "sys.argv = ['formation'] + sys.argv[1:]\n"
            "program()\n")
    env = dict(os.environ, FORMATION_CACHE_DIR=str(tmp_path / "cache"))

    def run(out):
        done = subprocess.run([sys.executable, "-c", code, "run", str(paper_native_ssp),
                               "--stop-time", "0.5", "--no-figures", "--no-progress",
                               "--out", str(tmp_path / out)],
                              env=env, capture_output=True, text=True, timeout=300, cwd=ROOT)
        assert done.returncode == 0, done.stderr
        assert (tmp_path / out / "results.csv").is_file()
        line = next(x for x in done.stdout.splitlines() if x.startswith("LOADED "))
        return set(line.split()[1:])

    run("first")                                    # fills the description cache
    loaded = run("second")
    assert "formation_fmu.pipeline.run" in loaded   # the probe sees the run's modules
    assert [m for m in loaded if m.split(".")[0] in {"fmpy", "pythonfmu", "matplotlib", "dask",
                                                     "lxml"}
            or any(m == n or m.startswith(n + ".") for n in NOT_IN_A_RUN)] == []
