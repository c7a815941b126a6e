"""An .ssp archive's System as the reader read it, kept on disk for the next process.

:func:`formation_fmu.ssp.reader.read_system` parses an archive's XML with lxml, checks
it against the SSP schema and its FMUs, and builds a
:class:`~formation_fmu.ssp.model.System`. For an archive it has read before, without a
problem and without a note, a later process takes that System from
:mod:`formation_fmu.diskcache` instead. It then imports no lxml and parses no XML, and the
archive is still extracted, checked and bounded as always (its FMUs are files the runner
loads).

An entry is found by the SHA-256 of the archive's bytes, whether the FMUs were checked
(``check_fmus``), and the SHA-256 of this package's SSP modules (a reader changed since
reads the archive again). Its FMU paths are put into the new extraction, and its messages'
names are made from the path the archive is read by now. The checked FMUs take their
uncompressed sizes of the archive's budget, as the reader's check of them does; an entry
that would exceed it is not used, and the reader says so as always. Only successful
readings are kept: an archive with any byte changed, or one that failed, is read as on a
first reading. The entry is plain containers, as :mod:`formation_fmu.diskcache` requires.
"""
import functools
import hashlib
from pathlib import Path, PurePath

from .. import diskcache
from .fmu_files import charged
from .model import Component, Connection, Connector, Experiment, System

#: The entries' kind in the disk cache.
KIND = "system"


@functools.cache
def _code():
    """SHA-256 of the SSP package's modules (this folder's .py files): the reader's version."""
    h = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        h.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def _key(src, check_fmus):
    if src.archive is None or not src.sha256:
        return None
    return hashlib.sha256(f"{src.sha256} {bool(check_fmus)} {_code()}".encode()).hexdigest()


def load(path, src, check_fmus):
    """The System of the archive *src* (opened from *path*) as read before, or None."""
    key = _key(src, check_fmus)
    payload = diskcache.load(KIND, key) if key else None
    if payload is None:
        return None
    try:
        return _system(payload, path, src)
    except (TypeError, ValueError, KeyError):       # not this layout: read the archive
        return None


def store(system, src, check_fmus):
    """Keep *system*, read from the archive *src* without a problem, for the next process
    (nothing when it has notes, is not an archive's, or the cache cannot keep it)."""
    key = _key(src, check_fmus)
    if key is None or system is None or system.notes:
        return
    payload = _plain(system, src)
    if payload is not None:
        diskcache.store(KIND, key, payload)


def _plain(system, src):
    components = []
    sizes = {}                   # each FMU file checked, once, as the reader charged it
    for c in system.components.values():
        rel = None
        if c.fmu is not None:
            try:
                rel = PurePath(c.fmu).relative_to(src.base).as_posix()
            except ValueError:
                return None                         # not inside the extraction: not kept
        if c.fmu_digest is not None and rel not in sizes:
            sizes[rel] = charged(c.fmu_digest)
            if sizes[rel] is None:
                return None                         # not checked in this process
        components.append((c.name, c.source, rel,
                           [(k.name, k.kind, k.type, k.unit) for k in c.connectors],
                           dict(c.parameters), c.model, c.fmu_digest))
    e = system.experiment
    return {"name": system.name, "components": components, "charged": list(sizes.values()),
            "connections": [(x.start_element, x.start_connector, x.end_element, x.end_connector)
                            for x in system.connections],
            "experiment": (e.start_time, e.stop_time, e.step_size)}


def _system(payload, path, src):
    components = {}
    for name, source, rel, connectors, parameters, model, digest in payload["components"]:
        if rel is not None and (PurePath(rel).is_absolute() or ".." in PurePath(rel).parts):
            raise ValueError(f"{rel!r} is not inside the archive")
        fmu = None if rel is None else src.base / rel
        components[name] = Component(
            name=name, source=source, fmu=fmu, connectors=[Connector(*k) for k in connectors],
            parameters=dict(parameters), model=model,
            fmu_display=None if fmu is None else src.display(fmu), fmu_digest=digest)
    sizes = [int(n) for n in payload["charged"]]
    if src.budget.used + sum(sizes) > src.budget.limit:
        return None                             # the reader reports it, naming the FMU
    for n in sizes:
        src.budget.take(n, src.label)
    return System(name=payload["name"], components=components,
                  connections=[Connection(*x) for x in payload["connections"]],
                  experiment=Experiment(*payload["experiment"]), path=Path(path),
                  workdir=src.archive, notes=[])
