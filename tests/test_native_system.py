"""The paper's system on the native FMUs: the runner, ecos's command-line program, ecospy and
libcosim, against the same system on the Python FMUs.

paper-native.ssp holds the same SystemStructure.ssd and .ssv files as paper.ssp.  The
native FMUs need no Python: ecos's command-line program runs them without LD_PRELOAD or
PYTHONHOME (the Python FMUs segfault there without the preload, tests/test_ecos.py).
"""
import os
import zipfile

import numpy as np
import pytest

from formation_fmu.cosim import FMUError, simulate
from formation_fmu.external import ExternalToolError, differences, ecos, run_isolated

TOL = 1e-9
#: ecos's CSV prints six decimals (tests/test_ecos.py).
CSV_TOL = 5e-7 + 1e-9


@pytest.fixture(scope="module")
def runs(paper_ssp, paper_native_ssp):
    """The whole 20 s run of the paper's system through the runner: Python and native FMUs."""
    return {"python": simulate(paper_ssp, echo=None), "native": simulate(paper_native_ssp, echo=None)}


def clean_env():
    return {k: v for k, v in os.environ.items()
            if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}


def assert_close(a, b, tol):
    bad = {n: d for n, d in differences(a, b).items() if not d <= tol}
    assert not bad, f"differences above {tol}: {bad}"


def test_the_native_ssp_has_the_same_system_files(paper_ssp, paper_native_ssp):
    with zipfile.ZipFile(paper_ssp) as a, zipfile.ZipFile(paper_native_ssp) as b:
        assert a.namelist() == b.namelist()
        for name in a.namelist():
            if not name.endswith(".fmu"):
                assert a.read(name) == b.read(name), name


@pytest.mark.slow
def test_the_paper_system_native_equals_python_in_closed_loop(runs):
    """20 s at 1 ms, disturbances on, through the runner: every output to 1e-9."""
    py, nat = runs["python"], runs["native"]
    assert py.dtype.names == nat.dtype.names and len(py) == len(nat) == 20001
    np.testing.assert_array_equal(py["time"], nat["time"])
    diff = {n: float(np.max(np.abs(py[n] - nat[n]))) for n in py.dtype.names[1:]}
    print(f"max |python - native| over 20 s: {max(diff.values()):.3g} ({max(diff, key=diff.get)}); "
          f"{sum(d == 0.0 for d in diff.values())} of {len(diff)} outputs bit-identical")
    assert max(diff.values()) <= TOL, {n: d for n, d in diff.items() if d > TOL}


@pytest.mark.slow
@pytest.mark.parametrize("tool, tol", [("ecos-cli", CSV_TOL), ("ecos", TOL), ("libcosim", TOL)])
def test_ecos_and_libcosim_run_the_native_system(paper_native_ssp, runs,
                                                 tool, tol):
    """ecos-cli is a C++ host with no libpython, run with no LD_PRELOAD and no PYTHONHOME.

    Formation errors (and every other output) as in the runner's Python run; ecos adds
    the step to its clock, and its plants still feel the runner's disturbance samples
    (tests/test_core_plant.py), as with the Python FMUs (tests/test_ecos.py).
    """
    if tool == "ecos-cli":
        theirs = ecos.simulate_cli(paper_native_ssp, env=clean_env(), timeout=600)
    else:
        theirs = run_isolated(tool, paper_native_ssp)
    assert theirs["time"][-1] == pytest.approx(20.0, abs=1e-9)
    for impl in ("native", "python"):
        assert_close(theirs, runs[impl], tol)


@pytest.mark.slow
def test_a_bad_parameter_is_named_by_every_host(paper_native_ssp, tmp_path):
    """m = -1: the runner and libcosim stop naming variable and value; ecos carries on, refused."""
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(paper_native_ssp) as zi, zipfile.ZipFile(bad, "w") as zo:
        for item in zi.infolist():
            data = zi.read(item.filename)
            if item.filename == "follower1.ssv":
                data = data.replace(b'<ssv:Real value="10.0" unit="kg"/>',
                                    b'<ssv:Real value="-1.0" unit="kg"/>')
                assert b'"-1.0"' in data
            zo.writestr(item, data)
    with pytest.raises(FMUError, match="m = -1.0 must be > 0"):
        simulate(bad, stop_time=0.01, echo=None)
    with pytest.raises(ExternalToolError, match=r"(?s)libcosim.*m = -1.0 must be > 0"):
        run_isolated("libcosim", bad, stop_time=0.01)
    res = ecos.simulate_cli(bad, stop_time=0.01, env=clean_env(), variables=["follower1.x", "follower1.y"])
    assert np.all(res["follower1.x"] == 0.0) and np.all(res["follower1.y"] == -0.5)


def test_write_ssp_native_writes_a_scenarios_ssp_with_the_native_fmus(native_build, native_fmus,
                                                                       tmp_path, capsys):
    """``formation write-ssp FILE.toml DIR --native``: the scenario's .ssp with the native FMUs."""
    from formation_fmu.cli import main
    from formation_fmu.ssp.reader import read_system
    build_dir = native_build[0].parent           # holds fmus-native/, current: not rebuilt
    stamps = {m: p.stat().st_mtime_ns for m, p in native_fmus.items()}
    assert main(["write-ssp", "wedge6", str(tmp_path / "w"), "--native",
                 "--build-dir", str(build_dir)]) == 0
    assert f"wrote {tmp_path / 'w' / 'wedge6.ssp'}" in capsys.readouterr().out
    assert {m: p.stat().st_mtime_ns for m, p in native_fmus.items()} == stamps
    system = read_system(tmp_path / "w" / "wedge6.ssp")
    assert len(system.components) == 13
    for comp in system.components.values():
        assert open(comp.fmu, "rb").read() == native_fmus[comp.model].read_bytes()
    assert main(["write-ssp", "paper", str(tmp_path / "p"), "--native",
                 "--build-dir", str(build_dir)]) == 0      # a shipped scenario's name
    paper = read_system(tmp_path / "p" / "paper.ssp")           # (its folder lives with it)
    assert paper.components["leader"].fmu.read_bytes() == \
        native_fmus["LeaderTrajectory"].read_bytes()
