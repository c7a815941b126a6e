"""The python-control reference model against the co-simulation and against the paper."""
import csv
import functools
import math
from dataclasses import replace

import numpy as np
import pytest
from fmpy import read_model_description

from formation_fmu.external import reference
from formation_fmu import simulate
from formation_fmu.core import formation, plant, trajectory
from formation_fmu.core.params import Gains, ParameterError, RobotParams
from formation_fmu.scenarios.model import ComponentSpec, ConnectionSpec, Scenario
from formation_fmu.scenarios.shipped import PAPER
from formation_fmu.ssp.reader import read_system
from formation_fmu.ssp.writer import write_ssp_folder

H = 1e-3


@functools.lru_cache(maxsize=None)
def _reference(disturbance, stop_time):
    return reference.reference_paper(H, stop_time, disturbance)


def _paper(disturbance):
    return PAPER if disturbance else reference.without_disturbance(PAPER)


def _run_fmus(scenario, fmu_dir, folder, h, stop_time):
    """The project's runner (Jacobi) on *scenario*, written as SSP and read back."""
    write_ssp_folder(scenario, folder)
    system = read_system(folder, fmu_search=[fmu_dir])
    return simulate(system, start_time=0.0, stop_time=stop_time, step_size=h,
                    algorithm="jacobi", echo=None)


def _max_abs_difference(a, b, fields):
    return max((float(np.max(np.abs(a[f] - b[f]))), f) for f in fields)


# -- the reference is the FMUs' interface ----------------------------------------

@pytest.mark.parametrize("model", ["LeaderTrajectory", "RobotPlant", "FormationController"])
def test_defaults_inputs_outputs_are_those_of_the_fmu(fmus, model):
    md = read_model_description(str(fmus[model]))
    params = {v.name: (int(v.start) if v.type == "Integer" else float(v.start))
              for v in md.modelVariables if v.causality == "parameter"}
    assert reference.DEFAULTS[model] == params
    assert reference.INPUTS[model] == tuple(v.name for v in md.modelVariables
                                            if v.causality == "input")
    assert reference.OUTPUTS[model] == tuple(v.name for v in md.modelVariables
                                             if v.causality == "output")


# -- the reference against the co-simulation --------------------------------------

@pytest.mark.parametrize("stop_time", [2.0, pytest.param(20.0, marks=pytest.mark.slow)])
@pytest.mark.parametrize("disturbance", [False, True], ids=["f_m=0", "f_m=0.5"])
def test_runner_agrees_with_reference(fmu_dir, tmp_path, disturbance, stop_time):
    ref = _reference(disturbance, stop_time)
    run = _run_fmus(_paper(disturbance), fmu_dir, tmp_path, H, stop_time)
    assert run.dtype.names == ref.dtype.names
    np.testing.assert_allclose(run["time"], ref["time"], rtol=0, atol=1e-12)
    checked = [f"{r}.{v}" for r in ("follower1", "follower2")
               for v in ("x", "y", "theta", "v", "omega")]
    checked += [f"{c}.{v}" for c in ("controller1", "controller2") for v in ("tau_l", "tau_r")]
    worst, field = _max_abs_difference(run, ref, checked)
    assert worst <= 1e-9, f"{field} differs by {worst:.3e}"
    worst, field = _max_abs_difference(run, ref, ref.dtype.names)
    assert worst <= 1e-9, f"{field} differs by {worst:.3e}"
    # the comparison is not vacuous: the disturbance is on or off as asked, and
    # it moves the trajectories far more than the tolerance
    drawn = np.abs(ref["follower1.f1"][1:])
    assert (drawn.max() > 0.1) if disturbance else (drawn.max() == 0.0)
    other = _reference(not disturbance, stop_time)
    assert np.max(np.abs(other["follower1.y"] - ref["follower1.y"])) > 1e-4


def _leader_only(profile, **params):
    return Scenario(name=f"leader{profile}", components=(
        ComponentSpec("leader", "LeaderTrajectory", {"profile": profile, **params}),),
        connections=())


@pytest.mark.parametrize("profile,params,stop_time,h", [
    (1, {"radius": -2.0, "v_ref": 1.5}, 10.0, 0.01),
    (2, {"amplitude": 3.0, "wavelength": 4.0}, 10.0, 0.01),
    (3, {"size": 5.0, "period": 30.0}, 30.0, 0.01),
])
def test_leader_profiles_agree_with_the_fmu(fmu_dir, tmp_path, profile, params, stop_time, h):
    scenario = _leader_only(profile, **params)
    ref = reference.simulate(scenario, h, stop_time, 0.0)
    run = _run_fmus(scenario, fmu_dir, tmp_path, h, stop_time)
    worst, field = _max_abs_difference(run, ref, ref.dtype.names)
    assert worst <= 1e-9, f"{field} differs by {worst:.3e}"
    if profile == 3:          # the heading leaves (-pi, pi]: continuity is exercised
        assert ref["leader.theta"].min() < -math.pi - 1.0


def test_circle_leader_closed_loop_agrees_with_the_fmus(fmu_dir, tmp_path):
    comps = tuple(replace(c, parameters={**c.parameters, "profile": 1, "radius": 8.0})
                  if c.model == "LeaderTrajectory" else c for c in PAPER.components)
    scenario = replace(PAPER, components=comps)
    ref = reference.simulate(scenario, 2e-3, 2.0, 0.0)
    run = _run_fmus(scenario, fmu_dir, tmp_path, 2e-3, 2.0)
    assert ref["leader.omega"][-1] == pytest.approx(1.0 / 8.0)
    worst, field = _max_abs_difference(run, ref, ref.dtype.names)
    assert worst <= 1e-9, f"{field} differs by {worst:.3e}"


# -- the sample-and-hold semantics, checked row by row with the core functions ------

def test_every_step_is_the_jacobi_step_of_docs_architecture():
    ref = _reference(True, 2.0)
    n = len(ref) - 1
    params = {c.name: reference.DEFAULTS[c.model] | dict(c.parameters) for c in PAPER.components}
    leader = params["leader"]
    for k in range(n + 1):
        expect = trajectory.leader_state(0, k * H, leader["x0"], leader["y0"], leader["theta0"],
                                         leader["v_ref"])
        got = tuple(ref[f"leader.{v}"][k] for v in reference.OUTPUTS["LeaderTrajectory"])
        assert got == pytest.approx(expect, abs=1e-12)
    for follower, controller in (("follower1", "controller1"), ("follower2", "controller2")):
        pp, pc = params[follower], params[controller]
        robot = tuple(pp[k] for k in RobotParams._fields)
        gains = Gains(*(pc[k] for k in Gains._fields))
        crobot = RobotParams(*(pc[k] for k in RobotParams._fields))
        # the controller's initial outputs are zero
        assert all(ref[f"{controller}.{v}"][0] == 0.0
                   for v in reference.OUTPUTS["FormationController"])
        for k in range(n):
            row, nxt = ref[k], ref[k + 1]
            state = tuple(row[f"{follower}.{v}"] for v in ("x", "y", "theta", "v", "omega"))
            lead = tuple(row[f"leader.{v}"] for v in reference.OUTPUTS["LeaderTrajectory"])
            # the plant holds over [t_k, t_k+1] the torque the controller shows at t_k
            # and the disturbance sample k (h = h_d = 1 ms: one sample per step)
            f1, f2 = plant.disturbance_sample(pp["seed"], k, (pp["f_m1"], pp["f_m2"]),
                                              (pp["sigma1"], pp["sigma2"]))
            assert (nxt[f"{follower}.f1"], nxt[f"{follower}.f2"]) == (f1, f2)
            after = plant.integrate(state, H, pp["h_max"], row[f"{controller}.tau_l"],
                                    row[f"{controller}.tau_r"], f1, f2, *robot)
            got = tuple(nxt[f"{follower}.{v}"] for v in ("x", "y", "theta", "v", "omega"))
            assert got == pytest.approx(after, abs=1e-12)
            # the controller shows at t_k+1 the law on the outputs at t_k
            out = formation.control(*lead, *state, pc["rho_d"], pc["phi_d"], gains, crobot,
                                    pc["g_min"], pc["tau_max"])
            assert nxt[f"{controller}.tau_l"] == pytest.approx(out.tau_l, abs=1e-12)
            assert nxt[f"{controller}.tau_r"] == pytest.approx(out.tau_r, abs=1e-12)
            assert nxt[f"{controller}.rho"] == pytest.approx(
                formation.formation_measures(*lead[:3], *state[:2])[0], abs=1e-12)
    # so the torque over the first step is zero: only the disturbance moves v
    # (and d omega^2, of order 1e-12 here)
    assert ref["follower1.v"][1] == pytest.approx(-H * ref["follower1.f1"][1], abs=1e-10)
    assert ref["controller1.tau_l"][1] != 0.0


# -- the reference against the paper's requirement ----------------------------------

@pytest.mark.parametrize("disturbance", [False, True], ids=["f_m=0", "f_m=0.5"])
def test_reference_holds_the_formation_after_12_s(disturbance):
    ref = _reference(disturbance, 20.0)
    late = ref[ref["time"] >= 12.0 - 1e-9]
    assert late["time"][0] == pytest.approx(12.0) and late["time"][-1] == pytest.approx(20.0)
    for follower, controller in (("follower1", "controller1"), ("follower2", "controller2")):
        pc = PAPER.component(controller).parameters
        rho, phi = np.array([formation.formation_measures(
            r["leader.x"], r["leader.y"], r["leader.theta"], r[f"{follower}.x"],
            r[f"{follower}.y"]) for r in late]).T
        assert np.max(np.abs(pc["rho_d"] - rho)) <= 0.01, follower
        assert np.max(np.abs(pc["phi_d"] - phi)) <= 0.01, follower
    # it starts far from it: the requirement is not met trivially
    first = ref[0]
    rho0, _ = formation.formation_measures(first["leader.x"], first["leader.y"], 0.0,
                                           first["follower1.x"], first["follower1.y"])
    assert abs(rho0 - 2.0) > 1.0


# -- bad input -----------------------------------------------------------------------

def _edit(name, **params):
    comps = tuple(replace(c, parameters={**c.parameters, **params}) if c.name == name else c
                  for c in PAPER.components)
    return replace(PAPER, components=comps)


@pytest.mark.parametrize("scenario,words", [
    (_edit("follower1", mass=3.0), ["follower1", "mass"]),
    (_edit("follower2", m=-1.0), ["follower2", "m = -1.0"]),
    (_edit("controller1", k3=0.0), ["controller1", "k3"]),
    (_edit("leader", profile=4), ["leader", "profile = 4"]),
    (_edit("follower1", tau_l=2.0), ["follower1", "tau_l"]),
    (_edit("follower1", h_max=float("nan")), ["follower1", "h_max"]),
    (replace(PAPER, components=PAPER.components[:4] + (
        ComponentSpec("controller2", "Robot"),)), ["controller2", "'Robot'"]),
    (replace(PAPER, connections=PAPER.connections + (
        ConnectionSpec("leader", "speed", "controller1", "v_l"),)), ["leader", "'speed'"]),
    (replace(PAPER, connections=PAPER.connections + (
        ConnectionSpec("leader", "v", "controller1", "v_l"),)),
     ["controller1.v_l", "more than once"]),
])
def test_bad_scenarios_are_refused_with_a_clear_message(scenario, words):
    with pytest.raises(ParameterError) as err:
        reference.simulate(scenario, H, 0.01)
    for word in words:
        assert word in str(err.value)


@pytest.mark.parametrize("step_size,stop_time", [(0.0, 1.0), (1e-3, 0.0), (1e-3, 0.0105),
                                                 (float("nan"), 1.0), (1e-3, float("inf"))])
def test_bad_experiment_is_refused(step_size, stop_time):
    with pytest.raises(ParameterError):
        reference.simulate(PAPER, step_size, stop_time)


# -- convergence study ------------------------------------------------------------------

from formation_fmu.studies import convergence  # noqa: E402
from formation_fmu.cli import main  # noqa: E402


@pytest.mark.parametrize("p", [0.5, 1.0, 2.0])
def test_orders_are_recovered_from_synthetic_errors(p):
    hf, steps = 0.5e-3, (10e-3, 5e-3, 2e-3, 1e-3)
    e = [3.0 * (h ** p - hf ** p) for h in steps]
    for (h1, e1), (h2, e2) in zip(zip(steps, e), zip(steps[1:], e[1:])):
        assert convergence.corrected_order(h1, h2, hf, e1, e2) == pytest.approx(p, abs=1e-6)
        plain = [3.0 * h ** p for h in (h1, h2)]
        assert convergence.observed_order(h1, h2, *plain) == pytest.approx(p, abs=1e-12)
    fit_p, fit_c, spread = convergence.fitted_order(steps, e, hf)
    assert (fit_p, fit_c) == (pytest.approx(p, abs=1e-5), pytest.approx(3.0, rel=1e-4))
    assert spread < 1e-5


def _fake_run(h, stop_time, offset):
    """A result whose follower1 position is off by *offset(t)* in x."""
    t = np.arange(int(round(stop_time / h)) + 1) * h
    names = ["time"] + [f"{c}.{v}" for c in ("leader", "follower1", "follower2")
                        for v in ("x", "y", "theta", "v")]
    out = np.zeros(len(t), dtype=[(n, "f8") for n in names])
    out["time"] = out["leader.x"] = t
    out["follower1.x"] = t - 1.4 + offset(t)
    out["follower1.y"] = out["follower2.y"] = -1.4
    out["follower2.x"] = t - 1.4
    return out


def test_table_measures_against_the_finest_on_the_coarse_grid():
    steps = (0.04, 0.02, 0.01, 0.005)
    runs = {h: _fake_run(h, 1.0, lambda t, h=h: 0.1 * h * np.sin(3 * t)) for h in steps}
    tab = convergence.table(runs)
    assert list(tab["h"]) == list(steps[:-1])
    t = np.arange(26) * 0.04
    for row in tab:
        expect = np.max(np.abs(0.1 * (row["h"] - 0.005) * np.sin(3 * t)))
        assert row["e_pos"] == pytest.approx(expect, rel=1e-9)
    assert np.all(np.abs(tab["pstar_pos"][1:] - 1.0) < 1e-6)
    assert np.all(tab["e_theta"] == 0.0) and np.all(np.isnan(tab["p_theta"]))


def test_convergence_command_writes_table_and_plot(tmp_path, capsys):
    out = tmp_path / "conv"
    assert main(["convergence", "--out", str(out), "--steps", "8", "4", "2", "0.5",
                 "--stop-time", "2"]) == 0
    for name in ("convergence.csv", "convergence.md", "convergence.png"):
        assert (out / name).stat().st_size > 0
    with open(out / "convergence.csv") as fh:
        rows = list(csv.DictReader(fh))
    h = [float(r["h_s"]) for r in rows]
    assert h == [8e-3, 4e-3, 2e-3]
    # the claim of docs/verification.md: first order in the pose, once the
    # finest run's own error is accounted for
    for metric in ("pos", "theta"):
        e = [float(r[f"e_{metric}"]) for r in rows]
        assert e[0] > e[1] > e[2] > 0.0
        p, _, _ = convergence.fitted_order(h, e, 0.5e-3)
        assert 0.8 < p < 1.2, (metric, p)
    assert "| h [ms] |" in (out / "convergence.md").read_text()


@pytest.mark.parametrize("args,word", [
    (["--steps", "4", "2"], "--steps"),
    (["--steps", "4", "3", "1"], "--steps"),
    (["--steps", "4", "0", "1"], "--steps"),
    (["--steps", "4", "2", "1", "--stop-time", "0.0105"], "stop_time"),
    (["--steps", "4", "2", "1", "--stop-time", "-1"], "stop_time"),
])
def test_convergence_command_refuses_bad_input(tmp_path, capsys, args, word):
    assert main(["convergence", "--out", str(tmp_path), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("formation convergence: ") and word in err
    assert "Traceback" not in err
    assert not (tmp_path / "convergence.csv").exists()
