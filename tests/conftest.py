"""Shared fixtures: the FMUs are built once per test session into a temporary folder."""
from pathlib import Path

import pytest

from formation_fmu.build import MODELS, build_all

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """Folder holding freshly built RobotPlant.fmu, FormationController.fmu, LeaderTrajectory.fmu."""
    out = tmp_path_factory.mktemp("fmus")
    build_all(out, echo=None)
    return out


@pytest.fixture(scope="session")
def fmus(fmu_dir):
    """Model name -> path of the freshly built FMU."""
    return {m: fmu_dir / f"{m}.fmu" for m in MODELS}
