"""Run an .ssp in OMSimulator (OpenModelica), through its Python API or its command line.

OMSimulator is built from source by ``scripts/build-hosts.sh`` (commit acb56d9d,
docs/importing.md); :mod:`formation_fmu.external.hosts` says where.  It reads the SSD
itself: components, connections, the .ssv ParameterBindings (with unit checks).  The
adapter passes the stop time (and, to the Python API, the step) and reads OMSimulator's
result file back: a MAT v4 file, every value a double (its CSV writer keeps about 12
significant digits).

What OMSimulator does, measured and read in its sources (SystemWC.cpp, OMSimulator.cpp):

* the master is its fixed-step weakly-coupled one (``oms-ma``): the inputs see the
  initial outputs before the first step, then Jacobi coupling;
* time: its clock adds the step to itself, so after 20,000 steps of 1 ms it reads
  20 s to 3.4e-12 (as ecos's), and the FMUs see these times.  It steps while the clock
  is below the stop time and cuts the last step at the stop time: given the nominal
  stop time it takes one more step of the remainder when its clock falls short
  (1.1e-13 s after 2,000 steps of 1 ms) and shortens the last one when the clock
  overshoots.  The adapter passes the time its clock reads after the n steps asked for
  (:func:`clock_after`), so that every step is one of h;
* the result file holds one row at the start time and then two rows per
  communication point, the outputs equal in both; the adapter keeps the last;
* the command-line program (a C++ host: libpython preloaded for the Python FMUs,
  :func:`formation_fmu.external.ecos.host_environment`) sets the start and stop time
  from its own options (default 0 and 1 s: DefaultExperiment is ignored) and takes the
  step from the SSD's ``org.openmodelica`` annotation only (``--stepSize`` is not
  applied to an .ssp); without that annotation it aborts ("[NewSystem] internal error",
  signal 6).  The SSD writer adds the annotation (:mod:`formation_fmu.ssp.writer`).
"""
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .common import (ExternalToolError, experiment, module_main, program_failure, result_array,
                     select, summary)
from .hosts import omsimulator_prefix


def read_result(path, pairs):
    """Read OMSimulator's MAT v4 result file into the runner's layout.

    Signals are named ``[model.]system.component.variable``; each pair
    ``(component, variable)`` must match the end of exactly one name.  Of the two rows
    OMSimulator writes at each communication point, the last is kept.
    """
    from scipy.io import loadmat
    m = loadmat(str(path), chars_as_strings=False)
    if "".join(m["Aclass"][3]).strip() != "binTrans":
        raise ExternalToolError(f"{path}: not the transposed MAT v4 layout OMSimulator writes")
    names = ["".join(col).rstrip("\x00 ") for col in m["name"].T]    # one name per column
    info, data = m["dataInfo"], {1: m["data_1"], 2: m["data_2"]}

    def signal(j, n):
        which, index = int(info[0, j]), int(info[1, j])
        rows = data[2 if which == 0 else which]
        values = rows[abs(index) - 1] * (1.0 if index > 0 else -1.0)
        return np.broadcast_to(values, (n,)) if which == 1 else values   # 1: constants

    time = signal(0, None)
    last = np.r_[np.nonzero(np.diff(time))[0], len(time) - 1]   # last row of each time point
    columns = []
    for comp, var in pairs:
        found = [j for j, n in enumerate(names) if n.endswith(f".{comp}.{var}")]
        if len(found) != 1:
            raise ExternalToolError(f"{path}: {len(found)} signals named *.{comp}.{var} "
                                    "in OMSimulator's result file")
        columns.append(signal(found[0], len(time))[last])
    return result_array(time[last], pairs, np.column_stack(columns) if columns else
                        np.empty((len(last), 0)))


def clock_after(start, step, n):
    """What OMSimulator's clock reads after *n* steps of *step* from *start* (``t += h``)."""
    t = start
    for _ in range(n):
        t += step
    return t


def _rows(ssp, result, pairs, n):
    """The result file's rows, checked to be the n + 1 communication points asked for."""
    res = read_result(result, pairs)
    if len(res) != n + 1:
        raise ExternalToolError(f"{ssp}: OMSimulator recorded {len(res)} rows, expected "
                                f"{n + 1}: it stepped with another step than the SSD's")
    return res


def _library_path():
    return str(omsimulator_prefix() / "lib" / "x86_64-linux-gnu")


def simulate(ssp, stop_time=None, step_size=None, variables=None):
    """Run *ssp* with OMSimulator's Python API, in this process.

    ``SSP(path).instantiate()``, ``setFixedStepSize``, ``setStopTime``, ``initialize``,
    ``simulate``: the parameters are those OMSimulator takes from the SSP.  The API
    keeps one model per process (it is always named "model") and writes temporary
    folders into ``tempfile``'s folder, which is pointed at a folder removed afterwards.

    Parameters
    ----------
    ssp : path
        An .ssp archive.
    stop_time, step_size : float, optional
        [s]; default: the SSD's DefaultExperiment stopTime and step-size annotation.
    variables : list of str, optional
        ``component.variable`` names; default: every output connector.

    Returns
    -------
    numpy.ndarray
        Structured array: ``time`` [s] (OMSimulator's clock) and one float64 field per
        ``component.variable``; row 0 holds the initial outputs.
    """
    s = summary(ssp)
    start, stop, step, n = experiment(s, stop_time, step_size)
    pairs = select(s, variables)
    lib = _library_path()
    if lib not in sys.path:
        sys.path.insert(0, lib)
    try:
        from OMSimulator import SSP
    except ImportError as exc:
        raise ExternalToolError(f"OMSimulator's Python API in {lib} does not import: {exc}") from None
    saved = tempfile.tempdir
    with tempfile.TemporaryDirectory(prefix="formation_oms_") as tmp:
        tempfile.tempdir = tmp
        try:
            model = SSP(str(Path(ssp).resolve()), temp_dir=tmp).instantiate()
            result = Path(tmp) / "result.mat"
            try:
                model.setResultFile(str(result))
                model.setFixedStepSize(step)
                model.setStartTime(start)
                model.setStopTime(clock_after(start, step, n))
                model.initialize()
                model.simulate()
                model.terminate()
            finally:
                model.delete()
        except RuntimeError as exc:        # the API's way of reporting a failed status
            raise ExternalToolError(f"{ssp}: OMSimulator: {exc}") from None
        finally:
            tempfile.tempdir = saved
        return _rows(ssp, result, pairs, n)


def simulate_cli(ssp, stop_time=None, variables=None, env=None, timeout=None):
    """Run *ssp* with OMSimulator's command-line program, the file as it is.

    ``OMSimulator --startTime=S --stopTime=T --resultFile=R.mat SSP`` in a temporary
    working folder; the step is the SSD's (its ``org.openmodelica`` annotation).

    Parameters
    ----------
    ssp, stop_time, variables
        As for :func:`simulate`.
    env : dict, optional
        Environment of the process (default :func:`formation_fmu.external.ecos.host_environment`:
        libpython preloaded, which the Python FMUs need; the native FMUs need nothing).
    timeout : float, optional
        [s] of wall time.
    """
    from .ecos import host_environment
    s = summary(ssp)
    start, stop, step, n = experiment(s, stop_time, None)
    pairs = select(s, variables)
    program = omsimulator_prefix() / "bin" / "OMSimulator"
    with tempfile.TemporaryDirectory(prefix="formation_oms_") as tmp:
        result = Path(tmp) / "result.mat"
        cmd = [str(program), f"--startTime={start!r}",
               f"--stopTime={clock_after(start, step, n)!r}", f"--resultFile={result}",
               f"--tempDir={tmp}", f"--workingDir={tmp}", str(Path(ssp).resolve())]
        proc = subprocess.run(cmd, cwd=tmp, env=host_environment() if env is None else env,
                              capture_output=True, text=True, timeout=timeout)
        out = proc.stdout + proc.stderr
        if proc.returncode != 0 or "error:" in out or not result.is_file():
            raise program_failure(f"{ssp}: OMSimulator's command-line program", proc)
        return _rows(ssp, result, pairs, n)


def main(argv=None):
    """``python -m formation_fmu.external.omsimulator SSP --out result.npy [--cli]``."""
    def run(ssp, cli=False, step_size=None, **kw):
        if cli:
            if step_size is not None:
                raise ExternalToolError("OMSimulator's command line takes the step from the "
                                        "SSD's org.openmodelica annotation only")
            return simulate_cli(ssp, **kw)
        return simulate(ssp, step_size=step_size, **kw)
    return module_main("omsimulator", run, argv, extra={
        "--cli": dict(action="store_true", help="use OMSimulator's command-line program")})


if __name__ == "__main__":
    raise SystemExit(main())
