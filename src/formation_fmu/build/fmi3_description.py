"""The FMI 3.0 model description of a native FMU, made from its FMI 2.0 one.

One source for both: :func:`formation_fmu.build.native_fmus.model_description` makes the
FMI 2.0 ``modelDescription.xml`` from the model's ``VARIABLES`` tuple (units, causality,
variability, descriptions, start values, ModelStructure with dependencies, the default
experiment); :func:`fmi3_model_description` rewrites that document in FMI 3.0's terms and
adds nothing of its own:

* ``guid`` -> ``instantiationToken`` (the binary checks it as fmi2Instantiate checks the GUID);
* ``ScalarVariable`` + ``<Real>``/``<Integer>`` -> ``<Float64>``/``<Int32>`` with the same
  attributes, and the independent variable ``time`` FMI 3.0 asks for (value reference: the
  number of variables; fmi3GetFloat64 gives the instance's time), with the unit ``s``
  defined where the model has no variable in seconds;
* ``ModelStructure``'s ``Unknown index=`` (1-based positions) -> ``<Output>`` and
  ``<InitialUnknown>`` with ``valueReference=``, the dependencies as value references;
* ``CoSimulation``: the FMI 3.0 attributes (no event mode, no intermediate update, no early
  return), its ``SourceFiles`` moved to ``sources/buildDescription.xml`` (:func:`build_description`),
  as FMI 3.0 wants.
"""
from xml.etree import ElementTree as ET

#: FMI 2.0 CoSimulation attributes kept under the same name in FMI 3.0 (FMUstate -> FMUState).
_CS_KEPT = ("modelIdentifier", "needsExecutionTool", "canHandleVariableCommunicationStepSize",
            "canBeInstantiatedOnlyOncePerProcess")
_CS_RENAMED = {"canGetAndSetFMUstate": "canGetAndSetFMUState",
               "canSerializeFMUstate": "canSerializeFMUState"}
#: What the FMI 3.0 FMUs state of themselves: one step per doStep, nothing else.
_CS_FMI3 = {"hasEventMode": "false", "providesIntermediateUpdate": "false",
            "mightReturnEarlyFromDoStep": "false", "canReturnEarlyAfterIntermediateUpdate": "false",
            "providesDirectionalDerivatives": "false", "providesAdjointDerivatives": "false",
            "providesPerElementDependencies": "false", "maxOutputDerivativeOrder": "0"}
_ROOT_KEPT = ("modelName", "description", "author", "version", "copyright", "license",
              "generationTool", "generationDateAndTime", "variableNamingConvention")
_TYPES = {"Real": "Float64", "Integer": "Int32"}
#: FMI 3.0's platform tuples for the FMI 2.0 build's folders (native_fmus.PLATFORMS).
PLATFORM_FOLDERS = {"linux64": "x86_64-linux", "win64": "x86_64-windows",
                    "aarch64-linux": "aarch64-linux"}


def fmi3_model_description(fmi2_xml):
    """The FMI 3.0 ``modelDescription.xml`` (bytes) of the FMI 2.0 one *fmi2_xml* (bytes)."""
    src = ET.fromstring(fmi2_xml)
    root = ET.Element("fmiModelDescription", fmiVersion="3.0")
    for name in _ROOT_KEPT[:1]:
        root.set(name, src.get(name))
    root.set("instantiationToken", src.get("guid"))
    for name in _ROOT_KEPT[1:]:
        if src.get(name) is not None:
            root.set(name, src.get(name).replace("build_native", "build_native, FMI 3.0"))
    cs_src = src.find("CoSimulation")
    cs = ET.SubElement(root, "CoSimulation")
    for name in _CS_KEPT:
        if cs_src.get(name) is not None:
            cs.set(name, cs_src.get(name))
    for old, new in _CS_RENAMED.items():
        if cs_src.get(old) is not None:
            cs.set(new, cs_src.get(old))
    for name, value in _CS_FMI3.items():
        cs.set(name, value)
    units = src.find("UnitDefinitions")
    if units is None:
        units = ET.Element("UnitDefinitions")
    if not any(u.get("name") == "s" for u in units):     # the unit of time (below)
        ET.SubElement(ET.SubElement(units, "Unit", name="s"), "BaseUnit", s="1")
    root.append(units)
    cats = src.find("LogCategories")
    if cats is not None:
        out = ET.SubElement(root, "LogCategories")
        for c in cats:
            text = (c.get("description") or "").replace("fmi2", "fmi3")
            ET.SubElement(out, "Category", name=c.get("name"), description=text)
    default = src.find("DefaultExperiment")
    if default is not None:
        root.append(default)
    variables = ET.SubElement(root, "ModelVariables")
    # the independent variable FMI 3.0 asks for, after the model's value references (fmi3.c)
    n = len(src.find("ModelVariables"))
    ET.SubElement(variables, "Float64", name="time", valueReference=str(n), causality="independent",
                  variability="continuous", description="Simulation time", unit="s")
    by_index = []
    for sv in src.find("ModelVariables"):
        typed = sv[0]
        if typed.tag not in _TYPES:
            raise ValueError(f"{sv.get('name')}: type {typed.tag} has no FMI 3.0 counterpart here")
        var = ET.SubElement(variables, _TYPES[typed.tag])
        for name in ("name", "valueReference", "description", "causality", "variability",
                     "initial"):
            if sv.get(name) is not None:
                var.set(name, sv.get(name))
        for name, value in typed.attrib.items():
            var.set(name, value)
        by_index.append(sv.get("valueReference"))
        if int(by_index[-1]) != len(by_index) - 1:
            raise ValueError(f"{sv.get('name')}: value reference {by_index[-1]} is not its position")
    structure = ET.SubElement(root, "ModelStructure")
    for group, tag in (("Outputs", "Output"), ("InitialUnknowns", "InitialUnknown")):
        for u in src.findall(f"ModelStructure/{group}/Unknown"):
            el = ET.SubElement(structure, tag, valueReference=by_index[int(u.get("index")) - 1])
            deps = u.get("dependencies")
            if deps is not None:
                el.set("dependencies", " ".join(by_index[int(i) - 1] for i in deps.split()))
            if u.get("dependenciesKind") is not None:
                el.set("dependenciesKind", u.get("dependenciesKind"))
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def build_description(model, c_files, definitions=("NATIVE_FMI3",)):
    """``sources/buildDescription.xml`` (FMI 3.0, 2.4.9): the C files, the definition, libm."""
    root = ET.Element("fmiBuildDescription", fmiVersion="3.0")
    config = ET.SubElement(root, "BuildConfiguration", modelIdentifier=model)
    files = ET.SubElement(config, "SourceFileSet", language="C99")
    for name in c_files:
        ET.SubElement(files, "SourceFile", name=name)
    for name in definitions:
        ET.SubElement(files, "PreprocessorDefinition", name=name)
    ET.SubElement(config, "Library", name="m")
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)
