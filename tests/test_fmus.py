"""The three FMUs through fmpy: model description, validation, simulation, state, bad input."""
import json
import math
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from formation_fmu.build.python_fmus import MODELS
from formation_fmu.core import formation as fm
from formation_fmu.core import plant
from formation_fmu.core.params import PAPER_GAINS, PIONEER
from formation_fmu.cosim.errors import ERROR
from formation_fmu.cosim.host import Slave

_count = iter(range(10**6))


def slave(fmus, model, **parameters):
    """A fresh, initialized instance with a unique name."""
    s = Slave(fmus[model], f"{model}_{next(_count)}")
    s.initialize(parameters=parameters)
    return s


def md_root(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


# ---------------------------------------------------------------- model description
@pytest.mark.parametrize("model", MODELS)
def test_every_real_has_a_description_and_a_defined_unit(fmus, model):
    root = md_root(fmus[model])
    defined = {u.get("name") for u in root.find("UnitDefinitions")}
    for sv in root.find("ModelVariables"):
        assert sv.get("description"), sv.get("name")
        real = sv.find("Real")
        if real is not None:
            assert real.get("unit") in defined, sv.get("name")


@pytest.mark.parametrize("model", MODELS)
def test_model_structure_declares_outputs_without_direct_feedthrough(fmus, model):
    root = md_root(fmus[model])
    variables = list(root.find("ModelVariables"))
    outputs = {str(i) for i, sv in enumerate(variables, 1) if sv.get("causality") == "output"}
    ms = root.find("ModelStructure")
    listed = {u.get("index"): u.get("dependencies") for u in ms.find("Outputs")}
    assert set(listed) == outputs
    assert set(listed.values()) == {""}          # no output depends directly on an input
    assert {u.get("index") for u in ms.find("InitialUnknowns")} == outputs


@pytest.mark.parametrize("model", MODELS)
def test_default_experiment_state_flags_and_documentation(fmus, model):
    root = md_root(fmus[model])
    de = root.find("DefaultExperiment")
    assert (float(de.get("startTime")), float(de.get("stopTime")), float(de.get("stepSize"))) == (0, 20, 1e-3)
    cs = root.find("CoSimulation")
    assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"
    with zipfile.ZipFile(fmus[model]) as z:
        doc = z.read("documentation/index.html").decode()
    for sv in root.find("ModelVariables"):
        assert f"<code>{sv.get('name')}</code>" in doc
    assert "Equations" in doc


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_command_line_info_and_simulate(fmus, model, tmp_path):
    fmpy_cli = str(Path(sys.executable).parent / "fmpy")
    info = subprocess.run([fmpy_cli, "info", str(fmus[model])],
                          capture_output=True, text=True, timeout=120)
    assert info.returncode == 0 and "Co-Simulation" in info.stdout
    out = tmp_path / "out.csv"
    sim = subprocess.run([fmpy_cli, "simulate", str(fmus[model]),
                          "--output-file", str(out)], capture_output=True, text=True, timeout=300)
    assert sim.returncode == 0, sim.stderr
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data["time"][-1] == pytest.approx(20.0)
    assert all(np.all(np.isfinite(data[n])) for n in data.dtype.names)


# ---------------------------------------------------------------- behaviour = core functions
def test_plant_fmu_equals_the_core_functions_bit_for_bit(fmus):
    s = slave(fmus, "RobotPlant", x0=1.0, y0=0.5, seed=3)
    ref_state = (1.0, 0.5, 0.0, 0.0, 0.0)
    h = 1e-3
    for k in range(300):
        t = k * h
        tau = (0.3 * math.sin(k / 30), 0.2 + 0.1 * math.cos(k / 20))
        s.set(tau_l=tau[0], tau_r=tau[1])
        s.fmu.doStep(t, h)
        # one piece per step (h = h_d), sample k over [t_k, t_k+1]
        f = plant.disturbance_sample(3, k, (0.5, 0.5), (0.25, 0.25))
        ref_state = plant.integrate(ref_state, h, 1e-3, *tau, *f, *PIONEER)
        assert s.get("x", "y", "theta", "v", "omega") == list(ref_state)
        assert s.get("f1", "f2") == list(f)
    s.close()


def test_controller_fmu_equals_the_core_law_and_holds_one_step(fmus):
    s = slave(fmus, "FormationController", rho_d=2.0, phi_d=-math.pi / 4)
    assert s.get("tau_l", "tau_r") == [0.0, 0.0]          # initial torques
    inputs = dict(x_l=0.1, y_l=0.0, theta_l=0.0, v_l=1.0, omega_l=0.0, v_dot_l=0.0, omega_dot_l=0.0,
                  x_f=0.7, y_f=0.4, theta_f=0.1, v_f=0.2, omega_f=-0.1)
    s.set(**inputs)
    assert s.get("tau_l") == 0.0                          # no direct feedthrough
    s.fmu.doStep(0.0, 1e-3)
    ref = fm.control(*inputs.values(), 2.0, -math.pi / 4, PAPER_GAINS, PIONEER, 1e-3, 50.0)
    assert s.get("tau_l", "tau_r", "s1", "s2", "x_e", "y_e", "theta_e", "det_G") == [
        ref.tau_l, ref.tau_r, ref.s1, ref.s2, ref.x_e, ref.y_e, ref.theta_e, ref.det_G]
    assert s.get("rho", "phi") == list(fm.formation_measures(0.1, 0.0, 0.0, 0.7, 0.4))
    s.close()


@pytest.mark.parametrize("profile", [0, 1, 2, 3])
def test_leader_fmu_equals_the_closed_form_profile(fmus, profile):
    from formation_fmu.core import trajectory
    s = slave(fmus, "LeaderTrajectory", profile=profile, x0=1.0, y0=2.0, theta0=0.5)
    th = None
    for k in range(1, 101):
        s.fmu.doStep((k - 1) * 0.01, 0.01)
        want = trajectory.leader_state(profile, k * 0.01, 1.0, 2.0, 0.5, theta_prev=th)
        th = want[2]
        got = s.get("x", "y", "theta", "v", "omega", "v_dot", "omega_dot")
        assert got == pytest.approx(want, abs=1e-12)
    s.close()


def test_leader_input_mode_integrates_v_and_omega(fmus):
    s = slave(fmus, "LeaderTrajectory", profile=4)
    s.set(v_in=1.0, omega_in=0.5)
    t = 0.0
    for _ in range(1000):
        s.fmu.doStep(t, 1e-3)
        t += 1e-3
    x, y, th = s.get("x", "y", "theta")
    # exact arc of radius 2 m over 1 s
    assert (x, y, th) == pytest.approx((2 * math.sin(0.5), 2 * (1 - math.cos(0.5)), 0.5), abs=1e-12)
    s.close()


def test_plant_accepts_any_communication_step(fmus):
    """10 ms steps use 10 RK4 sub-steps of 1 ms: the same result as ten 1 ms steps, no disturbance."""
    a = slave(fmus, "RobotPlant", f_m1=0.0, f_m2=0.0)
    b = slave(fmus, "RobotPlant", f_m1=0.0, f_m2=0.0)
    for s in (a, b):
        s.set(tau_l=0.2, tau_r=0.3)
    a.fmu.doStep(0.0, 0.01)
    for k in range(10):
        b.fmu.doStep(k * 1e-3, 1e-3)
    assert a.get("x", "y", "theta", "v", "omega") == pytest.approx(b.get("x", "y", "theta", "v", "omega"), abs=1e-15)
    c = slave(fmus, "RobotPlant", f_m1=0.0, f_m2=0.0)
    c.set(tau_l=0.2, tau_r=0.3)
    c.fmu.doStep(0.0, 0.0123)                     # not a multiple of h_max
    assert np.all(np.isfinite(c.get("x", "v")))
    for s in (a, b, c):
        s.close()


def _zero_torque_run(fmus, h, stop=0.4, **params):
    """RobotPlant from rest, zero torque: (time, x, y, theta, v, omega, f1, f2) after every step."""
    s = slave(fmus, "RobotPlant", **params)
    rows = []
    for k in range(int(round(stop / h))):
        s.fmu.doStep(k * h, h)
        rows.append([(k + 1) * h] + s.get("x", "y", "theta", "v", "omega", "f1", "f2"))
    s.close()
    return np.array(rows)


def test_plant_disturbance_is_the_same_signal_for_any_communication_step(fmus):
    """Issue 7.3: 1, 2, 4, 8 ms, zero torque: the same applied f and the same trajectory."""
    base = _zero_torque_run(fmus, 1e-3)
    assert len(set(base[:, 6])) > 300                      # a new sample every ms
    for h in (2e-3, 4e-3, 8e-3):
        run = _zero_torque_run(fmus, h)
        stride = int(round(h / 1e-3))
        ref = base[stride - 1::stride]
        assert np.max(np.abs(run[:, 0] - ref[:, 0])) < 1e-12
        # the disturbance held over the last millisecond of every step is the 1 ms run's
        assert np.array_equal(run[:, 6:], ref[:, 6:]), h
        assert np.max(np.abs(run[:, 1:6] - ref[:, 1:6])) < 1e-11, h


def test_plant_disturbance_is_unchanged_by_save_and_restore(fmus):
    """Save at 50 ms, step on, restore, step again: the same disturbance and states as one run."""
    whole = _zero_torque_run(fmus, 2e-3, stop=0.2)
    s = slave(fmus, "RobotPlant")
    names = ("x", "y", "theta", "v", "omega", "f1", "f2")
    for k in range(25):
        s.fmu.doStep(k * 2e-3, 2e-3)
    state = s.fmu.getFMUstate()
    data = s.fmu.serializeFMUstate(state)
    assert set(json.loads(bytes(data).decode())["extra"]) == {"state"}    # no generator state
    for k in range(25, 40):
        s.fmu.doStep(k * 2e-3, 2e-3)
    s.fmu.setFMUstate(state)
    again = []
    for k in range(25, 100):
        s.fmu.doStep(k * 2e-3, 2e-3)
        again.append(s.get(*names))
    assert np.array_equal(np.array(again), whole[25:, 1:])
    s.fmu.freeFMUstate(state)
    s.close()


# ---------------------------------------------------------------- FMU state
@pytest.mark.parametrize("model", MODELS)
def test_a_serialized_state_is_a_json_document(fmus, model):
    """pythonfmu's format (the restore itself: tests/test_fmu_kinds.py, both kinds)."""
    s = slave(fmus, model)
    s.fmu.doStep(0.0, 1e-3)
    data = s.fmu.serializeFMUstate(s.fmu.getFMUstate())
    assert isinstance(json.loads(bytes(data).decode()), dict)
    s.close()


# ---------------------------------------------------------------- bad input
BAD_PARAMETERS = [
    ("RobotPlant", "m", 0.0), ("RobotPlant", "I", -1.0), ("RobotPlant", "r", math.nan),
    ("RobotPlant", "b", math.inf), ("RobotPlant", "h_max", 0.0), ("RobotPlant", "f_m1", -0.1),
    ("RobotPlant", "d", math.nan), ("RobotPlant", "h_d", 0.0), ("RobotPlant", "h_d", math.nan),
    ("FormationController", "k1", 0.0), ("FormationController", "k3", -0.002),
    ("FormationController", "kappa1", -1.0), ("FormationController", "p2", math.nan),
    ("FormationController", "l1", 0.0), ("FormationController", "rho_d", 0.0),
    ("FormationController", "phi_d", math.inf), ("FormationController", "m", -10.0),
    ("LeaderTrajectory", "wavelength", 0.0), ("LeaderTrajectory", "radius", 0.0),
    ("LeaderTrajectory", "profile", 7),
]


def _failing_call(fmu, name, case):
    """Run one failing case; return (status, error texts, values seen); the instance is freed."""
    s = Slave(fmu, name)
    s.fmu.setupExperiment(startTime=0.0)
    status, seen = 0, []
    try:
        if case["kind"] == "init":
            s.set(**{case["name"]: case["value"]})
            s.fmu.enterInitializationMode()
            s.fmu.exitInitializationMode()
        else:
            s.fmu.enterInitializationMode()
            s.fmu.exitInitializationMode()
            for var, value in case["sets"]:
                s.set(**{var: value})
                seen.append(s.get(var))
    except FMICallException as exc:
        status = exc.status
    s.fmu.freeInstance()               # allowed after fmi2Error (FMI 2.0, 4.2.4)
    return {"status": status, "errors": s.texts("error"), "seen": seen}


@pytest.fixture(scope="module")
def failing(fmus):
    """What each failing case returned and logged."""
    cases = [dict(id=f"{m}.{n}={v!r}", fmu=fmus[m], kind="init", name=n, value=v)
             for m, n, v in BAD_PARAMETERS]
    return {c["id"]: _failing_call(c["fmu"], f"failing{i}", c) for i, c in enumerate(cases)}


@pytest.mark.parametrize("model,name,value", BAD_PARAMETERS)
def test_bad_parameter_fails_initialization_naming_variable_and_value(failing, model, name, value):
    res = failing[f"{model}.{name}={value!r}"]
    # fmi2Error (the wrapper library maps a Python exception to it, native/pythonfmu-export)
    assert res["status"] == ERROR
    assert f"{name} = {value!r}" in " ".join(res["errors"])


def test_after_an_error_a_saved_state_is_restored_and_the_run_goes_on(fmus):
    """FMI 2.0: after fmi2Error the host may restore an earlier state with fmi2SetFMUstate."""
    s = slave(fmus, "FormationController", x_f=-1.0, v_l=1.0)
    ref = slave(fmus, "FormationController", x_f=-1.0, v_l=1.0)
    outputs = s.names("output")
    for k in range(3):
        s.fmu.doStep(k * 1e-3, 1e-3)
        ref.fmu.doStep(k * 1e-3, 1e-3)
    state = s.fmu.getFMUstate()
    with pytest.raises(FMICallException) as err:
        s.set(rho_d=-1.0)
    assert err.value.status == ERROR
    assert "rho_d = -1.0 must be > 0" in s.texts("error")[-2]
    assert "Python exception in [setReal]" in s.texts("error")[-1]
    s.fmu.setFMUstate(state)
    s.fmu.freeFMUstate(state)
    for k in range(3, 6):
        s.fmu.doStep(k * 1e-3, 1e-3)
        ref.fmu.doStep(k * 1e-3, 1e-3)
    assert s.get(*outputs) == ref.get(*outputs)
    s.close()
    ref.close()


def test_after_an_error_reset_gives_a_fresh_instance(fmus):
    """FMI 2.0: after fmi2Error the host may call fmi2Reset and initialize again."""
    s = Slave(fmus["RobotPlant"], "reset-after-error")
    s.fmu.setupExperiment(startTime=0.0)
    s.set(m=-1.0)
    s.fmu.enterInitializationMode()
    with pytest.raises(FMICallException) as err:
        s.fmu.exitInitializationMode()
    assert err.value.status == ERROR
    s.fmu.reset()
    s.initialize(parameters={"x0": 0.5})
    s.fmu.doStep(0.0, 1e-3)
    assert s.get("x") == pytest.approx(0.5, abs=1e-6)
    s.close()


def test_a_step_without_initialization_is_refused(fmus):
    """A host that ignores a failed exitInitializationMode (ecos does) gets discards, no motion."""
    s = Slave(fmus["RobotPlant"], f"noinit_{next(_count)}")
    s.fmu.setupExperiment(startTime=0.0)
    s.fmu.enterInitializationMode()
    s.set(x0=2.0, v0=1.0)
    with pytest.raises(FMICallException) as err:
        s.fmu.doStep(0.0, 1e-3)
    assert err.value.status == 2
    assert "not initialized" in " ".join(s.texts("error"))
    assert s.get("x") == 2.0
    s.fmu.freeInstance()
