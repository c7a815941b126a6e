"""The FMUs' wrapper library compiles from a virtual environment that is not activated.

``.venv/bin/formation build`` run from a shell without ``activate`` (as pipx and
scripts run it) has the venv's ``bin`` off PATH; cmake's FindPython then took
the first ``python3.X-config`` on PATH (a pyenv shim of another version, which
fails) and found no headers, or found another Python's headers.  The build now
hands cmake the interpreter's own sysconfig include folder.  The test puts a
``python3.X-config`` of every version, each failing like an unset pyenv shim,
at the front of PATH and compiles with each cmake found on PATH (cmake 3.25,
Debian's, searched PATH before the fix; pip's 4.x looks beside the interpreter
first).
"""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent        # not resolved: the venv's bin, not the base Python's

FAKE_CONFIG = """#!/bin/sh
echo "pyenv: $(basename "$0"): command not found" >&2
exit 127
"""


def _unactivated_path():
    """PATH as a shell without the venv activated has it: the venv's bin taken out."""
    return [d for d in os.environ.get("PATH", "").split(os.pathsep)
            if d and Path(d).resolve() != VENV_BIN.resolve()]


def _cmakes():
    """Each distinct cmake on the unactivated PATH: (version line, path)."""
    found = {}
    for d in _unactivated_path():
        exe = Path(d) / "cmake"
        if not (exe.is_file() and os.access(exe, os.X_OK)):
            continue
        proc = subprocess.run([str(exe), "--version"], capture_output=True, text=True)
        if proc.returncode == 0 and proc.stdout:
            found.setdefault(proc.stdout.splitlines()[0], exe)
    return sorted(found.items())


CMAKES = _cmakes()


@pytest.mark.slow
@pytest.mark.skipif(not CMAKES, reason="no cmake on PATH outside the venv")
@pytest.mark.parametrize("version,cmake", CMAKES, ids=[v for v, _ in CMAKES])
def test_wrapper_compiles_from_unactivated_venv_with_foreign_config_first(version, cmake,
                                                                          tmp_path):
    fake = tmp_path / "fake-bin"
    fake.mkdir()
    for minor in range(0, 21):
        for name in (f"python3.{minor}-config", f"x86_64-linux-gnu-python3.{minor}-config"):
            (fake / name).write_text(FAKE_CONFIG)
            (fake / name).chmod(0o755)
    for name in ("python3-config", "python-config"):
        (fake / name).write_text(FAKE_CONFIG)
        (fake / name).chmod(0o755)
    chosen = tmp_path / "cmake-bin"                 # this cmake first, whatever else PATH holds
    chosen.mkdir()
    (chosen / "cmake").symlink_to(cmake)
    env = {k: v for k, v in os.environ.items()
           if k not in ("VIRTUAL_ENV", "PYTHONHOME", "CMAKE_PREFIX_PATH") and
           not k.startswith("Python3_")}
    env["PATH"] = os.pathsep.join([str(fake), str(chosen)] + _unactivated_path())
    cache = tmp_path / "cache"
    code = ("import sys; from formation_fmu.build.wrapper import export_library; "
            "print(export_library(cache_dir=sys.argv[1]))")
    proc = subprocess.run([sys.executable, "-c", code, str(cache)], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lib = Path(proc.stdout.strip().splitlines()[-1])
    assert lib.is_file() and lib.parent.parent == cache
    # built for this Python: the library's undefined Py* symbols, no libpython needed
    nm = shutil.which("nm")
    if nm:
        syms = subprocess.run([nm, "-D", "--undefined-only", str(lib)], capture_output=True,
                              text=True).stdout
        assert "PyObject_CallMethod" in syms
