"""A wheel carries fmu_sources/ and the wrapper library's sources, so `formation build` works
from a non-editable install: the wrapper library and a native FMU compile from the wheel's
copies (the one set of FMI 2.0 headers and the repr formatter are in its fmu_sources), and the
compiled stepping loop, which includes the same formatter, is in the wheel."""
import importlib.util
import os
import shutil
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


@pytest.mark.slow
def test_an_editable_install_writes_the_package_byte_code(tmp_path):
    """``pip install -e .`` (the README's install) writes the byte-code of every module of the
    package, as pip does for a wheel's: a process with ``PYTHONDONTWRITEBYTECODE=1`` (as this
    environment runs) reads it and compiles none of the package's modules from source."""
    tree = tmp_path / "tree"
    for name in ("setup.py", "pyproject.toml", "README.md"):
        (tree / name).parent.mkdir(parents=True, exist_ok=True)
        (tree / name).write_bytes((ROOT / name).read_bytes())
    for folder in ("src", "fmu_sources", "native/pythonfmu-export"):
        shutil.copytree(ROOT / folder, tree / folder,
                        ignore=shutil.ignore_patterns("__pycache__", "*.so", "*.egg-info"))
    assert not list((tree / "src").rglob("*.pyc"))
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=120)
    python = venv / "bin" / "python"
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    out = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install",
                          "-q", "--no-deps", "-e", str(tree)],
                         capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stderr
    modules = sorted((tree / "src" / "formation_fmu").rglob("*.py"))
    assert len(modules) > 100
    missing = [p for p in modules if not Path(importlib.util.cache_from_source(str(p))).is_file()]
    assert missing == []
    # byte-code writing off, the installed tree first on the path (this interpreter: the
    # installed packages): every module of the package the runner loads comes from its
    # byte-code (-v names the file each is read from)
    probe = subprocess.run([sys.executable, "-v", "-c", "import formation_fmu.cli, "
                            "formation_fmu.cosim, formation_fmu.pipeline.run"],
                           capture_output=True, text=True, timeout=300, cwd=tmp_path,
                           env=dict(env, PYTHONPATH=str(tree / "src")))
    assert probe.returncode == 0, probe.stderr[-3000:]
    loaded = [line.split()[-1].strip("'") for line in probe.stderr.splitlines()
              if line.startswith("# code object from") and "formation_fmu" in line]
    assert len(loaded) > 20
    assert [p for p in loaded if not p.endswith(".pyc")] == []
