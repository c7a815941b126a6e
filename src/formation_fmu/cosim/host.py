"""Open one FMI 2.0 co-simulation FMU with fmpy and collect its log messages.

A small convenience over :class:`fmpy.fmi2.FMU2Slave` used by the tests and
benchmarks: it extracts the FMU, instantiates it with a logger that keeps every
message (status, text) and gives name-based access to variables.

Example (needs a built FMU)::

    from formation_fmu.cosim.host import Slave
    s = Slave("build/fmus/RobotPlant.fmu", "robot")
    s.initialize(start_time=0.0, parameters={"x0": 1.0})
    s.get("x")        # 1.0
"""
import atexit
import ctypes
import os
import shutil
import sys
import tempfile
from ctypes import byref
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")

_calloc = fmi2CallbackAllocateMemoryTYPE(calloc)     # fmpy's own libc wrappers
_free = fmi2CallbackFreeMemoryTYPE(free)

# fmpy's variadic logger proxy keeps one Python logger per process (the last one
# installed wins), so one logger serves every instance and files each message
# under its instance name.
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


_callbacks = fmi2CallbackFunctions()
_callbacks.logger = fmi2CallbackLoggerTYPE(_log)
_callbacks.allocateMemory = _calloc
_callbacks.freeMemory = _free
addLoggerProxy(byref(_callbacks))


class FMU2SlaveCached(FMU2Slave):
    """fmpy's :class:`~fmpy.fmi2.FMU2Slave`, its table of FMI functions worked out once.

    For every instance fmpy reads the signature of each of its ~50 ``fmi2...``
    methods with :mod:`inspect` to set the ctypes argument and result types
    (``_loadFunctions``: about 1.5 ms, most of what loading an FMU costs when its
    library is loaded already).  The types depend on the class only, so this
    class takes them from the first instance and sets them on the functions of
    each later library handle directly; and for another instance of a library
    file, unchanged, that is loaded at the same address (its ``fmi2DoStep`` where it
    was: instances of one FMU share one loaded library) it takes the typed functions
    themselves (ctypes makes a function object per name and handle: 34 of them, about
    0.3 ms per instance).
    Everything else is fmpy's.  (The name must start with ``FMU2``: fmpy picks the
    FMI version by it.)

    :meth:`instantiate` also keeps ``sys.path`` from growing with FMUs built by upstream
    pythonfmu: its wrapper inserts the FMU's ``resources`` folder at the front of
    ``sys.path`` at every ``fmi2Instantiate`` and never removes it (five entries per
    set-up of the paper's system, three folders in all; every later import searched
    them all).  The project's FMUs carry the fixed wrapper, which inserts it once
    (native/pythonfmu-export/README.md, fix 6).
    When the folder was on ``sys.path`` already, the copy just put in front is taken
    out again; the first instance of a folder keeps its entry.
    """

    _table = None
    #: ``{(library file, device, inode, size, mtime): (address of fmi2DoStep, {name: ctypes
    #: function})}``: the typed functions of a library file, taken again while it is loaded
    #: at the same address.
    _loaded = {}

    def instantiate(self, *args, **kwargs):
        before = list(sys.path)
        try:
            return super().instantiate(*args, **kwargs)
        finally:
            if sys.path[1:] == before and sys.path[0] in before:
                del sys.path[0]

    def _loadFunctions(self):
        table = FMU2SlaveCached._table
        st = os.stat(self.dll._name)
        key = (self.dll._name, st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
        address = ctypes.cast(self.dll.fmi2DoStep, ctypes.c_void_p).value
        loaded = FMU2SlaveCached._loaded.get(key)
        if loaded is not None and loaded[0] == address:    # the same library, still there
            self._functions.update(loaded[1])
            return
        if table is None:
            super()._loadFunctions()
            FMU2SlaveCached._table = {name: (f.argnames, f.argtypes, f.restype)
                                      for name, f in self._functions.items()}
        else:
            for name, (argnames, argtypes, restype) in table.items():
                f = getattr(self.dll, name)
                f.argnames, f.argtypes, f.restype = argnames, argtypes, restype
                self._functions[name] = f
        FMU2SlaveCached._loaded[key] = (address, dict(self._functions))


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
    (confined, bounded in size and compression ratio).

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
            zipsafe.extract(path, dest, display)
        except zipsafe.ArchiveError:
            shutil.rmtree(dest, ignore_errors=True)
            raise
        except OSError as exc:
            shutil.rmtree(dest, ignore_errors=True)
            raise ValueError(f"{display or path}: cannot extract the FMU: {exc}") from None
        _EXTRACTED[key] = dest
    return _EXTRACTED[key]


def remove_extractions():
    """Delete the extracted FMU folders (at exit; the FMUs must not be used after it)."""
    for root in _EXTRACT_ROOT:
        shutil.rmtree(root, ignore_errors=True)
    _EXTRACT_ROOT.clear()
    _EXTRACTED.clear()


def callbacks():
    """The process-wide fmi2CallbackFunctions to pass to ``instantiate``.

    fmpy's logger proxy (``fmpy.logging.addLoggerProxy``) stores one Python
    logger for the whole process; installing another one and letting it be
    garbage collected makes the next FMU log message crash the process.  Every
    FMU instance in this package therefore uses this one struct.
    """
    return _callbacks


def message_log(instance_name):
    """A fresh list that receives (status, text) for every message of *instance_name*.

    status is the fmi2Status number (see :data:`STATUS`).
    """
    log = _logs[instance_name] = []
    return log


class Slave:
    """An instantiated FMU with a message log.

    Parameters
    ----------
    path : str or Path
        The .fmu file or an extracted folder.
    instance_name : str
        FMI instance name; messages are filed by it, so keep it unique.
    unzip_dir : str, optional
        Reuse an extracted folder.
    logging_on : bool
        ``fmi2Instantiate``'s loggingOn (default on: the debug categories too; errors
        and warnings reach the log either way).

    Attributes
    ----------
    fmu : FMU2SlaveCached
    md : fmpy.model_description.ModelDescription
    vr : dict
        variable name -> value reference.
    messages : list of (status, text)
        Everything the FMU logged; status is the fmi2Status number.
    """

    def __init__(self, path, instance_name="instance", unzip_dir=None, logging_on=True):
        path = str(path)
        self.md = read_model_description(path)
        self.unzip_dir = unzip_dir or (path if not path.endswith(".fmu") else extracted(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.messages = message_log(instance_name)
        self.fmu = FMU2SlaveCached(guid=self.md.guid, unzipDirectory=self.unzip_dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=instance_name)
        self.fmu.instantiate(callbacks=_callbacks, loggingOn=logging_on)

    def names(self, causality):
        """Names of the variables of one causality, in model-description order."""
        return [v.name for v in self.md.modelVariables if v.causality == causality]

    def set(self, **values):
        """Set variables by name (Real or Integer)."""
        for name, value in values.items():
            if self.types[name] == "Integer":
                self.fmu.setInteger([self.vr[name]], [int(value)])
            else:
                self.fmu.setReal([self.vr[name]], [float(value)])

    def get(self, *names):
        """Real values by name: one float for one name, else a list."""
        values = self.fmu.getReal([self.vr[n] for n in names])
        return values[0] if len(names) == 1 else values

    def initialize(self, start_time=0.0, stop_time=None, parameters=None):
        """setupExperiment, start values, enter and exit initialization mode."""
        self.fmu.setupExperiment(startTime=start_time, stopTime=stop_time)
        if parameters:
            self.set(**parameters)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def texts(self, status=None):
        """The logged texts, optionally only those of one status."""
        return [t for s, t in self.messages if status is None or STATUS[s] == status]

    def close(self):
        """terminate and freeInstance (only after OK, warning or discard)."""
        self.fmu.terminate()
        self.fmu.freeInstance()
