"""pythonfmu's wrapper library, compiled from ``native/pythonfmu-export`` with formation-fmu's fixes.

Every FMU that pythonfmu 0.7.0 builds carries a copy of its shared library
``libpythonfmu-export.so`` as ``binaries/linux64/<model>.so``.  The copy
shipped in the pythonfmu wheel writes into freed memory at every process exit
(and sometimes aborts the process), loses a reference to the slave module's
dictionary at every instantiation, and turns every Python exception into
fmi2Fatal.  ``native/pythonfmu-export/`` holds the library's sources (pythonfmu
0.7.0, MIT) with the fixes; its README lists them.  The build compiles them
once per source digest with CMake and a C++17 compiler and puts the result into
each FMU (:func:`fix_fmu`).  The Windows binary (``binaries/win64``) stays
pythonfmu's own: it cannot be compiled here.

Needs ``cmake`` (>= 3.18), a C++17 compiler (``g++``) and the Python headers of
the interpreter that builds (Debian: ``apt-get install cmake g++ python3-dev``);
``scripts/setup-env.sh`` installs them.
"""
import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path

from ..errors import BuildError
from ..paths import find_sources

LIBRARY_NAME = "libpythonfmu-export.so"
_HERE = Path(__file__).resolve()


def source_dir():
    """The folder of the library's sources: the checkout's, else the copy a wheel carries.

    Raises
    ------
    BuildError
        Neither holds ``CMakeLists.txt``.
    """
    package = _HERE.parents[1]                     # src/formation_fmu (or site-packages/formation_fmu)
    candidates = [p / "native" / "pythonfmu-export" for p in package.parents[0:2]]
    candidates.append(package / "pythonfmu_export")
    for c in candidates:
        if (c / "CMakeLists.txt").is_file() and (c / "src" / "pythonfmu").is_dir():
            return c
    raise BuildError("native/pythonfmu-export/ (the sources of the FMUs' wrapper library) not "
                 "found beside the package; run from a checkout of formation-fmu")


#: The FMI 2.0 headers the library includes: the native FMUs' copy (the one in the repository).
FMI2_HEADERS = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h")


def fmi2_headers():
    """The folder of the FMI 2.0 headers: ``fmu_sources/native_fmi`` (the checkout's or a wheel's)."""
    return find_sources() / "native_fmi"


def _digest(src):
    """Digest of the sources and of the Python the library is compiled for (12 hex digits)."""
    h = hashlib.sha256()
    h.update(sys.version.encode())
    h.update(str(sysconfig.get_paths()["include"]).encode())
    files = [src / "CMakeLists.txt"] + [p for p in (src / "src").rglob("*") if p.is_file()]
    for name in FMI2_HEADERS:
        h.update(name.encode())
        h.update((fmi2_headers() / name).read_bytes())
    for f in sorted(files):
        h.update(str(f.relative_to(src)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


def _default_cache(src):
    """``build/pythonfmu-export`` of the checkout, else the user's cache folder."""
    root = src.parents[1]
    if (root / "pyproject.toml").is_file() and os.access(root, os.W_OK):
        return root / "build" / "pythonfmu-export"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "formation-fmu" / "pythonfmu-export"


def _tools():
    """cmake and a C++ compiler, or a BuildError saying what to install."""
    cmake = shutil.which("cmake")
    cxx = os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")
    include = Path(sysconfig.get_paths()["include"])
    missing = []
    if cmake is None:
        missing.append("cmake")
    if cxx is None or shutil.which(cxx) is None:
        missing.append("a C++17 compiler (g++)")
    if not (include / "Python.h").is_file():
        missing.append(f"the Python headers ({include}/Python.h; Debian: python3-dev)")
    if missing:
        raise BuildError("compiling the FMUs' wrapper library (native/pythonfmu-export) needs "
                     + ", ".join(missing) + ": on Debian/Ubuntu `apt-get install cmake g++ "
                     "python3-dev`, or run scripts/setup-env.sh")
    return cmake, cxx


def export_library(cache_dir=None, echo=None):
    """Path of the fixed ``libpythonfmu-export.so``, compiled on first use.

    Parameters
    ----------
    cache_dir : path, optional
        Where compiled libraries are kept, one subfolder per digest of the
        sources and the Python version (default: ``build/pythonfmu-export`` of
        the checkout, else ``~/.cache/formation-fmu/pythonfmu-export``).
    echo : callable, optional
        Called with one line when the library is compiled.

    Raises
    ------
    BuildError
        cmake, the compiler or the Python headers are missing, or compiling
        failed (the end of the compiler's output is in the message).
    """
    src = source_dir()
    cache = Path(cache_dir) if cache_dir is not None else _default_cache(src)
    target = cache / _digest(src) / LIBRARY_NAME
    if target.is_file():
        return target
    cmake, cxx = _tools()
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="cmake_", dir=target.parent) as work:
        # this interpreter's own headers, not what FindPython finds (the first
        # python3.X-config on PATH: another Python's, when no venv is activated)
        steps = [[cmake, "-S", str(src), "-B", work, "-DCMAKE_BUILD_TYPE=Release",
                  f"-DCMAKE_CXX_COMPILER={cxx}",
                  f"-DPYTHONFMU_PYTHON_INCLUDE_DIR={sysconfig.get_paths()['include']}",
                  f"-DFMI2_HEADERS={fmi2_headers()}"],
                 [cmake, "--build", work, "--parallel", "2"]]
        for cmd in steps:
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-25:])
                raise BuildError(f"compiling the FMUs' wrapper library failed ({' '.join(cmd)}):\n"
                             f"{tail}")
        built = Path(work) / "binaries" / "linux64" / LIBRARY_NAME
        if not built.is_file():
            raise BuildError(f"cmake reported success but wrote no {built}")
        os.replace(built, target)          # atomic: a concurrent build sees all or nothing
    if echo:
        echo(f"compiled {target}")
    return target


def fix_fmu(path, library=None):
    """Replace the linux64 binary of the pythonfmu FMU at *path* with the fixed library.

    Parameters
    ----------
    path : path
        An .fmu made by pythonfmu 0.7.0 (rewritten in place).
    library : path, optional
        The library to put in (default: :func:`export_library`).

    Raises
    ------
    BuildError
        The FMU has no ``binaries/linux64/*.so``.
    """
    path = Path(path)
    data = Path(library or export_library()).read_bytes()
    tmp = path.with_name(path.name + ".tmp")
    replaced = 0
    try:
        with zipfile.ZipFile(path) as zin, \
                zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                content = zin.read(item.filename)
                if item.filename.startswith("binaries/linux64/") and item.filename.endswith(".so"):
                    content, replaced = data, replaced + 1
                zout.writestr(item, content)
        if not replaced:
            raise BuildError(f"{path}: no binaries/linux64/*.so to replace (not a pythonfmu FMU?)")
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)       # also after Ctrl-C: no half-written file left
    return path
