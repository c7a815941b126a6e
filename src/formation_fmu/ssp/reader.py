"""Read an SSP 1.0 system (.ssp archive, folder or .ssd file) into a :class:`System`.

The reader is the interface between the SSP files and the co-simulation
runner: it resolves everything the runner would otherwise need XML for, and
checks the files against the SSP 1.0 schemas and against the FMUs'
modelDescription.xml, so that a mistake in an SSP file is reported before any
FMU is instantiated, with the file, the line and the offending name.

Its parts: :mod:`.source` opens the path (an archive extracted safely),
:mod:`.safexml` parses and validates XML, :mod:`.fmus` resolves each
component's FMU and reads its model description, :mod:`.bindings` reads the
parameter values; this module walks the .ssd: components and their
connectors, parameters, connections, the DefaultExperiment.

Supported: one flat ``ssd:System`` of FMI 2.0 co-simulation FMU components;
ParameterBindings on components and on the system, from .ssv files or inline
(``ssd:ParameterValues/ssv:ParameterSet``), with ``prefix``; connections from
an output to an input of the same type.  Not supported (reported as errors
rather than silently ignored): nested systems, system connectors, signal
dictionaries, ParameterMapping, connection transformations, unit conversion.
"""
import math
import unicodedata
from pathlib import Path

from . import systemcache
from .bindings import TYPES, bindings, convert
from .errors import SSPError
from .fmu_files import Where, model_description, resolve_fmu
from .model import Component, Connection, Connector, Experiment, System
from .safexml import conforms, local_name, namespace, parse_xml, read_xml_digest  # noqa: F401  (parse_xml)
from .source import open_source, safe_extract  # noqa: F401  (safe_extract: part of the interface)
from .names import EXPERIMENT_ANNOTATION, NS, OSP_ANNOTATION

#: SSD connector kind -> FMI 2.0 causality it must have.
KIND_CAUSALITY = {"input": "input", "output": "output", "parameter": "parameter",
                  "calculatedParameter": "calculatedParameter"}
FMU_TYPE = "application/x-fmu-sharedlibrary"
#: Where a folder's or an .ssd's FMUs are looked for when their source does not
#: exist (relative to the working directory): what ``formation build`` makes.
DEFAULT_FMU_SEARCH = ("build/fmus",)
#: What the reader refuses inside an ssd:System: (path, what it is).
UNSUPPORTED = (("ssd:Elements/ssd:System", "nested systems"),
               ("ssd:Elements/ssd:SignalDictionaryReference", "signal dictionaries"),
               ("ssd:SignalDictionaries", "signal dictionaries"),
               ("ssd:Connectors/ssd:Connector", "system connectors"))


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


def _read(path, fmu_search, report, check_fmus=True):
    src = open_source(path)
    if fmu_search is None:
        fmu_search = () if src.archive is not None else DEFAULT_FMU_SEARCH
    # an archive read without a problem before: its System from the disk cache (systemcache;
    # an archive carries its FMUs, fmu_search is not used for it)
    kept = report.strict and src.archive is not None
    try:
        system = systemcache.load(path, src, check_fmus) if kept else None
        if system is None:
            system = _SsdReader(src, tuple(fmu_search), report, check_fmus).read(path)
            if kept:
                systemcache.store(system, src, check_fmus)
        return system
    except BaseException:
        if src.archive is not None:
            src.archive.cleanup()
        raise


class _SsdReader:
    """One pass over a SystemStructure.ssd: each method reads one part of it."""

    def __init__(self, src, fmu_search, report, check_fmus):
        self.src, self.fmu_search, self.report, self.check_fmus = (src, fmu_search, report,
                                                                    check_fmus)
        self.display = src.display(src.ssd)
        self.md_cache = {}
        self.components = {}
        self.variables = {}      # component -> {name: fmpy ScalarVariable} (if the FMU was read)
        self.params = {}         # component -> list of bindings.Param
        self.notes = []

    def read(self, path):
        """The System, or None when the .ssd does not conform to the schema (reported)."""
        display, report = self.display, self.report
        tree, digest = read_xml_digest(self.src.ssd, display)
        root = tree.getroot()
        if root.tag != f"{{{NS['ssd']}}}SystemStructureDescription":
            raise SSPError(f"root element is {root.tag}, not ssd:SystemStructureDescription "
                           f"(namespace {NS['ssd']})", display, root.sourceline)
        if not conforms(tree, "SystemStructureDescription.xsd", display, report, digest):
            return None
        sys_el = root.find("ssd:System", NS)
        name = sys_el.get("name")
        _check_name(name, "System", sys_el, display, report)
        for tag, what in UNSUPPORTED:
            for el in sys_el.findall(tag, NS):
                report(f"System {name!r}: {what} are not supported "
                       f"({local_name(el)} {el.get('name')!r})", display, el.sourceline)
        for el in sys_el.findall("ssd:Elements/ssd:Component", NS):
            self.component(el)
        self.system_bindings(sys_el, name)
        for comp in self.components.values():
            self.apply_parameters(comp)
        connections = self.connections(sys_el)
        return System(name=name, components=self.components, connections=connections,
                      experiment=_experiment(root, display, report), path=Path(path),
                      workdir=self.src.archive, notes=self.notes)

    def note(self, text):
        """Keep *text* for ``System.notes`` (once: components share FMU files)."""
        if text not in self.notes:
            self.notes.append(text)

    # -- components --------------------------------------------------------------
    def component(self, el):
        """One ssd:Component: its FMU, its connectors (checked against the FMU), its bindings."""
        display, report = self.display, self.report
        name = el.get("name")
        where = Where(f"Component {name!r}", display, el.sourceline)
        if name in self.components:
            report(f"{where}: duplicate component name", display, el.sourceline)
            return
        if not _check_name(name, "Component", el, display, report):
            return
        ctype = el.get("type", FMU_TYPE)
        if ctype != FMU_TYPE:
            report(f"{where}: type {ctype!r} is not supported (only FMUs, {FMU_TYPE})",
                   display, el.sourceline)
            return
        source = el.get("source")
        fmu = resolve_fmu(source, self.src, self.fmu_search, where, report, self.note)
        md = digest = None
        if fmu is not None and self.check_fmus:
            md, digest = model_description(fmu, where, report, self.md_cache, self.src)
        mvars = {v.name: v for v in md.modelVariables} if md is not None else None
        connectors = []
        seen = set()
        for c in el.findall("ssd:Connectors/ssd:Connector", NS):
            cname = c.get("name")
            if cname in seen:
                report(f"Connector {name}.{cname}: declared twice", display, c.sourceline)
                continue
            seen.add(cname)
            connector = self.connector(c, name, source, mvars)
            if connector is not None:
                connectors.append(connector)
        self.components[name] = Component(name=name, source=source, fmu=fmu,
                                          connectors=connectors,
                                          model=md.coSimulation.modelIdentifier if md else None,
                                          fmu_display=None if fmu is None
                                          else self.src.display(fmu), fmu_digest=digest)
        self.variables[name] = mvars
        self.params[name] = bindings(el, f"Component {name!r}", self.src, display, report)

    def connector(self, c, component, source, mvars):
        """One ssd:Connector, completed from the FMU variable (*mvars*), or None (reported)."""
        display, report = self.display, self.report
        cname, kind = c.get("name"), c.get("kind")
        cwhere = f"Connector {component}.{cname}"
        ctype, unit = _connector_type(c)
        if mvars is not None:
            var = mvars.get(cname)
            if var is None:
                report(f"{cwhere}: unknown connector: {Path(source).name} has no "
                       f"variable {cname!r}", display, c.sourceline)
                return None
            want = KIND_CAUSALITY.get(kind)
            if want is None:
                report(f"{cwhere}: kind {kind!r} has no FMI 2.0 equivalent",
                       display, c.sourceline)
                return None
            if var.causality != want:
                report(f"{cwhere}: kind {kind!r} but the FMU variable has causality "
                       f"{var.causality!r} (causality mismatch)", display, c.sourceline)
                return None
            if ctype is not None and ctype != var.type:
                report(f"{cwhere}: type {ctype} but the FMU variable is {var.type} "
                       "(type mismatch)", display, c.sourceline)
                return None
            if unit and var.unit and unit != var.unit:
                report(f"{cwhere}: unit {unit!r} but the FMU variable has unit "
                       f"{var.unit!r} (unit conversion is not supported)",
                       display, c.sourceline)
                return None
            ctype = ctype or var.type
            unit = unit or var.unit
        return Connector(cname, kind, ctype or "Real", unit)

    # -- parameters --------------------------------------------------------------
    def system_bindings(self, sys_el, sys_name):
        """System-level bindings: hierarchical names component.variable, applied last (they win)."""
        for p in bindings(sys_el, f"System {sys_name!r}", self.src, self.display, self.report):
            comp, dot, var = p.name.partition(".")
            if not dot or comp not in self.components:
                self.report(f"Parameter {p.name!r} of a system-level binding: no component "
                            f"{comp!r} in system {sys_name!r} (unknown component)", p.file, p.line)
                continue
            p.name = var
            self.params[comp].append(p)

    def apply_parameters(self, comp):
        """``comp.parameters`` from its bindings in order, each checked against its FMU variable."""
        report, name, mvars = self.report, comp.name, self.variables[comp.name]
        for p in self.params[name]:
            if mvars is None:
                value = convert(p, p.type, name, report)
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
                value = convert(p, var.type, name, report)
            if value is not None:
                comp.parameters[p.name] = value

    # -- connections -------------------------------------------------------------
    def connections(self, sys_el):
        """Every valid ssd:Connection, in document order."""
        out = []
        fed = {}                 # (component, input) -> line of the connection feeding it
        for c in sys_el.findall("ssd:Connections/ssd:Connection", NS):
            con = self.connection(c, fed)
            if con is not None:
                fed[(con.end_element, con.end_connector)] = c.sourceline
                out.append(con)
        return out

    def connection(self, c, fed):
        """One ssd:Connection checked (ends, causality, type, unit, one source), or None."""
        display, report = self.display, self.report
        a, ac = c.get("startElement"), c.get("startConnector")
        b, bc = c.get("endElement"), c.get("endConnector")
        text = f"Connection {a or ''}.{ac} -> {b or ''}.{bc}"
        line = c.sourceline
        if a is None or b is None:
            report(f"{text}: connections to system connectors are not supported",
                   display, line)
            return None
        if len(c):
            report(f"{text}: {local_name(c[0])} on connections is not supported", display, line)
            return None
        ends = []
        for element, connector in ((a, ac), (b, bc)):
            comp = self.components.get(element)
            if comp is None:
                report(f"{text}: unknown component {element!r}", display, line)
                return None
            con = next((x for x in comp.connectors if x.name == connector), None)
            if con is None:
                report(f"{text}: unknown connector {element}.{connector} (component "
                       f"{element!r} declares no such connector)", display, line)
                return None
            ends.append(con)
        start, end = ends
        if start.kind != "output":
            report(f"{text}: starts at {a}.{ac}, which is an {start.kind}, not an output "
                   "(causality mismatch)", display, line)
        elif end.kind != "input":
            report(f"{text}: ends at {b}.{bc}, which is an {end.kind}, not an input "
                   "(connection into an output or parameter)", display, line)
        elif start.type != end.type:
            report(f"{text}: {start.type} into {end.type} (type mismatch)", display, line)
        elif start.unit and end.unit and start.unit != end.unit:
            report(f"{text}: unit {start.unit!r} into {end.unit!r} (unit conversion is not "
                   "supported)", display, line)
        elif (b, bc) in fed:
            report(f"{text}: input {b}.{bc} is already connected (line {fed[(b, bc)]})",
                   display, line)
        else:
            return Connection(a, ac, b, bc)
        return None


def _check_name(name, element, el, display, report):
    """False (reported) if the System's or a Component's *name* holds a control character.

    A line break or another control character (C0, DEL, C1) in a name would
    break the one-line messages, the CSV header and the summary.
    """
    bad = next((ch for ch in name or "" if unicodedata.category(ch) == "Cc"), None)
    if bad is None:
        return True
    report(f"{element} {name!r}: the name holds the control character {bad!r} "
           f"(U+{ord(bad):04X}); names must be printable", display, el.sourceline)
    return False


def _connector_type(c):
    t = next((x for x in c if namespace(x) == NS["ssc"] and local_name(x) in TYPES),
             None)
    if t is None:
        return None, None
    return local_name(t), t.get("unit")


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
        after ``formation build``), and ``System.notes`` says which FMU was
        taken from where.  Never for an .ssp: an archive carries its FMUs,
        one missing is an error.  ``()`` turns the search off.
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
        At the first problem, naming the file (``archive.ssp!/member`` for
        files inside an archive), the line and the offending element and value.
    """
    return _read(path, fmu_search, _Report(strict=True), check_fmus)


def validate_system(path, fmu_search=None, check_fmus=True, notes=None):
    """Every problem of an SSP system, as readable strings (empty if it is fine).

    Same checks as :func:`read_system` but collecting the problems instead of
    stopping at the first one (a problem that makes the rest unreadable, such
    as malformed XML, ends the list).  Each string starts with
    ``file:line:``.  *notes*, a list, receives the reader's notes
    (``System.notes``).
    """
    report = _Report(strict=False)
    try:
        system = _read(path, fmu_search, report, check_fmus)
        if system is not None and notes is not None:
            notes += system.notes
        if system is not None and system.workdir is not None:
            system.workdir.cleanup()
    except SSPError as exc:
        report.problems.append(str(exc))
    return report.problems
