"""Opening a system: an .ssp archive extracted safely, a folder, or an .ssd file (:class:`Source`).

An .ssp is extracted entry by entry into a private temporary folder, refusing
entries that would escape it (absolute paths, ``..``, symbolic links) and
archives whose uncompressed size or entry count is implausible.
"""
import re
import shutil
import stat
import tempfile
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from .errors import SSPError
from .writer import SSD_NAME

#: Largest total uncompressed size of an .ssp archive (bytes) and entry count.
MAX_ARCHIVE_BYTES = 4 * 2**30
MAX_ARCHIVE_ENTRIES = 10000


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
class Source:
    """Where a system's files are: the .ssd, the folder sources resolve against, the archive."""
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


def open_source(path):
    """The :class:`Source` of an .ssp (extracted safely), a folder or an .ssd file."""
    path = Path(path)
    if not path.exists():
        raise SSPError("no such file or folder", path)
    if path.is_dir():
        ssd = path / SSD_NAME
        if not ssd.is_file():
            raise SSPError(f"folder has no {SSD_NAME}", path)
        return Source(ssd, path, label=str(path))
    if path.suffix.lower() == ".ssd":
        return Source(path, path.parent, label=str(path))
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
    return Source(ssd, Path(tmp.name), archive=tmp, label=str(path))
