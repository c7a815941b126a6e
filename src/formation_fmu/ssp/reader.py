"""Read an SSP 1.0 system (.ssp archive, folder or .ssd file) into a :class:`System`.

The reader is the interface between the SSP files and the co-simulation
runner: it resolves everything the runner would otherwise need XML for, and
checks the files against the SSP 1.0 schemas and against the FMUs'
modelDescription.xml, so that a mistake in an SSP file is reported before any
FMU is instantiated, with the file, the line and the offending name.

Safety: XML is parsed without DTDs, entities or network access (defusedxml
rejects DOCTYPE and entity declarations first, then lxml parses with
``resolve_entities=False, no_network=True``); an .ssp is extracted entry by
entry into a private temporary folder, refusing entries that would escape it
(absolute paths, ``..``, symbolic links) and archives whose uncompressed size
is implausible.

Supported: one flat ``ssd:System`` of FMI 2.0 co-simulation FMU components;
ParameterBindings on components and on the system, from .ssv files or inline
(``ssd:ParameterValues/ssv:ParameterSet``), with ``prefix``; connections from
an output to an input of the same type.  Not supported (reported as errors
rather than silently ignored): nested systems, system connectors, signal
dictionaries, ParameterMapping, connection transformations, unit conversion.
"""
import functools
import math
import os
import re
import shutil
import stat
import tempfile
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from urllib.parse import unquote, urlparse

from lxml import etree

from .errors import SSPError
from .model import Component, Connection, Connector, Experiment, System
from .writer import EXPERIMENT_ANNOTATION, NS, OSP_ANNOTATION, SSD_NAME, SSV_TYPE

#: Largest XML file read (bytes).
MAX_XML_BYTES = 64 * 2**20
#: Largest total uncompressed size of an .ssp archive (bytes) and entry count.
MAX_ARCHIVE_BYTES = 4 * 2**30
MAX_ARCHIVE_ENTRIES = 10000

#: SSD connector kind -> FMI 2.0 causality it must have.
KIND_CAUSALITY = {"input": "input", "output": "output", "parameter": "parameter",
                  "calculatedParameter": "calculatedParameter"}
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
FMU_TYPE = "application/x-fmu-sharedlibrary"


def _q(prefix, tag):
    return f"{{{NS[prefix]}}}{tag}"


def _local(el):
    return etree.QName(el).localname


# -- reporting ----------------------------------------------------------------
class _Report:
    """Collects problems (validate) or raises the first one (read)."""

    def __init__(self, strict):
        self.strict = strict
        self.problems = []

    def __call__(self, message, file=None, line=None):
        err = SSPError(message, file, line)
        if self.strict:
            raise err
        self.problems.append(str(err))


# -- safe XML -----------------------------------------------------------------
_PARSER = dict(resolve_entities=False, no_network=True, load_dtd=False, dtd_validation=False,
               huge_tree=False, remove_blank_text=False)


def parse_xml(data, display):
    """Parse XML *data* (bytes) safely; *display* names the file in messages.

    Raises
    ------
    SSPError
        Malformed XML, a DOCTYPE or entity declaration, or a file that is too large.
    """
    import defusedxml.ElementTree as DET
    from defusedxml import DefusedXmlException

    if len(data) > MAX_XML_BYTES:
        raise SSPError(f"XML file of {len(data)} bytes is larger than {MAX_XML_BYTES}", display)
    try:
        DET.fromstring(data, forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except DefusedXmlException as exc:
        line = _line_of(data, b"<!DOCTYPE") or _line_of(data, b"<!ENTITY")
        raise SSPError(f"DTD/entity declarations are not allowed in SSP files "
                       f"(entity expansion): {exc}", display, line) from None
    except DET.ParseError as exc:
        raise SSPError(f"malformed XML: {exc}", display, getattr(exc, "position", (None,))[0]
                       ) from None
    try:
        root = etree.fromstring(data, etree.XMLParser(**_PARSER))
    except etree.XMLSyntaxError as exc:
        raise SSPError(f"malformed XML: {exc.msg}", display, exc.lineno) from None
    return root.getroottree()


def _line_of(data, needle):
    i = data.find(needle)
    return None if i < 0 else data.count(b"\n", 0, i) + 1


def _read_xml_file(path, display):
    try:
        size = os.path.getsize(path)
        if size > MAX_XML_BYTES:
            raise SSPError(f"XML file of {size} bytes is larger than {MAX_XML_BYTES}", display)
        data = Path(path).read_bytes()
    except OSError as exc:
        raise SSPError(f"cannot read: {exc.strerror or exc}", display) from None
    return parse_xml(data, display)


@functools.lru_cache(maxsize=None)
def _schema(name):
    import fmpy
    folder = Path(fmpy.__file__).parent / "ssp" / "schema"
    return etree.XMLSchema(etree.parse(str(folder / name)))


def _conforms(tree_or_element, xsd, display, report):
    """Validate against an SSP 1.0 schema of fmpy; report each error. True if valid."""
    schema = _schema(xsd)
    if schema.validate(tree_or_element):
        return True
    for e in schema.error_log:
        report(f"not valid SSP 1.0 ({xsd}): {e.message}", display, e.line)
    return False


# -- archives -----------------------------------------------------------------
def safe_extract(zip_path, dest, display=None):
    """Extract the zip *zip_path* into the folder *dest*, refusing unsafe entries.

    Raises
    ------
    SSPError
        Not a zip file, a corrupt entry, an entry escaping *dest* (absolute
        path, drive letter, ``..``, backslash, symbolic link), too many entries
        or too many bytes.
    """
    display = display or str(zip_path)
    dest = Path(dest)
    root = dest.resolve()
    try:
        zf = zipfile.ZipFile(zip_path)
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise SSPError(f"not a valid .ssp (zip) archive: {exc}", display) from None
    with zf:
        infos = zf.infolist()
        if len(infos) > MAX_ARCHIVE_ENTRIES:
            raise SSPError(f"archive has {len(infos)} entries (more than "
                           f"{MAX_ARCHIVE_ENTRIES})", display)
        total = sum(i.file_size for i in infos)
        if total > MAX_ARCHIVE_BYTES:
            raise SSPError(f"archive would extract to {total} bytes (more than "
                           f"{MAX_ARCHIVE_BYTES})", display)
        for info in infos:
            name = info.filename
            parts = PurePosixPath(name).parts
            bad = ("\\" in name or name.startswith("/") or re.match(r"^[A-Za-z]:", name)
                   or ".." in parts or "\x00" in name)
            if not bad:
                target = (dest / name).resolve()
                bad = target != root and root not in target.parents
            if bad:
                raise SSPError(f"zip entry {name!r} would escape the extraction folder "
                               "(zip slip); refusing to extract", display)
            if stat.S_ISLNK(info.external_attr >> 16):
                raise SSPError(f"zip entry {name!r} is a symbolic link; refusing to extract",
                               display)
        for info in infos:
            target = dest / info.filename
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                with zf.open(info) as src, open(target, "wb") as out:
                    shutil.copyfileobj(src, out, 2**20)
            except (zipfile.BadZipFile, zlib.error, OSError, EOFError,
                    NotImplementedError) as exc:
                raise SSPError(f"corrupt zip entry {info.filename!r}: {exc}", display) from None


@dataclass
class _Source:
    ssd: Path                 # the .ssd file on disk
    base: Path                # folder relative sources resolve against
    archive: object = None    # TemporaryDirectory of an extracted .ssp
    label: str = ""           # how the origin is named in messages

    def display(self, path):
        """Name of *path* in messages: inside an archive, ``archive[member]``."""
        if self.archive is None:
            return str(path)
        try:
            rel = Path(path).resolve().relative_to(self.base.resolve())
        except ValueError:
            return str(path)
        return f"{self.label}[{rel.as_posix()}]"


def _open(path):
    path = Path(path)
    if not path.exists():
        raise SSPError("no such file or folder", path)
    if path.is_dir():
        ssd = path / SSD_NAME
        if not ssd.is_file():
            raise SSPError(f"folder has no {SSD_NAME}", path)
        return _Source(ssd, path, label=str(path))
    if path.suffix.lower() == ".ssd":
        return _Source(path, path.parent, label=str(path))
    if not zipfile.is_zipfile(path):
        raise SSPError("not a valid .ssp (zip) archive (file is corrupt or not a zip)", path)
    tmp = tempfile.TemporaryDirectory(prefix="formation_ssp_")
    try:
        safe_extract(path, tmp.name, str(path))
        ssd = Path(tmp.name) / SSD_NAME
        if not ssd.is_file():
            raise SSPError(f"archive has no {SSD_NAME} at its root", path)
    except BaseException:
        tmp.cleanup()
        raise
    return _Source(ssd, Path(tmp.name), archive=tmp, label=str(path))


# -- FMUs ---------------------------------------------------------------------
def _resolve_source(source, src, fmu_search, where, report):
    """Local path of a component's FMU, or None (reported)."""
    parsed = urlparse(source)
    if len(parsed.scheme) > 1:
        if parsed.scheme != "file":
            report(f"{where}: source {source!r}: only relative paths and file: URIs are "
                   "supported (no network access)", *_where_loc(where))
            return None
        rel = Path(unquote(parsed.path))
    else:
        rel = Path(unquote(source))
    cand = rel if rel.is_absolute() else src.base / rel
    if src.archive is not None and not rel.is_absolute():
        root = src.base.resolve()
        if root not in cand.resolve().parents:
            report(f"{where}: source {source!r} points outside the archive",
                   *_where_loc(where))
            return None
    if cand.exists():
        return cand
    for d in fmu_search:
        c = Path(d) / rel.name
        if c.exists():
            return c
    looked = [str(cand)] + [str(Path(d) / rel.name) for d in fmu_search]
    report(f"{where}: FMU {source!r} not found (looked for {', '.join(looked)}; "
           "run `formation build`)", *_where_loc(where))
    return None


def _where_loc(where):
    """(file, line) carried by a :class:`_Where`, else (None, None)."""
    return (where.file, where.line) if isinstance(where, _Where) else (None, None)


class _Where(str):
    """A description of an element ("Component 'leader'") that knows its file and line."""

    def __new__(cls, text, file, line):
        s = super().__new__(cls, text)
        s.file, s.line = file, line
        return s


def _model_description(fmu, where, report, cache):
    """fmpy's ModelDescription of *fmu* (cached), or None (reported)."""
    key = str(Path(fmu).resolve())
    if key in cache:
        return cache[key]
    from fmpy import read_model_description
    md = None
    try:
        if Path(fmu).is_dir():
            data = (Path(fmu) / "modelDescription.xml").read_bytes()
        else:
            with zipfile.ZipFile(fmu) as z:
                data = z.read("modelDescription.xml")
        parse_xml(data, f"{fmu}[modelDescription.xml]")
        md = read_model_description(str(fmu), validate=False)
    except SSPError as exc:
        report(f"{where}: {exc}", *_where_loc(where))
    except (zipfile.BadZipFile, KeyError, OSError, EOFError) as exc:
        report(f"{where}: FMU {fmu} is corrupt or has no modelDescription.xml ({exc})",
               *_where_loc(where))
    except Exception as exc:   # fmpy raises plain Exception for a bad modelDescription
        report(f"{where}: fmpy cannot read the model description of {fmu}: {exc}",
               *_where_loc(where))
    if md is not None and (md.fmiVersion != "2.0" or md.coSimulation is None):
        report(f"{where}: {fmu} is not an FMI 2.0 co-simulation FMU "
               f"(fmiVersion {md.fmiVersion}, co-simulation "
               f"{'yes' if md.coSimulation else 'no'})", *_where_loc(where))
        md = None
    cache[key] = md
    return md


# -- parameters ---------------------------------------------------------------
@dataclass
class _Param:
    name: str
    type: str
    text: str
    unit: object
    file: str
    line: int


def _parameter_set(el, display):
    """The parameters of an ``ssv:ParameterSet`` element."""
    out = []
    for p in el.findall("ssv:Parameters/ssv:Parameter", NS):
        value = next((c for c in p if etree.QName(c).namespace == NS["ssv"]
                      and _local(c) in TYPES), None)
        if value is None:
            continue   # rejected by the schema already
        out.append(_Param(p.get("name"), _local(value), value.get("value"), value.get("unit"),
                          display, p.sourceline))
    return out


def _bindings(el, owner, src, display, report):
    """Parameters of every ParameterBinding of *el*, in order (later ones win)."""
    params = []
    for b in el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        where = f"{owner}: ParameterBinding"
        btype = b.get("type", SSV_TYPE)
        if btype != SSV_TYPE:
            report(f"{where}: type {btype!r} is not supported (only {SSV_TYPE})",
                   display, b.sourceline)
            continue
        if b.find("ssd:ParameterMapping", NS) is not None:
            report(f"{where}: ParameterMapping is not supported", display, b.sourceline)
            continue
        if b.get("sourceBase", "SSD") != "SSD":
            report(f"{where}: sourceBase {b.get('sourceBase')!r} is not supported",
                   display, b.sourceline)
            continue
        prefix = b.get("prefix", "")
        found = []
        source = b.get("source")
        if source:
            parsed = urlparse(source)
            rel = Path(unquote(parsed.path if len(parsed.scheme) > 1 else source))
            if len(parsed.scheme) > 1 and parsed.scheme != "file":
                report(f"{where}: source {source!r}: only relative paths and file: URIs are "
                       "supported", display, b.sourceline)
                continue
            path = rel if rel.is_absolute() else src.ssd.parent / rel
            if src.archive is not None and src.base.resolve() not in path.resolve().parents:
                report(f"{where}: source {source!r} points outside the archive",
                       display, b.sourceline)
                continue
            if not path.is_file():
                report(f"{where}: parameter file {source!r} not found", display, b.sourceline)
                continue
            ssv_display = src.display(path)
            tree = _read_xml_file(path, ssv_display)
            if etree.QName(tree.getroot()).localname != "ParameterSet":
                report(f"root element is {tree.getroot().tag}, not ssv:ParameterSet",
                       ssv_display, tree.getroot().sourceline)
                continue
            if not _conforms(tree, "SystemStructureParameterValues.xsd", ssv_display, report):
                continue
            found = _parameter_set(tree.getroot(), ssv_display)
        else:
            sets = b.findall("ssd:ParameterValues/ssv:ParameterSet", NS)
            if not sets:
                report(f"{where}: neither a source nor an inline ssv:ParameterSet",
                       display, b.sourceline)
                continue
            for s in sets:
                if _conforms(s, "SystemStructureParameterValues.xsd", display, report):
                    found += _parameter_set(s, display)
        for p in found:
            p.name = prefix + p.name
        params += found
    return params


def _convert(p, var_type, component, report):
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
            return int(text)
        if var_type == "Boolean":
            return text.strip() in ("true", "1")
        if var_type == "String":
            return text
    except (TypeError, ValueError):
        report(f"{where}: value {text!r} is not a valid {var_type}", p.file, p.line)
        return None
    report(f"{where}: {var_type} parameters are not supported", p.file, p.line)
    return None


# -- the reader ---------------------------------------------------------------
def _connector_type(c):
    t = next((x for x in c if etree.QName(x).namespace == NS["ssc"] and _local(x) in TYPES),
             None)
    if t is None:
        return None, None
    return _local(t), t.get("unit")


#: Where a folder's or an .ssd's FMUs are looked for when their source does not
#: exist (relative to the working directory): what ``formation build`` makes.
DEFAULT_FMU_SEARCH = ("build/fmus",)


def _read(path, fmu_search, report, check_fmus=True):
    src = _open(path)
    if fmu_search is None:
        fmu_search = () if src.archive is not None else DEFAULT_FMU_SEARCH
    try:
        return _read_source(path, src, tuple(fmu_search), report, check_fmus)
    except BaseException:
        if src.archive is not None:
            src.archive.cleanup()
        raise


def _read_source(path, src, fmu_search, report, check_fmus):
    display = src.display(src.ssd)
    tree = _read_xml_file(src.ssd, display)
    root = tree.getroot()
    if root.tag != _q("ssd", "SystemStructureDescription"):
        raise SSPError(f"root element is {root.tag}, not ssd:SystemStructureDescription "
                       f"(namespace {NS['ssd']})", display, root.sourceline)
    if not _conforms(tree, "SystemStructureDescription.xsd", display, report):
        return None
    sys_el = root.find("ssd:System", NS)
    sys_name = sys_el.get("name")
    for tag, what in (("ssd:Elements/ssd:System", "nested systems"),
                      ("ssd:Elements/ssd:SignalDictionaryReference", "signal dictionaries"),
                      ("ssd:SignalDictionaries", "signal dictionaries"),
                      ("ssd:Connectors/ssd:Connector", "system connectors")):
        for el in sys_el.findall(tag, NS):
            report(f"System {sys_name!r}: {what} are not supported "
                   f"({etree.QName(el).localname} {el.get('name')!r})", display, el.sourceline)

    md_cache = {}
    components = {}
    variables = {}           # component -> {name: fmpy ScalarVariable} (if the FMU was read)
    elements = {}            # component -> element (for line numbers)
    params = {}              # component -> list of _Param
    for el in sys_el.findall("ssd:Elements/ssd:Component", NS):
        name = el.get("name")
        where = _Where(f"Component {name!r}", display, el.sourceline)
        if name in components:
            report(f"{where}: duplicate component name", display, el.sourceline)
            continue
        ctype = el.get("type", FMU_TYPE)
        if ctype != FMU_TYPE:
            report(f"{where}: type {ctype!r} is not supported (only FMUs, {FMU_TYPE})",
                   display, el.sourceline)
            continue
        source = el.get("source")
        fmu = _resolve_source(source, src, fmu_search, where, report)
        md = None
        if fmu is not None and check_fmus:
            md = _model_description(fmu, where, report, md_cache)
        mvars = {v.name: v for v in md.modelVariables} if md is not None else None
        connectors = []
        seen = set()
        for c in el.findall("ssd:Connectors/ssd:Connector", NS):
            cname, kind = c.get("name"), c.get("kind")
            cwhere = f"Connector {name}.{cname}"
            if cname in seen:
                report(f"{cwhere}: declared twice", display, c.sourceline)
                continue
            seen.add(cname)
            ctype_, unit = _connector_type(c)
            if mvars is not None:
                var = mvars.get(cname)
                if var is None:
                    report(f"{cwhere}: unknown connector: {Path(source).name} has no "
                           f"variable {cname!r}", display, c.sourceline)
                    continue
                want = KIND_CAUSALITY.get(kind)
                if want is None:
                    report(f"{cwhere}: kind {kind!r} has no FMI 2.0 equivalent",
                           display, c.sourceline)
                    continue
                if var.causality != want:
                    report(f"{cwhere}: kind {kind!r} but the FMU variable has causality "
                           f"{var.causality!r} (causality mismatch)", display, c.sourceline)
                    continue
                if ctype_ is not None and ctype_ != var.type:
                    report(f"{cwhere}: type {ctype_} but the FMU variable is {var.type} "
                           "(type mismatch)", display, c.sourceline)
                    continue
                if unit and var.unit and unit != var.unit:
                    report(f"{cwhere}: unit {unit!r} but the FMU variable has unit "
                           f"{var.unit!r} (unit conversion is not supported)",
                           display, c.sourceline)
                    continue
                ctype_ = ctype_ or var.type
                unit = unit or var.unit
            connectors.append(Connector(cname, kind, ctype_ or "Real", unit))
        components[name] = Component(name=name, source=source, fmu=fmu,
                                     connectors=connectors,
                                     model=md.coSimulation.modelIdentifier if md else None)
        variables[name] = mvars
        elements[name] = el
        params[name] = _bindings(el, f"Component {name!r}", src, display, report)

    # system-level bindings: hierarchical names component.variable, take precedence
    for p in _bindings(sys_el, f"System {sys_name!r}", src, display, report):
        comp, dot, var = p.name.partition(".")
        if not dot or comp not in components:
            report(f"Parameter {p.name!r} of a system-level binding: no component "
                   f"{comp!r} in system {sys_name!r} (unknown component)", p.file, p.line)
            continue
        p.name = var
        params[comp].append(p)

    for name, comp in components.items():
        mvars = variables[name]
        for p in params[name]:
            if mvars is None:
                value = _convert(p, p.type, name, report)
            else:
                var = mvars.get(p.name)
                if var is None:
                    report(f"Parameter {p.name!r} for component {name!r}: unknown parameter: "
                           f"{Path(comp.source).name} has no variable {p.name!r}",
                           p.file, p.line)
                    continue
                if var.causality not in ("parameter", "input") or var.variability == "constant":
                    report(f"Parameter {p.name!r} for component {name!r}: the FMU variable "
                           f"has causality {var.causality!r}, variability "
                           f"{var.variability!r} and cannot be set (causality mismatch)",
                           p.file, p.line)
                    continue
                if p.unit and var.unit and p.unit != var.unit:
                    report(f"Parameter {p.name!r} for component {name!r}: unit {p.unit!r} "
                           f"but the FMU variable has unit {var.unit!r} (unit conversion "
                           "is not supported)", p.file, p.line)
                    continue
                value = _convert(p, var.type, name, report)
            if value is not None:
                comp.parameters[p.name] = value

    connections = []
    fed = {}
    for c in sys_el.findall("ssd:Connections/ssd:Connection", NS):
        a, ac = c.get("startElement"), c.get("startConnector")
        b, bc = c.get("endElement"), c.get("endConnector")
        text = f"Connection {a or ''}.{ac} -> {b or ''}.{bc}"
        line = c.sourceline
        if a is None or b is None:
            report(f"{text}: connections to system connectors are not supported",
                   display, line)
            continue
        if len(c):
            report(f"{text}: {_local(c[0])} on connections is not supported", display, line)
            continue
        ends = []
        for element, connector, role in ((a, ac, "start"), (b, bc, "end")):
            comp = components.get(element)
            if comp is None:
                report(f"{text}: unknown component {element!r}", display, line)
                break
            con = next((x for x in comp.connectors if x.name == connector), None)
            if con is None:
                report(f"{text}: unknown connector {element}.{connector} (component "
                       f"{element!r} declares no such connector)", display, line)
                break
            ends.append(con)
        if len(ends) < 2:
            continue
        start, end = ends
        if start.kind != "output":
            report(f"{text}: starts at {a}.{ac}, which is an {start.kind}, not an output "
                   "(causality mismatch)", display, line)
            continue
        if end.kind != "input":
            report(f"{text}: ends at {b}.{bc}, which is an {end.kind}, not an input "
                   "(connection into an output or parameter)", display, line)
            continue
        if start.type != end.type:
            report(f"{text}: {start.type} into {end.type} (type mismatch)", display, line)
            continue
        if start.unit and end.unit and start.unit != end.unit:
            report(f"{text}: unit {start.unit!r} into {end.unit!r} (unit conversion is not "
                   "supported)", display, line)
            continue
        if (b, bc) in fed:
            report(f"{text}: input {b}.{bc} is already connected (line {fed[(b, bc)]})",
                   display, line)
            continue
        fed[(b, bc)] = line
        connections.append(Connection(a, ac, b, bc))

    experiment = _experiment(root, display, report)
    return System(name=sys_name, components=components, connections=connections,
                  experiment=experiment, path=Path(path), workdir=src.archive)


def _experiment(root, display, report):
    exp = Experiment()
    de = root.find("ssd:DefaultExperiment", NS)
    if de is None:
        return exp
    exp.start_time = float(de.get("startTime", "0"))
    if de.get("stopTime") is not None:
        exp.stop_time = float(de.get("stopTime"))
    own = de.find(f"ssd:Annotations/ssc:Annotation[@type='{EXPERIMENT_ANNOTATION}']", NS)
    step_el = None
    if own is not None:
        step_el, attr = own.find("ffmu:Experiment", NS), "stepSize"
    if step_el is None:
        osp = de.find(f"ssd:Annotations/ssc:Annotation[@type='{OSP_ANNOTATION}']", NS)
        if osp is not None:
            step_el, attr = osp.find("osp:Algorithm/osp:FixedStepAlgorithm", NS), "baseStepSize"
    if step_el is not None:
        text = step_el.get(attr)
        try:
            step = float(text)
        except (TypeError, ValueError):
            step = math.nan
        if not (math.isfinite(step) and step > 0):
            report(f"DefaultExperiment: step size {attr}={text!r} is not a positive number",
                   display, step_el.sourceline)
        else:
            exp.step_size = step
    for name, value in (("startTime", exp.start_time), ("stopTime", exp.stop_time)):
        if value is not None and not math.isfinite(value):
            report(f"DefaultExperiment: {name}={value!r} is not finite", display, de.sourceline)
    if exp.stop_time is not None and exp.stop_time <= exp.start_time:
        report(f"DefaultExperiment: stopTime={exp.stop_time!r} is not after "
               f"startTime={exp.start_time!r}", display, de.sourceline)
    return exp


def read_system(path, fmu_search=None, check_fmus=True):
    """Read an SSP 1.0 system into a :class:`~formation_fmu.ssp.model.System`.

    This is the stable interface of the SSP package; the runner uses only this.

    Parameters
    ----------
    path : str or Path
        An ``.ssp`` archive, a folder holding ``SystemStructure.ssd``, or an
        ``.ssd`` file.  An archive is extracted (safely) into a temporary
        folder that lives as long as the returned System (``System.workdir``).
    fmu_search : sequence of path, optional
        Folders searched, by file name, for a component's FMU when its
        ``source`` does not exist relative to the .ssd.  Default: for a folder
        or an .ssd, :data:`DEFAULT_FMU_SEARCH` (``build/fmus`` of the working
        directory, so the committed ``ssp/`` folder, which holds no FMUs, runs
        after ``formation build``); for an .ssp, nothing (an archive carries
        its FMUs).  ``()`` turns the search off.
    check_fmus : bool
        Read every FMU's modelDescription.xml and check connectors and
        parameters against it (default).  With False, names and types are
        taken from the SSD as written.

    Returns
    -------
    System
        ``components``: name -> Component with ``fmu`` (local .fmu path),
        ``model`` (modelIdentifier), ``connectors`` (kind, type and unit,
        completed from the FMU) and ``parameters``: variable name -> value
        (float, int, bool or str) after applying every ParameterBinding in SSP
        order (component-level bindings in document order, later ones winning,
        then system-level bindings ``component.variable``, which take
        precedence).  Start values of inputs are bindings too (an SSP 1.0
        connector has no start attribute); variables no binding names keep
        the FMU's own start values and are not listed.  ``connections``: output -> input, in document order.
        ``experiment``: DefaultExperiment startTime (default 0.0) and stopTime
        (None if absent); step_size from the ``org.formation-fmu.experiment``
        annotation, else from libcosim's ``osp:FixedStepAlgorithm``, else None.

    Raises
    ------
    SSPError
        At the first problem, naming the file (``archive.ssp[member]`` for
        files inside an archive), the line and the offending element and value.
    """
    return _read(path, fmu_search, _Report(strict=True), check_fmus)


def validate_system(path, fmu_search=None, check_fmus=True):
    """Every problem of an SSP system, as readable strings (empty if it is fine).

    Same checks as :func:`read_system` but collecting the problems instead of
    stopping at the first one (a problem that makes the rest unreadable, such
    as malformed XML, ends the list).  Each string starts with
    ``file:line:``.
    """
    report = _Report(strict=False)
    try:
        system = _read(path, fmu_search, report, check_fmus)
        if system is not None and system.workdir is not None:
            system.workdir.cleanup()
    except SSPError as exc:
        report.problems.append(str(exc))
    return report.problems
