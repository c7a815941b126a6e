"""What set-up parsed of a file, kept on disk between processes, keyed by the file's SHA-256.

The in-process caches of set-up (docs/architecture.md, "Set-up, once per content")
end with the process; this one keeps, for the next process, what parsing a file's
bytes gave: an FMU's model description as fmpy reads it (the runner's
:class:`formation_fmu.cosim.instances.Unit` and the SSP reader's check,
:mod:`formation_fmu.ssp.fmu_files`), the XML verdicts, an .ssp archive's System
(:mod:`formation_fmu.ssp.systemcache`).  An entry is found by the SHA-256 of the
file's bytes (:func:`formation_fmu.zipsafe.digest`) and *kind*, never by path or
time stamp, so a file with any byte changed is read as on a first reading; only
successful readings are stored.

The folder: ``$FORMATION_CACHE_DIR``, else ``$XDG_CACHE_HOME/formation-fmu``, else
``~/.cache/formation-fmu``; ``FORMATION_CACHE_DIR=off`` (or empty) turns the cache
off.  It is created with mode 0700 and used only while it is a real folder (not a
symbolic link) owned by the user and writable by nobody else; each entry is read
only if it is a regular file owned by the user, at most :data:`MAX_ENTRY_BYTES`.
Otherwise nothing is read or written: the cache is an optimisation, never a
requirement, and never a reason to fail.

An entry is a pickle read back by an unpickler that builds only the classes of
:data:`ALLOWED` (plain containers) and of this module (:class:`Plain`,
:class:`PlainDescription`: a model description as fmpy read it, its fields copied by
:func:`plain`, so that reading an entry needs neither fmpy nor attrs): a file put
there by someone else cannot run code.  Its header holds the format, the
package's and fmpy's versions, the kind and the digest; an entry that does not
match, does not unpickle or is cut short is ignored (and replaced when the file is
read again).  Entries are written to a temporary file and renamed into place (a
reader never sees half an entry); the folder keeps at most :data:`MAX_ENTRIES`,
the least recently used removed first.
"""
import io
import os
import pickle
import re
import stat
import sys
from pathlib import Path

from ._version import __version__

#: The entries' layout; bump when a payload changes (2: plain model descriptions).
FORMAT = 2
#: Most entries kept in the folder (the least recently used removed beyond it).
MAX_ENTRIES = 512
#: Largest entry read or written (bytes).
MAX_ENTRY_BYTES = 4 * 2**20
_MAGIC = b"formation-fmu cache\n"

#: ``(module, name)`` of every global an entry may name.
ALLOWED = frozenset({("builtins", n) for n in ("set", "frozenset", "float", "int", "complex",
                                                 "list", "dict", "tuple", "str", "bytes",
                                                 "bool")})
_ALLOWED_MODULES = (__name__,)


class Plain:
    """One object of fmpy's model description (``ModelVariable``, ``CoSimulation``, ...) as
    plain attributes: every field of fmpy's class, under its name, with the value fmpy read
    (:func:`plain`).  ``kind`` is the name of fmpy's class."""

    def __init__(self, kind):
        self.kind = kind

    def __repr__(self):
        name = getattr(self, "name", None) or getattr(self, "modelName", None)
        return f"<{self.kind} {name!r}>" if name else f"<{self.kind}>"


class PlainDescription(Plain):
    """fmpy's ``ModelDescription`` as :class:`Plain`, with its properties."""

    @property
    def guid(self):
        return self.instantiationToken

    @guid.setter
    def guid(self, value):
        self.instantiationToken = value

    @property
    def fmiMajorVersion(self):
        return int(self.fmiVersion.split(".")[0])

    @property
    def modelIdentifier(self):
        ids = [i.modelIdentifier for i in (self.modelExchange, self.coSimulation,
                                           self.scheduledExecution) if i]
        if not ids:
            raise Exception("Model description does not define any model identifiers.")
        if not all(ids[0] == i for i in ids):
            raise Exception("Model description defines different model identifiers.")
        return ids[0]


def plain(md):
    """fmpy's ModelDescription *md* as :class:`PlainDescription`: every object of it a
    :class:`Plain` with its fields (attrs' ``__attrs_attrs__``), the same values, shared
    objects shared (a variable and an output's ``variable`` stay one object)."""
    memo = {}

    def copy(x):
        if x is None or isinstance(x, (str, int, float, complex, bytes)):
            return x
        if isinstance(x, type) and (x.__module__, x.__name__) in ALLOWED:
            return x                    # a variable's Python type (float, int, bool, str)
        if id(x) in memo:
            return memo[id(x)]
        if isinstance(x, list):
            out = memo[id(x)] = []
            out.extend(copy(e) for e in x)
            return out
        if isinstance(x, tuple):
            return tuple(copy(e) for e in x)
        if isinstance(x, dict):
            out = memo[id(x)] = {}
            out.update((copy(k), copy(v)) for k, v in x.items())
            return out
        if isinstance(x, (set, frozenset)):
            return type(x)(copy(e) for e in x)
        fields = getattr(type(x), "__attrs_attrs__", None)
        if fields is None:
            raise TypeError(f"{type(x).__name__} in a model description: not copied")
        kind = type(x).__name__
        out = memo[id(x)] = (PlainDescription if kind == "ModelDescription" else Plain)(kind)
        for f in fields:
            setattr(out, f.name, copy(getattr(x, f.name)))
        return out
    return copy(md)


def folder():
    """The cache folder, created if missing, or None when the cache is off or unsafe."""
    env = os.environ.get("FORMATION_CACHE_DIR")
    if env is not None:
        if env.strip() in ("", "off", "0"):
            return None
        path = Path(env)
    elif os.environ.get("XDG_CACHE_HOME"):
        path = Path(os.environ["XDG_CACHE_HOME"]) / "formation-fmu"
    else:
        path = Path.home() / ".cache" / "formation-fmu"
    try:
        os.makedirs(path, mode=0o700, exist_ok=True)
        st = os.lstat(path)
    except OSError:
        return None
    if (not stat.S_ISDIR(st.st_mode) or st.st_uid != os.geteuid()
            or st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)):
        return None
    return path


def _versions():
    """The package's and fmpy's versions (fmpy's read from its ``__init__.py`` when fmpy is not
    imported: the entries hold what fmpy read, and a run from the cache need not import it)."""
    version = None
    try:
        if "fmpy" in sys.modules:
            version = sys.modules["fmpy"].__version__
        else:
            import importlib.util
            spec = importlib.util.find_spec("fmpy")
            text = Path(spec.origin).read_text(encoding="utf-8") if spec and spec.origin else ""
            m = re.search(r"""^__version__\s*=\s*['"]([^'"]+)['"]""", text, re.M)
            version = m.group(1) if m else None
    except Exception:
        version = None
    return __version__, version


_VERSIONS = []


def _header(kind, digest):
    if not _VERSIONS:
        _VERSIONS.append(_versions())
    return (FORMAT, *_VERSIONS[0], kind, digest)


def _entry(root, kind, digest):
    if not kind.isidentifier() or not all(c in "0123456789abcdef" for c in digest):
        raise ValueError(f"bad cache key {kind!r} {digest!r}")
    return root / f"{kind}-{digest}.pickle"


class _Unpickler(pickle.Unpickler):
    def find_class(self, module, name):
        if (module, name) in ALLOWED:
            return super().find_class(module, name)
        if module in _ALLOWED_MODULES:
            cls = super().find_class(module, name)
            if isinstance(cls, type) and cls.__module__ == module:
                return cls
        raise pickle.UnpicklingError(f"{module}.{name} is not allowed in a cache entry")


def load(kind, digest):
    """The payload stored for (*kind*, *digest*), or None (no entry, unreadable, not ours)."""
    root = folder()
    if root is None or not digest:
        return None
    path = _entry(root, kind, digest)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        with os.fdopen(fd, "rb") as f:
            st = os.fstat(f.fileno())
            if (not stat.S_ISREG(st.st_mode) or st.st_uid != os.geteuid()
                    or st.st_size > MAX_ENTRY_BYTES):
                return None
            data = f.read(MAX_ENTRY_BYTES + 1)
        if not data.startswith(_MAGIC):
            raise ValueError("not a cache entry")
        header, payload = _Unpickler(io.BytesIO(data[len(_MAGIC):])).load()
        if tuple(header) != _header(kind, digest):
            return None                       # another version's entry: read the file again
    except Exception:
        _remove(path)                         # corrupt or foreign: ignored, and gone
        return None
    try:
        os.utime(path)                        # recently used
    except OSError:
        pass
    return payload


def store(kind, digest, payload):
    """Keep *payload* for (*kind*, *digest*); silently nothing when that is not possible."""
    root = folder()
    if root is None or not digest:
        return
    try:
        data = _MAGIC + pickle.dumps((_header(kind, digest), payload), protocol=5)
    except Exception:
        return
    if len(data) > MAX_ENTRY_BYTES:
        return
    path = _entry(root, kind, digest)
    import tempfile
    try:
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=root)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            os.replace(tmp, path)
        except BaseException:
            _remove(tmp)
            raise
    except OSError:
        return
    prune(root)


def prune(root, keep=None):
    """Remove the least recently used entries of *root* beyond *keep* (:data:`MAX_ENTRIES`)."""
    keep = MAX_ENTRIES if keep is None else keep
    try:
        entries = [e for e in os.scandir(root) if e.name.endswith(".pickle")]
    except OSError:
        return
    if len(entries) <= keep:
        return
    def mtime(e):
        try:
            return e.stat(follow_symlinks=False).st_mtime_ns
        except OSError:
            return 0
    entries.sort(key=mtime)
    for e in entries[:len(entries) - keep]:
        _remove(e.path)


def _remove(path):
    try:
        os.unlink(path)
    except OSError:
        pass
