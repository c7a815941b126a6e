#!/usr/bin/env python3
"""Hardware and an operator in the loop of the paper's system, with both replaced by stubs.

Usage: python examples/hil_joystick_stub.py [--stop-time 10] [--real-time 1] [--out DIR]
                                           [--ssp PATH]

What a real set-up would do, and what stands in for it here:

* **an operator with a joystick drives the leader**: the leader runs the
  LeaderTrajectory input profile (``profile = 4``), which integrates
  ``v_in`` and ``omega_in``; :class:`JoystickStub` plays a scripted operator
  (straight on, a left turn, a right turn) instead of reading a device;
* **follower1 is a real robot**: controller1's torques are sent to it and its
  measured pose goes back into controller1 (``x_f``, ``y_f``, ``theta_f``),
  replacing the simulated pose the connection would give.
  :class:`RobotStub` stands in for the robot: it "measures" the simulated
  follower1 (the RobotPlant FMU plays the robot's body) and adds seeded sensor
  noise, so the controller runs on noisy measurements as it would on a real
  robot.

Replace the two stub classes by your device drivers (same methods) and run at
``--real-time 1``: every communication point is then reached at its wall-clock
time, and the summary says how many steps were late.  The run writes
``DIR/results.csv`` (every output of every component at every step) and prints
the run summary and the final formation errors.  See docs/hil.md.
"""
import argparse
import math
import random
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class JoystickStub:
    """A scripted operator: (v [m/s], omega [rad/s]) as a function of the time [s].

    A real driver would read the device here (and ignore *t*).
    """

    def read(self, t):
        if t < 3.0:
            return 1.0, 0.0          # straight on
        if t < 6.0:
            return 1.0, 0.3          # left turn
        return 0.8, -0.2             # right turn, slower


class RobotStub:
    """Stands in for follower1's real robot: takes torques, returns a measured pose.

    Parameters
    ----------
    noise_xy : float
        Standard deviation of the position measurement [m].
    noise_theta : float
        Standard deviation of the heading measurement [rad].
    seed : int
    """

    def __init__(self, noise_xy=0.002, noise_theta=0.002, seed=7):
        self.noise_xy, self.noise_theta = noise_xy, noise_theta
        self.rng = random.Random(seed)
        self.torques = (0.0, 0.0)

    def send_torques(self, tau_l, tau_r):
        """A real driver would command the wheel motors [N.m] here."""
        self.torques = (tau_l, tau_r)

    def measure_pose(self, step):
        """A real driver would read the localisation; the stub reads the simulated body."""
        g = self.rng.gauss
        return (step.get("follower1.x") + g(0.0, self.noise_xy),
                step.get("follower1.y") + g(0.0, self.noise_xy),
                step.get("follower1.theta") + g(0.0, self.noise_theta))


def make_hook(joystick, robot):
    """The on_step hook: joystick -> leader inputs, torques -> robot, measured pose -> controller1."""
    def hil_step(step):
        v, omega = joystick.read(step.time)
        step.set("leader.v_in", v)
        step.set("leader.omega_in", omega)
        robot.send_torques(step.get("controller1.tau_l"), step.get("controller1.tau_r"))
        x, y, theta = robot.measure_pose(step)
        step.set("controller1.x_f", x)
        step.set("controller1.y_f", y)
        step.set("controller1.theta_f", theta)
    return hil_step


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--stop-time", type=float, default=10.0, help="[s] (default: 10)")
    ap.add_argument("--real-time", type=float, default=1.0,
                    help="real-time factor (default 1: wall clock)")
    ap.add_argument("--out", default=str(ROOT / "results" / "hil_example"),
                    help="output folder (default: results/hil_example)")
    ap.add_argument("--ssp", help="the paper's system (default: build/ssp/paper.ssp, built "
                    "when missing)")
    args = ap.parse_args(argv)

    from formation_fmu import simulate
    from formation_fmu.core.formation import formation_measures, wrap_angle
    from formation_fmu.build.python_fmus import ensure_built

    ssp = args.ssp or ensure_built(ROOT / "build", echo=None)
    out = Path(args.out)
    # the leader starts at 1 m/s (v_in at initialization), as the joystick's first reading
    data = simulate(ssp, stop_time=args.stop_time,
                    parameters={"leader.profile": 4, "leader.v_in": 1.0},
                    real_time=args.real_time, on_step=make_hook(JoystickStub(), RobotStub()),
                    csv_path=out / "results.csv", progress=False, echo=print)   # the summary
    last = data[-1]
    for follower, phi_d in (("follower1", math.pi / 4), ("follower2", -math.pi / 4)):
        rho, phi = formation_measures(last["leader.x"], last["leader.y"], last["leader.theta"],
                                      last[f"{follower}.x"], last[f"{follower}.y"])
        print(f"{follower} at t = {last['time']:g} s: rho_d - rho = {2.0 - rho:+.4f} m, "
              f"phi_d - phi = {wrap_angle(phi_d - phi):+.4f} rad")
    print(f"wrote {out / 'results.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
