"""Setuptools hook: a wheel carries fmu_sources/ as formation_fmu/fmu_sources and
native/pythonfmu-export/ (the FMUs' wrapper library) as formation_fmu/pythonfmu_export,
so that `formation build` works from an installed (non-editable) package too.  Metadata
is in pyproject.toml."""
import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py


class BuildPyWithFmuSources(build_py):
    def run(self):
        super().run()
        for src, name in (("fmu_sources", "fmu_sources"),
                          ("native/pythonfmu-export", "pythonfmu_export")):
            src = Path(__file__).parent / src
            if src.is_dir():
                dst = Path(self.build_lib) / "formation_fmu" / name
                shutil.copytree(src, dst, dirs_exist_ok=True,
                                ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))


setup(cmdclass={"build_py": BuildPyWithFmuSources})
