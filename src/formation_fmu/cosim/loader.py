"""An FMI 2.0 co-simulation FMU's shared library loaded with ctypes alone, its log messages, its folder.

The runner's instances (:class:`formation_fmu.cosim.instances.Instance`) load an FMI 2.0
FMU's library with :class:`Library`: the same library file fmpy's ``FMU2Slave`` loads
(``binaries/<platform>/<modelIdentifier>.so``, loaded from its folder), the FMI functions the
runner calls with the ctypes types fmpy gives them, ``fmi2Instantiate`` with the same
arguments, ``dlclose`` at the end; so a run does not import fmpy (nor attrs, which fmpy's
model descriptions need) when its model descriptions come from the disk cache
(:mod:`formation_fmu.diskcache`), about 50 ms of a fresh process's CPU time
(docs/performance.md, "Whole processes").  The FMI 2.0 logger is variadic, which ctypes
cannot receive: the compiled extension's ``log_proxy`` formats each message as fmpy's own
proxy does and hands it to :func:`_log`.  Without the extension (no C compiler at install),
on another platform than Linux or macOS, and for FMI 3.0 FMUs, fmpy loads the FMUs
(:mod:`formation_fmu.cosim.host`): :func:`available` says which.

Also here, because neither needs fmpy: the messages every instance logged, filed by
instance name (:func:`message_log`; fmpy's logger proxy files them here too), and the
extracted folder of each FMU file (:func:`extracted`).
"""
import atexit
import ctypes
import os
import platform as _platform
import shutil
import sys
import tempfile
from contextlib import contextmanager
from functools import lru_cache
from pathlib import Path

STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")

# -- the messages ------------------------------------------------------------------------
_logs = {}


def _log(component, name, status, category, message):
    try:
        key = name.decode("utf-8", "replace") if name else ""
        text = message.decode("utf-8", "replace") if message else ""
        _logs.setdefault(key, []).append((status, text))
    except Exception:            # never let an exception cross the C boundary
        pass


def fmi3_logger(instance_name):
    """An FMI 3.0 log callback (fmpy's ``FMU3Slave.instantiate(logMessage=...)``) filing each
    message under *instance_name*, as :func:`_log` does for FMI 2.0 (the FMI 3.0 callback
    is not variadic and names no instance: one per instance)."""
    def log(environment, status, category, message):
        _log(None, instance_name.encode("utf-8"), status, category, message)
    return log


def message_log(instance_name):
    """A fresh list that receives (status, text) for every message of *instance_name*.

    status is the fmi2Status number (see :data:`STATUS`).
    """
    log = _logs[instance_name] = []
    return log


# -- the library -------------------------------------------------------------------------
_c_uint_p, _c_double_p = ctypes.POINTER(ctypes.c_uint), ctypes.POINTER(ctypes.c_double)
_c_int_p, _c_char_p_p = ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_char_p)
LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_char_p)
ALLOCATE = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t)
FREE = ctypes.CFUNCTYPE(None, ctypes.c_void_p)
STEP_FINISHED = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int)


class CallbackFunctions(ctypes.Structure):
    """FMI 2.0's ``fmi2CallbackFunctions`` (fmi2FunctionTypes.h; fmpy's is the same)."""
    _fields_ = [("logger", LOGGER), ("allocateMemory", ALLOCATE), ("freeMemory", FREE),
                ("stepFinished", STEP_FINISHED), ("componentEnvironment", ctypes.c_void_p)]


def _status(*args):
    return (ctypes.c_int, list(args))


#: The FMI 2.0 functions the runner calls: ``{name: (restype, argtypes)}``, fmpy's types
#: (``FMU2Slave._functions``; tests/test_setup_cache.py compares them).
SIGNATURES = {
    "fmi2Instantiate": (ctypes.c_void_p, [ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                                          ctypes.c_char_p, ctypes.POINTER(CallbackFunctions),
                                          ctypes.c_int, ctypes.c_int]),
    "fmi2FreeInstance": (None, [ctypes.c_void_p]),
    "fmi2SetupExperiment": _status(ctypes.c_void_p, ctypes.c_int, ctypes.c_double,
                                   ctypes.c_double, ctypes.c_int, ctypes.c_double),
    **{name: _status(ctypes.c_void_p) for name in (
        "fmi2EnterInitializationMode", "fmi2ExitInitializationMode", "fmi2Terminate",
        "fmi2Reset")},
    **{f"fmi2{op}{kind}": _status(ctypes.c_void_p, _c_uint_p, ctypes.c_size_t, pointer)
       for op in ("Get", "Set")
       for kind, pointer in (("Real", _c_double_p), ("Integer", _c_int_p),
                             ("Boolean", _c_int_p), ("String", _c_char_p_p))},
    "fmi2DoStep": _status(ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int),
}
#: Every function of the FMI 2.0 co-simulation interface: fmpy refuses a library without
#: one of them, and so does :class:`Library` (the same FMUs load).
REQUIRED = SIGNATURES.keys() | {
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2GetFMUstate",
    "fmi2SetFMUstate", "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize",
    "fmi2SerializeFMUstate", "fmi2DeSerializeFMUstate", "fmi2GetDirectionalDerivative",
    "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives", "fmi2CancelStep",
    "fmi2GetStatus", "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus",
    "fmi2GetStringStatus"}


def _platform_folder():
    """fmpy's name of this platform's binaries folder, or None where :class:`Library` is not used."""
    if not sys.platform.startswith(("linux", "darwin")) or sys.maxsize <= 2 ** 32:
        return None
    if _platform.machine().lower() not in ("aarch64", "arm64", "amd64", "x86_64"):
        return None
    return ("linux" if sys.platform.startswith("linux") else "darwin") + "64"


@lru_cache(maxsize=None)
def _native():
    """``(callbacks, dlclose)`` of the own loader, or None (fmpy loads the FMUs)."""
    folder = _platform_folder()
    if folder is None:
        return None
    try:        # a compiled module: no .py file for the layer check to read
        import importlib
        ext = importlib.import_module(f"{__package__}._steploop")
        proxy, set_target = ext.log_proxy, ext.set_log_target
    except (ImportError, AttributeError):       # not built, or built before the proxy
        return None
    libc = ctypes.CDLL(None)                    # the process's calloc, free and dlclose
    callbacks = CallbackFunctions()
    callbacks.logger = LOGGER(proxy)
    callbacks.allocateMemory = ALLOCATE(("calloc", libc))
    callbacks.freeMemory = FREE(("free", libc))
    target = LOGGER(_log)
    ctypes.CFUNCTYPE(None, LOGGER)(set_target)(target)
    dlclose = libc.dlclose
    dlclose.argtypes = [ctypes.c_void_p]
    _KEEP.extend((target, callbacks))
    return callbacks, dlclose


_KEEP = []      # the logger's ctypes function and the struct: alive as long as the process


def available():
    """True where :class:`Library` loads FMI 2.0 FMUs (Linux or macOS, the extension built)."""
    return _native() is not None


def callbacks():
    """The process-wide ``fmi2CallbackFunctions`` of :class:`Library` instances."""
    return _native()[0]


@contextmanager
def sys_path_kept():
    """Keep ``sys.path`` from growing by an ``fmi2Instantiate`` of an FMU built by upstream
    pythonfmu: its wrapper inserts the FMU's ``resources`` folder at the front at every call
    and never removes it; when the folder was on ``sys.path`` already, the copy just put in
    front is taken out again (the first instance of a folder keeps its entry).  For
    :meth:`Library.instantiate` and fmpy's (:class:`formation_fmu.cosim.host.FMU2SlaveCached`)."""
    before = list(sys.path)
    try:
        yield
    finally:
        if sys.path[1:] == before and sys.path[0] in before:
            del sys.path[0]


class LoadedFunctions:
    """The typed functions of each library file, taken again for another instance while the
    file, unchanged, is loaded at the same address (its ``fmi2DoStep`` where it was: instances
    of one FMU share one loaded library); one store per loader (:class:`Library`, fmpy's
    :class:`formation_fmu.cosim.host.FMU2SlaveCached`), whose tables differ."""

    def __init__(self):
        #: ``{(library file, device, inode, size, mtime): (address of fmi2DoStep, functions)}``
        self._loaded = {}

    def functions(self, dll, path, load):
        """``{name: ctypes function}`` of *dll* (loaded from *path*): those taken before, or
        ``load()``'s, kept for the next instance."""
        st = os.stat(path)
        key = (path, st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
        address = ctypes.cast(dll.fmi2DoStep, ctypes.c_void_p).value
        loaded = self._loaded.get(key)
        if loaded is not None and loaded[0] == address:     # the same library, still there
            return dict(loaded[1])
        functions = load()
        self._loaded[key] = (address, dict(functions))
        return functions


class Library:
    """One FMI 2.0 co-simulation instance's library: what the runner used of fmpy's ``FMU2Slave``.

    ``_functions`` (the runner's ``Instance.fn``) holds the functions of :data:`SIGNATURES`,
    typed; ``component`` the instance after :meth:`instantiate`.  The typed functions of a
    library file loaded at the same address already are taken again (:class:`LoadedFunctions`).
    """

    _loaded = LoadedFunctions()

    def __init__(self, guid, unzipDirectory, modelIdentifier, instanceName):
        self.guid, self.unzipDirectory = guid, unzipDirectory
        self.modelIdentifier, self.instanceName = modelIdentifier, instanceName
        self.component = None
        library_dir = os.path.abspath(os.path.join(unzipDirectory, "binaries",
                                                   _platform_folder()))
        path = os.path.join(library_dir, modelIdentifier
                            + (".so" if sys.platform.startswith("linux") else ".dylib"))
        if not os.path.isfile(path):
            raise Exception(f"Cannot find shared library {path}.")
        work_dir = os.getcwd()
        os.chdir(library_dir)          # as fmpy: some libraries find their own files so
        try:
            self.dll = ctypes.CDLL(path)
        except Exception as exc:
            raise Exception(f"Failed to load shared library {path}. {exc}") from None
        finally:
            os.chdir(work_dir)
        self._functions = Library._loaded.functions(self.dll, path,
                                                    lambda: self._typed_functions(path))

    def _typed_functions(self, path):
        """The functions of :data:`SIGNATURES`, typed; an Exception naming those of
        :data:`REQUIRED` the library lacks."""
        missing = sorted(n for n in REQUIRED if not hasattr(self.dll, n))
        if missing:
            raise Exception(f"{path} lacks {', '.join(missing)}")
        functions = {}
        for name, (restype, argtypes) in SIGNATURES.items():
            f = getattr(self.dll, name)
            f.restype, f.argtypes = restype, argtypes
            functions[name] = f
        return functions

    def instantiate(self, callbacks, loggingOn=False, visible=False):
        """``fmi2Instantiate`` as fmpy calls it; an Exception when it gives no instance.

        ``sys.path`` is kept from growing (:func:`sys_path_kept`)."""
        self.callbacks = callbacks
        resources = Path(self.unzipDirectory, "resources").as_uri()
        with sys_path_kept():
            self.component = self._functions["fmi2Instantiate"](
                self.instanceName.encode("utf-8"), 1, self.guid.encode("utf-8"),
                resources.encode("utf-8"), ctypes.byref(callbacks), int(bool(visible)),
                int(bool(loggingOn)))
        if self.component is None:
            raise Exception("Failed to instantiate model")

    def freeLibrary(self):
        """``dlclose`` of this instance's handle (the library stays while others hold it)."""
        _native()[1](self.dll._handle)


def installed_pythonfmu_first(unzipdir):
    """Import the installed ``pythonfmu`` before an FMU made with it is loaded (its
    ``resources/slavemodule.txt``), when no ``pythonfmu`` is imported yet.

    Such an FMU imports ``pythonfmu`` into this interpreter from its own ``resources``
    folder, a copy without the builder's binaries; once in ``sys.modules`` that copy
    would be the one a later build in the same process takes, making FMUs without
    binaries (:func:`formation_fmu.build.python_fmus.build_all` refuses them).  Done
    here, where such an FMU is about to run, so that a process that runs only native
    FMUs does not import pythonfmu (15-40 ms of its start).
    """
    if "pythonfmu" in sys.modules:
        return
    if os.path.isfile(os.path.join(unzipdir, "resources", "slavemodule.txt")):
        try:
            import pythonfmu  # noqa: F401  (imported for its place in sys.modules)
        except ImportError:     # not installed: the FMU's own copy is the only one
            pass


# -- the extracted folders ---------------------------------------------------------------------
_EXTRACTED = {}          # sha256 of an .fmu file -> its extracted folder (for the process)
_EXTRACT_ROOT = []


def extracted(path, display=None, digest=None):
    """The folder an .fmu is extracted to: one per content, kept until the process ends.

    pythonfmu FMUs import their bundled modules into the host interpreter by
    name; a module stays in ``sys.modules`` after its instance is freed and
    later instances of any FMU bundling the same name import its submodules
    from the folder it was first loaded from.  Removing that folder after a run
    makes the next run fail (seen: ``cannot import name 'trajectory'``), and
    extracting again for every instance loads one more copy of the FMU's shared
    library each time.  So extractions are cached by content and removed at exit.

    The archive is checked and extracted by :func:`formation_fmu.zipsafe.extract`
    (confined, bounded in size and compression ratio): every entry is checked, and those
    a run of it on this machine uses are extracted (:func:`needed`: not ``sources/``,
    ``documentation/`` nor the binaries of another platform).

    *digest*, the file's :func:`formation_fmu.zipsafe.digest` if the caller has it
    already, saves hashing the file again.

    Raises ValueError (:class:`formation_fmu.zipsafe.ArchiveError` for an unsafe,
    too large or corrupt archive) naming the file (as *display*, default its
    path) when it cannot be extracted.
    """
    from .. import zipsafe
    try:
        key = digest or zipsafe.digest(path)
    except OSError as exc:
        raise ValueError(f"{display or path}: cannot read the FMU: {exc.strerror or exc}") from None
    if key not in _EXTRACTED or not os.path.isdir(_EXTRACTED[key]):
        if not _EXTRACT_ROOT:
            _EXTRACT_ROOT.append(tempfile.mkdtemp(prefix="formation_fmus_"))
            atexit.register(remove_extractions)
        dest = tempfile.mkdtemp(prefix=Path(path).stem + "_", dir=_EXTRACT_ROOT[0])
        try:
            zipsafe.extract(path, dest, display, keep=needed)
        except zipsafe.ArchiveError:
            shutil.rmtree(dest, ignore_errors=True)
            raise
        except OSError as exc:
            shutil.rmtree(dest, ignore_errors=True)
            raise ValueError(f"{display or path}: cannot extract the FMU: {exc}") from None
        _EXTRACTED[key] = dest
    return _EXTRACTED[key]


#: The binaries folders of FMI 2.0 (fmpy's names) and FMI 3.0; those of this machine are kept.
PLATFORM_FOLDERS = frozenset({"win32", "win64", "linux32", "linux64", "darwin32", "darwin64",
                              "x86-windows", "x86_64-windows", "x86-linux", "x86_64-linux",
                              "aarch64-linux", "x86_64-darwin", "aarch64-darwin"})


@lru_cache(maxsize=None)
def _own_platforms():
    """The binaries folders a library of this machine may be in (FMI 2.0 as fmpy names them,
    FMI 3.0's platform tuple; the project's FMI 2.0 FMUs put aarch64 binaries in the tuple's
    folder too), or None when the machine is none of :data:`PLATFORM_FOLDERS`' (keep all)."""
    machine = _platform.machine().lower()
    arch = {"amd64": "x86_64", "x86_64": "x86_64", "aarch64": "aarch64", "arm64": "aarch64"}.get(
        machine)
    system = ("linux" if sys.platform.startswith("linux") else "darwin"
              if sys.platform == "darwin" else "windows" if sys.platform.startswith("win")
              else None)
    if arch is None or system is None or sys.maxsize <= 2 ** 32:
        return None
    fmi2 = {"linux": "linux64", "darwin": "darwin64", "windows": "win64"}[system]
    return frozenset({fmi2, f"{arch}-{system}"})


def needed(name):
    """Whether the FMU's entry *name* is one a run on this machine may use: anything but
    ``sources/``, ``documentation/`` and ``binaries/<another platform>/`` (FMI 2.0, 2.3: the
    library is loaded from ``binaries/<platform>``, the FMU is given ``resources/``)."""
    parts = name.split("/")
    if parts[0] in ("sources", "documentation") and len(parts) > 1:
        return False
    if parts[0] == "binaries" and len(parts) > 2 and parts[1] in PLATFORM_FOLDERS:
        own = _own_platforms()
        return own is None or parts[1] in own
    return True


def remove_extractions():
    """Delete the extracted FMU folders (at exit; the FMUs must not be used after it)."""
    for root in _EXTRACT_ROOT:
        shutil.rmtree(root, ignore_errors=True)
    _EXTRACT_ROOT.clear()
    _EXTRACTED.clear()
