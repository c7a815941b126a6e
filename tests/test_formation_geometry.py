"""Beyond the paper's straight line: a column (a follower leading another) and a circle."""
import math

import numpy as np
import pytest

from formation_fmu.core.formation import formation_measures, wrap_angle
from formation_fmu.cosim import simulate
from formation_fmu.scenarios.model import (ComponentSpec, ExperimentSpec, Scenario, controller,
                                          follower, leader_follower_connections)
from formation_fmu.scenarios.shipped import COLUMN
from formation_fmu.ssp.archive import build_ssp


def measures(res, lead, fol):
    return np.array([formation_measures(res[f"{lead}.x"][k], res[f"{lead}.y"][k],
                                        res[f"{lead}.theta"][k], res[f"{fol}.x"][k],
                                        res[f"{fol}.y"][k]) for k in range(len(res))]).T


@pytest.mark.slow
def test_a_follower_can_lead_another_robot(fmu_dir, tmp_path):
    """follower2's controller takes follower1's outputs (accelerations included) as its leader."""
    leads = {(c.start_element, c.end_connector) for c in COLUMN.connections
             if c.end_element == "controller2"}
    assert ("follower1", "v_dot_l") in leads and ("follower1", "omega_dot_l") in leads
    res = simulate(build_ssp(COLUMN, tmp_path, fmu_dir), echo=None)
    late = res["time"] >= 12.0
    for lead, fol in (("leader", "follower1"), ("follower1", "follower2")):
        rho, phi = measures(res, lead, fol)
        assert abs(1.5 - rho[0]) > 0.3                       # starts out of formation
        assert np.max(np.abs(1.5 - rho[late])) <= 0.01
        assert np.max(np.abs(phi[late])) <= 0.01


@pytest.mark.slow
def test_on_a_circle_R_h_meets_R_v_but_theta_e_cannot_vanish(fmu_dir, tmp_path):
    """Theorem 1 says theta_e -> 0 too; on a circle of radius R the nonholonomic follower
    can keep R_h on R_v only with its heading turned by asin(D_f / R) from the leader's."""
    R, D_f = 10.0, 1.5
    circle = Scenario(
        name="circle", description="one follower behind a leader on a circle",
        components=(ComponentSpec("leader", "LeaderTrajectory", {
                        "profile": 1, "x0": 0.0, "y0": 0.0, "theta0": 0.0, "v_ref": 1.0,
                        "radius": R}),
                    follower("follower1", -1.0, -0.5, 0.0, seed=1),
                    controller("controller1", D_f, 0.0)),
        connections=leader_follower_connections("leader", (("follower1", "controller1"),)),
        experiment=ExperimentSpec(0.0, 20.0, 1e-3))
    res = simulate(build_ssp(circle, tmp_path, fmu_dir), echo=None)
    late = res["time"] >= 12.0
    assert np.max(np.abs(res["controller1.x_e"][late])) < 1e-3
    assert np.max(np.abs(res["controller1.y_e"][late])) < 1e-3
    assert res["controller1.theta_e"][-1] == pytest.approx(-math.asin(D_f / R), abs=1e-3)
    rho, phi = measures(res, "leader", "follower1")
    heading_gap = wrap_angle(res["follower1.theta"][-1] - res["leader.theta"][-1])
    assert rho[-1] == pytest.approx(D_f, abs=1e-3)
    assert phi[-1] == pytest.approx(heading_gap, abs=1e-4)
