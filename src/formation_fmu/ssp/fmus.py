"""The FMUs of a system: a component's ``source`` resolved to a local file, its model description.

A source is a relative path or a ``file:`` URI (no network); inside an
archive it may not point outside it.  Model descriptions are parsed safely
(:func:`formation_fmu.ssp.safexml.parse_xml`) before fmpy reads them, and
must be FMI 2.0 co-simulation.
"""
import zipfile
from pathlib import Path
from urllib.parse import unquote, urlparse

from .errors import SSPError
from .safexml import parse_xml


def resolve_fmu(source, src, fmu_search, where, report):
    """Local path of a component's FMU, or None (reported)."""
    parsed = urlparse(source)
    if len(parsed.scheme) > 1:
        if parsed.scheme != "file":
            report(f"{where}: source {source!r}: only relative paths and file: URIs are "
                   "supported (no network access)", *where_loc(where))
            return None
        rel = Path(unquote(parsed.path))
    else:
        rel = Path(unquote(source))
    cand = rel if rel.is_absolute() else src.base / rel
    if src.archive is not None and not rel.is_absolute():
        root = src.base.resolve()
        if root not in cand.resolve().parents:
            report(f"{where}: source {source!r} points outside the archive",
                   *where_loc(where))
            return None
    if cand.exists():
        return cand
    for d in fmu_search:
        c = Path(d) / rel.name
        if c.exists():
            return c
    looked = [str(cand)] + [str(Path(d) / rel.name) for d in fmu_search]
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


def model_description(fmu, where, report, cache):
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
        report(f"{where}: {exc}", *where_loc(where))
    except (zipfile.BadZipFile, KeyError, OSError, EOFError) as exc:
        report(f"{where}: FMU {fmu} is corrupt or has no modelDescription.xml ({exc})",
               *where_loc(where))
    except Exception as exc:   # fmpy raises plain Exception for a bad modelDescription
        report(f"{where}: fmpy cannot read the model description of {fmu}: {exc}",
               *where_loc(where))
    if md is not None and (md.fmiVersion != "2.0" or md.coSimulation is None):
        report(f"{where}: {fmu} is not an FMI 2.0 co-simulation FMU "
               f"(fmiVersion {md.fmiVersion}, co-simulation "
               f"{'yes' if md.coSimulation else 'no'})", *where_loc(where))
        md = None
    cache[key] = md
    return md
