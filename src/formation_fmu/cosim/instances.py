"""The FMUs of a run: FMU files (:class:`Unit`) and their instances (:class:`Instance`).

A :class:`Unit` is read once per FMU file (model description, extracted
folder, direct feedthrough from ModelStructure); every component using that
file gets its own :class:`Instance`: fmpy's ``FMU2Slave`` for loading the
shared library, then the raw FMI functions, and the life-cycle state that
decides which calls the standard still allows (FMI 2.0 section 4.2.4).  An FMI 3.0
FMU is loaded with fmpy's ``FMU3Slave`` and seen in FMI 2.0's terms
(:mod:`formation_fmu.cosim.fmi3`).
"""
import ctypes
import os
from pathlib import Path

import numpy as np

from .. import diskcache
from .errors import FATAL, STATUS, WARNING, SetupError

#: Types the master moves between FMUs, their ctypes and numpy types, get and set functions.
TYPES = ("Real", "Integer", "Boolean")
CTYPE = {"Real": ctypes.c_double, "Integer": ctypes.c_int, "Boolean": ctypes.c_int}
NPTYPE = {"Real": np.float64, "Integer": np.int32, "Boolean": np.int32}
GET = {"Real": "fmi2GetReal", "Integer": "fmi2GetInteger", "Boolean": "fmi2GetBoolean"}
SET = {"Real": "fmi2SetReal", "Integer": "fmi2SetInteger", "Boolean": "fmi2SetBoolean"}


#: ``{SHA-256 of an .fmu file: (model description, extracted folder, variables, feedthrough)}``
#: for the process: what :class:`Unit` read and checked of that content (shared, not changed);
#: between processes the model description and feedthrough are kept on disk
#: (:mod:`formation_fmu.diskcache`, kind ``unit``).
_READ = {}


def kind_of(var):
    """The master's type of an fmpy ModelVariable (Enumeration moves as Integer)."""
    return "Integer" if var.type == "Enumeration" else var.type


class Unit:
    """One FMU file: model description, extracted folder, direct feedthrough.

    *display* names the file in messages (default: its path); inside an .ssp
    the reader's ``archive.ssp!/resources/X.fmu``, not the temporary path.

    An .fmu file is checked, read and extracted once per content in a process
    (:data:`_READ`, keyed by its SHA-256): a later Unit of a file with the same
    bytes (another run, another .ssp holding the same FMU) takes the model
    description, the folder and the feedthrough read then; a file whose bytes
    changed is checked afresh.  *digest*, the file's SHA-256 as the SSP reader
    found it (``Component.fmu_digest``), saves hashing it again when those bytes
    are in the cache: the run then uses exactly the bytes the reader checked.
    """

    def __init__(self, path, display=None, digest=None):
        from .. import zipsafe
        path = Path(path)
        self.display = display = str(path) if display is None else display
        if not path.exists():
            raise SetupError(f"{display}: FMU not found")
        self.path = path
        key = None
        if not path.is_dir():
            hit = _READ.get(digest) if digest is not None else None
            if hit is None:
                try:
                    key = zipsafe.digest(path)
                except OSError as exc:
                    raise SetupError(f"{display}: cannot read the FMU: "
                                     f"{exc.strerror or exc}") from None
                hit = _READ.get(key)
            if hit is not None and os.path.isdir(hit[1]):
                self.md, self.unzipdir, self.variables, self.feedthrough = hit
                return
            key = key or zipsafe.digest(path)
            if self._from_disk(path, display, key):
                return
        try:
            if key is not None:
                zipsafe.check_file(path, display)      # before fmpy reads anything of it
            from fmpy import read_model_description
            md = read_model_description(str(path))
        except zipsafe.ArchiveError as exc:
            raise SetupError(str(exc)) from None
        except Exception as exc:       # fmpy raises plain Exceptions on bad files
            raise SetupError(f"{display}: not a readable FMU: {exc}") from None
        self.md = diskcache.plain(md)          # as the disk cache keeps it: no fmpy class
        if self.md.fmiVersion not in ("2.0", "3.0") or self.md.coSimulation is None:
            raise SetupError(f"{display}: FMI {self.md.fmiVersion} FMU without co-simulation; "
                             "the runner needs FMI 2.0 or 3.0 co-simulation FMUs")
        if self.md.fmiVersion == "3.0":
            from ..ssp.fmu_files import normalize
            problem = normalize(self.md, display)
            if problem is not None:
                raise SetupError(problem)
        self.unzipdir = str(path) if key is None else extracted(path, display, key)
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.feedthrough = self._dependencies()
        if key is not None:
            _READ[key] = (self.md, self.unzipdir, self.variables, self.feedthrough)
            diskcache.store("unit", key, (self.md, self.feedthrough))

    def _from_disk(self, path, display, key):
        """Take the model description and feedthrough read of these bytes by an earlier
        process (:mod:`formation_fmu.diskcache`); extract the file.  False on a miss."""
        hit = diskcache.load("unit", key)
        if hit is None:
            return False
        self.md, self.feedthrough = hit
        self.unzipdir = extracted(path, display, key)
        self.variables = {v.name: v for v in self.md.modelVariables}
        _READ[key] = (self.md, self.unzipdir, self.variables, self.feedthrough)
        return True

    def _dependencies(self):
        """``{output: set of inputs it depends on directly}`` from ModelStructure/Outputs.

        A missing ``dependencies`` attribute means every input (FMI 2.0, 2.2.8; FMI 3.0,
        2.4.8); every output has an entry, and only outputs have one.  FMI 2.0 names the
        variables by index (``Outputs/Unknown index=``), FMI 3.0 by value reference
        (``Output valueReference=``).
        """
        from defusedxml import ElementTree as DET
        inputs = {v.name for v in self.md.modelVariables if v.causality == "input"}
        root = DET.parse(os.path.join(self.unzipdir, "modelDescription.xml")).getroot()
        if self.md.fmiVersion == "3.0":
            by_vr = {str(v.valueReference): v for v in self.md.modelVariables}
            unknowns, key, var = root.findall("ModelStructure/Output"), "valueReference", by_vr.get
        else:
            by_index = self.md.modelVariables
            unknowns, key = root.findall("ModelStructure/Outputs/Unknown"), "index"
            var = lambda i: by_index[int(i) - 1]          # noqa: E731
        deps = {}
        for u in unknowns:
            name = var(u.get(key)).name
            text = u.get("dependencies")
            if text is None:
                deps[name] = set(inputs)
            else:
                deps[name] = {var(i).name for i in text.split()} & inputs
        for v in self.md.modelVariables:       # outputs not listed: treat as depending on all
            if v.causality == "output" and v.name not in deps:
                deps[v.name] = set(inputs)
        outputs = {v.name for v in self.md.modelVariables if v.causality == "output"}
        return {name: ins for name, ins in deps.items() if name in outputs}


def extracted(path, display=None, digest=None):
    """The folder the .fmu is extracted to, shared for the process (see loader.extracted)."""
    from .loader import extracted as shared_extraction
    try:
        return shared_extraction(path, display, digest)
    except ValueError as exc:
        raise SetupError(str(exc)) from None


def fmi2_callbacks():
    """The process-wide ``fmi2CallbackFunctions`` :meth:`Instance.instantiate` is given: the
    own loader's where it loads FMI 2.0 FMUs (:func:`formation_fmu.cosim.loader.available`),
    else those of fmpy's logger proxy (:func:`formation_fmu.cosim.host.callbacks`)."""
    from . import loader
    if loader.available():
        return loader.callbacks()
    from .host import callbacks
    return callbacks()


class Instance:
    """One component: fmpy slave, raw FMI functions and the life-cycle state."""

    def __init__(self, name, unit):
        self.name = name
        self.unit = unit
        # new, instantiated, initialized, terminated (parked for another run),
        # failed-<status>, freed
        self.state = "new"
        self.resets = 0         # how often fmi2Reset brought it back for another run
        self.slave = None
        self.c = None
        self.fn = None
        #: an FMI 3.0 FMU: its functions are seen as FMI 2.0's (:mod:`formation_fmu.cosim.fmi3`)
        self.fmi3 = unit is not None and unit.md.fmiVersion == "3.0"   # None: no FMU (tests)

    def function_name(self, fmi2_name):
        """The name of the FMI function the runner's *fmi2_name* call is (for messages)."""
        if not self.fmi3:
            return fmi2_name
        from .fmi3 import NAMES
        return NAMES.get(fmi2_name, fmi2_name)

    def instantiate(self, callbacks):
        """Load the library and ``fmi2Instantiate`` with *callbacks* (:func:`fmi2_callbacks`):
        False when the FMU gives no instance; SetupError when its library does not load.
        An FMI 2.0 FMU's library is loaded by :class:`formation_fmu.cosim.loader.Library`
        where it is available, else by fmpy (as an FMI 3.0 FMU's)."""
        from . import loader
        md = self.unit.md
        loader.installed_pythonfmu_first(self.unit.unzipdir)
        try:
            if self.fmi3:
                from fmpy.fmi3 import FMU3Slave
                cls = FMU3Slave
            elif loader.available():
                cls = loader.Library
            else:
                from .host import FMU2SlaveCached
                cls = FMU2SlaveCached
            self.slave = cls(guid=md.guid, unzipDirectory=self.unit.unzipdir,
                             modelIdentifier=md.coSimulation.modelIdentifier,
                             instanceName=self.name)
        except Exception as exc:
            raise SetupError(f"{self.unit.display}: cannot load the FMU's binary for "
                             f"{self.name}: {exc}") from None
        try:
            if self.fmi3:
                from .fmi3 import fmi2_view
                self.fn = fmi2_view(self.slave._functions)
                self.slave.instantiate(loggingOn=True,
                                       logMessage=loader.fmi3_logger(self.name))
            else:
                self.fn = self.slave._functions
                self.slave.instantiate(callbacks=callbacks, loggingOn=True)
        except Exception:
            self.slave.freeLibrary()
            self.slave = None
            return False
        self.c = self.slave.component
        self.state = "instantiated"
        return True

    def failed(self, status):
        self.state = "failed-" + STATUS[status]

    def park(self):
        """After a run that ended well: ``fmi2Terminate``, the instance kept for another run
        (state ``terminated``); freed instead when the FMU does not terminate cleanly."""
        if self.state != "initialized":
            self.shutdown()
            return False
        return self._call_or_free("fmi2Terminate", "terminated")

    def reset(self):
        """A parked instance back to its state after ``fmi2Instantiate`` (``fmi2Reset``):
        True, or False when the FMU refuses (the instance is then freed: instantiate anew)."""
        if self.state != "terminated":
            return False
        done = self._call_or_free("fmi2Reset", "instantiated")
        self.resets += done
        return done

    def _call_or_free(self, function, state):
        """*function* of the instance; then *state*, or failed and freed above a warning."""
        status = self.fn[function](self.c)
        if status > WARNING:
            self.failed(status)
            self.shutdown()
            return False
        self.state = state
        return True

    def shutdown(self):
        """terminate and free, as far as the standard allows in the current state."""
        state, self.state = self.state, "freed"
        fn, c, slave = self.fn, self.c, self.slave
        self.fn = self.c = self.slave = None      # no handle to a freed instance is kept
        if state in ("new", "freed", "failed-fatal"):
            return
        if state in ("initialized", "failed-discard"):
            if fn["fmi2Terminate"](c) >= FATAL:
                return
        fn["fmi2FreeInstance"](c)
        slave.freeLibrary()
