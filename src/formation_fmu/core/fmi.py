"""Thin pythonfmu glue shared by the FMU classes in ``fmu_sources/``.

An FMU class declares its interface once, as a tuple of :class:`V`; this module
registers the variables with pythonfmu, gives fast ``get_real``/``set_real``,
range checks for parameters, complete FMU state (registered variables plus
whatever the class adds in :meth:`Fmi2Slave.extra_state`), and a one-shot
warning helper.  The build (``formation_fmu.build.python_fmus``) reads the same tuple to
write units, descriptions and dependencies into modelDescription.xml.

pythonfmu's loader finds the model class with the regular expression
``^class (\\w+)\\(\\s*Fmi2Slave\\s*\\)\\s*:``, so this base class is named
``Fmi2Slave`` and the FMU classes write ``class RobotPlant(Fmi2Slave):``.

Status codes (the wrapper library the build puts into the FMUs,
native/pythonfmu-export): a Python exception raised from any callback becomes
fmi2Error with the exception's text in the log (the instance stays intact: the
host may restore a saved state, reset or free it); ``do_step`` returning False
becomes fmi2Discard.  (pythonfmu's own library made every exception fmi2Fatal.)

Refused calls (each logged with the variable and the value, nothing changed):

* ``doStep`` with a current time that is not finite or a communication step
  that is not finite and > 0 (:func:`check_step_arguments`), ``setupExperiment``
  with a start time that is not finite: a bad argument, refused with
  :class:`StepArgumentError` (fmi2Error), as the native FMUs do;
* ``setFMUstate`` with a state that is not one of this model's states
  (:meth:`Fmi2Slave.check_state`: keys, types, sizes, finiteness, parameter
  ranges): refused with :class:`StateError` (fmi2Error), the instance keeps its state;
  a serialized state that is not such a JSON object is refused by
  ``deSerializeFMUstate`` already.
"""
import json
import math
from collections import namedtuple
from operator import attrgetter

from pythonfmu import Fmi2Slave as _PythonFmuSlave
from pythonfmu import Fmi2Causality, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Status

from .params import ParameterError

#: Keys of an FMU state (:meth:`Fmi2Slave._get_fmu_state`).
STATE_KEYS = ("values", "time", "initialized", "warned", "extra")
#: Range of an FMI 2.0 Integer (fmi2Integer is a 32-bit int).
INT32 = (-2**31, 2**31 - 1)


class StateError(ValueError):
    """An FMU state that is not one of this model's states (the message says why)."""


class StepArgumentError(ValueError):
    """doStep called with a time that is not finite or a step that is not finite and > 0,
    or setupExperiment with a start time that is not finite.

    A bad argument from the host: raised (fmi2Error), the instance unchanged.
    """


def check_step_arguments(current_time, step_size):
    """Refuse a doStep whose time is not finite or whose step is not finite and > 0.

    Returns
    -------
    str or None
        The message naming the argument and its value, or None if both are valid.

    Examples
    --------
    >>> check_step_arguments(0.0, 1e-3) is None
    True
    >>> check_step_arguments(0.0, -1e-3)
    'communication step size = -0.001 s must be finite and > 0'
    >>> check_step_arguments(float("nan"), 1e-3)
    'current communication point = nan s is not finite'
    """
    if not (is_real(current_time) and math.isfinite(current_time)):
        return f"current communication point = {current_time!r} s is not finite"
    if not (is_real(step_size) and math.isfinite(step_size) and step_size > 0.0):
        return f"communication step size = {step_size!r} s must be finite and > 0"
    return None


def is_real(value):
    """True for a float or an int that is not a bool (JSON may give either)."""
    return isinstance(value, (float, int)) and not isinstance(value, bool)


def finite_reals(value, size):
    """True if *value* is a list of *size* finite reals."""
    return (isinstance(value, list) and len(value) == size
            and all(is_real(x) and math.isfinite(x) for x in value))


def check_state_structure(state):
    """Raise :class:`StateError` unless *state* has the shape of an FMU state.

    A dict with exactly :data:`STATE_KEYS`: ``values`` a list, ``time`` a finite
    number, ``initialized`` a bool, ``warned`` a list of str.  The model checks
    the rest (:meth:`Fmi2Slave.check_state`).
    """
    if not isinstance(state, dict):
        raise StateError(f"the FMU state is a {type(state).__name__}, not an object with "
                         f"keys {', '.join(STATE_KEYS)}")
    if set(state) != set(STATE_KEYS):
        missing = [k for k in STATE_KEYS if k not in state]
        extra = sorted(str(k) for k in state if k not in STATE_KEYS)
        raise StateError(f"the FMU state's keys are wrong (missing: {', '.join(missing) or '-'}; "
                         f"unknown: {', '.join(extra) or '-'})")
    if not isinstance(state["values"], list):
        raise StateError(f"state 'values' = {state['values']!r:.60} is not a list")
    t = state["time"]
    if not (is_real(t) and math.isfinite(t)):
        raise StateError(f"state 'time' = {t!r:.60} is not a finite number")
    if not isinstance(state["initialized"], bool):
        raise StateError(f"state 'initialized' = {state['initialized']!r:.60} is not a boolean")
    warned = state["warned"]
    if not (isinstance(warned, list) and all(isinstance(w, str) for w in warned)):
        raise StateError(f"state 'warned' = {warned!r:.60} is not a list of strings")

#: One variable: ``kind`` is parameter, tunable, input or output; ``unit`` a
#: unit name of :data:`UNITS` ("" for Integer); ``check`` a function
#: ``check(name, value)`` raising ParameterError, or None.
V = namedtuple("V", "name kind unit start description type check")
V.__new__.__defaults__ = ("Real", None)

#: Unit definitions: name -> SI base-unit exponents (kg, m, s, rad).
UNITS = {
    "m": {"m": 1},
    "rad": {"rad": 1},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "m/s": {"m": 1, "s": -1},
    "rad/s": {"rad": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad/s2": {"rad": 1, "s": -2},
    "1/s": {"s": -1},
    "1": {},
}

_CAUSALITY = {
    "parameter": (Fmi2Causality.parameter, Fmi2Variability.fixed),
    "tunable": (Fmi2Causality.parameter, Fmi2Variability.tunable),
    "input": (Fmi2Causality.input, Fmi2Variability.continuous),
    "output": (Fmi2Causality.output, Fmi2Variability.continuous),
}


class Messages:
    """The messages half of :class:`Fmi2Slave`: errors, one-time warnings, bad inputs."""

    def bad_inputs(self):
        """Log and return True if an input is NaN or infinite (caller discards the step)."""
        if self._input_values is not None:
            # fast path: a sum is finite when every term is (an overflow to inf
            # falls through to the exact check below)
            total = sum(self._input_values(self))
            if total - total == 0.0:
                return False
        for name in self._inputs:
            value = getattr(self, name)
            if not math.isfinite(value):
                self.error(f"input {name} = {value!r} at t = {self.time!r} s is not finite; "
                           "step discarded")
                return True
        return False

    def error(self, message):
        """Log *message* with status error (the caller then discards the step)."""
        self.log(f"{self.instance_name}: {message}", Fmi2Status.error)

    def warn_once(self, key, message):
        """Log *message* as a warning the first time *key* is seen."""
        if key not in self._warned:
            self._warned.append(key)
            self.log(f"{self.instance_name}: {message}", Fmi2Status.warning)


class FmuState:
    """The FMU-state half of :class:`Fmi2Slave`: get, set and (de)serialize, checked.

    pythonfmu's default saves only the registered variables; a model's own
    state (integrator, disturbance generator) comes in through
    :meth:`extra_state` / :meth:`set_extra_state`, and every restored state is
    checked before any of it is applied.
    """

    def extra_state(self):
        """JSON-friendly internal state that is not an FMI variable."""
        return None

    def set_extra_state(self, state):
        """Restore what :meth:`extra_state` returned (checked by :meth:`check_extra_state`)."""

    def check_extra_state(self, extra):
        """Raise :class:`StateError` unless *extra* is what :meth:`extra_state` returns."""
        if extra is not None:
            raise StateError(f"state 'extra' = {extra!r:.60} must be null for this model")

    def restored(self):
        """Called after an initialized state was restored (rebuild derived values)."""

    def check_state(self, state):
        """Raise :class:`StateError` unless *state* is a valid state of this model.

        Checks the structure (:func:`check_state_structure`), one value per
        variable of the right type (Real: a number, Integer: an int in the
        32-bit range), and for an initialized state: every parameter passes its
        check, every output is finite, ``extra`` passes
        :meth:`check_extra_state`.  Inputs may be non-finite (a doStep refuses
        them).  Nothing is changed.
        """
        check_state_structure(state)
        values = state["values"]
        if len(values) != len(self._names):
            raise StateError(f"state 'values' has {len(values)} entries; this model has "
                             f"{len(self._names)} variables")
        init = state["initialized"]
        for v, value in zip(self.VARIABLES, values):
            if v.type == "Integer":
                if not (isinstance(value, int) and not isinstance(value, bool)
                        and INT32[0] <= value <= INT32[1]):
                    raise StateError(f"state value of {v.name} = {value!r:.60} is not a 32-bit "
                                     "integer")
                continue
            if not is_real(value):
                raise StateError(f"state value of {v.name} = {value!r:.60} is not a number")
            if not init or v.kind == "input":
                continue
            check = self._checks.get(v.name)
            try:
                if check is not None:
                    check(v.name, value)
                elif not math.isfinite(value):
                    raise ParameterError(f"{v.name} = {value!r} is not a finite number")
            except ParameterError as exc:
                raise StateError(f"state value {exc}") from None
        if init:
            if state["extra"] is None and type(self).extra_state is not Fmi2Slave.extra_state:
                raise StateError("state 'extra' is null in an initialized state")
            self.check_extra_state(state["extra"])
        elif state["extra"] is not None:
            raise StateError("state 'extra' must be null in a state before initialization")

    def _get_fmu_state(self):
        return {"values": [getattr(self, n) for n in self._names],
                "time": self.time,
                "initialized": self._initialized,
                "warned": list(self._warned),
                "extra": self.extra_state() if self._initialized else None}

    def _set_fmu_state(self, state):
        try:
            self.check_state(state)
        except StateError as exc:
            self.error(f"setFMUstate refused: {exc}; the instance keeps its state")
            raise StateError(f"{self.instance_name}: setFMUstate refused: {exc}") from None
        for v, value in zip(self.VARIABLES, state["values"]):
            setattr(self, v.name, int(value) if v.type == "Integer" else float(value))
        self.time = float(state["time"])
        self._initialized = state["initialized"]
        self._warned = list(state["warned"])
        if state["extra"] is not None:
            self.set_extra_state(state["extra"])
        if self._initialized:
            self.restored()

    @staticmethod
    def _fmu_state_from_bytes(state):
        try:
            value = json.loads(bytes(state).decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as exc:
            raise StateError(f"deSerializeFMUstate refused: not a serialized FMU state "
                             f"(not JSON: {exc})") from None
        try:
            check_state_structure(value)
        except StateError as exc:
            raise StateError(f"deSerializeFMUstate refused: {exc}") from None
        return value


class Fmi2Slave(Messages, FmuState, _PythonFmuSlave):
    """Base of the project's FMU classes (abstract: subclasses add ``do_step``).

    Subclasses set ``VARIABLES`` (a tuple of :class:`V`), ``default_experiment``
    and ``description``, and may override :meth:`validate`, :meth:`start`,
    :meth:`extra_state` and :meth:`set_extra_state`.
    """

    VARIABLES = ()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        names = []
        real = {}
        integer = {}
        checks = {}
        tunable = set()
        fixed = set()
        for vr, v in enumerate(self.VARIABLES):
            causality, variability = _CAUSALITY[v.kind]
            if v.type == "Integer":
                setattr(self, v.name, int(v.start))
                var = Integer(v.name, causality=causality, variability=variability,
                              description=v.description)
                integer[vr] = v.name
            else:
                setattr(self, v.name, float(v.start))
                var = Real(v.name, causality=causality, variability=variability,
                           description=v.description)
                real[vr] = v.name
            self.register_variable(var)
            assert var.value_reference == vr
            names.append(v.name)
            if v.check is not None:
                checks[v.name] = v.check
            if v.kind == "tunable":
                tunable.add(vr)
            elif v.kind == "parameter":
                fixed.add(vr)
        self._names = names
        self._real = real
        self._integer = integer
        self._checks = checks
        self._tunable = tunable
        self._fixed = fixed
        self._inputs = tuple(v.name for v in self.VARIABLES if v.kind == "input")
        self._input_values = attrgetter(*self._inputs) if len(self._inputs) > 1 else None
        # value references that may be set at any time without a check
        self._free = frozenset(vr for vr, v in enumerate(self.VARIABLES) if v.kind == "input")
        self._output_vrs = frozenset(vr for vr, v in enumerate(self.VARIABLES) if v.kind == "output")
        self._output_names = tuple(v.name for v in self.VARIABLES
                                   if v.kind == "output" and v.type == "Real")
        getter = attrgetter(*self._output_names) if self._output_names else (lambda obj: ())
        self._output_values = (lambda obj: (getter(obj),)) if len(self._output_names) == 1 \
            else getter
        self._getters = {}
        self._setters = {}
        self._in_init = False
        self._init_pending = False
        self._initialized = False
        self._warned = []
        self.time = 0.0

    # -- values ------------------------------------------------------------
    def get_real(self, vrs):
        if self._init_pending:
            self._initial_outputs()
        key = tuple(vrs)
        getter = self._getters.get(key)
        if getter is None:
            names = self._real
            getter = attrgetter(*[names[vr] for vr in key]) if key else (lambda obj: ())
            if len(key) == 1:
                single = getter
                getter = lambda obj: (single(obj),)  # noqa: E731
            self._getters[key] = getter
        return list(getter(self))

    def set_real(self, vrs, values):
        key = tuple(vrs)
        names = self._setters.get(key)
        if names is None:
            real = self._real
            names = tuple(real[vr] for vr in key)
            if not self._free.issuperset(key):
                names = False          # checked on every call once initialized
            self._setters[key] = names
        if names is False and self._initialized:
            for vr, value in zip(key, values):
                name = self._real[vr]
                if vr in self._tunable:
                    self._check(name, value)
                elif vr in self._fixed:
                    self._refuse(f"{name} is a fixed parameter and cannot be set after "
                                 f"initialization (value {value!r})")
                elif vr in self._output_vrs:
                    self._refuse(f"{name} is an output and cannot be set (value {value!r})")
                setattr(self, name, value)
        else:
            if names is False:
                names = tuple(self._real[vr] for vr in key)
            # every registered variable is a plain instance attribute
            self.__dict__.update(zip(names, values))
            if self._in_init:
                self._init_pending = True

    def get_integer(self, vrs):
        names = self._integer
        return [getattr(self, names[vr]) for vr in vrs]

    def set_integer(self, vrs, values):
        names = self._integer
        for vr, value in zip(vrs, values):
            if self._initialized and vr in self._fixed:
                self._refuse(f"{names[vr]} is a fixed parameter and cannot be set after "
                             f"initialization (value {value!r})")
            setattr(self, names[vr], int(value))
        if self._in_init:
            self._init_pending = True

    def _refuse(self, message):
        self.error(message)
        raise ParameterError(f"{self.instance_name}: {message}")

    # -- life cycle ----------------------------------------------------------
    def _check(self, name, value):
        check = self._checks.get(name)
        try:
            if check is not None:
                check(name, value)
            elif not math.isfinite(value):
                raise ParameterError(f"{name} = {value!r} is not a finite number")
        except ParameterError as exc:
            self.error(str(exc))
            raise ParameterError(f"{self.instance_name}: {exc}") from None

    def validate(self):
        """Check every parameter; raise ParameterError naming variable and value."""
        for v in self.VARIABLES:
            if v.kind in ("parameter", "tunable") and v.type == "Real":
                self._check(v.name, getattr(self, v.name))

    def start(self, start_time):
        """Compute initial outputs; called once at exitInitializationMode."""

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        """Take the start time; refuse one that is not finite (fmi2Error, the instance
        unchanged), as the native FMUs do.  Stop time and tolerance are not used."""
        if not math.isfinite(start_time):
            message = f"fmi2SetupExperiment: start time = {start_time!r} s is not finite"
            self.error(message)
            raise StepArgumentError(f"{self.instance_name}: {message}")
        self.time = float(start_time)

    def enter_initialization_mode(self):
        self._in_init = True
        self._init_pending = True

    def _initial_outputs(self):
        """Outputs asked for in initialization mode: computed from the values set so far.

        FMI 2.0 lets a host read outputs between enter- and exitInitializationMode
        (fmpy's container does its only exchange before the first step there).
        Errors are not reported here: exitInitializationMode validates and reports.
        """
        self._init_pending = False
        try:
            self.start(self.time)
        except Exception:
            pass

    def exit_initialization_mode(self):
        self._in_init = False
        self._init_pending = False
        try:
            self.validate()
            self.start(self.time)
        except ParameterError:
            raise                       # already logged by _check
        except Exception as exc:
            # the wrapper reports the exception as fmi2Error with its repr; log
            # it first so the host sees what failed in words.
            self.error(f"exitInitializationMode failed: {type(exc).__name__}: {exc}")
            raise
        self._initialized = True

    def step(self, current_time, step_size):
        """Advance from *current_time* by *step_size*; return False to discard.

        Called only with a finite time and a finite step > 0.
        """
        raise NotImplementedError

    def do_step(self, current_time, step_size):
        """Check inputs, call :meth:`step`, turn any exception into a logged discard.

        A Python exception leaving ``do_step`` would be fmi2Error (some hosts,
        ecos and libcosim, do not survive a failed step); a discarded step lets
        the master stop cleanly.
        """
        problem = check_step_arguments(current_time, step_size)
        if problem is not None:
            message = f"doStep at t = {current_time!r} s refused: {problem}; the instance " \
                      "keeps its state"
            self.error(message)
            raise StepArgumentError(f"{self.instance_name}: {message}")
        self.time = current_time
        if not self._initialized:
            # exitInitializationMode failed (or was never called) and the host
            # steps anyway (ecos ignores status codes): refuse every step
            self.error(f"doStep at t = {current_time!r} s refused: the instance is not "
                       "initialized (exitInitializationMode failed or was not called)")
            return False
        saved = self._output_values(self)
        try:
            if self.bad_inputs():
                return False
            ok = self.step(current_time, step_size)
        except Exception as exc:
            self._restore_outputs(saved)
            self.error(f"doStep at t = {current_time!r} s failed: {type(exc).__name__}: "
                       f"{exc} (communication step size = {step_size!r} s, inputs "
                       f"{self._describe_inputs()}); step discarded, the outputs keep their "
                       "values")
            return False
        if ok:
            values = self._output_values(self)
            total = sum(values)
            if total - total != 0.0:          # an output is NaN or infinite
                bad = [f"{n} = {v!r}" for n, v in zip(self._output_names, values)
                       if not math.isfinite(v)]
                self._restore_outputs(saved)
                self.error(f"doStep at t = {current_time!r} s: outputs became non-finite "
                           f"({', '.join(bad[:3])}) with inputs {self._describe_inputs()}; "
                           "step discarded, the outputs keep their values")
                return False
            self.time = current_time + step_size
        return ok

    def _describe_inputs(self):
        return ", ".join(f"{n} = {getattr(self, n)!r}" for n in self._inputs) or "none"

    def _restore_outputs(self, values):
        self.__dict__.update(zip(self._output_names, values))
