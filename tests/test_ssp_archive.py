"""The .ssp archive: layout, reproducibility, `formation build`, and other SSP tools reading it."""
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from formation_fmu.cli import main
from formation_fmu.scenarios.shipped import PAPER
from formation_fmu.ssp import SSPError, read_system
from formation_fmu.ssp.archive import build_ssp
from formation_fmu.ssp.writer import system_files

ROOT = Path(__file__).resolve().parents[1]
SSV = ["leader.ssv", "follower1.ssv", "follower2.ssv", "controller1.ssv", "controller2.ssv"]
RESOURCES = ["resources/FormationController.fmu", "resources/LeaderTrajectory.fmu",
             "resources/RobotPlant.fmu"]


@pytest.fixture(scope="module")
def ssp(fmu_dir, tmp_path_factory):
    return build_ssp(PAPER, tmp_path_factory.mktemp("ssp"), fmu_dir)


def test_archive_layout(ssp, fmu_dir):
    assert ssp.name == "paper.ssp"
    with zipfile.ZipFile(ssp) as z:
        assert z.namelist() == ["SystemStructure.ssd"] + SSV + RESOURCES
        for name in ["SystemStructure.ssd"] + SSV:
            assert z.read(name) == (ROOT / "ssp" / name).read_bytes()
        for name in RESOURCES:
            assert z.read(name) == (fmu_dir / Path(name).name).read_bytes()


def test_archive_is_reproducible(ssp, fmu_dir, tmp_path):
    again = build_ssp(PAPER, tmp_path, fmu_dir)
    assert again.read_bytes() == ssp.read_bytes()


def test_stored_fmus_same_system_and_files(ssp, fmu_dir, tmp_path):
    """compress=False (a sweep's run): the FMUs stored, not deflated; the files, the bytes
    inside and the system read are those of the deflated archive; reproducible too."""
    stored = build_ssp(PAPER, tmp_path / "a", fmu_dir, compress=False)
    assert build_ssp(PAPER, tmp_path / "b", fmu_dir, compress=False).read_bytes() == \
        stored.read_bytes()
    with zipfile.ZipFile(stored) as z, zipfile.ZipFile(ssp) as d:
        assert z.namelist() == d.namelist()
        for info in z.infolist():
            assert info.compress_type == (zipfile.ZIP_STORED if info.filename in RESOURCES
                                          else zipfile.ZIP_DEFLATED)
            assert z.read(info) == d.read(info.filename)
        assert d.getinfo(RESOURCES[0]).compress_type == zipfile.ZIP_DEFLATED
    a, b = read_system(stored), read_system(ssp)
    assert {n: c.parameters for n, c in a.components.items()} == \
        {n: c.parameters for n, c in b.components.items()}
    assert a.connections == b.connections


def test_missing_fmu_is_a_clear_error(tmp_path):
    with pytest.raises(SSPError, match=r"LeaderTrajectory\.fmu.*formation build"):
        build_ssp(PAPER, tmp_path / "out", tmp_path / "no-fmus")
    assert not (tmp_path / "out" / "paper.ssp").exists()


@pytest.mark.slow
def test_formation_build_makes_fmus_and_ssp(tmp_path, capsys):
    assert main(["build", "--out", str(tmp_path)]) == 0
    for m in ("RobotPlant", "FormationController", "LeaderTrajectory"):
        assert (tmp_path / "fmus" / f"{m}.fmu").is_file()
    system = read_system(tmp_path / "ssp" / "paper.ssp")
    assert system.components["controller2"].parameters["rho_d"] == 2.0
    assert "paper.ssp" in capsys.readouterr().out


def test_write_ssp_command(tmp_path, build_dir, capsys):
    assert main(["write-ssp", str(tmp_path), "--build-dir", str(build_dir)]) == 0
    for name, data in system_files(PAPER).items():
        assert (tmp_path / name).read_bytes() == data
    assert read_system(tmp_path / "paper.ssp").name == "paper"
    assert main(["write-ssp", str(tmp_path), "--scenario", "nope"]) == 2
    assert "unknown scenario 'nope'" in capsys.readouterr().err


# Other masters read the archive in a child process (a crash there must not take
# the test session down) and print what they see after 10 ms.
LIBCOSIM = """
import json, sys
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
ex = CosimExecution.from_ssp_file(sys.argv[1])        # step from the osp annotation
obs = CosimObserver.create_last_value()
ex.add_observer(obs)
idx = {s.name.decode(): s.index for s in ex.slave_infos()}
ex.simulate_until(10_000_000)
out = {}
for comp, var in (("follower2", "x0"), ("follower2", "y0"), ("controller2", "phi_d"),
                  ("controller1", "phi_d"), ("leader", "v_ref")):
    refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx[comp])}
    out[comp + "." + var] = obs.last_real_values(idx[comp], [refs[var]])[0]
refs = {v.name.decode(): v.reference for v in ex.slave_variables(idx["follower2"])}
out["follower2.seed"] = obs.last_integer_values(idx["follower2"], [refs["seed"]])[0]
print("RESULT" + json.dumps(out))
"""
ECOS = """
import json, sys
from ecospy import EcosSimulation
sim = EcosSimulation(step_size=0.001, ssp_path=sys.argv[1])
sim.init(parameter_set="paper")
sim.step_until(0.01)
out = {n.replace("::", "."): sim.get_real(n) for n in (
    "follower2::x0", "follower2::y0", "controller2::phi_d", "controller1::phi_d", "leader::v_ref")}
out["follower2.seed"] = sim.get_integer("follower2::seed")
sim.terminate()
print("RESULT" + json.dumps(out))
"""


@pytest.mark.slow
@pytest.mark.parametrize("tool, script", [("libcosim", LIBCOSIM), ("ecos", ECOS)])
def test_other_ssp_masters_apply_the_parameter_set(ssp, tool, script):
    proc = subprocess.run([sys.executable, "-c", script, str(ssp)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, f"{tool}: rc {proc.returncode}\n{proc.stderr[-2000:]}"
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT"))
    got = json.loads(line[len("RESULT"):])
    assert got == {"follower2.x0": 1.0, "follower2.y0": 0.5,
                   "controller2.phi_d": -0.7853981633974483,
                   "controller1.phi_d": 0.7853981633974483, "leader.v_ref": 1.0,
                   "follower2.seed": 2}


FMPY = """
import json, sys
from fmpy.ssp.simulation import simulate_ssp
r = simulate_ssp(sys.argv[1], stop_time=0.01, step_size=0.001)
print("RESULT" + json.dumps({"rows": len(r), "has": "controller2.tau_l" in r.dtype.names}))
"""


@pytest.mark.slow
def test_fmpy_simulate_ssp_runs_the_archive(ssp):
    # fmpy ignores the bindings (facts file); it must at least load and step the system
    proc = subprocess.run([sys.executable, "-c", FMPY, str(ssp)], capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    line = next(x for x in proc.stdout.splitlines() if x.startswith("RESULT"))
    assert json.loads(line[len("RESULT"):])["has"] is True
