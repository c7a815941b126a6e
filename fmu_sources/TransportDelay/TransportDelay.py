"""TransportDelay: the robot link's sample delay offline (docs/hil.md, 'Timing').

Between a controller's torque outputs and a plant's torque inputs: each doStep takes the
inputs at its start and shows, at its end, the inputs of ``steps`` communication steps
before (a shift register of ``steps`` entries), the initial values until then.  No output
depends directly on an input.  With it a Jacobi run computes what the robot link computes
with the sample delay ``d = steps + 1``: the torque computed from the state of tick k is
applied at tick k + d.  A thin wrapper: the register is formation_fmu.core.delay.
"""
from formation_fmu.core import delay
from formation_fmu.core.delay import MAX_STEPS
from formation_fmu.core.fmi import V, Fmi2Slave, StateError, finite_reals
from pythonfmu.default_experiment import DefaultExperiment
VARIABLES = (
    V("steps", "parameter", "", 1, "Delay in communication steps (1 .. 100000)", type="Integer"),
    V("tau_l0", "parameter", "N.m", 0.0, "Output tau_l until the first input has passed"),
    V("tau_r0", "parameter", "N.m", 0.0, "Output tau_r until the first input has passed"),
    V("tau_l_in", "input", "N.m", 0.0, "Torque left wheel, in"),
    V("tau_r_in", "input", "N.m", 0.0, "Torque right wheel, in"),
    V("tau_l", "output", "N.m", 0.0, "Torque left wheel, steps communication steps later"),
    V("tau_r", "output", "N.m", 0.0, "Torque right wheel, steps communication steps later"),
)


class TransportDelay(Fmi2Slave):
    """A delay of a whole number of communication steps on two torques."""

    VARIABLES = VARIABLES
    description = ("Transport delay of the robot link (formation-fmu): the torques of "
                   "`steps` communication steps before; the link's sample delay offline")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)

    def validate(self):
        super().validate()
        message = delay.check_steps(self.steps)
        if message:
            self._refuse(message)

    def start(self, start_time):
        # also read in initialization mode, before validate: a register of 1 .. MAX_STEPS
        steps = min(max(1, int(self.steps)), MAX_STEPS)
        self._line = delay.initial_line(steps, self.tau_l0, self.tau_r0)
        self._head = 0
        self.tau_l, self.tau_r = self.tau_l0, self.tau_r0

    def step(self, current_time, step_size):
        (self.tau_l, self.tau_r), self._head = delay.shift(self._line, self._head,
                                                           self.tau_l_in, self.tau_r_in)
        return True

    def extra_state(self):
        return {"line": [list(p) for p in delay.ordered(self._line, self._head)]}

    def check_extra_state(self, extra):
        if not (isinstance(extra, dict) and set(extra) == {"line"}
                and isinstance(extra["line"], list) and len(extra["line"]) == self.steps
                and all(finite_reals(p, 2) for p in extra["line"])):
            raise StateError(f"state 'extra' = {extra!r:.80} must be {{\"line\": [[tau_l, "
                             f"tau_r], ...]}} with {self.steps} pairs of finite numbers")

    def set_extra_state(self, extra):
        self._line = [(float(a), float(b)) for a, b in extra["line"]]
        self._head = 0
