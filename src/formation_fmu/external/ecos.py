"""Run an .ssp in ecos (ecospy), from Python or with ecos's command-line program.

ecos reads the SSD itself: components, connections and the component
ParameterBindings.  It applies a parameter set only when initialization names
it (``sim.init(parameter_set=NAME)``, ``--parameterSet NAME``), NAME being the
``ssv:ParameterSet/@name`` of the bound .ssv files; an unknown name is ignored
silently.  This adapter reads the name from the SSP (:func:`common.summary`)
and passes it, with the step and the stop time; nothing else.

What ecos does, measured and read in its sources (simulation.cpp):

* initialization: enterInitializationMode, the parameter set, rounds of
  get/set with transfers, exitInitializationMode, then outputs read and
  transferred to the inputs once more: the inputs see the initial outputs
  before the first step;
* stepping: Jacobi (the FMUs stepped in parallel threads), then a transfer;
* time: ``t += h`` in floating point, so after 1000 steps of 1 ms the clock
  reads 1.0000000000000007 s and the FMUs see the accumulated times;
  ``step_until(T)`` can stop one step short or long, so this adapter counts
  steps instead.
* a Python exception escaping an FMU callback crashes the process (run it
  with :func:`formation_fmu.external.run_isolated`).

The command-line program (``ecospy/binaries/ecos``, a C++ host without an
embedded Python) loads the FMUs' Python runtime only if the libpython shared
library is preloaded (:func:`host_environment`).  Its CSV prints values with
six decimals, so its results are good to 5e-7 only.
"""
import ctypes.util
import os
import shutil
import stat
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

import numpy as np

from .common import (ExternalToolError, experiment, module_main, program_failure, result_array,
                     select, summary)


def _parameter_set(s, parameter_set):
    return s.parameter_set_name() if parameter_set is None else parameter_set


def simulate(ssp, stop_time=None, step_size=None, variables=None, parameter_set=None):
    """Run *ssp* in ecos with the parameter set ecos takes from the SSP.

    Parameters
    ----------
    ssp : path
        An .ssp archive (or a folder with SystemStructure.ssd).
    stop_time : float, optional
        [s]; default: the SSD's DefaultExperiment stopTime (ecos ignores it).
    step_size : float, optional
        Communication step [s]; default: the SSD's step-size annotation.
    variables : list of str, optional
        ``component.variable`` names; default: every output connector.
    parameter_set : str, optional
        Name of the parameter set; default: the one name the bindings use.

    Returns
    -------
    numpy.ndarray
        Structured array: ``time`` [s] (ecos's accumulated clock) and one
        float64 field per ``component.variable``; row 0 holds the initial outputs.
    """
    from ecospy import EcosSimulation

    s = summary(ssp)
    start, stop, step, n = experiment(s, stop_time, step_size)
    pairs = select(s, variables)
    name = _parameter_set(s, parameter_set)
    try:
        sim = EcosSimulation(step_size=step, ssp_path=str(ssp))
    except Exception as exc:            # ecospy raises bare Exception with ecos's message
        raise ExternalToolError(f"{ssp}: ecos could not load the SSP: {exc}") from None
    try:
        if not sim.init(start_time=start, parameter_set=name):
            raise ExternalToolError(f"{ssp}: ecos failed to initialize (see its log)")
        ids = [f"{c}::{v}" for c, v in pairs]
        get = sim.get_real
        try:
            get(ids[0])
        except Exception as exc:
            raise ExternalToolError(f"{ssp}: {exc}") from None
        cols = np.empty((n + 1, len(ids)))
        times = np.empty(n + 1)
        times[0] = sim.get_time()
        cols[0] = [get(i) for i in ids]
        for k in range(1, n + 1):
            times[k] = sim.step(1)
            cols[k] = [get(i) for i in ids]
        sim.terminate()
    finally:
        sim.free()
    return result_array(times, pairs, cols)


# -- the command-line program -----------------------------------------------------
def cli_program(cache_dir=None):
    """Path of an executable copy of ecos's command-line program.

    The ecospy wheel ships ``ecospy/binaries/ecos`` without the execute bit;
    it is copied once to *cache_dir* (default: a folder under the system's
    temporary directory) and made executable.
    """
    import ecospy
    src = Path(ecospy.__file__).parent / "binaries" / "ecos"
    if not src.is_file():
        raise ExternalToolError(f"{src}: ecos's command-line program is not in the ecospy wheel")
    cache = Path(cache_dir or Path(tempfile.gettempdir()) / f"formation_fmu_ecos_{os.getuid()}")
    cache.mkdir(parents=True, exist_ok=True)
    dst = cache / "ecos"
    if not dst.is_file() or dst.stat().st_size != src.stat().st_size:
        tmp = cache / f"ecos.{os.getpid()}"
        shutil.copyfile(src, tmp)
        tmp.chmod(tmp.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        tmp.replace(dst)
    return dst


def libpython():
    """The libpython shared library an embedded FMU runtime needs, and its PYTHONHOME.

    First the library of the running interpreter (``sysconfig`` LIBDIR and
    LDLIBRARY, when Python was built with ``--enable-shared``), with
    PYTHONHOME = ``sys.base_prefix``; else the system's ``libpythonX.Y``
    (Debian's ``libpython3.11`` package), which finds its own standard library.

    Returns
    -------
    (Path, str or None)
    """
    ver = f"{sys.version_info.major}.{sys.version_info.minor}"
    libdir, ldlib = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LDLIBRARY")
    if sysconfig.get_config_var("Py_ENABLE_SHARED") and libdir and ldlib:
        p = Path(libdir) / ldlib
        if p.is_file():
            return p, sys.base_prefix
    found = ctypes.util.find_library(f"python{ver}")
    if found:
        for d in ("/lib/x86_64-linux-gnu", "/usr/lib/x86_64-linux-gnu", "/usr/lib", "/lib"):
            if (Path(d) / found).is_file():
                return Path(d) / found, None
    raise ExternalToolError(
        f"no libpython{ver} shared library: this Python ({sys.executable}) was not built "
        f"with --enable-shared and the system has none (Debian: apt-get install libpython{ver})")


def host_environment(base=None):
    """Environment for a non-Python host process that loads our FMUs.

    ``LD_PRELOAD`` names libpython (:func:`libpython`), ``PYTHONHOME`` its
    prefix when needed; PYTHONPATH is dropped, since the FMUs need only the
    standard library and the modules bundled in their resources.
    """
    lib, home = libpython()
    env = dict(os.environ if base is None else base)
    env.pop("PYTHONPATH", None)
    env.pop("PYTHONHOME", None)
    env["LD_PRELOAD"] = str(lib)
    if home:
        env["PYTHONHOME"] = home
    return env


def _csv_config(pairs, path):
    comps = {}
    for c, v in pairs:
        comps.setdefault(c, []).append(v)
    body = "".join(f'<ecos:component name="{c}">'
                   + "".join(f'<ecos:variable name="{v}"/>' for v in vs) + "</ecos:component>"
                   for c, vs in comps.items())
    path.write_text('<?xml version="1.0" encoding="UTF-8"?>\n'
                    '<ecos:CsvConfig xmlns:ecos="http://github.com/Ecos-platform/ecos">'
                    f"<ecos:components>{body}</ecos:components></ecos:CsvConfig>\n")


def read_cli_csv(path, pairs=None):
    """Read the CSV of ecos's command-line program into the runner's layout.

    Columns ``iterations, time, inst::var[REAL], ...`` become fields ``time``
    and ``inst.var`` (all of them, or *pairs* in that order).
    """
    with open(path) as f:
        header = [h.strip() for h in f.readline().split(",")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    cols = {}
    for i, h in enumerate(header[2:], start=2):
        if h.endswith("[REAL]"):
            c, _, v = h[:-len("[REAL]")].partition("::")
            cols[c, v] = data[:, i]
    if pairs is None:
        pairs = list(cols)
    missing = [f"{c}.{v}" for c, v in pairs if (c, v) not in cols]
    if missing:
        raise ExternalToolError(f"{path}: ecos wrote no column for {', '.join(missing)}")
    return result_array(data[:, 1], pairs, np.column_stack([cols[p] for p in pairs]))


def simulate_cli(ssp, stop_time=None, step_size=None, variables=None, parameter_set=None,
                 workdir=None, env=None, timeout=None):
    """Run *ssp* with ecos's command-line program (a C++ host process).

    Parameters
    ----------
    ssp, stop_time, step_size, variables, parameter_set
        As for :func:`simulate`.
    workdir : path, optional
        Where ecos writes ``<ssp stem>.csv`` (default: a temporary folder).
    env : dict, optional
        Environment of the process (default :func:`host_environment`).
    timeout : float, optional
        [s] of wall time.

    Returns
    -------
    numpy.ndarray
        As :func:`simulate`; values carry the six decimals of ecos's CSV.
    """
    s = summary(ssp)
    start, stop, step, n = experiment(s, stop_time, step_size)
    pairs = select(s, variables)
    name = _parameter_set(s, parameter_set)
    ssp = Path(ssp).resolve()
    with tempfile.TemporaryDirectory(prefix="formation_ecos_") as tmp:
        wd = Path(workdir or tmp)
        wd.mkdir(parents=True, exist_ok=True)
        cfg = Path(tmp) / "csv.xml"
        _csv_config(pairs, cfg)
        # half a step past the last one: ecos steps while t + h < stop (float clock)
        cmd = [str(cli_program()), "simulate", "--path", str(ssp), "--startTime", repr(start),
               "--stopTime", repr(start + (n + 0.5) * step), "--stepSize", repr(step),
               "--csvConfig", str(cfg), "-l", "warn"]
        if name:
            cmd += ["--parameterSet", name]
        proc = subprocess.run(cmd, cwd=wd, env=host_environment() if env is None else env,
                              capture_output=True, text=True, timeout=timeout)
        if proc.returncode != 0:
            raise program_failure(f"{ssp}: ecos's command-line program", proc)
        csv = wd / f"{ssp.stem}.csv"
        if not csv.is_file():
            raise ExternalToolError(f"{ssp}: ecos wrote no {csv.name} in {wd}")
        return read_cli_csv(csv, pairs)


def main(argv=None):
    """``python -m formation_fmu.external.ecos SSP --out result.npy [--cli]``."""
    def run(ssp, cli=False, parameter_set=None, **kw):
        return (simulate_cli if cli else simulate)(ssp, parameter_set=parameter_set, **kw)
    return module_main("ecos", run, argv, extra={
        "--cli": dict(action="store_true", help="use ecos's command-line program"),
        "--parameter-set": dict(help="parameter set name (default: the SSP's)")})


if __name__ == "__main__":
    raise SystemExit(main())
