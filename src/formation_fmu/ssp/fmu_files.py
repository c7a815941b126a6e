"""The FMUs of a system: a component's ``source`` resolved to a local file, its model description.

A source is a relative path or a ``file:`` URI (no network); inside an
archive it may not point outside it, however written
(:meth:`formation_fmu.ssp.source.Source.locate`), and the FMU must be there.
Model descriptions are parsed safely (:func:`formation_fmu.ssp.safexml.parse_xml`)
after the FMU archive was checked (:mod:`formation_fmu.zipsafe`) and before
fmpy reads them, and must be FMI 2.0 co-simulation.
"""
from pathlib import Path

from .. import diskcache, zipsafe
from .errors import SSPError
from .safexml import MAX_XML_BYTES, parse_xml


def resolve_fmu(source, src, fmu_search, where, report, note=None):
    """Local path of a component's FMU, or None (reported).

    Inside an archive the FMU must be in the archive (any ``source`` pointing
    elsewhere is refused, and *fmu_search* is not used: an .ssp carries its
    FMUs).  For a folder or an .ssd, a source that does not exist is looked
    for by file name in the *fmu_search* folders, and *note* (a callable)
    is told which file is used instead.
    """
    cand, problem = src.locate(source)
    if problem is not None:
        report(f"{where}: source {source!r} {problem}", *where_loc(where))
        return None
    if cand.exists():
        return cand
    if src.archive is not None:
        report(f"{where}: FMU {source!r} is not in the archive ({src.display(cand)}); an .ssp "
               "carries its FMUs", *where_loc(where))
        return None
    for d in fmu_search:
        c = Path(d) / cand.name
        if c.exists():
            if note is not None:
                note(f"FMU {source!r} is not in {src.label}; using {c}")
            return c
    looked = [str(cand)] + [str(Path(d) / cand.name) for d in fmu_search]
    report(f"{where}: FMU {source!r} not found (looked for {', '.join(looked)}; "
           "run `formation build`)", *where_loc(where))
    return None


def where_loc(where):
    """(file, line) carried by a :class:`Where`, else (None, None)."""
    return (where.file, where.line) if isinstance(where, Where) else (None, None)


class Where(str):
    """A description of an element ("Component 'leader'") that knows its file and line."""

    def __new__(cls, text, file, line):
        s = super().__new__(cls, text)
        s.file, s.line = file, line
        return s


#: ``{SHA-256 of an .fmu file: (model description, uncompressed size)}`` for the process:
#: model descriptions read and checked (safe XML, FMI 2.0 co-simulation) once per content.
_CHECKED = {}


def model_description(fmu, where, report, cache, src=None):
    """``(md, digest)``: fmpy's ModelDescription of *fmu* (as :func:`formation_fmu.diskcache.plain`
    copies it; cached) or None (reported), and
    the SHA-256 of the .fmu file (None for a folder, or when it cannot be read).

    The FMU archive is checked first (:mod:`formation_fmu.zipsafe`; inside an
    .ssp against the archive's budget); messages name it as *src* displays it
    (``archive.ssp!/resources/X.fmu``).  *cache* (one reader's) is keyed by
    the path; an .fmu file whose bytes were checked before in the process
    (:data:`_CHECKED`, keyed by its SHA-256) is not read again, only charged
    to the budget as its first reading was.  The digest of a file an archive's
    extraction just wrote is taken from it (``Source.digests``).
    """
    key = str(Path(fmu).resolve())
    if key in cache:
        return cache[key]
    display = src.display(fmu) if src is not None else str(fmu)
    budget = src.budget if src is not None and src.archive is not None else None
    md = digest = None
    try:
        if Path(fmu).is_dir():
            md = _read(fmu, display, None)
        else:
            digest = (src.digests.get(key) if src is not None else None) or zipsafe.digest(fmu)
            hit = _CHECKED.get(digest) or diskcache.load("reader", digest)
            if hit is not None:
                md, size = hit
                if budget is not None:
                    budget.take(size, display)
                _CHECKED[digest] = hit
            else:
                budget = budget or zipsafe.Budget()
                used = budget.used
                md = _read(fmu, display, budget)
                size = budget.used - used           # the archive's uncompressed size
    except (SSPError, zipsafe.ArchiveError) as exc:
        report(f"{where}: {exc}", *where_loc(where))
    except OSError as exc:
        report(f"{where}: FMU {display} has no readable modelDescription.xml "
               f"({exc.strerror or exc})", *where_loc(where))
    except Exception as exc:   # fmpy raises plain Exception for a bad modelDescription
        report(f"{where}: fmpy cannot read the model description of {display}: {exc}",
               *where_loc(where))
    if md is not None and (md.fmiVersion not in ("2.0", "3.0") or md.coSimulation is None):
        report(f"{where}: {display} is not an FMI 2.0 or 3.0 co-simulation FMU "
               f"(fmiVersion {md.fmiVersion}, co-simulation "
               f"{'yes' if md.coSimulation else 'no'})", *where_loc(where))
        md = None
    if md is not None and md.fmiVersion == "3.0":
        problem = normalize(md, display)         # Float64 -> Real, Int32 -> Integer
        if problem is not None:
            report(f"{where}: {problem}", *where_loc(where))
            md = None
    if md is not None and digest is not None and digest not in _CHECKED:
        _CHECKED[digest] = (md, size)
        diskcache.store("reader", digest, (md, size))
    cache[key] = md, digest
    return cache[key]


def charged(digest):
    """[bytes] what the FMU of SHA-256 *digest*, checked in this process, takes of its archive's
    budget (its uncompressed size), or None when it was not checked here."""
    hit = _CHECKED.get(digest)
    return None if hit is None else hit[1]


def _read(fmu, display, budget):
    """The model description of *fmu* (an .fmu or a folder), parsed safely, then by fmpy
    (:func:`formation_fmu.diskcache.plain`)."""
    from fmpy import read_model_description
    if Path(fmu).is_dir():
        data = (Path(fmu) / "modelDescription.xml").read_bytes()
    else:
        data = zipsafe.read(fmu, "modelDescription.xml", display, budget, MAX_XML_BYTES)
    parse_xml(data, zipsafe.member(display, "modelDescription.xml"))
    return diskcache.plain(read_model_description(str(fmu), validate=False))


#: FMI 3.0 types the runner moves -> the FMI 2.0 names the package uses (same C types).
FMI3_TYPES = {"Float64": "Real", "Int32": "Integer"}


def normalize(md, display):
    """*md* (fmpy's model description of an FMI 3.0 FMU) in the runner's terms, in place.

    Returns None, or the one line saying why the runner cannot run the FMU (a variable of
    another type or an array, other than the independent variable).  Normalizing twice
    (a description from a cache) changes nothing.
    """
    names = set(FMI3_TYPES.values())
    for v in md.modelVariables:
        if v.causality == "independent" or (v.type in names and not v.dimensions):
            continue
        if v.type not in FMI3_TYPES or v.dimensions:
            shape = " array" if v.dimensions else ""
            return (f"{display}: variable {v.name!r} is a {v.type}{shape}; the runner moves "
                    "FMI 3.0 FMUs' Float64 and Int32 scalars only")
        v.type = FMI3_TYPES[v.type]
    return None
