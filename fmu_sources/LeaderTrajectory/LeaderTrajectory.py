"""LeaderTrajectory: the leader robot's reference motion.

A thin wrapper: the curves are formation_fmu.core.trajectory.  The build
renames ``formation_fmu.core`` to a version-specific bundled package.
"""
import math

from formation_fmu.core import trajectory
from formation_fmu.core.fmi import V, Fmi2Slave, StateError, finite_reals
from formation_fmu.core.params import ParameterError, check_positive
from pythonfmu.default_experiment import DefaultExperiment


def _check_nonzero(name, value):
    if not math.isfinite(value) or value == 0.0:
        raise ParameterError(f"{name} = {value!r} must be finite and non-zero")


VARIABLES = (
    V("profile", "parameter", "", 0, "0 line, 1 circle, 2 sinusoid, 3 figure eight, 4 input (integrates v_in, omega_in)", type="Integer"),
    V("x0", "parameter", "m", 0.0, "Initial x"),
    V("y0", "parameter", "m", 0.0, "Initial y"),
    V("theta0", "parameter", "rad", 0.0, "Initial heading"),
    V("v_ref", "parameter", "m/s", 1.0, "Speed of the line and circle, forward speed of the sinusoid", check=check_positive),
    V("radius", "parameter", "m", 5.0, "Circle radius (> 0 turns left, < 0 right)", check=_check_nonzero),
    V("amplitude", "parameter", "m", 1.0, "Sinusoid amplitude"),
    V("wavelength", "parameter", "m", 10.0, "Sinusoid wavelength", check=check_positive),
    V("size", "parameter", "m", 5.0, "Half width a of the figure eight", check=check_positive),
    V("period", "parameter", "s", 30.0, "Period of the figure eight", check=check_positive),
    V("v_in", "input", "m/s", 0.0, "Linear velocity (profile 4)"),
    V("omega_in", "input", "rad/s", 0.0, "Angular velocity (profile 4)"),
    V("x", "output", "m", 0.0, "Leader x"),
    V("y", "output", "m", 0.0, "Leader y"),
    V("theta", "output", "rad", 0.0, "Leader heading (continuous)"),
    V("v", "output", "m/s", 0.0, "Leader linear velocity"),
    V("omega", "output", "rad/s", 0.0, "Leader angular velocity"),
    V("v_dot", "output", "m/s2", 0.0, "Leader linear acceleration (profile 4: change of v_in over the last step / step)"),
    V("omega_dot", "output", "rad/s2", 0.0, "Leader angular acceleration (profile 4: change of omega_in over the last step / step)"),
)


class LeaderTrajectory(Fmi2Slave):
    """Reference trajectory of the leader: line, circle, sinusoid, figure eight or driven by inputs."""

    VARIABLES = VARIABLES
    description = ("Leader of 'Formation Control of Mobile Robots with Disturbances': pose, "
                   "velocities and exact accelerations of a line (the paper), circle, sinusoid "
                   "or figure eight, or the integral of v_in, omega_in")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)

    def validate(self):
        super().validate()
        if self.profile not in (0, 1, 2, 3, 4):
            self._refuse(f"profile = {self.profile!r} must be 0 (line), 1 (circle), "
                         "2 (sinusoid), 3 (eight) or 4 (input)")

    def start(self, start_time):
        self._t0 = start_time
        if self.profile == 4:
            self.x, self.y, self.theta = self.x0, self.y0, self.theta0
            self.v, self.omega = self.v_in, self.omega_in
            self.v_dot = self.omega_dot = 0.0
        else:
            self._set(start_time)

    def _set(self, t):
        (self.x, self.y, self.theta, self.v, self.omega, self.v_dot,
         self.omega_dot) = trajectory.leader_state(
            self.profile, t - self._t0, self.x0, self.y0, self.theta0, self.v_ref, self.radius,
            self.amplitude, self.wavelength, self.size, self.period, self.theta)

    def bad_inputs(self):
        # v_in and omega_in are read only in the input profile
        return self.profile == 4 and super().bad_inputs()

    def step(self, current_time, step_size):
        if self.profile == 4:
            v, w = self.v_in, self.omega_in
            self.x, self.y, self.theta = trajectory.unicycle_step(
                self.x, self.y, self.theta, v, w, step_size)
            self.v_dot = (v - self.v) / step_size
            self.omega_dot = (w - self.omega) / step_size
            self.v, self.omega = v, w
        else:
            self._set(current_time + step_size)
        return True

    def extra_state(self):
        return {"t0": self._t0}

    def check_state(self, state):
        super().check_state(state)
        if state["initialized"]:
            profile = state["values"][self._names.index("profile")]
            if profile not in (0, 1, 2, 3, 4):
                raise StateError(f"state value of profile = {profile!r} must be 0 to 4")

    def check_extra_state(self, extra):
        if not (isinstance(extra, dict) and set(extra) == {"t0"}
                and finite_reals([extra["t0"]], 1)):
            raise StateError(f"state 'extra' = {extra!r:.80} must be {{\"t0\": a finite number}}")

    def set_extra_state(self, extra):
        self._t0 = float(extra["t0"])
