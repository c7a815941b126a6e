"""The runner for hardware in the loop: real-time pacing and the on_step hook, on the real FMUs.

Timing is asserted as lower bounds only (a paced run takes at least its
simulated time over the factor); overruns are provoked deterministically (a
hook slower than the step, or a factor no machine can keep up with).
"""
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from formation_fmu.core.formation import control
from formation_fmu.core.params import Gains, RobotParams
from formation_fmu.cosim import FMUError, SetupError, simulate
from formation_fmu.cosim.instances import Instance as _Instance
from formation_fmu.cosim.hook import HookError, OverrideError
from formation_fmu.cosim.pacing import Pacer
from formation_fmu.scenarios.shipped import PAPER
from formation_fmu.ssp.archive import build_ssp

ROOT = Path(__file__).resolve().parents[1]
H = 1e-3
LEADER = ["leader.x", "leader.y", "leader.theta", "leader.v", "leader.omega"]
CONTROLLER_INPUTS = ["x_l", "y_l", "theta_l", "v_l", "omega_l", "v_dot_l", "omega_dot_l",
                     "x_f", "y_f", "theta_f", "v_f", "omega_f"]


@pytest.fixture(scope="module")
def paper_ssp(fmu_dir, tmp_path_factory):
    return build_ssp(PAPER, tmp_path_factory.mktemp("ssp"), fmu_dir)


@pytest.fixture(scope="module")
def free_run(paper_ssp):
    """0.2 s of the paper's scenario, as fast as possible, no hook."""
    return simulate(paper_ssp, stop_time=0.2, echo=None)


# -- real time -----------------------------------------------------------------------------


@pytest.mark.parametrize("factor", [1.0, 4.0])
def test_a_paced_run_takes_at_least_its_simulated_time(paper_ssp, free_run, factor):
    from formation_fmu.cosim import Simulation
    t0 = time.perf_counter()
    res = Simulation(paper_ssp, stop_time=0.2).run(real_time=factor)
    wall = time.perf_counter() - t0
    assert wall >= 0.2 / factor
    s = res.summary
    assert s.paced_wall_time >= 0.2 / factor
    assert s.real_time == factor and s.achieved_real_time_factor <= factor
    assert 0 <= s.steps_late <= s.steps_done == 200
    assert "real time: target factor" in s.format() and "steps late" in s.format()
    # pacing changes when, not what
    for name in free_run.dtype.names:
        np.testing.assert_array_equal(res.data[name], free_run[name], err_msg=name)


def test_every_point_is_reached_no_earlier_than_its_target(paper_ssp):
    """The hook runs after the wait: at t_k the wall clock reads >= w_0 + t_k / factor,
    w_0 (the start of stepping) being later than the call to simulate."""
    factor, seen = 1.0, []

    def clock(step):
        seen.append((step.time, time.perf_counter()))

    w_call = time.perf_counter()
    simulate(paper_ssp, stop_time=0.1, real_time=factor, on_step=clock, echo=None)
    assert len(seen) == 101
    for t, w in seen:
        assert w - w_call >= t / factor


def test_a_hook_slower_than_the_step_makes_every_point_late(paper_ssp):
    """Each hook call sleeps 4 ms at a 1 ms step: point k is at least k * 3 ms late."""
    n = 30
    res_summary = []

    def slow(step):
        time.sleep(0.004)

    from formation_fmu.cosim import Simulation
    res = Simulation(paper_ssp, stop_time=n * H).run(real_time=1.0, on_step=slow)
    s = res.summary
    res_summary.append(s)
    assert s.steps_late == n
    assert s.max_lateness >= n * 0.003
    assert s.achieved_real_time_factor < 1.0 / 3.0     # >= 4 ms of wall time per 1 ms step
    assert f"steps late {n}/{n}" in s.format()


def test_a_factor_no_machine_can_keep_makes_every_point_late(paper_ssp):
    """At 1e6 x real time a 1 ms step has 1 ns: no step of five FMUs is that fast."""
    from formation_fmu.cosim import Simulation
    s = Simulation(paper_ssp, stop_time=0.05).run(real_time=1e6).summary
    assert s.steps_late == s.steps_done == 50
    assert s.max_lateness > 0.0


def test_pacer_counts_only_late_points(monkeypatch):
    """The pacer itself, on a fake clock: on time -> sleeps up to the target; late -> counted."""
    now = [100.0]
    monkeypatch.setattr(time, "perf_counter", lambda: now[0])
    # the fake sleep overshoots by more than the spin, as a real one may
    monkeypatch.setattr(time, "sleep", lambda s: now.__setitem__(0, now[0] + s + 5e-4))
    p = Pacer(2.0, 10.0)
    p.start()
    p.wait(10.5)                   # target 100 + 0.5 / 2: sleeps, not late
    assert now[0] >= 100.25 and p.late == 0
    now[0] = 100.75                # target of 11.0 is 100.5: 0.25 s late
    p.wait(11.0)
    assert p.late == 1 and p.max_lateness == pytest.approx(0.25)
    assert p.wall_time == pytest.approx(0.75)


@pytest.mark.parametrize("factor", [0, -1.0, math.nan, math.inf, "fast", True])
def test_a_bad_factor_is_a_setup_error(paper_ssp, factor):
    with pytest.raises(SetupError, match=r"real_time \(--real-time\) = .*finite number > 0"):
        simulate(paper_ssp, stop_time=0.01, real_time=factor, echo=None)


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "formation_fmu.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_cli_real_time(paper_ssp, tmp_path):
    r = _cli("run", str(paper_ssp), "--stop-time", "0.1", "--real-time", "2", "--out",
             str(tmp_path / "out"), "--no-progress", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "real time: target factor 2, achieved" in r.stdout
    rt = json.loads((tmp_path / "out" / "summary.json").read_text())["real_time"]
    assert rt["target_factor"] == 2.0 and 0 <= rt["steps_late"] <= 100
    assert 0 < rt["achieved_factor"] <= 2.0
    assert len((tmp_path / "out" / "results.csv").read_text().splitlines()) == 102


def test_cli_real_time_without_factor_is_wall_clock(paper_ssp, tmp_path):
    r = _cli("run", str(paper_ssp), "--stop-time", "0.05", "--real-time", "--out",
             str(tmp_path / "out"), "--no-progress", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "real time: target factor 1, achieved" in r.stdout


def test_cli_bad_factor(paper_ssp, tmp_path):
    r = _cli("run", str(paper_ssp), "--real-time", "0", cwd=tmp_path)
    assert r.returncode == 2
    assert "real_time (--real-time) = 0.0" in r.stderr and "Traceback" not in r.stderr


# -- the hook: driving the leader ----------------------------------------------------------


def arc(x, y, theta, v, omega, t):
    """Closed-form pose after t seconds at constant (v, omega != 0) from (x, y, theta)."""
    return (x + v / omega * (math.sin(theta + omega * t) - math.sin(theta)),
            y - v / omega * (math.cos(theta + omega * t) - math.cos(theta)),
            theta + omega * t)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_a_joystick_hook_drives_the_leader_along_the_exact_arcs(paper_ssp, algorithm):
    """Profile 4 integrates v_in, omega_in: 1 m/s, 0.5 rad/s until 0.5 s, then 0.8 m/s, -1 rad/s."""
    def joystick(step):
        v, w = (1.0, 0.5) if step.time < 0.5 - 1e-9 else (0.8, -1.0)
        step.set("leader.v_in", v)
        step["leader.omega_in"] = w

    d = simulate(paper_ssp, stop_time=1.0, algorithm=algorithm, outputs=LEADER,
                 parameters={"leader.profile": 4}, on_step=joystick, echo=None)
    assert len(d) == 1001
    t = d["time"]
    mid = arc(0.0, 0.0, 0.0, 1.0, 0.5, 0.5)
    for k in (1, 10, 250, 500, 501, 750, 1000):
        tk = t[k]
        want = arc(0.0, 0.0, 0.0, 1.0, 0.5, tk) if k <= 500 else arc(*mid, 0.8, -1.0, tk - 0.5)
        got = (d["leader.x"][k], d["leader.y"][k], d["leader.theta"][k])
        assert got == pytest.approx(want, abs=1e-12), (k, tk)
    # the row at t_(k+1) shows the input held over [t_k, t_(k+1)]
    np.testing.assert_array_equal(d["leader.v"][1:501], 1.0)
    np.testing.assert_array_equal(d["leader.v"][501:], 0.8)
    np.testing.assert_array_equal(d["leader.omega"][501:], -1.0)


def test_an_unconnected_input_keeps_the_value_last_set(paper_ssp):
    """Set once at t0: the leader keeps turning on the same circle to the end."""
    def once(step):
        if step.index == 0:
            step.set("leader.v_in", 2.0)
            step.set("leader.omega_in", 1.0)

    d = simulate(paper_ssp, stop_time=0.5, outputs=LEADER, parameters={"leader.profile": 4},
                 on_step=once, echo=None)
    assert (d["leader.x"][-1], d["leader.y"][-1], d["leader.theta"][-1]) == pytest.approx(
        arc(0.0, 0.0, 0.0, 2.0, 1.0, 0.5), abs=1e-12)


# -- the hook: a measured pose into a controller ------------------------------------------


def _controller_setup(fmu):
    md = read_model_description(str(fmu))
    p = {v.name: float(v.start) for v in md.modelVariables
         if v.causality == "parameter" and v.start is not None}
    p.update(next(c for c in PAPER.components if c.name == "controller1").parameters)
    return (p["rho_d"], p["phi_d"], Gains(**{k: p[k] for k in Gains._fields}),
            RobotParams(**{k: p[k] for k in RobotParams._fields}), p["g_min"], p["tau_max"])


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_a_measured_pose_changes_the_torque_as_the_control_law_says(paper_ssp, fmus, free_run,
                                                                    algorithm):
    """At t_K the hook replaces follower1's pose as controller1 sees it by a 'measured' one:
    controller1's torques at t_(K+1) are formation.control of what it then held."""
    K = 100
    measured = {}

    def robot(step):
        if step.index == K:
            measured.update({"x_f": step.get("follower1.x") + 0.05,
                             "y_f": step.get("follower1.y") - 0.02,
                             "theta_f": step.get("follower1.theta") + 0.01})
            for var, value in measured.items():
                step.set(f"controller1.{var}", value)

    recorded = ([f"controller1.{v}" for v in CONTROLLER_INPUTS]
                + ["controller1.tau_l", "controller1.tau_r", "follower1.x", "follower1.y",
                   "follower1.theta"])
    d = simulate(paper_ssp, stop_time=0.2, algorithm=algorithm, outputs=recorded, on_step=robot,
                 echo=None)
    row = d[K + 1]             # the recorded inputs show what was held over [t_K, t_(K+1)]
    for var, value in measured.items():
        assert row[f"controller1.{var}"] == value
    rho_d, phi_d, gains, robot_p, g_min, tau_max = _controller_setup(fmus["FormationController"])
    want = control(*(float(row[f"controller1.{v}"]) for v in CONTROLLER_INPUTS),
                   rho_d, phi_d, gains, robot_p, g_min, tau_max)
    assert (row["controller1.tau_l"], row["controller1.tau_r"]) == (want.tau_l, want.tau_r)
    if algorithm == "jacobi":
        # without the hook the torques at t_(K+1) were others
        assert abs(want.tau_l - free_run["controller1.tau_l"][K + 1]) > 1e-3
    # one step only: at the next step the connection feeds the simulated pose again
    assert d["controller1.x_f"][K + 2] == d["follower1.x"][K + 1 if algorithm == "jacobi"
                                                            else K + 2]


def test_tuning_rho_d_during_the_run(paper_ssp, fmus):
    """controller1.rho_d = 3 m from t_K on: its torques at t_(K+1) are the law's with 3 m."""
    K = 100

    def operator(step):
        if step.index == K:
            step.tune("controller1.rho_d", 3.0)

    recorded = [f"controller1.{v}" for v in CONTROLLER_INPUTS] + ["controller1.tau_l",
                                                                  "controller1.tau_r"]
    d = simulate(paper_ssp, stop_time=0.2, outputs=recorded, on_step=operator, echo=None)
    rho_d, phi_d, gains, robot_p, g_min, tau_max = _controller_setup(fmus["FormationController"])
    for k, rho in ((K, rho_d), (K + 1, 3.0), (K + 50, 3.0)):
        row = d[k]
        want = control(*(float(row[f"controller1.{v}"]) for v in CONTROLLER_INPUTS),
                       rho, phi_d, gains, robot_p, g_min, tau_max)
        assert (row["controller1.tau_l"], row["controller1.tau_r"]) == (want.tau_l, want.tau_r)


@pytest.mark.parametrize("name, value, words", [
    ("follower1.m", 3.0, "follower1.m is a fixed parameter, not a tunable parameter"),
    ("leader.v_in", 1.0, "leader.v_in is an input, not a tunable parameter"),
    ("controller1.rho", 1.0, "controller1.rho is an output, not a tunable parameter"),
    ("controller1.rho_d", "far", "controller1.rho_d = 'far': not a valid Real value"),
])
def test_a_bad_tune_names_it(paper_ssp, name, value, words):
    def tune(step):
        step.tune(name, value)

    with pytest.raises(HookError, match="cannot tune|not a valid") as info:
        simulate(paper_ssp, stop_time=0.01, on_step=tune, echo=None)
    assert words in str(info.value)


def test_a_value_the_fmu_refuses_is_the_fmus_error(paper_ssp):
    """rho_d = -1 m: controller1 answers error; the run stops, rows kept, only freeInstance follows."""
    def neg(step):
        if step.index == 5:
            step.tune("controller1.rho_d", -1.0)

    with pytest.raises(FMUError, match=r"controller1: fmi2SetReal returned status error at "
                                       r"t = 0.005 s: controller1: rho_d = -1.0 must be > 0") \
            as info:
        simulate(paper_ssp, stop_time=0.1, on_step=neg, echo=None)
    assert len(info.value.result) == 6


def test_a_nan_measurement_is_the_controllers_clear_error(paper_ssp, free_run):
    """A sensor giving NaN: controller1 discards the step naming the input; rows kept."""
    def broken_sensor(step):
        if step.index == 10:
            step.set("controller1.x_f", math.nan)

    with pytest.raises(FMUError, match=r"controller1: fmi2DoStep returned status discard at "
                                       r"t = 0.01 s: controller1: input x_f = nan") as info:
        simulate(paper_ssp, stop_time=0.1, on_step=broken_sensor, echo=None)
    assert len(info.value.result) == 11
    np.testing.assert_array_equal(info.value.result["follower1.x"], free_run["follower1.x"][:11])


def test_a_do_nothing_hook_changes_nothing(paper_ssp, free_run):
    calls = []
    d = simulate(paper_ssp, stop_time=0.2, on_step=calls.append, echo=None)
    for name in free_run.dtype.names:
        np.testing.assert_array_equal(d[name], free_run[name], err_msg=name)
    assert [s for s in calls] and len(calls) == 201


def test_the_step_object(paper_ssp):
    seen = []

    def look(step):
        seen.append((step.time, step.index, step.last, step.get("follower1.x")))
        if step.index == 0:
            seen.append((set(step.inputs), set(step.outputs)))
            assert set(step.tunables) == {"controller1.rho_d", "controller1.phi_d",
                                          "controller2.rho_d", "controller2.phi_d"}

    d = simulate(paper_ssp, stop_time=0.01, on_step=look, echo=None)
    inputs, outputs = seen.pop(1)
    assert {"leader.v_in", "leader.omega_in", "controller1.x_f", "follower1.tau_l",
            "follower2.f1_ext"} <= inputs
    assert not inputs & {"leader.x", "controller1.rho_d", "follower1.m"}
    assert {"leader.x", "follower1.omega_wl", "controller2.det_G"} <= outputs
    assert [s[0] for s in seen] == d["time"].tolist()
    assert [s[1] for s in seen] == list(range(11))
    assert [s[2] for s in seen] == [False] * 10 + [True]
    assert [s[3] for s in seen] == d["follower1.x"].tolist()


# -- the hook: errors ----------------------------------------------------------------------


@pytest.mark.parametrize("name, value, words", [
    ("leader.v_inn", 1.0, "leader (LeaderTrajectory.fmu) has no variable 'v_inn'"),
    ("robot3.tau_l", 1.0, "no component 'robot3'"),
    ("leader.x", 1.0, "leader.x is an output, not an input"),
    ("follower1.m", 12.0, "follower1.m is a fixed parameter, not an input"),
    ("controller1.rho_d", 3.0, "controller1.rho_d is a parameter, not an input"),
    ("leader.v_in", "fast", "leader.v_in = 'fast': not a valid Real value"),
    ("leader.v_in", None, "leader.v_in = None: not a valid Real value"),
])
def test_a_bad_override_stops_the_run_naming_it(paper_ssp, free_run, tmp_path, name, value,
                                                words):
    def override(step):
        if step.index == 20:
            step.set(name, value)

    with pytest.raises(HookError) as info:
        simulate(paper_ssp, stop_time=0.2, on_step=override, csv_path=tmp_path / "r.csv",
                 echo=None)
    exc = info.value
    assert words in str(exc) and "override" in str(exc) and "t = 0.02 s" in str(exc)
    assert isinstance(exc.__cause__, OverrideError)
    assert len(exc.result) == 21 and exc.summary.steps_done == 20
    np.testing.assert_array_equal(exc.result["follower1.x"], free_run["follower1.x"][:21])
    assert len((tmp_path / "r.csv").read_text().splitlines()) == 22


def test_reading_an_unknown_name_names_it(paper_ssp):
    def read(step):
        step.get("follower1.z")

    with pytest.raises(HookError, match="cannot read 'follower1.z': follower1 "
                                        r"\(RobotPlant.fmu\) has no variable 'z'"):
        simulate(paper_ssp, stop_time=0.01, on_step=read, echo=None)


def test_an_exception_in_the_hook_stops_cleanly(paper_ssp, free_run, monkeypatch):
    """Rows kept, every FMU terminated and freed, the message names the hook, the next run works."""
    states = []
    real_shutdown = _Instance.shutdown

    def spy(inst):
        states.append((inst.name, inst.state))
        real_shutdown(inst)
        states.append((inst.name, inst.state))

    monkeypatch.setattr(_Instance, "shutdown", spy)

    def sensor_lost(step):
        if step.time >= 0.05:
            raise RuntimeError("robot 1: pose sensor lost")

    printed = []
    with pytest.raises(HookError) as info:
        simulate(paper_ssp, stop_time=0.2, on_step=sensor_lost, echo=printed.append)
    exc = info.value
    assert str(exc).startswith("on_step hook test_an_exception_in_the_hook_stops_cleanly."
                               "<locals>.sensor_lost raised RuntimeError at t = 0.05 s: "
                               "robot 1: pose sensor lost")
    assert isinstance(exc.__cause__, RuntimeError) and exc.hook.endswith("sensor_lost")
    assert len(exc.result) == 51
    for name in free_run.dtype.names:
        np.testing.assert_array_equal(exc.result[name], free_run[name][:51], err_msg=name)
    # terminate + free on every instance (state "initialized" -> "freed")
    assert sorted(states[0::2]) == sorted((c.name, "initialized") for c in PAPER.components)
    assert all(s == "freed" for _, s in states[1::2])
    assert "FAILED: on_step hook" in printed[0]
    monkeypatch.undo()
    again = simulate(paper_ssp, stop_time=0.2, echo=None)
    np.testing.assert_array_equal(again["follower1.x"], free_run["follower1.x"])


def test_on_step_must_be_callable(paper_ssp):
    with pytest.raises(SetupError, match="on_step = 3 is not callable"):
        simulate(paper_ssp, stop_time=0.01, on_step=3, echo=None)


# -- the worked example ----------------------------------------------------------------------


def test_the_joystick_example_runs(paper_ssp, tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "hil_joystick_stub.py"),
                        "--stop-time", "1", "--real-time", "5", "--out", str(tmp_path),
                        "--ssp", str(paper_ssp)],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "real time: target factor 5, achieved" in r.stdout
    d = np.genfromtxt(tmp_path / "results.csv", delimiter=",", names=True)
    assert len(d) == 1001


def _external(tool, ssp, factor, stop_time):
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "realtime_external.py"), tool,
                        "--factor", str(factor), "--stop-time", str(stop_time), "--ssp", str(ssp)],
                       capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_libcosim_real_time_mode(paper_ssp):
    """libcosim paced at 2 x real time: 0.5 s take >= 0.25 s and end where the runner ends."""
    out = _external("libcosim", paper_ssp, 2.0, 0.5)
    assert out["wall_time"] >= 0.25 and out["simulated_time"] == 0.5
    ours = simulate(paper_ssp, stop_time=0.5, outputs=["follower1.x"], echo=None)
    assert out["follower1.x"] == pytest.approx(ours["follower1.x"][-1], abs=1e-9)


@pytest.mark.slow
def test_ecos_real_time_mode(paper_ssp):
    """ecos's runner at 2 x real time for 0.25 s of wall time: it advances, never ahead of pace."""
    out = _external("ecos", paper_ssp, 2.0, 0.5)
    assert 0.0 < out["simulated_time"] <= 2.0 * out["wall_time"] + H
