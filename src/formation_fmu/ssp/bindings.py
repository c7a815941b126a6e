"""ParameterBindings: the parameter values of a component or a system, from .ssv files or inline.

Supported: ``ssd:ParameterBinding`` of type ``application/x-ssp-parameter-set``
with a ``source`` (.ssv file, relative or ``file:``) or inline
``ssd:ParameterValues/ssv:ParameterSet``, with ``prefix``.  Not supported
(reported): other types, ParameterMapping, a ``sourceBase`` other than SSD.
"""
import math
from dataclasses import dataclass

from .safexml import conforms, local_name, namespace, read_xml_digest
from .names import NS, SSV_TYPE

#: SSP value types (the element names of a typed value).
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")


@dataclass
class Param:
    """One parameter value as written: name, SSV type, text, unit, and where it was written."""
    name: str
    type: str
    text: str
    unit: object
    file: str
    line: int


def parameter_set(el, display):
    """The parameters of an ``ssv:ParameterSet`` element."""
    out = []
    for p in el.findall("ssv:Parameters/ssv:Parameter", NS):
        value = next((c for c in p if namespace(c) == NS["ssv"]
                      and local_name(c) in TYPES), None)
        if value is None:
            continue   # rejected by the schema already
        out.append(Param(p.get("name"), local_name(value), value.get("value"), value.get("unit"),
                          display, p.sourceline))
    return out


def bindings(el, owner, src, display, report):
    """Parameters of every ParameterBinding of *el*, in order (later ones win)."""
    params = []
    for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        found = _binding(b, f"{owner}: ParameterBinding", src, display, report)
        prefix = b.get("prefix", "")
        for p in found:
            p.name = prefix + p.name
        params += found
    return params


def _binding(b, where, src, display, report):
    """The parameters of one ParameterBinding *b* (none if it is not supported: reported)."""
    btype = b.get("type", SSV_TYPE)
    if btype != SSV_TYPE:
        report(f"{where}: type {btype!r} is not supported (only {SSV_TYPE})",
               display, b.sourceline)
    elif b.find("ssd:ParameterMapping", NS) is not None:
        report(f"{where}: ParameterMapping is not supported", display, b.sourceline)
    elif b.get("sourceBase", "SSD") != "SSD":
        report(f"{where}: sourceBase {b.get('sourceBase')!r} is not supported",
               display, b.sourceline)
    elif b.get("source"):
        return _from_file(b, b.get("source"), where, src, display, report)
    else:
        sets = b.findall("ssd:ParameterValues/ssv:ParameterSet", NS)
        if not sets:
            report(f"{where}: neither a source nor an inline ssv:ParameterSet",
                   display, b.sourceline)
        return [p for s in sets
                if conforms(s, "SystemStructureParameterValues.xsd", display, report)
                for p in parameter_set(s, display)]
    return []


def _from_file(b, source, where, src, display, report):
    """The parameters of the .ssv file *source* of binding *b* (none if it cannot be read)."""
    path, problem = src.locate(source, src.ssd.parent)
    if problem is not None:
        report(f"{where}: source {source!r} {problem}", display, b.sourceline)
        return []
    if not path.is_file():
        report(f"{where}: parameter file {source!r} not found", display, b.sourceline)
        return []
    ssv_display = src.display(path)
    tree, digest = read_xml_digest(path, ssv_display)
    if local_name(tree.getroot()) != "ParameterSet":
        report(f"root element is {tree.getroot().tag}, not ssv:ParameterSet",
               ssv_display, tree.getroot().sourceline)
        return []
    if not conforms(tree, "SystemStructureParameterValues.xsd", ssv_display, report, digest):
        return []
    return parameter_set(tree.getroot(), ssv_display)


def convert(p, var_type, component, report):
    """The Python value of a parameter for a variable of type *var_type*, or None."""
    text = p.text
    where = f"Parameter {p.name!r} for component {component!r}"
    if p.type != var_type:
        report(f"{where}: {p.type} value {text!r} for a variable of type {var_type} "
               "(type mismatch)", p.file, p.line)
        return None
    try:
        if var_type == "Real":
            value = float(text)
            if not math.isfinite(value):
                report(f"{where}: value {text!r} is not a finite number", p.file, p.line)
                return None
            return value
        if var_type == "Integer":
            return int(text)     # the schema's xs:int: within 32 bits
        if var_type == "Boolean":
            return text.strip() in ("true", "1")
        if var_type == "String":
            return text
    except (TypeError, ValueError):
        report(f"{where}: value {text!r} is not a valid {var_type}", p.file, p.line)
        return None
    report(f"{where}: {var_type} parameters are not supported", p.file, p.line)
    return None
