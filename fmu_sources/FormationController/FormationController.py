"""FormationController: sliding-mode formation law with computed torque.

A thin wrapper: the equations are formation_fmu.core.formation.  The build
renames ``formation_fmu.core`` to a version-specific bundled package.

Sampling: at each doStep the controller samples its inputs (the values at the
start of the step), computes the torques and presents them as outputs at the
end of the step, a zero-order hold with one communication step of
computation delay, like a digital controller.  No output depends directly on an
input, so a system of these FMUs never has an algebraic loop.  Until the first
step has been taken the torques are zero.
"""
import math

from formation_fmu.core import formation
from formation_fmu.core.fmi import V, Fmi2Slave
from formation_fmu.core.params import (PAPER_GAINS, PIONEER, Gains, RobotParams,
                                       check_nonnegative, check_positive)
from pythonfmu.default_experiment import DefaultExperiment

G, P = PAPER_GAINS, PIONEER
VARIABLES = (
    V("rho_d", "tunable", "m", 2.0, "Desired distance between leader and follower", check=check_positive),
    V("phi_d", "tunable", "rad", math.pi / 4, "Desired angle of the leader seen from the follower, in the leader frame"),
    V("k1", "parameter", "1/s", G.k1, "Gain of s_x = x_e' + k1 x_e (10)", check=check_positive),
    V("k2", "parameter", "1/s", G.k2, "Gain of s_y = y_e' + k2 y_e (10)", check=check_positive),
    V("k3", "parameter", "1/s", G.k3, "Gain of s_theta = theta_e' + k3 theta_e (10)", check=check_positive),
    V("l1", "parameter", "1/s", G.l1, "Reaching gain l1 of L = diag(l1, l2) (17)", check=check_positive),
    V("l2", "parameter", "1/s", G.l2, "Reaching gain l2 of L = diag(l1, l2) (17)", check=check_positive),
    V("p1", "parameter", "m/s2", G.p1, "Switching gain p1 of P = diag(p1, p2) (17)", check=check_nonnegative),
    V("p2", "parameter", "m/s2", G.p2, "Switching gain p2 of P = diag(p1, p2) (17)", check=check_nonnegative),
    V("kappa1", "parameter", "m/s", G.kappa1, "Scale of alpha = tanh(v_l / kappa1) (13)", check=check_positive),
    V("epsilon", "parameter", "m/s", G.epsilon, "Boundary-layer width of sgn(S); 0 = sgn as in the paper", check=check_nonnegative),
    V("g_min", "parameter", "m", 1e-3, "det G below which the solve is regularized", check=check_positive),
    V("tau_max", "parameter", "N.m", 50.0, "Bound of each output torque", check=check_positive),
    V("m", "parameter", "kg", P.m, "Nominal mass used by the computed torque", check=check_positive),
    V("I", "parameter", "kg.m2", P.I, "Nominal inertia about the axle midpoint", check=check_positive),
    V("r", "parameter", "m", P.r, "Nominal wheel radius", check=check_positive),
    V("b", "parameter", "m", P.b, "Nominal half axle length", check=check_positive),
    V("d", "parameter", "m", P.d, "Nominal centre-of-mass offset ahead of the axle"),
    V("x_l", "input", "m", 0.0, "Leader x"),
    V("y_l", "input", "m", 0.0, "Leader y"),
    V("theta_l", "input", "rad", 0.0, "Leader heading"),
    V("v_l", "input", "m/s", 0.0, "Leader linear velocity"),
    V("omega_l", "input", "rad/s", 0.0, "Leader angular velocity"),
    V("v_dot_l", "input", "m/s2", 0.0, "Leader linear acceleration"),
    V("omega_dot_l", "input", "rad/s2", 0.0, "Leader angular acceleration"),
    V("x_f", "input", "m", 0.0, "Follower x"),
    V("y_f", "input", "m", 0.0, "Follower y"),
    V("theta_f", "input", "rad", 0.0, "Follower heading"),
    V("v_f", "input", "m/s", 0.0, "Follower linear velocity"),
    V("omega_f", "input", "rad/s", 0.0, "Follower angular velocity"),
    V("tau_l", "output", "N.m", 0.0, "Torque command, left wheel"),
    V("tau_r", "output", "N.m", 0.0, "Torque command, right wheel"),
    V("s1", "output", "m/s", 0.0, "Sliding variable s1 (14)"),
    V("s2", "output", "m/s", 0.0, "Sliding variable s2 (14)"),
    V("x_e", "output", "m", 0.0, "Tracking error x_h - x_v (9)"),
    V("y_e", "output", "m", 0.0, "Tracking error y_h - y_v (9)"),
    V("theta_e", "output", "rad", 0.0, "Tracking error theta_h - theta_v (9), wrapped to (-pi, pi]"),
    V("rho", "output", "m", 0.0, "Measured leader-follower distance"),
    V("phi", "output", "rad", 0.0, "Measured angle of the leader in the leader frame"),
    V("det_G", "output", "m", 0.0, "det G = alpha (D_f + cos(theta_h) q) of dS/dt = G z' + h"),
)
INPUTS = tuple(v.name for v in VARIABLES if v.kind == "input")


class FormationController(Fmi2Slave):
    """Leader-follower formation controller: sliding mode plus computed torque."""

    VARIABLES = VARIABLES
    description = ("Formation controller of 'Formation Control of Mobile Robots with "
                   "Disturbances': sliding surface (14), reaching law dS/dt = -L S - P sgn(S), "
                   "computed torque (15); sampled, one-step output delay")
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=20.0, step_size=1e-3)

    def start(self, start_time):
        self._gains = Gains(self.k1, self.k2, self.k3, self.l1, self.l2, self.p1, self.p2,
                            self.kappa1, self.epsilon)
        self._robot = RobotParams(self.m, self.I, self.r, self.b, self.d)

    def restored(self):
        self.start(self.time)           # the gains and robot of the restored parameters

    def step(self, current_time, step_size):
        out = formation.control(
            self.x_l, self.y_l, self.theta_l, self.v_l, self.omega_l, self.v_dot_l,
            self.omega_dot_l, self.x_f, self.y_f, self.theta_f, self.v_f, self.omega_f,
            self.rho_d, self.phi_d, self._gains, self._robot, self.g_min, self.tau_max)
        self.tau_l, self.tau_r = out.tau_l, out.tau_r
        self.s1, self.s2 = out.s1, out.s2
        self.x_e, self.y_e, self.theta_e, self.det_G = out.x_e, out.y_e, out.theta_e, out.det_G
        self.rho, self.phi = formation.formation_measures(self.x_l, self.y_l, self.theta_l,
                                                          self.x_f, self.y_f)
        if out.regularized:
            self.warn_once("singular", (
                f"det G = {out.det_G!r} m below g_min = {self.g_min!r} m at t = {current_time!r} s "
                f"(v_l = {self.v_l!r} m/s, D_f = {self.rho_d * math.cos(self.phi_d)!r} m): the "
                "leader is stopped or |D_f| is small; the solve is regularized and the "
                "torques stay bounded (reported once)"))
        return True
