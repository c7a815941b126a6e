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
from ctypes import byref

from fmpy import read_model_description
from fmpy.fmi1 import calloc, free
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.logging import addLoggerProxy

from .loader import (STATUS, LoadedFunctions, _log, extracted, fmi3_logger,  # noqa: F401
                     message_log, remove_extractions, sys_path_kept)

_calloc = fmi2CallbackAllocateMemoryTYPE(calloc)     # fmpy's own libc wrappers
_free = fmi2CallbackFreeMemoryTYPE(free)

# fmpy's variadic logger proxy keeps one Python logger per process (the last one
# installed wins), so one logger serves every instance and files each message
# under its instance name (formation_fmu.cosim.loader, where the runner's own loader
# files them too).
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
    #: the typed functions of a library file, taken again while it is loaded at the same address
    _loaded = LoadedFunctions()

    def instantiate(self, *args, **kwargs):
        with sys_path_kept():
            return super().instantiate(*args, **kwargs)

    def _loadFunctions(self):
        self._functions.update(FMU2SlaveCached._loaded.functions(self.dll, self.dll._name,
                                                                 self._typed_functions))

    def _typed_functions(self):
        table = FMU2SlaveCached._table
        if table is None:
            super()._loadFunctions()
            FMU2SlaveCached._table = {name: (f.argnames, f.argtypes, f.restype)
                                      for name, f in self._functions.items()}
        else:
            for name, (argnames, argtypes, restype) in table.items():
                f = getattr(self.dll, name)
                f.argnames, f.argtypes, f.restype = argnames, argtypes, restype
                self._functions[name] = f
        return dict(self._functions)


def callbacks():
    """The process-wide fmi2CallbackFunctions to pass to ``instantiate``.

    fmpy's logger proxy (``fmpy.logging.addLoggerProxy``) stores one Python
    logger for the whole process; installing another one and letting it be
    garbage collected makes the next FMU log message crash the process.  Every
    FMU instance in this package therefore uses this one struct.
    """
    return _callbacks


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
