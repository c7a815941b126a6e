"""Write a :class:`~formation_fmu.scenarios.model.Scenario` as SSP 1.0 files.

Output (all deterministic: no time stamps, fixed element and attribute order,
floats written with ``repr`` so they round-trip exactly):

``SystemStructure.ssd``
    One ``ssd:System`` named after the scenario.  Every component has
    ``source="resources/<Model>.fmu"`` and connectors, with type and unit, for
    the parameters the scenario sets, the inputs that are connected and every
    output of the FMU.  ``ssd:Units`` defines each unit used.  The
    ``ssd:DefaultExperiment`` holds startTime and stopTime and two annotations
    with the communication step: the project's own
    (``org.formation-fmu.experiment``, read by :mod:`formation_fmu.ssp.reader`)
    and the Open Simulation Platform's ``osp:FixedStepAlgorithm`` (libcosim).
    The ``ssd:System`` carries the same step in OpenModelica's annotation
    (``org.openmodelica``: ``oms:SimulationInformation/oms:FixedStepMaster``):
    OMSimulator's command-line program refuses a system without it ("[NewSystem]
    internal error") and takes its step from there only.  OMSimulator matches
    these elements by their prefixed names (``ssd:Annotations``,
    ``ssc:Annotation``, ``oms:...``) and reads only the first ``ssc:Annotation``
    of an ``ssd:Annotations``: the prefixes are the ones declared here, and the
    System has this annotation alone.
``<component>.ssv``
    One parameter set per component, all named after the scenario (``paper``;
    ecos applies a set only when asked for it by this name), bound from the
    component's ``ssd:ParameterBinding``.  Names are bare FMU variable names,
    as SSP 1.0 asks for component-level bindings.

Unconnected inputs get no connector: fmpy's ``simulate_ssp`` fails on an
input connector without a connection.
"""
import importlib.util
import math
from collections import namedtuple
from pathlib import Path

from lxml import etree

from .errors import SSPError
from .names import (EXPERIMENT_ANNOTATION, FMU_TYPE, NS, OMS_ANNOTATION, OSP_ANNOTATION,
                    SSD_NAME, SSV_TYPE)

#: One FMU variable: kind is "parameter", "tunable", "input" or "output";
#: type "Real", "Integer", "Boolean" or "String"; unit "" when it has none.
Variable = namedtuple("Variable", "name kind type unit")


def _q(prefix, tag):
    return f"{{{NS[prefix]}}}{tag}"


def source_interface(model, sources=None):
    """The variables of *model* as declared in ``fmu_sources/<model>/<model>.py``.

    Parameters
    ----------
    model : str
        FMU model name, e.g. ``"RobotPlant"``.
    sources : path, optional
        The ``fmu_sources`` folder (found beside the package by default).

    Returns
    -------
    tuple of Variable
    """
    return tuple(Variable(v.name, v.kind, v.type, v.unit) for v in source_variables(model, sources))


#: ``(script path, its bytes)`` -> the script's VARIABLES: each FMU script is executed once
#: per process and content (a sweep writes an .ssp per run; a changed file is read again).
_DECLARED = {}


def source_variables(model, sources=None):
    """The full declarations of *model*: ``formation_fmu.core.fmi.V`` tuples
    (name, kind, unit, start, description, type, check), as the FMU declares them."""
    from ..errors import BuildError
    from ..paths import find_sources
    try:
        folder = find_sources(sources)
    except BuildError as exc:
        raise SSPError(str(exc)) from None
    script = Path(folder) / model / f"{model}.py"
    if not script.is_file():
        raise SSPError(f"unknown model {model!r}: no {script}")
    key = (str(script.resolve()), script.read_bytes())
    if key not in _DECLARED:
        spec = importlib.util.spec_from_file_location(f"_formation_interface_{model}", script)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        _DECLARED[key] = tuple(mod.VARIABLES)
    return _DECLARED[key]


def scenario_interfaces(scenario, sources=None):
    """``{model: tuple of Variable}`` for every model the scenario uses."""
    return {m: source_interface(m, sources)
            for m in dict.fromkeys(c.model for c in scenario.components)}


def format_value(value, type_, where):
    """The XML text of *value* for an SSP value of *type_* (Real, Integer, ...)."""
    if type_ == "Real":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SSPError(f"{where}: Real value expected, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise SSPError(f"{where}: value {value!r} is not finite")
        return repr(value)
    if type_ == "Integer":
        if isinstance(value, bool) or not isinstance(value, int):
            if not (isinstance(value, float) and value.is_integer()):
                raise SSPError(f"{where}: Integer value expected, got {value!r}")
        return str(int(value))
    if type_ == "Boolean":
        if not isinstance(value, bool):
            raise SSPError(f"{where}: Boolean value expected, got {value!r}")
        return "true" if value else "false"
    if type_ == "String":
        return str(value)
    raise SSPError(f"{where}: unsupported type {type_!r}")


def _type_element(parent, prefix, var):
    el = etree.SubElement(parent, _q(prefix, var.type))
    if var.type == "Real" and var.unit:
        el.set("unit", var.unit)
    return el


def _connectors(scenario, interfaces):
    """Per component: the list of Variables that get a connector, checked."""
    by_comp = {}
    for comp in scenario.components:
        if comp.model not in interfaces:
            raise SSPError(f"scenario {scenario.name!r}: component {comp.name!r}: "
                           f"no interface for model {comp.model!r}")
        by_comp[comp.name] = {v.name: v for v in interfaces[comp.model]}
    connected_inputs = {}
    for con in scenario.connections:
        start = by_comp[con.start_element].get(con.start_connector)
        end = by_comp[con.end_element].get(con.end_connector)
        text = (f"connection {con.start_element}.{con.start_connector} -> "
                f"{con.end_element}.{con.end_connector}")
        if start is None or end is None:
            missing = (f"{con.start_element}.{con.start_connector}" if start is None
                       else f"{con.end_element}.{con.end_connector}")
            raise SSPError(f"scenario {scenario.name!r}: {text}: no variable {missing}")
        if start.kind != "output" or end.kind != "input":
            raise SSPError(f"scenario {scenario.name!r}: {text}: the start is of kind "
                           f"{start.kind!r}, the end of kind {end.kind!r} (a connection goes "
                           "from an output to an input)")
        if start.type != end.type:
            raise SSPError(f"scenario {scenario.name!r}: {text}: {start.type} into {end.type}")
        connected_inputs.setdefault(con.end_element, set()).add(con.end_connector)
    result = {}
    for comp in scenario.components:
        variables = by_comp[comp.name]
        for name in comp.parameters:
            v = variables.get(name)
            if v is None or v.kind == "output":
                raise SSPError(f"scenario {scenario.name!r}: component {comp.name!r} "
                               f"({comp.model}) has no parameter or input {name!r}")
        chosen = [v for v in variables.values()
                  if (v.kind in ("parameter", "tunable") and v.name in comp.parameters)
                  or (v.kind == "input" and (v.name in connected_inputs.get(comp.name, ())
                                             or v.name in comp.parameters))
                  or v.kind == "output"]
        result[comp.name] = chosen
    return result


def _units_element(parent, prefix, names):
    from ..core.fmi import UNITS
    units = etree.SubElement(parent, _q(prefix, "Units"))
    for name in names:
        if name not in UNITS:
            raise SSPError(f"unit {name!r} has no definition in formation_fmu.core.fmi.UNITS")
        u = etree.SubElement(units, _q("ssc", "Unit"), name=name)
        base = etree.SubElement(u, _q("ssc", "BaseUnit"))
        for k, e in UNITS[name].items():
            base.set(k, str(e))
    return units


def _tostring(root):
    return (b'<?xml version="1.0" encoding="UTF-8"?>\n'
            + etree.tostring(root, xml_declaration=False, encoding="UTF-8", pretty_print=True))


def ssv_bytes(scenario, component, interface):
    """The .ssv parameter set of one component (ParameterSet name = scenario name)."""
    variables = {v.name: v for v in interface}
    root = etree.Element(_q("ssv", "ParameterSet"), nsmap={k: NS[k] for k in ("ssc", "ssv")})
    root.set("version", "1.0")
    root.set("name", scenario.name)
    root.set("description", f"{component.name} ({component.model}) of {scenario.name}")
    params = etree.SubElement(root, _q("ssv", "Parameters"))
    units = []
    for name, value in component.parameters.items():
        v = variables[name]
        p = etree.SubElement(params, _q("ssv", "Parameter"), name=name)
        el = etree.SubElement(p, _q("ssv", v.type),
                              value=format_value(value, v.type, f"scenario {scenario.name!r}: "
                                                 f"parameter {component.name}.{name}"))
        if v.type == "Real" and v.unit:
            el.set("unit", v.unit)
            if v.unit not in units:
                units.append(v.unit)
    if units:
        _units_element(root, "ssv", units)
    return _tostring(root)


def ssv_name(component):
    """File name of a component's parameter set."""
    return f"{component.name}.ssv"


def ssd_bytes(scenario, interfaces):
    """The SystemStructure.ssd of *scenario*."""
    connectors = _connectors(scenario, interfaces)
    root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=dict(NS))
    root.set("version", "1.0")
    root.set("name", scenario.name)
    root.set("generationTool", "formation-fmu")
    system = etree.SubElement(root, _q("ssd", "System"), name=scenario.name)
    if scenario.description:
        system.set("description", scenario.description)
    elements = etree.SubElement(system, _q("ssd", "Elements"))
    units = []
    for comp in scenario.components:
        el = etree.SubElement(elements, _q("ssd", "Component"), name=comp.name,
                              type=FMU_TYPE, source=f"resources/{comp.model}.fmu")
        cons = etree.SubElement(el, _q("ssd", "Connectors"))
        for v in connectors[comp.name]:
            kind = "parameter" if v.kind == "tunable" else v.kind
            c = etree.SubElement(cons, _q("ssd", "Connector"), name=v.name, kind=kind)
            _type_element(c, "ssc", v)
            if v.type == "Real" and v.unit and v.unit not in units:
                units.append(v.unit)
        if comp.parameters:
            pbs = etree.SubElement(el, _q("ssd", "ParameterBindings"))
            etree.SubElement(pbs, _q("ssd", "ParameterBinding"), type=SSV_TYPE,
                             source=ssv_name(comp))
    if scenario.connections:
        cons = etree.SubElement(system, _q("ssd", "Connections"))
        for con in scenario.connections:
            etree.SubElement(cons, _q("ssd", "Connection"),
                             startElement=con.start_element, startConnector=con.start_connector,
                             endElement=con.end_element, endConnector=con.end_connector)
    exp = scenario.experiment
    if exp.step_size is not None:
        # OMSimulator's fixed-step master ("oms-ma") with the communication step
        a = etree.SubElement(etree.SubElement(system, _q("ssd", "Annotations")),
                             _q("ssc", "Annotation"), type=OMS_ANNOTATION)
        info = etree.SubElement(etree.SubElement(a, _q("oms", "Annotations")),
                                _q("oms", "SimulationInformation"))
        etree.SubElement(info, _q("oms", "FixedStepMaster"), description="oms-ma",
                         stepSize=repr(float(exp.step_size)))
    if units:
        _units_element(root, "ssd", units)
    de = etree.SubElement(root, _q("ssd", "DefaultExperiment"),
                          startTime=repr(float(exp.start_time)),
                          stopTime=repr(float(exp.stop_time)))
    if exp.step_size is not None:
        step = repr(float(exp.step_size))
        anns = etree.SubElement(de, _q("ssd", "Annotations"))
        a = etree.SubElement(anns, _q("ssc", "Annotation"), type=EXPERIMENT_ANNOTATION)
        etree.SubElement(a, _q("ffmu", "Experiment"), stepSize=step)
        a = etree.SubElement(anns, _q("ssc", "Annotation"), type=OSP_ANNOTATION)
        alg = etree.SubElement(a, _q("osp", "Algorithm"))
        etree.SubElement(alg, _q("osp", "FixedStepAlgorithm"), baseStepSize=step)
    return _tostring(root)


def system_files(scenario, interfaces=None, sources=None):
    """Every file of the SSP folder: ``{file name: bytes}``, the .ssd first.

    Parameters
    ----------
    scenario : Scenario
    interfaces : dict, optional
        ``{model: tuple of Variable}``; read from ``fmu_sources`` by default.
    sources : path, optional
        The ``fmu_sources`` folder.
    """
    if interfaces is None:
        interfaces = scenario_interfaces(scenario, sources)
    files = {SSD_NAME: ssd_bytes(scenario, interfaces)}
    for comp in scenario.components:
        if comp.parameters:
            files[ssv_name(comp)] = ssv_bytes(scenario, comp, interfaces[comp.model])
    return files


def write_ssp_folder(scenario, out_dir, interfaces=None, sources=None):
    """Write SystemStructure.ssd and the .ssv files of *scenario* into *out_dir*.

    Stale .ssd/.ssv files in *out_dir* that the scenario does not produce are
    removed, so the folder is exactly what the writer produces.

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = system_files(scenario, interfaces, sources)
    for old in list(out.glob("*.ssv")) + list(out.glob("*.ssd")):
        if old.name not in files:
            old.unlink()
    paths = []
    for name, data in files.items():
        p = out / name
        p.write_bytes(data)
        paths.append(p)
    return paths
