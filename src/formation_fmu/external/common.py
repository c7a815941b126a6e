"""What the external-tool adapters share: a summary of the .ssp, result arrays, errors.

The adapters tell each tool only the communication step and the stop time; the
tool reads the components, connections and parameter values from the .ssp
itself.  :func:`summary` reads just enough of the SSD to know which variables
to record (every output connector) and which parameter set to name.
"""
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

import numpy as np
from defusedxml import ElementTree as ET

from .. import zipsafe
from ..errors import FormationError
from ..ssp.safexml import MAX_XML_BYTES

SSD = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
SSV = "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}"
FFMU = "{urn:formation-fmu:ssp}"
SSD_NAME = "SystemStructure.ssd"


class ExternalToolError(FormationError, RuntimeError):
    """An external tool failed, crashed or was given something it cannot run.

    The message names the tool, the file and what went wrong.
    """


@dataclass
class SspSummary:
    """The parts of an .ssp the adapters need.

    Attributes
    ----------
    path : Path
        The .ssp archive or the folder holding ``SystemStructure.ssd``.
    outputs : dict
        Component name -> list of its output connector names, in SSD order.
    start_time, stop_time, step_size : float or None
        ``DefaultExperiment`` start and stop time and the project's step-size
        annotation (``ffmu:Experiment/@stepSize``) or the OSP
        ``FixedStepAlgorithm/@baseStepSize``.
    parameter_sets : dict
        Component name -> names (``ssv:ParameterSet/@name``) of the parameter
        sets bound to it.
    """
    path: Path
    outputs: Dict[str, List[str]] = field(default_factory=dict)
    start_time: float = 0.0
    stop_time: Optional[float] = None
    step_size: Optional[float] = None
    parameter_sets: Dict[str, List[str]] = field(default_factory=dict)

    def variables(self):
        """Every output as ``(component, variable)``, in SSD order."""
        return [(c, v) for c, names in self.outputs.items() for v in names]

    def parameter_set_name(self):
        """The one parameter set name used by every binding, or None if there is none.

        Raises
        ------
        ExternalToolError
            If the bindings use more than one name (the caller must choose).
        """
        names = sorted({n for sets in self.parameter_sets.values() for n in sets})
        if len(names) > 1:
            raise ExternalToolError(f"{self.path}: the parameter bindings name several "
                                    f"parameter sets {names}; choose one with parameter_set=")
        return names[0] if names else None


def _reader(path):
    """A function ``read(name) -> bytes`` for a file inside the .ssp archive or folder.

    The tools extract an archive themselves, without bounds: it is checked here
    first, with every FMU inside it (:mod:`formation_fmu.zipsafe`, one budget).
    A name (a binding's ``source``) may not leave the folder.
    """
    path = Path(path)
    if path.is_dir():
        root = path.resolve()

        def read_file(name):
            p = (path / name).resolve()
            if root not in p.parents:
                raise ExternalToolError(f"{path}: {name!r} points outside the folder")
            return p.read_bytes()
        return read_file
    if not path.is_file():
        raise ExternalToolError(f"{path}: no such .ssp file or folder")
    if not zipfile.is_zipfile(path):
        raise ExternalToolError(f"{path}: not an .ssp archive (not a zip file)")
    _check_archive(path)

    def read(name):
        with zipfile.ZipFile(path) as z:
            info = z.getinfo(name)
            if info.file_size > MAX_XML_BYTES:
                raise ExternalToolError(f"{zipsafe.member(path, name)}: {info.file_size} bytes "
                                        f"(more than {MAX_XML_BYTES})")
            return z.read(info)
    return read


def _check_archive(path):
    """ExternalToolError unless the .ssp and each FMU in it pass :func:`zipsafe.check`."""
    budget = zipsafe.Budget()
    try:
        with zipsafe.open_zip(path) as z:
            zipsafe.check(z, str(path), budget)
            for info in z.infolist():
                if not info.filename.lower().endswith(".fmu"):
                    continue
                inner = zipsafe.member(path, info.filename)
                with z.open(info) as f:
                    try:
                        fmu = zipfile.ZipFile(f)
                    except zipsafe.CORRUPT as exc:
                        raise zipsafe.ArchiveError(f"not a zip archive ({exc})", inner) from None
                    with fmu:
                        zipsafe.check(fmu, inner, budget)
    except zipsafe.ArchiveError as exc:
        raise ExternalToolError(f"{exc} (not handed to the tool)") from None


def summary(path):
    """Read the outputs, the experiment and the parameter-set names of an .ssp.

    Parameters
    ----------
    path : path
        An .ssp archive or a folder holding ``SystemStructure.ssd``.

    Returns
    -------
    SspSummary
    """
    read = _reader(path)
    try:
        root = ET.fromstring(read(SSD_NAME))
    except (KeyError, FileNotFoundError):
        raise ExternalToolError(f"{path}: no {SSD_NAME} inside") from None
    except ET.ParseError as exc:
        raise ExternalToolError(f"{path}: {SSD_NAME} is not well-formed XML: {exc}") from None
    s = SspSummary(Path(path))
    for comp in root.iter(SSD + "Component"):
        name = comp.get("name")
        s.outputs[name] = [c.get("name") for c in comp.iter(SSD + "Connector")
                           if c.get("kind") == "output"]
        sets = []
        for b in comp.iter(SSD + "ParameterBinding"):
            inline = b.find(f"{SSD}ParameterValues/{SSV}ParameterSet")
            if inline is None and b.get("source"):
                try:
                    inline = ET.fromstring(read(b.get("source")))
                except (KeyError, FileNotFoundError):
                    raise ExternalToolError(f"{path}: component {name!r} binds "
                                            f"{b.get('source')!r}, which is not in the SSP") from None
            if inline is not None and inline.get("name"):
                sets.append(inline.get("name"))
        s.parameter_sets[name] = sets
    ex = root.find(SSD + "DefaultExperiment")
    if ex is not None:
        s.start_time = float(ex.get("startTime", 0.0))
        s.stop_time = float(ex.get("stopTime")) if ex.get("stopTime") else None
        for el in ex.iter():
            if el.tag == FFMU + "Experiment" and el.get("stepSize"):
                s.step_size = float(el.get("stepSize"))
            elif el.tag.endswith("FixedStepAlgorithm") and el.get("baseStepSize") and s.step_size is None:
                s.step_size = float(el.get("baseStepSize"))
    return s


def experiment(s, stop_time, step_size):
    """Resolve stop time, step size and number of steps from arguments and the SSP.

    Returns
    -------
    (start_time, stop_time, step_size, n_steps)
    """
    stop = s.stop_time if stop_time is None else float(stop_time)
    step = s.step_size if step_size is None else float(step_size)
    if stop is None:
        raise ExternalToolError(f"{s.path}: no DefaultExperiment stopTime; pass stop_time")
    if step is None or not step > 0.0:
        raise ExternalToolError(f"{s.path}: no positive step size (got {step!r}); pass step_size")
    n = int(round((stop - s.start_time) / step))
    if n < 1 or abs(s.start_time + n * step - stop) > 1e-9 * max(1.0, abs(stop)):
        raise ExternalToolError(f"{s.path}: stop time {stop!r} s is not start time "
                                f"{s.start_time!r} s plus a whole number of steps of {step!r} s")
    return s.start_time, stop, step, n


def select(s, variables):
    """The ``(component, variable)`` pairs to record: *variables* or every output."""
    if variables is None:
        return s.variables()
    pairs = []
    for v in variables:
        comp, dot, name = v.partition(".")
        if not dot or comp not in s.outputs:
            raise ExternalToolError(f"{s.path}: variable {v!r} is not 'component.variable' "
                                    f"with a component of the SSP ({', '.join(s.outputs)})")
        pairs.append((comp, name))
    return pairs


def result_array(time, pairs, columns):
    """The runner's result layout: fields ``time`` and ``component.variable`` (float64).

    Parameters
    ----------
    time : array_like, shape (n,)
    pairs : list of (component, variable)
    columns : array_like, shape (n, len(pairs))
    """
    time = np.asarray(time, dtype=float)
    columns = np.asarray(columns, dtype=float).reshape(len(time), len(pairs))
    out = np.empty(len(time), dtype=[("time", "f8")] + [(f"{c}.{v}", "f8") for c, v in pairs])
    out["time"] = time
    for i, (c, v) in enumerate(pairs):
        out[f"{c}.{v}"] = columns[:, i]
    return out


def module_main(tool, simulate, argv=None, extra=None):
    """Command line of an adapter module: run an .ssp, save the result as .npy.

    ``python -m formation_fmu.external.<tool> SSP --out result.npy [--stop-time T]
    [--step-size H] [--variables comp.var ...]``; used by
    :func:`formation_fmu.external.run_isolated` to keep a crashing tool out of
    the caller's process.
    """
    import argparse
    import sys
    p = argparse.ArgumentParser(prog=f"python -m formation_fmu.external.{tool}",
                                description=f"Run an .ssp in {tool}; save the result as .npy")
    p.add_argument("ssp")
    p.add_argument("--out", required=True, help="result file (.npy, structured array)")
    p.add_argument("--stop-time", type=float)
    p.add_argument("--step-size", type=float)
    p.add_argument("--variables", nargs="+", help="component.variable (default: every output)")
    for args, kwargs in (extra or {}).items():
        p.add_argument(args, **kwargs)
    a = p.parse_args(argv)
    kw = {k: v for k, v in vars(a).items() if k not in ("ssp", "out")}
    try:
        res = simulate(a.ssp, **kw)
    except ExternalToolError as exc:
        print(f"{tool}: {exc}", file=sys.stderr)
        return 1
    np.save(a.out, res)
    return 0


def program_failure(what, proc):
    """ExternalToolError for a tool's process that failed: its exit status (a signal
    named) and the last lines of its output."""
    rc = proc.returncode
    if rc in (-11, 139):
        how = " (segmentation fault, signal 11: is libpython preloaded?)"
    elif rc < 0:
        how = f" (killed by signal {-rc})"
    else:
        how = ""
    tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-10:])
    return ExternalToolError(f"{what} exited with {rc}{how}:\n{tail}")


def differences(result, reference):
    """Largest absolute difference of every field of two results of the same run.

    Parameters
    ----------
    result, reference : numpy.ndarray
        Structured arrays in the runner's layout.

    Returns
    -------
    dict
        Field name -> max |result - reference| (``time`` included).

    Raises
    ------
    ValueError
        If the fields or the number of rows differ.
    """
    if result.dtype.names != reference.dtype.names:
        only = sorted(set(result.dtype.names) ^ set(reference.dtype.names))
        raise ValueError(f"the results have different fields (or order); not in both: {only}")
    if len(result) != len(reference):
        raise ValueError(f"the results have {len(result)} and {len(reference)} rows")
    return {n: float(np.max(np.abs(result[n] - reference[n]))) for n in reference.dtype.names}
