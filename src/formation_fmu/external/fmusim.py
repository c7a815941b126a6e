"""Run one FMU in fmusim, the Modelica Association's reference host (Reference-FMUs).

fmusim was removed from modelica/Reference-FMUs at 7b3fc08; ``scripts/build-hosts.sh``
builds it from the parent commit c8d4e6d against Debian's SUNDIALS and minizip
(docs/importing.md); :mod:`formation_fmu.external.hosts` says where.  It is a C host:
the Python FMUs need libpython preloaded (:func:`formation_fmu.external.ecos.host_environment`),
the native ones nothing.

Co-simulation as fmusim does it (FMI2CSSimulation.c): at each communication point
t_k = start + k h (not an accumulated clock) the inputs of the input file are set, then
``fmi2DoStep(t_k, t_(k+1) - t_k)``; the outputs are recorded after initialization (row 0)
and after each step.  Its CSV prints values
with 16 significant digits (``%.16g``), so a value read back is good to 1e-16 relative,
not bit for bit.
"""
import subprocess
import tempfile
from pathlib import Path

from .common import ExternalToolError, program_failure
from .hosts import fmusim_program


def simulate_fmu(fmu, stop_time, output_interval, input_file=None, start_values=(),
                 env=None, timeout=None):
    """Run *fmu* (co-simulation) in fmusim and return its rows.

    Parameters
    ----------
    fmu : path
    stop_time, output_interval : float
        [s]; the communication step is the output interval.
    input_file : path, optional
        CSV: a ``time`` column and one column per input (fmpy's format).
    start_values : iterable of (name, value)
        ``--start-value name value`` for each.
    env : dict, optional
        Environment of the process (default :func:`formation_fmu.external.ecos.host_environment`).
    timeout : float, optional
        [s] of wall time.

    Returns
    -------
    numpy.ndarray
        Structured array: ``time`` and one field per variable fmusim records.
    """
    from fmpy import read_csv

    from .ecos import host_environment
    with tempfile.TemporaryDirectory(prefix="formation_fmusim_") as tmp:
        out = Path(tmp) / "out.csv"
        cmd = [str(fmusim_program()), "--interface-type", "cs", "--stop-time", repr(stop_time),
               "--output-interval", repr(output_interval), "--output-file", str(out)]
        if input_file is not None:
            cmd += ["--input-file", str(input_file)]
        for name, value in start_values:
            cmd += ["--start-value", str(name), str(value)]
        cmd.append(str(fmu))
        proc = subprocess.run(cmd, cwd=tmp, env=host_environment() if env is None else env,
                              capture_output=True, text=True, timeout=timeout)
        if proc.returncode != 0 or not out.is_file():
            raise program_failure(f"{fmu}: fmusim", proc)
        try:
            return read_csv(str(out))
        except Exception as exc:          # fmpy's reader raises whatever numpy raises
            raise ExternalToolError(f"{fmu}: fmusim wrote an unreadable {out.name}: {exc}") from None
