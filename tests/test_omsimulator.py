"""The written .ssp files in OMSimulator: its Python API and its command-line program.

OMSimulator is built from source by ``scripts/build-hosts.sh`` (docs/importing.md); when
it is not, each test is skipped with one line (``scripts/test-hosts.sh`` makes that a
failure).  Every run happens in a child process (:func:`formation_fmu.external.run_isolated`).

Tolerance 1e-9 on every output: OMSimulator's result file (MAT v4) holds doubles, so
what is left is its clock, which adds the step to itself (3.4e-12 s after 20,000 steps,
as ecos's) and reaches the outputs through the leader's trajectory and the disturbance
sample boundaries (measured: 2.0e-11 at most, follower2.omega_wl).
"""
import subprocess
import zipfile

import pytest

from formation_fmu.cosim import simulate
from formation_fmu.external import ExternalToolError, differences, run_isolated

pytestmark = pytest.mark.slow
TOL = 1e-9


def assert_runner_equal(tool_result, ssp, stop_time=None):
    ours = simulate(ssp, stop_time=stop_time, echo=None)
    assert len(tool_result) == len(ours)
    diff = differences(tool_result, ours)
    bad = {n: d for n, d in diff.items() if not d <= TOL}
    assert not bad, f"differences above {TOL}: {bad}"
    worst = max((n for n in diff if n != "time"), key=diff.get)
    print(f"{ssp.name}: {len(ours)} rows, largest difference {diff[worst]:.2g} ({worst}), "
          f"time {diff['time']:.2g}")
    # the run did something: the followers moved (0.87 m in 2 s)
    assert abs(tool_result["follower1.x"][-1] - tool_result["follower1.x"][0]) > 0.5


def test_python_api_runs_paper_ssp(omsimulator, paper_ssp):
    """20 s at 1 ms, disturbances on, the .ssv parameters applied by OMSimulator."""
    res = run_isolated("omsimulator", paper_ssp, timeout=600)
    assert res["time"][-1] == pytest.approx(20.0, abs=1e-10)
    assert (res["follower2.x"][0], res["follower2.y"][0]) == (1.0, 0.5)   # follower2.ssv
    assert_runner_equal(res, paper_ssp)


def test_python_api_runs_paper_native_ssp(omsimulator, paper_native_ssp):
    assert_runner_equal(run_isolated("omsimulator", paper_native_ssp, timeout=600),
                        paper_native_ssp)


def test_python_api_runs_a_scenario_files_ssp(omsimulator, build_dir, tmp_path):
    """``formation write-ssp wedge6 DIR``: seven robots, six controllers; 5 s of it."""
    out = tmp_path / "wedge6"
    proc = subprocess.run(["formation", "write-ssp", "wedge6", str(out),
                           "--build-dir", str(build_dir)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    ssp = out / "wedge6.ssp"
    res = run_isolated("omsimulator", ssp, stop_time=5.0, timeout=600)
    assert "follower6.x" in res.dtype.names
    assert_runner_equal(res, ssp, stop_time=5.0)


def test_command_line_runs_the_written_ssp(omsimulator, paper_ssp):
    """The file as the writer made it; the step from its org.openmodelica annotation."""
    res = run_isolated("omsimulator-cli", paper_ssp, timeout=600)
    assert res["time"][-1] == pytest.approx(20.0, abs=1e-10)
    assert_runner_equal(res, paper_ssp)


def test_command_line_runs_native_fmus_without_python(omsimulator, paper_native_ssp):
    """No libpython, no PYTHONHOME: the native FMUs need nothing of the host."""
    from formation_fmu.external import omsimulator as oms
    res = oms.simulate_cli(paper_native_ssp, stop_time=2.0, env={"PATH": "/usr/bin:/bin"},
                           timeout=600)
    assert_runner_equal(res, paper_native_ssp, stop_time=2.0)


def test_command_line_takes_the_step_from_the_annotation(omsimulator, paper_ssp, tmp_path):
    """A 2 ms step in the annotation (the other step annotations left at 1 ms): 500 rows
    for 1 s, the runner's 2 ms run."""
    ssp = _with_ssd(paper_ssp, tmp_path / "two_ms.ssp",
                    lambda ssd: ssd.replace(b'description="oms-ma" stepSize="0.001"',
                                            b'description="oms-ma" stepSize="0.002"'))
    from formation_fmu.external import omsimulator as oms
    with pytest.raises(ExternalToolError, match="OMSimulator recorded 501 rows"):
        oms.simulate_cli(ssp, stop_time=1.0, timeout=600)


def test_command_line_refuses_the_ssp_without_the_annotation(omsimulator, paper_ssp, tmp_path):
    """Why the writer adds it: without it OMSimulator's program aborts."""
    def strip(ssd):
        start = ssd.index(b"<ssd:Annotations>\n      <ssc:Annotation type=\"org.openmodelica\">")
        end = ssd.index(b"</ssd:Annotations>", start) + len(b"</ssd:Annotations>")
        return ssd[:start] + ssd[end:]
    ssp = _with_ssd(paper_ssp, tmp_path / "plain.ssp", strip)
    with pytest.raises(ExternalToolError, match="internal error"):
        run_isolated("omsimulator-cli", ssp, stop_time=0.01, timeout=600)


def _with_ssd(ssp, out, edit):
    """A copy of *ssp* whose SystemStructure.ssd is ``edit(bytes)`` (changed: checked)."""
    with zipfile.ZipFile(ssp) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            data = src.read(info)
            if info.filename == "SystemStructure.ssd":
                new = edit(data)
                assert new != data
                data = new
            dst.writestr(info, data)
    return out
