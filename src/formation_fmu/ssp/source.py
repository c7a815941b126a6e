"""Opening a system: an .ssp archive extracted safely, a folder, or an .ssd file (:class:`Source`).

An .ssp is checked and extracted by :mod:`formation_fmu.zipsafe` into a
private temporary folder: entries that would escape it (absolute paths,
``..``, symbolic links) are refused, and so are archives too large or too
compressed (zip bombs).  One :class:`~formation_fmu.zipsafe.Budget` bounds the
archive and the FMUs inside it together.  Inside an archive every file is
named ``archive.ssp!/member`` in messages, never by its temporary path, and
every ``source`` must stay inside the archive.

An archive read once is kept in memory, keyed by the SHA-256 of its bytes
(:data:`ARCHIVE_CACHE_BYTES` in all, the least recently used dropped first): reading
the same bytes again writes the files it extracted to then into the new
folder instead of checking and decompressing it again; an archive with any
byte changed is checked and extracted afresh.
"""
import errno
import functools
import hashlib
import os
import stat
import tempfile
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote, urlparse

from .. import zipsafe
from ..inputs import kind, shown
from .errors import SSPError
from .names import SSD_NAME


def safe_extract(zip_path, dest, display=None, budget=None):
    """Extract the zip *zip_path* into the folder *dest*, refusing unsafe entries.

    Raises
    ------
    SSPError
        Not a zip file, a corrupt entry, an entry escaping *dest* (absolute
        path, drive letter, ``..``, backslash, symbolic link), a name twice,
        too many entries, too many bytes or too high a compression ratio
        (:func:`formation_fmu.zipsafe.check`); the message names the entry.
    """
    display = display or str(zip_path)
    try:
        zipsafe.extract(zip_path, dest, display, budget)
    except zipsafe.ArchiveError as exc:
        problem = exc.problem.replace("not a zip archive", "not a valid .ssp (zip) archive", 1)
        raise SSPError(problem, exc.file) from None
    except OSError as exc:
        raise SSPError(f"cannot extract: {exc.strerror or exc}", display) from None


#: Most bytes of extracted archives kept in memory for the process (:func:`open_source`).
ARCHIVE_CACHE_BYTES = 32 * 2**20
#: ``{SHA-256 of an .ssp: (folders, [(relative path, bytes, SHA-256)], budget used)}``,
#: oldest first.
_ARCHIVES = OrderedDict()
_ARCHIVES_LOCK = threading.Lock()        # runs may read systems from several threads


def _extract_archive(path, dest, display, budget):
    """Extract the .ssp *path* into *dest* (:func:`safe_extract`), or write what it extracted to.

    Returns ``(SHA-256 of the archive, {resolved path of a file extracted: its SHA-256})``
    (the dict empty when the archive is too large to be cached).
    """
    try:
        key = zipsafe.digest(path)
    except OSError as exc:
        raise SSPError(f"cannot read: {exc.strerror or exc}", display) from None
    with _ARCHIVES_LOCK:
        hit = _ARCHIVES.get(key)
        if hit is not None:
            _ARCHIVES.move_to_end(key)
    if hit is not None:
        folders, files, used = hit
        budget.take(used, display)           # as the check of the archive did
        digests = {}
        try:
            for rel in folders:
                os.makedirs(os.path.join(dest, rel), exist_ok=True)
            for rel, data, digest in files:
                target = Path(dest, rel)
                target.write_bytes(data)
                digests[str(target.resolve())] = digest
        except OSError as exc:
            raise SSPError(f"cannot extract: {exc.strerror or exc}", display) from None
        return key, digests
    safe_extract(path, dest, display, budget)
    if budget.used > ARCHIVE_CACHE_BYTES:
        return key, {}
    folders, files, digests = [], [], {}
    for root, dirs, names in os.walk(dest):
        rel = os.path.relpath(root, dest)
        folders += [os.path.normpath(os.path.join(rel, d)) for d in dirs]
        for name in names:
            target = Path(root, name)
            data = target.read_bytes()
            digest = digests[str(target.resolve())] = hashlib.sha256(data).hexdigest()
            files.append((os.path.relpath(target, dest), data, digest))
    with _ARCHIVES_LOCK:
        _ARCHIVES[key] = (folders, files, budget.used)
        while sum(v[2] for v in _ARCHIVES.values()) > ARCHIVE_CACHE_BYTES:
            _ARCHIVES.popitem(last=False)
    return key, digests


@dataclass
class Source:
    """Where a system's files are: the .ssd, the folder sources resolve against, the archive."""
    ssd: Path                 # the .ssd file on disk
    base: Path                # folder relative sources resolve against
    archive: object = None    # TemporaryDirectory of an extracted .ssp
    label: str = ""           # how the origin is named in messages
    budget: zipsafe.Budget = field(default_factory=zipsafe.Budget)   # bytes the archive may use
    # {resolved path: SHA-256} of the files an archive's extraction wrote just now
    digests: dict = field(default_factory=dict)
    sha256: str = ""          # of an archive's bytes (what it was extracted from)

    @functools.cached_property
    def base_resolved(self):
        """:attr:`base` resolved (once: display and locate compare every path with it)."""
        return self.base.resolve()

    def display(self, path):
        """Name of *path* in messages: inside an archive, ``archive.ssp!/member``."""
        if self.archive is None:
            return str(path)
        try:
            rel = Path(path).resolve().relative_to(self.base_resolved)
        except ValueError:
            return str(path)
        return zipsafe.member(self.label, rel.as_posix())

    def locate(self, source, folder=None):
        """The local file a ``source`` attribute names: ``(path, None)`` or ``(None, problem)``.

        *source* is a relative path or a ``file:`` URI (no host), relative to
        *folder* (default: :attr:`base`).  Inside an archive it must name a
        file inside the archive, however written (``../``, an absolute path,
        ``file:///...``); *problem* completes ``source '...' ...``.
        """
        parsed = urlparse(source)
        if len(parsed.scheme) > 1:              # (one letter: a drive, not a scheme)
            if parsed.scheme != "file":
                return None, ("is not a relative path or a file: URI (only those are "
                              "supported: no network access)")
            if parsed.netloc not in ("", "localhost"):
                return None, f"names the host {parsed.netloc!r} (no network access)"
            rel = Path(unquote(parsed.path))
        else:
            rel = Path(unquote(source))
        path = rel if rel.is_absolute() else Path(folder or self.base) / rel
        if self.archive is not None and self.base_resolved not in path.resolve().parents:
            return None, "points outside the archive"
        return path, None


def open_source(path):
    """The :class:`Source` of an .ssp (extracted safely), a folder or an .ssd file."""
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise SSPError("no such file or folder", shown(path)) from None
    except OSError as exc:
        if exc.errno == errno.ENAMETOOLONG:
            raise SSPError("the path is too long for this system (ENAMETOOLONG)",
                           shown(path)) from None
        raise SSPError(f"cannot read: {exc.strerror or exc}", shown(path)) from None
    if not (stat.S_ISDIR(mode) or stat.S_ISREG(mode)):
        raise SSPError(f"is {kind(mode)}, not a regular file; refusing to read it", path)
    if stat.S_ISDIR(mode):
        ssd = path / SSD_NAME
        if not ssd.is_file():
            if ssd.exists():
                raise SSPError(f"is {kind(ssd.stat().st_mode)}, not a regular file; refusing "
                               "to read it", ssd)
            raise SSPError(f"folder has no {SSD_NAME}", path)
        return Source(ssd, path, label=str(path))
    if path.suffix.lower() == ".ssd":
        return Source(path, path.parent, label=str(path))
    tmp = tempfile.TemporaryDirectory(prefix="formation_ssp_")
    budget = zipsafe.Budget()
    try:
        sha256, digests = _extract_archive(path, tmp.name, str(path), budget)
        ssd = Path(tmp.name) / SSD_NAME
        if not ssd.is_file():
            raise SSPError(f"archive has no {SSD_NAME} at its root", path)
    except BaseException:
        tmp.cleanup()
        raise
    return Source(ssd, Path(tmp.name), archive=tmp, label=str(path), budget=budget,
                  digests=digests, sha256=sha256)
