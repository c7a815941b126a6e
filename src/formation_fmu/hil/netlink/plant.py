"""A RobotPlant FMU as the robot of :class:`.robot.RobotSide` (:class:`FmuPlant`)."""
import ctypes
from pathlib import Path

from ...errors import InputError
from . import protocol as P


class PlantError(InputError, ValueError):
    """The plant refused its parameters (exit 2): the FMU's own message, its file's name."""


class FmuPlant:
    """A RobotPlant FMU as the robot: one fmi2SetReal, fmi2DoStep, fmi2GetReal per tick.

    Parameters
    ----------
    fmu : path
        RobotPlant.fmu (or any FMU with inputs tau_l, tau_r and outputs x, y,
        theta, v, omega).
    parameters : dict
        Parameter values by variable name (e.g. a system component's bindings).
    name : str
        FMI instance name.
    start_time : float
        [s] the FMU's own start time (its time goes on in steps of ``h``).
    """

    def __init__(self, fmu, parameters=None, name="robot", start_time=0.0):
        from ...cosim.host import Slave
        self.slave = Slave(fmu, name)
        try:
            ints = {k for k, v in self.slave.types.items() if v in ("Integer", "Boolean")}
            params = {}
            for k, v in (parameters or {}).items():
                if k not in self.slave.vr:
                    raise PlantError(f"no variable {k!r} in {Path(fmu).name}")
                try:
                    params[k] = int(v) if k in ints else float(v)
                except (TypeError, ValueError):
                    raise PlantError(f"{k} = {v!r}: not a number") from None
            try:
                self.slave.initialize(start_time=start_time, parameters=params)
            except Exception as exc:         # fmpy's FMICallException: the FMU refused
                said = [t for t in self.slave.texts("error") + self.slave.texts("fatal")
                        if not t.startswith("Python exception")]
                raise PlantError((said[0] if said else str(exc)) + f" ({Path(fmu).name})") \
                    from None
        except PlantError:
            self.slave.fmu.freeInstance()
            raise
        fn = self.slave.fmu._functions
        self._c = self.slave.fmu.component
        self._set, self._do, self._get = fn["fmi2SetReal"], fn["fmi2DoStep"], fn["fmi2GetReal"]
        vr = self.slave.vr
        self._in_vr = (ctypes.c_uint * 2)(vr["tau_l"], vr["tau_r"])
        self._in = (ctypes.c_double * 2)()
        names = [n for n, _ in P.VALUES[P.STATE]]
        self._out_vr = (ctypes.c_uint * len(names))(*[vr[n] for n in names])
        self._out = (ctypes.c_double * len(names))()
        self.t = self.t0 = start_time
        self.steps = 0
        self._read()

    def _read(self):
        if self._get(self._c, self._out_vr, len(self._out), self._out) > 1:
            raise RuntimeError(f"fmi2GetReal failed: {self.slave.texts()[-3:]}")
        self._state = tuple(self._out)

    def state(self):
        """(x [m], y [m], theta [rad], v [m/s], omega [rad/s]) now."""
        return self._state

    def apply(self, tau_l, tau_r):
        """Wheel torques [N.m] for the next :meth:`advance`."""
        self._in[0], self._in[1] = tau_l, tau_r
        if self._set(self._c, self._in_vr, 2, self._in) > 1:
            raise RuntimeError(f"fmi2SetReal failed: {self.slave.texts()[-3:]}")

    def advance(self, h):
        """Integrate over *h* [s] (one fmi2DoStep)."""
        st = self._do(self._c, self.t, h, 1)
        if st > 1:
            raise RuntimeError(f"fmi2DoStep at t = {self.t!r} s returned status "
                               f"{st}: {' | '.join(self.slave.texts()[-3:])}")
        self.steps += 1                # t_k = t_0 + k h, as the runner counts (no sum of h)
        self.t = self.t0 + self.steps * h
        self._read()

    def close(self):
        self.slave.close()
