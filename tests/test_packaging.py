"""A wheel carries fmu_sources/ and the wrapper library's sources, so `formation build` works
from a non-editable install."""
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_contains_the_fmu_sources_and_the_build_finds_them(tmp_path):
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps",
                          str(ROOT), "-w", str(tmp_path / "whl")],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    wheel = next((tmp_path / "whl").glob("formation_fmu-*.whl"))
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        z.extractall(site)
    for model in ("RobotPlant", "FormationController", "LeaderTrajectory"):
        assert f"formation_fmu/fmu_sources/{model}/{model}.py" in names
        assert f"formation_fmu/fmu_sources/{model}/README.md" in names
    assert "formation_fmu/pythonfmu_export/src/pythonfmu/PySlaveInstance.cpp" in names
    assert "formation_fmu/pythonfmu_export/LICENSE" in names
    probe = ("import sys; sys.path.insert(0, sys.argv[1]); "
             "from formation_fmu.build.python_fmus import find_sources; print(find_sources()); "
             "from formation_fmu.build.wrapper import source_dir; print(source_dir())")
    found = subprocess.run([sys.executable, "-c", probe, str(site)], capture_output=True,
                           text=True, cwd=tmp_path, timeout=120)
    assert found.returncode == 0, found.stderr
    sources, export = found.stdout.split()
    assert Path(sources) == site / "formation_fmu" / "fmu_sources"
    assert Path(export) == site / "formation_fmu" / "pythonfmu_export"
