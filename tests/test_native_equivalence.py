"""The native FMUs against the Python FMUs: every output, random inputs and parameters; closed loop.

Both FMUs of a model get the same random parameter set, start time, inputs and step
sizes through fmpy; every output after every step must agree to a relative 1e-12
(the C port makes the same operations in the same order, so most are bit-identical).
The closed loop (the paper's system, native against Python) is in
tests/test_native_system.py.
"""
import math
import random

import numpy as np
import pytest

from formation_fmu.cosim.host import Slave

#: Parameter sets per model; each is stepped STEPS times with fresh random inputs.
CASES = 400
STEPS = 3
REL = 1e-12
_count = iter(range(10**7))


def u(rng, lo, hi):
    return rng.uniform(lo, hi)


def plant_case(rng):
    params = dict(m=u(rng, 1, 50), I=u(rng, 0.05, 5), r=u(rng, 0.02, 0.3), b=u(rng, 0.05, 0.5),
                  d=u(rng, -0.2, 0.2), x0=u(rng, -10, 10), y0=u(rng, -10, 10),
                  theta0=u(rng, -4, 4), v0=u(rng, -2, 2), omega0=u(rng, -2, 2),
                  f_m1=rng.choice([0.0, u(rng, 0, 1)]), f_m2=rng.choice([0.0, u(rng, 0, 1)]),
                  sigma1=u(rng, 0, 1), sigma2=u(rng, 0, 1),
                  seed=rng.randint(-2**31, 2**31 - 1),
                  h_d=rng.choice([1e-3, 2.5e-4, 3e-3, u(rng, 1e-4, 1e-2)]),
                  h_max=rng.choice([1e-3, u(rng, 1e-4, 5e-3)]))
    inputs = lambda: dict(tau_l=u(rng, -5, 5), tau_r=u(rng, -5, 5),  # noqa: E731
                          f1_ext=rng.choice([0.0, u(rng, -1, 1)]), f2_ext=rng.choice([0.0, u(rng, -1, 1)]))
    return params, inputs


def controller_case(rng):
    params = dict(rho_d=u(rng, 0.3, 5), phi_d=u(rng, -3.2, 3.2), k1=u(rng, 0.1, 5),
                  k2=u(rng, 0.1, 5), k3=u(rng, 1e-3, 2), l1=u(rng, 0.1, 5), l2=u(rng, 0.1, 5),
                  p1=u(rng, 0.1, 5), p2=u(rng, 0.1, 5), kappa1=u(rng, 5e-3, 1),
                  epsilon=rng.choice([0.0, u(rng, 1e-3, 0.1)]), g_min=u(rng, 1e-4, 1e-2),
                  tau_max=rng.choice([50.0, u(rng, 0.5, 100)]), m=u(rng, 1, 50), I=u(rng, 0.05, 5),
                  r=u(rng, 0.02, 0.3), b=u(rng, 0.05, 0.5), d=u(rng, -0.2, 0.2))
    inputs = lambda: dict(  # noqa: E731
        x_l=u(rng, -10, 10), y_l=u(rng, -10, 10), theta_l=u(rng, -7, 7),
        v_l=rng.choice([0.0, u(rng, -0.02, 0.02), u(rng, -2, 2)]), omega_l=u(rng, -2, 2),
        v_dot_l=u(rng, -3, 3), omega_dot_l=u(rng, -3, 3), x_f=u(rng, -10, 10), y_f=u(rng, -10, 10),
        theta_f=u(rng, -7, 7), v_f=u(rng, -2, 2), omega_f=u(rng, -2, 2))
    return params, inputs


def leader_case(rng):
    params = dict(profile=rng.randint(0, 4), x0=u(rng, -10, 10), y0=u(rng, -10, 10),
                  theta0=u(rng, -4, 4), v_ref=u(rng, 0.1, 3),
                  radius=rng.choice([-1, 1]) * u(rng, 0.5, 20), amplitude=u(rng, -3, 3),
                  wavelength=u(rng, 1, 30), size=u(rng, 0.5, 10), period=u(rng, 5, 60))
    inputs = lambda: dict(v_in=u(rng, -2, 2), omega_in=rng.choice([0.0, 1e-8, u(rng, -2, 2)]))  # noqa: E731
    return params, inputs


CASE_MAKERS = {"RobotPlant": plant_case, "FormationController": controller_case,
               "LeaderTrajectory": leader_case}


def relative(a, b):
    """|a - b| / max(|a|, |b|), 0 for equal values."""
    a, b = np.asarray(a), np.asarray(b)
    scale = np.maximum(np.abs(a), np.abs(b))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(a == b, 0.0, np.abs(a - b) / scale)


@pytest.mark.parametrize("model", list(CASE_MAKERS))
def test_every_output_equals_the_python_fmu(fmus, native_fmus, model):
    rng = random.Random(f"native-{model}")
    worst, points, identical, values = 0.0, 0, 0, 0
    for case in range(CASES):
        params, inputs = CASE_MAKERS[model](rng)
        t0 = rng.choice([0.0, u(rng, -5, 100)])
        pair = [Slave(f[model], f"eq{model}_{next(_count)}") for f in (fmus, native_fmus)]
        for s in pair:
            s.initialize(start_time=t0, parameters=params)
        outs = pair[0].names("output")
        rows = [[s.get(*outs)] for s in pair]
        t = t0
        for _ in range(STEPS):
            h = rng.choice([1e-3, 2e-3, u(rng, 1e-4, 2e-2)])
            x = inputs()
            for s, r in zip(pair, rows):
                s.set(**x)
                s.fmu.doStep(t, h)
                r.append(s.get(*outs))
            t += h
        for s in pair:
            s.close()
        py, nat = np.array(rows[0]), np.array(rows[1])
        assert np.isfinite(py).all() and np.isfinite(nat).all(), (case, params)
        rel = relative(py, nat)
        bad = np.argwhere(rel > REL)
        assert not len(bad), (f"case {case}: {outs[bad[0][1]]} after step {bad[0][0]}: "
                              f"python {py[tuple(bad[0])]!r} native {nat[tuple(bad[0])]!r}; {params}")
        worst = max(worst, float(rel.max()))
        points += STEPS
        identical += int((py == nat).sum())
        values += py.size
    print(f"{model}: {CASES} parameter sets, {points} input points, {values} values, "
          f"{identical} bit-identical, max relative difference {worst:.3g}")
    assert points >= 1000


#: Values a fuzzing host sends: non-finite, huge, tiny, signed zeros.
EXTREME = (math.nan, math.inf, -math.inf, 1e300, -1e300, 1e-300, 0.0, -0.0, 1e154, -7e153)
FUZZ_CASES = 120
DISCARD, ERROR = 2, 3


def outcome(s, t, h):
    """fmi2 status of one doStep (0 ok)."""
    from fmpy.fmi1 import FMICallException
    try:
        s.fmu.doStep(t, h)
    except FMICallException as exc:
        return exc.status
    return 0


def setup(s, t0):
    """fmi2 status of fmi2SetupExperiment(start time t0) (0 ok)."""
    from fmpy.fmi1 import FMICallException
    try:
        s.fmu.setupExperiment(startTime=t0)
    except FMICallException as exc:
        return exc.status
    return 0


@pytest.mark.parametrize("model", list(CASE_MAKERS))
def test_extreme_inputs_and_steps_give_the_python_fmus_outcome(fmus, native_fmus, model):
    """Fuzz: start times, current times, inputs and step sizes from EXTREME among normal
    ones; native and Python agree.

    fmi2SetupExperiment: both accept the start time, or both refuse it (fmi2Error, one
    that is not finite) with an error logged and start at 0.  Each step: both OK with the
    same outputs (relative 1e-12), or both return the same status (fmi2Error for a
    current time that is not finite or a step size that is not finite and > 0, else
    fmi2Discard), log an error and keep the outputs they had, which agree.
    A case ends at its first failed step (the standard allows no step after a discard).
    """
    rng = random.Random(f"native-fuzz-{model}")
    tally = {"ok": 0, "discard": 0, "bad argument": 0, "start refused": 0}
    for case in range(FUZZ_CASES):
        params, inputs = CASE_MAKERS[model](rng)
        if model == "LeaderTrajectory":
            params["profile"] = rng.choice([4, 4, params["profile"]])
        pair = [Slave(f[model], f"fz{model}_{next(_count)}") for f in (fmus, native_fmus)]
        t = rng.choice(EXTREME) if rng.random() < 0.2 else 0.0
        py, nat = (setup(s, t) for s in pair)
        where = f"case {case}: setupExperiment(startTime = {t!r})"
        assert py == nat == (0 if math.isfinite(t) else ERROR), \
            (where, pair[0].texts("error"), pair[1].texts("error"))
        if py:
            assert pair[0].texts("error") and pair[1].texts("error"), where
            tally["start refused"] += 1
            t = 0.0                       # the instance keeps its start time
        for s in pair:
            s.set(**params)
            s.fmu.enterInitializationMode()
            s.fmu.exitInitializationMode()
        outs = pair[0].names("output")
        for k in range(STEPS):
            x = {n: (rng.choice(EXTREME) if rng.random() < 0.3 else v) for n, v in inputs().items()}
            h = rng.choice(EXTREME) if rng.random() < 0.2 else rng.choice([1e-3, u(rng, 1e-4, 0.05)])
            tk = rng.choice(EXTREME) if rng.random() < 0.1 else t
            for s in pair:
                s.set(**x)
            py, nat = (outcome(s, tk, h) for s in pair)
            a, b = (np.array(s.get(*outs)) for s in pair)
            where = f"case {case} step {k}: t = {tk!r}, h = {h!r}, inputs {x}, params {params}"
            if py == 0:
                assert nat == 0, (where, pair[1].texts("error"))
                assert np.isfinite(a).all() and (relative(a, b) <= REL).all(), where
                tally["ok"] += 1
                t = tk + h
                continue
            bad_argument = not (math.isfinite(h) and h > 0.0 and math.isfinite(tk))
            assert py == nat == (ERROR if bad_argument else DISCARD), \
                (where, pair[0].texts("error"), pair[1].texts("error"))
            assert pair[0].texts("error") and pair[1].texts("error"), where
            assert (relative(a, b) <= REL).all() and np.isfinite(b).all(), where
            tally["bad argument" if bad_argument else "discard"] += 1
            break                       # the standard allows no step after a discard
        for s in pair:
            s.close()
    print(f"{model}: {FUZZ_CASES} cases, {tally}")
    assert min(tally.values()) > 0
