"""Setuptools hook: a wheel carries fmu_sources/ as formation_fmu/fmu_sources and
native/pythonfmu-export/ (the FMUs' wrapper library) as formation_fmu/pythonfmu_export,
so that `formation build` works from an installed (non-editable) package too.  Metadata
is in pyproject.toml.

The compiled stepping loop (formation_fmu.cosim._steploop, plain C; also the CSV's number
formatter) is an optional extension: without a C compiler the package installs without it
and the runner uses its Python loop and formats the CSV with repr, the same bytes
(docs/performance.md).

An editable install (`pip install -e .`, the README's) also writes the byte-code of the
package's modules next to their sources, as pip does for the modules of a wheel it installs:
a process started with PYTHONDONTWRITEBYTECODE=1 then reads it instead of compiling every
module of the package from source (docs/performance.md, "Whole processes")."""
import compileall
import shutil
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext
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


class BuildExtAndByteCode(build_ext):
    def run(self):
        super().run()
        if self.inplace or getattr(self, "editable_mode", False):
            # the modules run from src/: their byte-code where the interpreter looks for it
            # (a module edited later is compiled again, as always); a read-only tree is left
            compileall.compile_dir(str(Path(__file__).parent / "src" / "formation_fmu"),
                                   quiet=2)


# The CSV's number formatter is the native FMUs' (one copy: fmu_sources/native_fmi/shortest_repr.h).
STEPLOOP = Extension("formation_fmu.cosim._steploop", ["src/formation_fmu/cosim/_steploop.c"],
                     include_dirs=["fmu_sources/native_fmi"],
                     depends=["fmu_sources/native_fmi/shortest_repr.h"],
                     optional=True,
                     # no fused multiply-add: every time t0 + k h is the Python loop's double
                     extra_compile_args=["-O2", "-ffp-contract=off"])

# The formation errors of a run (formation_fmu.analysis.metrics.formation_errors): the C port of
# core/formation.py, the native FormationController's (one copy), with math's hypot and atan2.
ERRORS = Extension("formation_fmu.analysis._errors", ["src/formation_fmu/analysis/_errors.c"],
                   include_dirs=["fmu_sources/FormationController/c", "fmu_sources/RobotPlant/c",
                                 "fmu_sources/native_fmi"],
                   depends=["fmu_sources/FormationController/c/formation.c",
                            "fmu_sources/FormationController/c/formation.h",
                            "fmu_sources/RobotPlant/c/plant.c", "fmu_sources/RobotPlant/c/plant.h"],
                   optional=True,
                   # math.sin and math.cos call C's sin and cos: no sincos merged in, no fused
                   # multiply-add (the core's operations one by one)
                   extra_compile_args=["-O2", "-ffp-contract=off", "-fno-builtin-sin",
                                       "-fno-builtin-cos"])

setup(cmdclass={"build_py": BuildPyWithFmuSources, "build_ext": BuildExtAndByteCode},
      ext_modules=[STEPLOOP, ERRORS])
