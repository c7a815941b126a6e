"""Adapters that run an .ssp in co-simulation tools this project did not write.

Each adapter hands the tool the .ssp, the communication step and the stop
time only; the tool reads components, connections and parameter values from
the SSP itself.  Results come back in the runner's layout
(:func:`formation_fmu.simulate`): a numpy structured array with a ``time``
field and one ``component.variable`` field per output.

Modules
-------
libcosim
    libcosim (Open Simulation Platform) through libcosimpy.
ecos
    ecos through ecospy, and ecos's command-line program (a non-Python host).
fmpy_ssp
    fmpy's own minimal SSP master, the parameters passed by hand.
omsimulator
    OMSimulator (OpenModelica) through its Python API and its command-line program,
    built from source by ``scripts/build-hosts.sh`` (:mod:`.hosts` says where).
fmusim
    One FMU in Reference-FMUs' fmusim, built by the same script.

:func:`run_isolated` runs an adapter in a child process, so that a tool that
crashes (ecos segfaults on a Python exception inside an FMU) fails the call
with :class:`ExternalToolError` instead of killing the caller.
"""
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .common import ExternalToolError, SspSummary, differences, summary

__all__ = ["ExternalToolError", "SspSummary", "differences", "run_isolated", "summary", "TOOLS"]

#: Adapter modules :func:`run_isolated` knows; "ecos-cli" and "omsimulator-cli" are the
#: tools' command-line programs, "fmpy-ssp" fmpy's own SSP master
#: (:mod:`formation_fmu.external.fmpy_ssp`).
TOOLS = ("libcosim", "ecos", "ecos-cli", "fmpy-ssp", "omsimulator", "omsimulator-cli")


def run_isolated(tool, ssp, stop_time=None, step_size=None, variables=None, timeout=None):
    """Run an adapter in a child Python process and return its result array.

    Parameters
    ----------
    tool : {"libcosim", "ecos", "ecos-cli", "fmpy-ssp", "omsimulator", "omsimulator-cli"}
    ssp : path
    stop_time, step_size : float, optional
        As for the adapters' ``simulate``.
    variables : list of str, optional
        ``component.variable`` names (default: every output).
    timeout : float, optional
        [s] of wall time for the child.

    Raises
    ------
    ExternalToolError
        The child failed or crashed; the message holds its exit status and the
        end of its output.
    """
    if tool not in TOOLS:
        raise ExternalToolError(f"unknown tool {tool!r}; known: {', '.join(TOOLS)}")
    cli = tool.endswith("-cli")
    module = tool.removesuffix("-cli").replace("-", "_")
    with tempfile.TemporaryDirectory(prefix=f"formation_{module}_") as tmp:
        out = Path(tmp) / "result.npy"
        cmd = [sys.executable, "-m", f"formation_fmu.external.{module}", str(ssp), "--out", str(out)]
        if cli:
            cmd.append("--cli")
        if stop_time is not None:
            cmd += ["--stop-time", repr(float(stop_time))]
        if step_size is not None:
            cmd += ["--step-size", repr(float(step_size))]
        if variables:
            cmd += ["--variables", *variables]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
        if proc.returncode != 0 or not out.is_file():
            rc = proc.returncode
            how = f"was killed by signal {-rc}" if rc < 0 else f"exited with {rc}"
            tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-15:])
            raise ExternalToolError(f"{tool} running {ssp} {how}:\n{tail}")
        return np.load(out)
