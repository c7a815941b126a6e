"""Zip archives from outside (.ssp, .fmu): confined, bounded extraction and reading.

Every archive the package opens goes through this module first, the .ssp and
each FMU inside it alike:

* the entries must stay inside the extraction folder (no absolute path, drive
  letter, ``..``, backslash, NUL or symbolic link: zip slip), each name once;
* at most :data:`MAX_ENTRIES` entries and :data:`MAX_BYTES` uncompressed bytes
  per archive; one :class:`Budget` can also bound an archive and everything
  nested in it together (an .ssp and its FMUs);
* no entry of more than :data:`RATIO_MIN_BYTES` may expand more than
  :data:`MAX_RATIO` times its compressed size (deflate reaches about 1030:1
  on zeros; the project's FMUs are stored, ratio 1, its .ssp files 3:1).

The sizes checked are the ones the central directory declares; Python's
:mod:`zipfile` never gives more bytes than declared (it stops there and the
CRC check fails), so the bound holds for what is extracted.

Messages name the archive and the entry as ``outer.ssp!/resources/X.fmu!/entry``
(see :func:`member`), never a temporary extraction folder.
"""
import hashlib
import re
import stat
import zipfile
import zlib
from pathlib import Path, PurePosixPath

from .errors import InputError
from .inputs import InputFileError, open_regular

#: Most entries of one archive.
MAX_ENTRIES = 10_000
#: Most uncompressed bytes of one archive (and of one :class:`Budget`).
MAX_BYTES = 2**30
#: Largest uncompressed/compressed ratio of an entry larger than RATIO_MIN_BYTES.
MAX_RATIO = 200
#: Entries up to this size are not held to MAX_RATIO (a small file may compress well).
RATIO_MIN_BYTES = 2**20
#: Errors of a corrupt archive or entry (zipfile raises all of these).
CORRUPT = (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, ValueError)


class ArchiveError(InputError, ValueError):
    """An archive that is not a zip, is corrupt, unsafe or too large.

    Attributes
    ----------
    file : str
        The archive as named in messages (``outer.ssp!/resources/X.fmu``).
    entry : str or None
        The offending entry, when there is one.
    problem : str
        The message without the archive's name.
    """

    def __init__(self, problem, file, entry=None):
        super().__init__(f"{file}: {problem}")
        self.file, self.entry, self.problem = str(file), entry, problem


def member(archive, name):
    """How an entry *name* of *archive* is named in messages: ``archive!/name``."""
    return f"{archive}!/{name}"


class Budget:
    """Uncompressed bytes left for one archive and the archives nested in it.

    Parameters
    ----------
    limit : int, optional
        Total bytes (default :data:`MAX_BYTES`).
    """

    def __init__(self, limit=None):
        self.limit = MAX_BYTES if limit is None else limit
        self.used = 0

    def take(self, nbytes, display):
        """Count *nbytes* more for the archive *display*; ArchiveError past the limit."""
        if self.used + nbytes > self.limit:
            raise ArchiveError(f"extracting it would bring the total to {self.used + nbytes} "
                               f"bytes with the archive it is in (more than {self.limit})",
                               display)
        self.used += nbytes


def open_zip(path, display=None):
    """``zipfile.ZipFile(path)``, or ArchiveError naming *display* (default: *path*)."""
    display = str(path) if display is None else display
    try:
        open_regular(path).close()     # a device or FIFO is refused, never read
    except InputFileError as exc:
        reason = "is a folder, not a zip archive" if "folder" in exc.reason else exc.reason
        raise ArchiveError(reason, display) from None
    try:
        return zipfile.ZipFile(path)
    except OSError as exc:
        raise ArchiveError(f"cannot read: {exc.strerror or exc}", display) from None
    except CORRUPT as exc:
        raise ArchiveError(f"not a zip archive ({exc})", display) from None


def _unsafe(name):
    parts = PurePosixPath(name).parts
    return ("\\" in name or name.startswith("/") or re.match(r"^[A-Za-z]:", name) is not None
            or ".." in parts or "\x00" in name)


def check(zf, display, budget=None):
    """Check the entries of the open archive *zf* (names, count, sizes, ratios).

    Parameters
    ----------
    zf : zipfile.ZipFile
    display : str
        The archive's name in messages.
    budget : Budget, optional
        Shared with the archive *zf* is nested in; its total is charged.

    Returns
    -------
    int
        The uncompressed size of the archive (bytes).

    Raises
    ------
    ArchiveError
        Naming the entry that is unsafe, too large or too compressed, or the
        count or total that is too large.
    """
    infos = zf.infolist()
    if len(infos) > MAX_ENTRIES:
        raise ArchiveError(f"{len(infos)} entries (more than {MAX_ENTRIES})", display)
    total = 0
    seen = set()
    for info in infos:
        name = info.filename
        if _unsafe(name):
            raise ArchiveError(f"entry {name!r} would escape the extraction folder (zip slip); "
                               "refusing to extract", display, name)
        if name in seen:         # tools differ in which copy they take
            raise ArchiveError(f"entry {name!r} appears twice (an ambiguous archive); refusing "
                               "to extract", display, name)
        seen.add(name)
        if stat.S_ISLNK(info.external_attr >> 16):
            raise ArchiveError(f"entry {name!r} is a symbolic link; refusing to extract",
                               display, name)
        size = info.file_size
        if size > MAX_BYTES:
            raise ArchiveError(f"{size} bytes uncompressed (more than {MAX_BYTES}); refusing "
                               "to extract", member(display, name), name)
        if size > RATIO_MIN_BYTES and size > MAX_RATIO * max(info.compress_size, 1):
            raise ArchiveError(f"{size} bytes compressed to {info.compress_size} (ratio "
                               f"{size / max(info.compress_size, 1):.0f}, more than "
                               f"{MAX_RATIO}): a zip bomb? refusing to extract",
                               member(display, name), name)
        total += size
    if total > MAX_BYTES:
        largest = max(infos, key=lambda i: i.file_size)
        raise ArchiveError(f"would extract to {total} bytes (more than {MAX_BYTES}; largest "
                           f"entry {largest.filename!r}, {largest.file_size} bytes)", display,
                           largest.filename)
    if budget is not None:
        budget.take(total, display)
    return total


def digest(path):
    """The SHA-256 (hex) of the file *path*: the key under which what was checked in it is cached.

    Caches keyed by it (the FMUs' model descriptions, an .ssp's extraction, schema checks)
    serve a file only with the very bytes that were checked; any change of a byte misses.

    Raises
    ------
    OSError
        The file cannot be read.
    """
    h = hashlib.sha256()
    try:
        f = open_regular(path)
    except InputFileError as exc:
        raise OSError(exc.reason) from None
    with f:
        while chunk := f.read(2**20):
            h.update(chunk)
    return h.hexdigest()


def check_file(path, display=None, budget=None):
    """Open and :func:`check` the archive at *path*; return its uncompressed size."""
    display = str(path) if display is None else display
    with open_zip(path, display) as zf:
        return check(zf, display, budget)


def read(path, name, display=None, budget=None, limit=None):
    """The bytes of the entry *name* of the archive *path*, after :func:`check`.

    Raises
    ------
    ArchiveError
        As :func:`check`; no entry *name* ("has no ..."); the entry is larger
        than *limit* bytes; a corrupt entry.
    """
    display = str(path) if display is None else display
    with open_zip(path, display) as zf:
        check(zf, display, budget)
        try:
            info = zf.getinfo(name)
        except KeyError:
            raise ArchiveError(f"has no {name}", display, name) from None
        if limit is not None and info.file_size > limit:
            raise ArchiveError(f"{info.file_size} bytes (more than {limit})",
                               member(display, name), name)
        try:
            return zf.read(info)
        except (*CORRUPT, OSError) as exc:
            raise ArchiveError(f"corrupt entry: {exc}", member(display, name), name) from None


def extract(path, dest, display=None, budget=None, keep=None):
    """Extract the archive *path* into the folder *dest*, after :func:`check`.

    *keep*, a function of an entry's name, extracts only the entries it is true for;
    every entry is checked either way (sizes, ratio, names: none may escape *dest*).

    Raises
    ------
    ArchiveError
        As :func:`check`, or a corrupt entry (named).
    OSError
        *dest* cannot be written.
    """
    display = str(path) if display is None else display
    dest = Path(dest)
    root = dest.resolve()
    with open_zip(path, display) as zf:
        check(zf, display, budget)
        infos = zf.infolist()
        for info in infos:
            resolved = (dest / info.filename).resolve()
            if resolved != root and root not in resolved.parents:
                raise ArchiveError(f"entry {info.filename!r} would escape the extraction "
                                   "folder (zip slip); refusing to extract", display,
                                   info.filename)
        for info in infos:
            if keep is not None and not keep(info.filename):
                continue
            target = dest / info.filename
            if info.is_dir():
                target.mkdir(parents=True, exist_ok=True)
                continue
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                src = zf.open(info)
            except (*CORRUPT, OSError) as exc:     # OSError: a header offset out of the file
                raise ArchiveError(f"corrupt entry: {exc}", member(display, info.filename),
                                   info.filename) from None
            with src, open(target, "wb") as out:   # OSError here: *dest* cannot be written
                while True:
                    try:
                        chunk = src.read(2**20)
                    except (*CORRUPT, OSError) as exc:
                        raise ArchiveError(f"corrupt entry: {exc}",
                                           member(display, info.filename), info.filename) from None
                    if not chunk:
                        break
                    out.write(chunk)
    return dest
