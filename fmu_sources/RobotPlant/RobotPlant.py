"""RobotPlant: dynamic model (1)-(4) of a differential-drive robot.

A thin wrapper: the equations are formation_fmu.core.plant.  The build renames
``formation_fmu.core`` to a version-specific bundled package.
"""
import math

from formation_fmu.core import plant
from formation_fmu.core.fmi import V, Fmi2Slave, StateError, finite_reals
from formation_fmu.core.params import PAPER_F_MAX, PIONEER, check_nonnegative, check_positive
from pythonfmu.default_experiment import DefaultExperiment

P = PIONEER
VARIABLES = (
    V("m", "parameter", "kg", P.m, "Mass of the robot", check=check_positive),
    V("I", "parameter", "kg.m2", P.I, "Moment of inertia about the axle midpoint", check=check_positive),
    V("r", "parameter", "m", P.r, "Wheel radius", check=check_positive),
    V("b", "parameter", "m", P.b, "Half axle length (wheel to axle midpoint)", check=check_positive),
    V("d", "parameter", "m", P.d, "Distance of the centre of mass ahead of the axle midpoint"),
    V("x0", "parameter", "m", 0.0, "Initial x of the axle midpoint"),
    V("y0", "parameter", "m", 0.0, "Initial y of the axle midpoint"),
    V("theta0", "parameter", "rad", 0.0, "Initial heading"),
    V("v0", "parameter", "m/s", 0.0, "Initial linear velocity"),
    V("omega0", "parameter", "rad/s", 0.0, "Initial angular velocity"),
    V("f_m1", "parameter", "m/s2", PAPER_F_MAX, "Bound of the disturbance f1 (0 turns it off)", check=check_nonnegative),
    V("f_m2", "parameter", "rad/s2", PAPER_F_MAX, "Bound of the disturbance f2 (0 turns it off)", check=check_nonnegative),
    V("sigma1", "parameter", "m/s2", PAPER_F_MAX / 2, "Standard deviation of f1 before clipping (default f_m1/2)", check=check_nonnegative),
    V("sigma2", "parameter", "rad/s2", PAPER_F_MAX / 2, "Standard deviation of f2 before clipping (default f_m2/2)", check=check_nonnegative),
    V("seed", "parameter", "", 1, "Seed of the disturbance generator", type="Integer"),
    V("h_d", "parameter", "s", 1e-3, "Sample period of the random disturbance", check=check_positive),
    V("h_max", "parameter", "s", 1e-3, "Longest internal RK4 step", check=check_positive),
    V("tau_l", "input", "N.m", 0.0, "Torque on the left wheel"),
    V("tau_r", "input", "N.m", 0.0, "Torque on the right wheel"),
    V("f1_ext", "input", "m/s2", 0.0, "External disturbance added to f1"),
    V("f2_ext", "input", "rad/s2", 0.0, "External disturbance added to f2"),
    V("x", "output", "m", 0.0, "x of the axle midpoint"),
    V("y", "output", "m", 0.0, "y of the axle midpoint"),
    V("theta", "output", "rad", 0.0, "Heading"),
    V("v", "output", "m/s", 0.0, "Linear velocity"),
    V("omega", "output", "rad/s", 0.0, "Angular velocity"),
    V("v_dot", "output", "m/s2", 0.0, "Linear acceleration at the end of the last step (torques and disturbance of that step)"),
    V("omega_dot", "output", "rad/s2", 0.0, "Angular acceleration at the end of the last step (torques and disturbance of that step)"),
    V("omega_wl", "output", "rad/s", 0.0, "Left wheel angular speed"),
    V("omega_wr", "output", "rad/s", 0.0, "Right wheel angular speed"),
    V("f1", "output", "m/s2", 0.0, "Disturbance f1 in effect at the end of the last step (random + external)"),
    V("f2", "output", "rad/s2", 0.0, "Disturbance f2 in effect at the end of the last step (random + external)"),
)
OUTPUTS = tuple(v.name for v in VARIABLES if v.kind == "output")


class RobotPlant(Fmi2Slave):
    """Differential-drive robot with a torque-level dynamic model and a bounded disturbance."""

    VARIABLES = VARIABLES
    description = ("Differential-drive mobile robot: kinematics (1) and dynamics (4) of "
                   "'Formation Control of Mobile Robots with Disturbances'; inputs wheel torques")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)

    def start(self, start_time):
        self._state = (self.x0, self.y0, self.theta0, self.v0, self.omega0)
        self.f1, self.f2 = self.f1_ext, self.f2_ext
        self._outputs()

    def _outputs(self):
        x, y, th, v, w = self._state
        self.x, self.y, self.theta, self.v, self.omega = x, y, th, v, w
        self.v_dot, self.omega_dot = plant.accelerations(
            v, w, self.tau_l, self.tau_r, self.f1, self.f2, self.m, self.I, self.r, self.b, self.d)
        self.omega_wl, self.omega_wr = plant.wheel_speeds(v, w, self.r, self.b)

    def step(self, current_time, step_size):
        try:
            state, (f1, f2) = plant.advance(
                self._state, current_time, step_size, self.h_max, self.h_d, self.tau_l,
                self.tau_r, self.f1_ext, self.f2_ext, self.seed, (self.f_m1, self.f_m2),
                (self.sigma1, self.sigma2), self.m, self.I, self.r, self.b, self.d)
        except plant.StepError as exc:
            self.error(f"doStep at t = {current_time!r} s refused: {exc}")
            return False
        except (ValueError, OverflowError):
            # an infinite angle inside RK4 (math.cos(inf) raises; C's cos gives NaN)
            state = (math.nan,) * 5
        saved = self._state, [getattr(self, n) for n in OUTPUTS]
        if all(map(math.isfinite, state)):
            self._state = state
            self.f1, self.f2 = f1, f2
            self._outputs()
            if all(math.isfinite(getattr(self, n)) for n in OUTPUTS):
                return True
        self._state = saved[0]
        for name, value in zip(OUTPUTS, saved[1]):
            setattr(self, name, value)
        self.error(f"state became non-finite at t = {current_time + step_size!r} s "
                   f"(tau_l = {self.tau_l!r}, tau_r = {self.tau_r!r}); step discarded, "
                   "the state and outputs keep their values at the start of the step")
        return False

    def extra_state(self):
        # the disturbance is a function of (seed, time): no generator state
        return {"state": list(self._state)}

    def check_extra_state(self, extra):
        if not (isinstance(extra, dict) and set(extra) == {"state"}
                and finite_reals(extra["state"], 5)):
            raise StateError(f"state 'extra' = {extra!r:.80} must be {{\"state\": [x, y, "
                             "theta, v, omega]}} with five finite numbers")

    def set_extra_state(self, extra):
        self._state = tuple(float(x) for x in extra["state"])
