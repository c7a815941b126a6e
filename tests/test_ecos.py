"""The paper's .ssp in ecos: from Python (ecospy) and with ecos's command-line program.

The command-line program is a C++ host without an embedded Python: it runs
our FMUs only with libpython preloaded (``LD_PRELOAD``), which
:func:`formation_fmu.external.ecos.host_environment` sets up.  Every ecos run
happens in a child process, so a crash fails one test instead of pytest.
"""
import os
import zipfile

import numpy as np
import pytest

from formation_fmu.external import ExternalToolError, differences, ecos, run_isolated
from formation_fmu.cosim import simulate

TOL = 1e-9
#: ecos's CSV prints six decimals: half a unit of the last digit, plus rounding of the run.
CSV_TOL = 5e-7 + 1e-9


@pytest.fixture(scope="module")
def runner_20s(paper_ssp):
    return simulate(paper_ssp, echo=None)


def edited_ssp(src, dst, entry, old, new):
    """Copy of the .ssp *src* with *old* replaced by *new* in the file *entry*."""
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w") as zo:
        for item in zi.infolist():
            data = zi.read(item.filename)
            if item.filename == entry:
                assert old in data, (entry, old)
                data = data.replace(old, new)
            zo.writestr(item, data)
    return dst


def assert_close(tool_result, runner_result, tol):
    """Same fields and rows, every variable (and the time) within *tol*."""
    bad = {n: d for n, d in differences(tool_result, runner_result).items() if not d <= tol}
    assert not bad, f"differences above {tol}: {bad}"


@pytest.mark.slow
@pytest.mark.parametrize("tool, tol", [("ecos", TOL), ("ecos-cli", CSV_TOL)])
def test_paper_scenario_agrees_with_the_runner(paper_ssp, runner_20s, tool, tol,
                                              master_clock):
    """20 s at 1 ms, disturbances on; ecos-cli is the non-Python host (libpython preloaded)."""
    theirs = run_isolated(tool, paper_ssp)
    assert theirs["time"][-1] == pytest.approx(20.0, abs=1e-9)
    # ecos's clock adds h to itself; its plants still feel the runner's disturbance samples
    assert_close(theirs, runner_20s, tol)
    if tool == "ecos":
        assert np.array_equal(theirs["time"][:-1], master_clock(len(runner_20s) - 1))


@pytest.mark.slow
@pytest.mark.parametrize("tool, tol", [("ecos", TOL), ("ecos-cli", CSV_TOL)])
def test_short_run_agrees_with_the_runner(paper_ssp, tool, tol):
    ours = simulate(paper_ssp, stop_time=0.2, echo=None)
    theirs = run_isolated(tool, paper_ssp, stop_time=0.2)
    assert_close(theirs, ours, tol)


@pytest.mark.slow
def test_the_clock_accumulates(paper_ssp):
    """ecos adds the step to its clock: after 1000 steps of 1 ms it is not exactly 1 s."""
    res = run_isolated("ecos", paper_ssp, stop_time=1.0, variables=["leader.x"])
    assert len(res) == 1001
    assert res["time"][-1] != 1.0
    assert res["time"][-1] == pytest.approx(1.0, abs=1e-12)


@pytest.mark.slow
def test_parameter_values_come_from_the_ssv_files(paper_ssp, tmp_path):
    """Edit one .ssv value: ecos's run and the runner's run of the edited SSP move together."""
    moved = edited_ssp(paper_ssp, tmp_path / "moved.ssp", "follower2.ssv",
                       b'<ssv:Real value="1.0" unit="m"/>', b'<ssv:Real value="3.0" unit="m"/>')
    theirs = run_isolated("ecos", moved, stop_time=0.1)
    assert theirs["follower2.x"][0] == 3.0
    assert_close(theirs, simulate(moved, stop_time=0.1, echo=None), TOL)


@pytest.mark.slow
def test_the_parameter_set_name_is_needed(paper_ssp):
    """Without the ssv:ParameterSet name ecos applies nothing (and says nothing): FMU defaults."""
    named = ecos.simulate(paper_ssp, stop_time=0.01, variables=["follower2.x"])
    unknown = ecos.simulate(paper_ssp, stop_time=0.01, variables=["follower2.x"],
                            parameter_set="no-such-set")
    assert named["follower2.x"][0] == 1.0
    assert unknown["follower2.x"][0] == 0.0


@pytest.mark.slow
def test_ecos_does_not_see_an_fmu_failure(paper_ssp, tmp_path):
    """A known limit, pinned: ecos ignores the status of exitInitializationMode and doStep.

    With a negative mass the RobotPlant fails initialization (fmi2Error); ecos
    carries on, the plant refuses every step (discard), follower1 stays at its
    initial pose (0, -0.5), and the run "succeeds".  The runner
    refuses the same file.  (If this test fails, ecos started checking:
    update docs/importing.md.)
    """
    from formation_fmu.cosim import FMUError
    bad = edited_ssp(paper_ssp, tmp_path / "bad.ssp", "follower1.ssv",
                     b'<ssv:Real value="10.0" unit="kg"/>', b'<ssv:Real value="-1.0" unit="kg"/>')
    res = run_isolated("ecos", bad, stop_time=0.01, variables=["follower1.x", "follower1.y"])
    assert np.all(res["follower1.x"] == 0.0) and np.all(res["follower1.y"] == -0.5)
    with pytest.raises(FMUError, match="m = -1.0 must be > 0"):
        simulate(bad, stop_time=0.01, echo=None)


@pytest.mark.slow
def test_the_host_needs_the_libpython_preload(paper_ssp):
    """The command-line program without LD_PRELOAD: segmentation fault, reported as such."""
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    with pytest.raises(ExternalToolError, match="segmentation fault, signal 11: is libpython preloaded"):
        ecos.simulate_cli(paper_ssp, stop_time=0.01, env=env)


def test_the_host_environment():
    lib, home = ecos.libpython()
    assert lib.is_file() and lib.name.startswith("libpython3")
    env = ecos.host_environment({"PYTHONPATH": "/somewhere", "HOME": "/root"})
    assert env["LD_PRELOAD"] == str(lib) and "PYTHONPATH" not in env
    assert env.get("PYTHONHOME") == home


def test_the_program_is_a_host_without_python():
    """It links no libpython of its own (which is why the preload is needed)."""
    import subprocess
    prog = ecos.cli_program()
    assert os.access(prog, os.X_OK)
    deps = subprocess.run(["ldd", str(prog)], capture_output=True, text=True).stdout
    assert "libpython" not in deps


def test_read_cli_csv(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("iterations, time, a::y[REAL], a::n[INT], b::z[REAL]\n"
                 "0, 0, 1.000000, 3, -2.500000\n1, 0.001, 1.500000, 3, -2.000000\n")
    res = ecos.read_cli_csv(p)
    assert res.dtype.names == ("time", "a.y", "b.z")
    assert res["time"].tolist() == [0.0, 0.001] and res["b.z"].tolist() == [-2.5, -2.0]
    with pytest.raises(ExternalToolError, match="c.w"):
        ecos.read_cli_csv(p, [("c", "w")])
