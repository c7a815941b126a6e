"""A wheel carries fmu_sources/ and the wrapper library's sources, so `formation build` works
from a non-editable install: the wrapper library and a native FMU compile from the wheel's
copies (the one set of FMI 2.0 headers and the repr formatter are in its fmu_sources), and the
compiled stepping loop, which includes the same formatter, is in the wheel."""
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_wheel_contains_the_fmu_sources_and_the_build_finds_them(tmp_path):
    out = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                          str(ROOT), "-w", str(tmp_path / "whl")],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    # the build backend says nothing to warn about (the license as a TOML table did:
    # "`project.license` as a TOML table is deprecated", building stops after 2027-02-18)
    warnings = [line for line in (out.stdout + out.stderr).splitlines()
                if "warning" in line.lower() or "deprecat" in line.lower()]
    assert warnings == []
    wheel = next((tmp_path / "whl").glob("formation_fmu-*.whl"))
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        z.extractall(site)
        metadata = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    assert "License-Expression: MIT" in metadata.splitlines()      # the SPDX form (PEP 639)
    for model in ("RobotPlant", "FormationController", "LeaderTrajectory"):
        assert f"formation_fmu/fmu_sources/{model}/{model}.py" in names
        assert f"formation_fmu/fmu_sources/{model}/README.md" in names
    assert "formation_fmu/pythonfmu_export/src/pythonfmu/PySlaveInstance.cpp" in names
    assert "formation_fmu/pythonfmu_export/LICENSE" in names
    assert "formation_fmu/fmu_sources/native_fmi/shortest_repr.h" in names
    assert any(n.startswith("formation_fmu/cosim/_steploop.") and n.endswith(".so") for n in names)
    probe = ("import sys; sys.path.insert(0, sys.argv[1]); "
             "from formation_fmu.paths import find_sources; print(find_sources()); "
             "from formation_fmu.build.wrapper import source_dir, export_library; print(source_dir()); "
             "print(export_library(cache_dir=sys.argv[2])); "
             "from formation_fmu.build.native_fmus import build_native_fmu; "
             "print(build_native_fmu('LeaderTrajectory', sys.argv[2])); "
             "from formation_fmu.cosim import _steploop; print(_steploop.__file__, _steploop.repr_double(0.1))")
    found = subprocess.run([sys.executable, "-c", probe, str(site), str(tmp_path / "out")],
                           capture_output=True, text=True, cwd=tmp_path, timeout=600)
    assert found.returncode == 0, found.stderr
    sources, export, library, fmu, steploop, tenth = found.stdout.split()
    assert Path(sources) == site / "formation_fmu" / "fmu_sources"
    assert Path(export) == site / "formation_fmu" / "pythonfmu_export"
    assert Path(library).is_file() and Path(fmu).is_file()
    assert Path(steploop).parent == site / "formation_fmu" / "cosim" and tenth == "0.1"
