"""The closed loop of the plain functions: the paper's scenario (Table 1, section 4)."""
import math

import numpy as np
import pytest

from formation_fmu.core import formation as fm
from formation_fmu.core import plant, trajectory
from formation_fmu.core.params import PAPER_F_MAX, PAPER_GAINS, PIONEER

H = 1e-3                      # communication step [s]
FOLLOWERS = [((0.0, -0.5, 0.0), math.pi / 4, 1), ((1.0, 0.5, 0.0), -math.pi / 4, 2)]


def closed_loop(f_max=PAPER_F_MAX, stop=20.0, h=H, gains=PAPER_GAINS):
    """Leader on the straight line, two followers, the controller sampled with one step of delay.

    The same semantics as the FMUs under a Jacobi master (docs/architecture.md).
    Returns time, rho, phi (n x 2) and S (n x 2 x 2).
    """
    n = int(round(stop / h))
    states = [(*pose, 0.0, 0.0) for pose, _, _ in FOLLOWERS]
    held = [(0.0, 0.0), (0.0, 0.0)]
    t = np.arange(n + 1) * h
    rho = np.empty((n + 1, 2))
    phi = np.empty((n + 1, 2))
    S = np.empty((n + 1, 2, 2))
    for k in range(n + 1):
        leader = trajectory.leader_state(0, t[k], 0.0, 0.0, 0.0, v_ref=1.0)
        new = []
        for i, ((_, phi_d, _), x) in enumerate(zip(FOLLOWERS, states)):
            out = fm.control(*leader, *x, 2.0, phi_d, gains, PIONEER)
            new.append((out.tau_l, out.tau_r))
            S[k, i] = out.s1, out.s2
            rho[k, i], phi[k, i] = fm.formation_measures(leader[0], leader[1], leader[2], x[0], x[1])
        if k == n:
            break
        for i, (_, _, seed) in enumerate(FOLLOWERS):
            states[i] = plant.advance(states[i], t[k], h, 1e-3, 1e-3, *held[i], 0.0, 0.0, seed,
                                      (f_max, f_max), (f_max / 2, f_max / 2), *PIONEER)[0]
        held = new
    return t, rho, phi, S


@pytest.fixture(scope="module")
def paper_run():
    return closed_loop()


@pytest.mark.slow
def test_both_followers_hold_the_formation_after_12_s(paper_run):
    t, rho, phi, _ = paper_run
    late = t >= 12.0
    phi_d = np.array([f[1] for f in FOLLOWERS])
    assert np.max(np.abs(2.0 - rho[late])) <= 0.01
    assert np.max(np.abs(phi_d - phi[late])) <= 0.01


@pytest.mark.slow
def test_formation_starts_far_from_the_desired_pose(paper_run):
    """The test above is not trivially true: the initial errors are large."""
    t, rho, phi, _ = paper_run
    assert np.min(np.abs(2.0 - rho[0])) > 0.5


@pytest.mark.slow
def test_lyapunov_function_decreases_outside_the_chattering_band(paper_run):
    """V = S^T S / 2 decreases at every step while max |s_i| > 5 p h (the band of a sampled sgn)."""
    _, _, _, S = paper_run
    band = 5 * PAPER_GAINS.p1 * H
    for i in range(2):
        V = 0.5 * np.sum(S[:, i] ** 2, axis=1)
        outside = np.max(np.abs(S[:-1, i]), axis=1) > band
        assert outside.sum() > 100                      # the reaching phase is seen
        assert np.all(np.diff(V)[outside] < 0)
        # and S stays inside a small band once reached
        assert np.max(np.abs(S[3000:, i])) < band


@pytest.mark.slow
def test_the_switching_gain_is_what_rejects_the_disturbance(paper_run):
    """With P below the disturbance's |G f|, S leaves the band the paper's P keeps it in."""
    band = 5 * PAPER_GAINS.p1 * H
    _, _, _, S = paper_run
    weak = PAPER_GAINS._replace(p1=0.02, p2=0.02)
    _, _, _, S_weak = closed_loop(stop=6.0, gains=weak)
    assert np.max(np.abs(S[3000:6001])) < band < np.max(np.abs(S_weak[3000:]))
