"""Each FMU alone under a host's command line, with an input file: ``fmpy simulate``
(the Python FMUs) and fmusim (the Python, the native and the FMI 3.0 native FMUs).

The expected trajectories are computed here with formation_fmu.core (the
functions the FMUs wrap), stepping exactly as both hosts' co-simulation loops do:
the inputs are applied at t_k (the input file holds one row per step, so no
interpolation happens), the FMU steps to t_k + h, the host records the outputs.

fmusim is built from source by ``scripts/build-hosts.sh`` (docs/importing.md); its
cases are skipped with one line when it is not built.  It runs the Python FMUs with
libpython preloaded (:func:`formation_fmu.external.ecos.host_environment`) and the
native ones in a plain environment (no LD_PRELOAD, no PYTHONHOME).
"""
import csv
import math
import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_csv

from formation_fmu.core import formation, plant, trajectory
from formation_fmu.core.params import PAPER_GAINS, PIONEER

H = 1e-3
TOL = 1e-12


def write_input(path, t, columns):
    """fmpy's input format: a CSV with a ``time`` column and one column per input."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", *columns])
        for k, tk in enumerate(t):
            w.writerow([repr(float(tk))] + [repr(float(columns[c][k])) for c in columns])


@pytest.fixture(params=[pytest.param(("fmpy", "fmus"), id="fmpy"),
                        pytest.param(("fmusim", "fmus"), id="fmusim", marks=pytest.mark.slow),
                        pytest.param(("fmusim", "native_fmus"), id="fmusim-native",
                                     marks=pytest.mark.slow),
                        pytest.param(("fmusim", "fmi3_fmus"), id="fmusim-fmi3",
                                     marks=pytest.mark.slow)])
def host(request):
    """``(tool, fixture name, {model: FMU})``: fmpy with the Python FMUs, fmusim with the
    Python, the native and the FMI 3.0 native FMUs."""
    tool, kind = request.param
    if tool == "fmusim":
        request.getfixturevalue("fmusim")          # skips when fmusim is not built
    return tool, kind, request.getfixturevalue(kind)


def host_simulate(host, model, tmp_path, stop, inputs, start_values=()):
    tool, kind, fmus = host
    t = np.arange(int(round(stop / H)) + 1) * H
    write_input(tmp_path / "in.csv", t, {k: f(t) for k, f in inputs.items()})
    if tool == "fmusim":
        from formation_fmu.external.fmusim import simulate_fmu
        env = {"PATH": "/usr/bin:/bin"} if kind in ("native_fmus", "fmi3_fmus") else None
        res = simulate_fmu(fmus[model], stop, H, tmp_path / "in.csv", start_values, env=env,
                           timeout=300)
    else:
        args = [sys.executable, "-m", "fmpy.cli", "simulate", str(fmus[model]),
                "--stop-time", repr(stop), "--output-interval", repr(H),
                "--input-file", str(tmp_path / "in.csv"), "--output-file", str(tmp_path / "out.csv")]
        if start_values:
            args += ["--start-values", *[str(x) for pair in start_values for x in pair]]
        proc = subprocess.run(args, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        res = read_csv(tmp_path / "out.csv")
    assert len(res) == len(t) and np.max(np.abs(res["time"] - t)) < 1e-12
    return res, t, {k: f(t) for k, f in inputs.items()}


@pytest.mark.parametrize("f_max, seed", [(0.0, 1), (0.5, 7)])
def test_robot_plant_with_torque_input(host, tmp_path, f_max, seed):
    x0, y0, th0 = 0.5, -1.0, 0.3
    res, t, u = host_simulate(
        host, "RobotPlant", tmp_path, 1.0,
        {"tau_l": lambda t: 0.8 + 0.5 * np.sin(3 * t), "tau_r": lambda t: 1.0 - 0.3 * np.cos(2 * t)},
        [("x0", x0), ("y0", y0), ("theta0", th0), ("f_m1", f_max), ("f_m2", f_max),
         ("sigma1", f_max / 2), ("sigma2", f_max / 2), ("seed", seed)])
    p = PIONEER
    state = (x0, y0, th0, 0.0, 0.0)
    rows = [state]
    acc = [plant.accelerations(0.0, 0.0, u["tau_l"][0], u["tau_r"][0], 0.0, 0.0, *p)]
    for k in range(len(t) - 1):
        f1, f2 = plant.disturbance_sample(seed, k, (f_max, f_max), (f_max / 2, f_max / 2))
        state = plant.integrate(state, H, H, u["tau_l"][k], u["tau_r"][k], f1, f2, *p)
        rows.append(state)
        acc.append(plant.accelerations(state[3], state[4], u["tau_l"][k], u["tau_r"][k], f1, f2, *p))
    rows, acc = np.array(rows), np.array(acc)
    for i, name in enumerate(("x", "y", "theta", "v", "omega")):
        assert np.max(np.abs(res[name] - rows[:, i])) <= TOL, name
    assert np.max(np.abs(res["v_dot"][1:] - acc[1:, 0])) <= TOL
    assert np.max(np.abs(res["omega_dot"][1:] - acc[1:, 1])) <= TOL
    assert abs(res["x"][-1] - x0) > 0.01            # the robot moved


def test_formation_controller_with_leader_and_follower_states(host, tmp_path):
    leader = {"x_l": lambda t: 1.0 * t, "y_l": lambda t: 0 * t, "theta_l": lambda t: 0 * t,
              "v_l": lambda t: 1.0 + 0 * t, "omega_l": lambda t: 0 * t,
              "v_dot_l": lambda t: 0 * t, "omega_dot_l": lambda t: 0 * t}
    follower = {"x_f": lambda t: -1.0 + 0.8 * t, "y_f": lambda t: -1.2 + 0.1 * np.sin(t),
                "theta_f": lambda t: 0.1 * t, "v_f": lambda t: 0.8 + 0 * t,
                "omega_f": lambda t: 0.1 + 0 * t}
    rho_d, phi_d = 2.0, math.pi / 4
    res, t, u = host_simulate(host, "FormationController", tmp_path, 0.5, {**leader, **follower},
                              [("rho_d", rho_d), ("phi_d", phi_d)])
    order = [*leader, *follower]
    assert res["tau_l"][0] == 0.0 and res["tau_r"][0] == 0.0   # zero before the first sample
    for k in range(len(t) - 1):      # row k+1 shows the law sampled at t_k (one-step delay)
        args = [u[n][k] for n in order]
        out = formation.control(*args, rho_d, phi_d, PAPER_GAINS, PIONEER, 1e-3, 50.0)
        rho, phi = formation.formation_measures(*args[:3], *args[7:9])
        got = {n: res[n][k + 1] for n in ("tau_l", "tau_r", "s1", "s2", "x_e", "y_e", "rho", "phi")}
        want = dict(tau_l=out.tau_l, tau_r=out.tau_r, s1=out.s1, s2=out.s2, x_e=out.x_e,
                    y_e=out.y_e, rho=rho, phi=phi)
        for n in got:
            assert got[n] == pytest.approx(want[n], abs=TOL), (n, k)


def test_leader_profile_4_integrates_its_inputs(host, tmp_path):
    x0, y0, th0 = 1.0, 2.0, 0.5
    res, t, u = host_simulate(host, "LeaderTrajectory", tmp_path, 1.0,
                              {"v_in": lambda t: 1.0 + 0.5 * t, "omega_in": lambda t: 0.4 * np.sin(2 * t)},
                              [("profile", 4), ("x0", x0), ("y0", y0), ("theta0", th0)])
    x, y, th, v = x0, y0, th0, u["v_in"][0]
    w = u["omega_in"][0]
    assert (res["x"][0], res["y"][0], res["theta"][0], res["v"][0]) == (x0, y0, th0, v)
    for k in range(len(t) - 1):
        vk, wk = u["v_in"][k], u["omega_in"][k]
        x, y, th = trajectory.unicycle_step(x, y, th, vk, wk, H)
        v_dot, w_dot = (vk - v) / H, (wk - w) / H
        v, w = vk, wk
        for name, want in (("x", x), ("y", y), ("theta", th), ("v", v), ("omega", w),
                           ("v_dot", v_dot), ("omega_dot", w_dot)):
            assert res[name][k + 1] == pytest.approx(want, abs=1e-9 if "dot" in name else TOL), (name, k)
    assert res["x"][-1] > x0 + 1.0
