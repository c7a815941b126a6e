"""One FMI 2.0 co-simulation FMU for a whole SSP system, with fmpy's container FMU.

``formation export-container`` reads the system with the project's SSP reader
and hands it to :func:`fmpy.container_fmu.cli.create_container_fmu`, which
nests the component FMUs under ``resources/`` and drives them with its own
fixed-step master (a Rust shared library shipped in fmpy).  The container

* has a parameter ``component.parameter`` for every parameter the SSP binds,
  its start value the SSP's value (the paper's numbers for ``ssp/``), mapped
  onto the component;
* has an output ``component.variable`` for every output connector of the SSP
  (the formation errors ``controllerN.rho``, ``phi``, ``x_e``, ``y_e``,
  ``theta_e``, the follower and leader poses, the torques ...), and an input
  for every input that no connection feeds (the external disturbances
  ``followerN.f1_ext``, ``f2_ext``; the leader's ``v_in``, ``omega_in``);
* steps with the SSP's communication step (``fixedInternalStepSize``).

What fmpy 0.3.32 leaves to fix (../shared/notes/toolchain-facts.md):

* connections in ``resources/container.json`` carry the FMI 2 type name
  (``Real``), which the container library rejects (``unknown variant `Real```):
  they are rewritten to ``Float64`` (``Int32`` for Integer, as fmpy already
  does for the variables);
* ModelStructure gets ``Outputs`` and ``InitialUnknowns``, so ``fmpy
  validate`` has nothing to report.  No output depends directly on an input
  (``dependencies=""``): the components' outputs do not, and the container
  maps its outputs straight onto theirs.

Coupling semantics of the container (read in fmpy's ``native/container-fmu``
sources and measured; docs/importing.md): Jacobi steps like the runner; the
only exchange before the first step happens in ``exitInitializationMode``
*before* the components leave initialization mode.  Our components answer
fmi2GetReal there with their initial outputs (formation_fmu.core.fmi, as FMI
2.0 allows), so the container passes the initial outputs before the first
step, as the runner does, and computes the runner's sequence (measured: no
difference in any output over the 20 s paper run; tests/test_container.py).
"""
import json
import shutil
import uuid
import zipfile
from pathlib import Path

from ..errors import FormationError


#: FMI 2 type names -> the container's variable types.
CONTAINER_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
DEFAULT_OUT = Path("build/container/FormationSystem.fmu")


class ContainerError(FormationError, RuntimeError):
    """The container FMU could not be made (the message names the file and the cause)."""


def _fmpy_md():
    from fmpy.model_description import (CoSimulation, DefaultExperiment, ModelDescription,
                                        ModelVariable, Unknown)
    return CoSimulation, DefaultExperiment, ModelDescription, ModelVariable, Unknown


def plan(system, inputs=None):
    """What the container exposes: parameters, inputs and outputs of the system.

    Parameters
    ----------
    system : formation_fmu.ssp.model.System
    inputs : dict, optional
        Component name -> every input of its FMU (default: the SSD's input
        connectors); those no connection feeds become container inputs.

    Returns
    -------
    dict
        ``{"parameters": [(component, variable, value)], "inputs": [(component,
        variable)], "outputs": [(component, variable)]}`` in SSD order.
    """
    fed = {(c.end_element, c.end_connector) for c in system.connections}
    out = {"parameters": [], "inputs": [], "outputs": []}
    for comp in system.components.values():
        for name, value in comp.parameters.items():
            out["parameters"].append((comp.name, name, value))
        names = (inputs or {}).get(comp.name)
        if names is None:
            names = [c.name for c in comp.connectors if c.kind == "input"]
        out["inputs"] += [(comp.name, n) for n in names if (comp.name, n) not in fed]
        out["outputs"] += [(comp.name, c.name) for c in comp.connectors if c.kind == "output"]
    return out


def _literal(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


def configuration(system, name="FormationSystem", parallel=False):
    """The :class:`fmpy.container_fmu.config.Configuration` of *system*.

    Parameters
    ----------
    system : formation_fmu.ssp.model.System
    name : str
        modelName of the container.
    parallel : bool
        fmpy's ``parallelDoStep`` (threads; off: our components are Python).
    """
    from fmpy import read_model_description
    from fmpy.container_fmu.config import Component, Configuration, Connection
    CoSimulation, DefaultExperiment, ModelDescription, ModelVariable, Unknown = _fmpy_md()

    ex = system.experiment
    if ex.step_size is None or ex.stop_time is None:
        raise ContainerError(f"{system.path}: the SSP gives no step size or stop time")
    comps, variables, units = {}, {}, {}
    for c in system.components.values():
        md = read_model_description(str(c.fmu), validate=False)
        comps[c.name] = Component(name=c.name, filename=Path(c.fmu), modelDescription=md)
        variables[c.name] = {v.name: v for v in md.modelVariables}
        for u in md.unitDefinitions:
            units.setdefault(u.name, u)
    what = plan(system, {c: [n for n, v in vs.items() if v.causality == "input"]
                         for c, vs in variables.items()})
    # value reference 0 is the container's clock: the library answers getReal(0)
    # with its time and maps value reference i > 0 onto container.json's variable i - 1
    clock = ModelVariable(name="time", type="Real", causality="independent",
                          variability="continuous", description="Simulation time")
    clock.unit = "s"
    mvs, mappings, outputs = [clock], {}, []

    def expose(comp, var, causality, start=None):
        v = variables[comp][var]
        mv = ModelVariable(name=f"{comp}.{var}", type=v.type, causality=causality,
                           variability=v.variability, description=v.description)
        mv.unit = getattr(v, "unit", None)
        if causality == "output":
            mv.initial = "calculated"
        elif start is not None:
            mv.start = _literal(start)
        elif v.start is not None:
            mv.start = str(v.start)
        if causality == "parameter":
            mv.initial = "exact"
        mvs.append(mv)
        mappings[mv] = [(comps[comp], v)]
        return mv

    for comp, var, value in what["parameters"]:
        expose(comp, var, "parameter", value)
    for comp, var in what["inputs"]:
        expose(comp, var, "input")
    for comp, var in what["outputs"]:
        outputs.append(expose(comp, var, "output"))
    used = {mv.unit for mv in mvs if mv.unit}
    if "s" in used and "s" not in units:
        from fmpy.model_description import BaseUnit, Unit
        units["s"] = Unit(name="s", baseUnit=BaseUnit(s=1))
    token = str(uuid.uuid5(uuid.NAMESPACE_URL, "formation-fmu:" + json.dumps(
        [[m.name, m.start] for m in mvs])))
    md = ModelDescription(
        fmiVersion="2.0", modelName=name,
        instantiationToken="{" + token + "}",
        description=f"SSP system {system.name!r} as one co-simulation FMU (fmpy container)",
        generationTool="formation-fmu export-container (fmpy.container_fmu)",
        unitDefinitions=[units[u] for u in sorted(used)],
        defaultExperiment=DefaultExperiment(startTime=_literal(ex.start_time),
                                            stopTime=_literal(ex.stop_time),
                                            stepSize=_literal(ex.step_size)),
        coSimulation=CoSimulation(modelIdentifier="container_fmu",
                                  fixedInternalStepSize=ex.step_size),
        modelVariables=mvs)
    # ModelStructure: no output depends directly on an input.
    md.outputs = [Unknown(index=i, variable=v, dependencies=[]) for i, v in enumerate(outputs)]
    md.initialUnknowns = [Unknown(index=i, variable=v, dependencies=[])
                          for i, v in enumerate(outputs)]
    connections = []
    for con in system.connections:
        a, b = con.start_element, con.end_element
        connections.append(Connection(comps[a], [variables[a][con.start_connector]],
                                      comps[b], [variables[b][con.end_connector]]))
    return Configuration(parallelDoStep=parallel, modelDescription=md,
                         components=list(comps.values()), connections=connections,
                         variableMappings=mappings)


def _fix_archive(path):
    """Rewrite container.json's connection types to the container's names (Real -> Float64)."""
    tmp = path.with_name(path.name + ".part")
    with zipfile.ZipFile(path) as zi, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zo:
        for item in zi.infolist():
            data = zi.read(item.filename)
            if item.filename == "resources/container.json":
                conf = json.loads(data)
                for c in conf["connections"]:
                    c["variableType"] = CONTAINER_TYPE.get(c["variableType"], c["variableType"])
                data = json.dumps(conf, indent=2).encode()
            zo.writestr(item, data)
    tmp.replace(path)


def export_container(ssp, out=DEFAULT_OUT, name="FormationSystem", validate=True):
    """Write the container FMU of the system *ssp*.

    Parameters
    ----------
    ssp : path
        An .ssp archive, a folder or an .ssd (read by :func:`formation_fmu.ssp.read_system`).
    out : path
        The .fmu to write (its folder is created; an existing file is replaced).
    name : str
        modelName of the container.
    validate : bool
        Run ``fmpy validate`` on the result; raise ContainerError on problems.

    Returns
    -------
    Path

    Raises
    ------
    OSError
        *out* cannot be written (nothing is left at *out* or beside it).
    """
    import tempfile

    from fmpy.container_fmu.cli import create_container_fmu

    from ..ssp import read_system

    system = read_system(ssp)
    config = configuration(system, name)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="formation_container_") as tmp:
        built = Path(tmp) / "container.fmu"
        unzip = Path(tmp) / "unzip"
        unzip.mkdir()                       # fmpy removes and re-creates it
        create_container_fmu(config, unzip, built)
        _fix_archive(built)
        part = out.with_name(out.name + ".part")     # beside *out*: /tmp may be another disk
        try:
            shutil.copyfile(built, part)
            part.replace(out)
        except OSError as exc:
            part.unlink(missing_ok=True)
            raise OSError(exc.errno, exc.strerror, str(out)) from None
        except BaseException:
            part.unlink(missing_ok=True)
            raise
    if validate:
        from .python_fmus import validate_fmu_file
        problems = validate_fmu_file(out)
        if problems:
            raise ContainerError(f"{out}: fmpy validate reports:\n  " + "\n  ".join(problems))
    return out
