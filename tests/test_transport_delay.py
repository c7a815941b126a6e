"""The TransportDelay, the robot link's sample delay offline (docs/hil.md, 'Timing'):
core.delay, the Python and the native FMU alike, and the paper's system with the delay
written by ``formation write-ssp --transport-delay D`` (with and without ``--native``) on the
runner, libcosim and ecos; the same system on the FMI 3.0 FMUs, and as the delay study and
the link's comparison run it.

What both FMU kinds share with the other models (validation, fmpy, FMU state, initial
outputs, non-finite inputs) is in tests/test_fmu_kinds.py.
"""
import random
import shutil
import struct
import zipfile

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from formation_fmu.core import delay
from formation_fmu.cosim import simulate
from formation_fmu.cosim.errors import ERROR
from formation_fmu.cosim.host import Slave
from formation_fmu.external import differences, run_isolated

#: The delay of the system tests [communication steps] (the link's --delay-steps 3).
D = 2
#: libcosim and ecos against the runner (ecos adds the step to its clock: tests/test_ecos.py).
TOL = 1e-9
_count = iter(range(10**6))


def inputs(n, seed=1):
    rng = random.Random(seed)
    return [(rng.uniform(-5, 5), rng.uniform(-5, 5)) for _ in range(n)]


@pytest.mark.parametrize("steps", [1, 2, 5, 13])
def test_the_register_shows_the_input_of_steps_steps_before(steps):
    """y(t_k) = u(t_(k - D)) for k >= D, the initial values before (README.md)."""
    u, y0 = inputs(40), (0.125, -3.5)
    line, head = delay.initial_line(steps, *y0), 0
    for k in range(len(u)):                 # the step from t_k: u(t_k) in, y(t_(k+1)) out
        y, head = delay.shift(line, head, *u[k])
        assert y == (u[k + 1 - steps] if k + 1 >= steps else y0), k
        assert len(delay.ordered(line, head)) == steps


@pytest.mark.parametrize("steps,refused", [(1, False), (100_000, False), (0, True),
                                           (-4, True), (100_001, True)])
def test_check_steps_names_the_value_and_the_range(steps, refused):
    message = delay.check_steps(steps)
    assert message == (f"steps = {steps} must be in 1 .. 100000" if refused else None)


@pytest.fixture(params=("python", "native"))
def kind(request):
    return request.param


def delay_slave(delay_fmus, kind, **parameters):
    s = Slave(delay_fmus[kind], f"delay_{next(_count)}")
    s.initialize(parameters=parameters)
    return s


@pytest.mark.parametrize("steps", [1, 4, 100])
def test_the_fmu_shows_the_torques_of_steps_communication_steps_before(delay_fmus, kind, steps):
    s = delay_slave(delay_fmus, kind, steps=steps, tau_l0=0.5, tau_r0=-1.5)
    u = inputs(3 * steps + 10, seed=steps)
    assert s.get("tau_l", "tau_r") == [0.5, -1.5]
    for k, (a, b) in enumerate(u):
        s.set(tau_l_in=a, tau_r_in=b)
        s.fmu.doStep(k * 1e-3, 1e-3)
        want = u[k + 1 - steps] if k + 1 >= steps else (0.5, -1.5)
        assert s.get("tau_l", "tau_r") == list(want), k
    s.close()


@pytest.mark.parametrize("steps", [0, -3, 100_001])
def test_a_delay_outside_1_to_100000_steps_is_refused_naming_it(delay_fmus, kind, steps):
    s = Slave(delay_fmus[kind], f"delay_{next(_count)}")
    s.fmu.setupExperiment(startTime=0.0)
    s.set(steps=steps)
    s.fmu.enterInitializationMode()
    with pytest.raises(FMICallException) as err:
        s.fmu.exitInitializationMode()
    assert err.value.status == ERROR
    assert s.texts("error")[0] == f"{s.fmu.instanceName}: steps = {steps} must be in 1 .. 100000"
    s.fmu.freeInstance()


#: The native serialized state: magic, GUID field, count (80 bytes), then the doubles: the
#: header (time, phase, init pending), the 7 variables, the register's head, its ring.
_HEAD = 80 + 8 * (3 + 7)


@pytest.mark.parametrize("at,value,words", [
    (_HEAD, 5.0, "head = 5.0 is not an entry of a register of 5"),
    (_HEAD, 1.5, "head = 1.5 is not an entry of a register of 5"),
    (_HEAD + 8 * 4, float("nan"), "register entry 1 tau_r = nan is not a finite number"),
])
def test_the_native_fmu_refuses_a_corrupt_register_in_a_serialized_state(delay_fmus, at, value,
                                                                          words):
    s = delay_slave(delay_fmus, "native", steps=5)
    for k in range(3):
        s.fmu.doStep(k * 1e-3, 1e-3)
    data = bytearray(s.fmu.serializeFMUstate(s.fmu.getFMUstate()))
    assert struct.unpack_from("<d", data, _HEAD)[0] == 3.0         # the head after 3 steps
    struct.pack_into("<d", data, at, value)
    with pytest.raises(FMICallException):
        s.fmu.deSerializeFMUstate(bytes(data))
    assert f"deSerializeFMUstate refused: state 'extra': {words}" in " ".join(s.texts("error"))
    s.close()


# ---------------------------------------------------------------- the delayed paper system
@pytest.fixture(scope="module")
def delayed(fmus, native_fmus, fmi3_fmus, delay_fmus, tmp_path_factory):
    """``{kind: paper_delay2.ssp}`` written by ``formation write-ssp paper DIR
    --transport-delay 2`` (and ``--native``) from copies of the session's FMUs; "fmi3" by
    :func:`formation_fmu.build.targets.delayed_paper` (``formation write-ssp`` writes no
    FMI 3.0 .ssp: ``formation build --native`` writes paper-fmi3.ssp); "build": the folder."""
    from formation_fmu.build.targets import delayed_paper
    from formation_fmu.paths import KINDS
    from formation_fmu.cli import main
    build = tmp_path_factory.mktemp("delayed")
    for kind, models in (("python", fmus), ("native", native_fmus), ("fmi3", fmi3_fmus)):
        (build / KINDS[kind].folder).mkdir()
        for p in (*models.values(), delay_fmus[kind]):
            shutil.copy(p, build / KINDS[kind].folder)
    out = {}
    for kind, flags in (("python", []), ("native", ["--native"])):
        assert main(["write-ssp", "paper", str(build / kind), "--transport-delay", str(D),
                     "--build-dir", str(build), *flags]) == 0
        out[kind] = build / kind / f"paper_delay{D}.ssp"
    out["fmi3"] = delayed_paper(D, build, "fmi3")
    assert out["fmi3"] == build / "ssp" / f"paper_delay{D}-fmi3.ssp"
    out["build"] = build
    return out


@pytest.fixture(scope="module")
def delayed_runs(delayed):
    return {kind: simulate(delayed[kind], echo=None) for kind in ("python", "native", "fmi3")}


def test_write_ssp_native_with_a_delay_holds_the_native_transport_delay(delayed, delay_fmus,
                                                                       native_fmus):
    with zipfile.ZipFile(delayed["native"]) as z, zipfile.ZipFile(delayed["python"]) as zp:
        assert z.read("resources/TransportDelay.fmu") == delay_fmus["native"].read_bytes()
        assert z.read("resources/RobotPlant.fmu") == native_fmus["RobotPlant"].read_bytes()
        assert zp.read("resources/TransportDelay.fmu") == delay_fmus["python"].read_bytes()
        for name in z.namelist():                         # the same system files
            if not name.endswith(".fmu"):
                assert z.read(name) == zp.read(name), name


def test_the_native_delayed_paper_system_equals_the_python_one_bit_for_bit(delayed_runs):
    """20 s at 1 ms through the runner: every output bit for bit but the controllers' rho,
    which differs by an ulp (glibc's hypot against Python's; the same without the delay,
    tests/test_native_system.py) and feeds nothing back; the plants get the torques D steps
    late."""
    py, nat = delayed_runs["python"], delayed_runs["native"]
    assert py.dtype.names == nat.dtype.names and len(py) == 20001
    rho = {n for n in py.dtype.names if n.endswith(".rho")}
    assert rho == {"controller1.rho", "controller2.rho"}
    for n in py.dtype.names:
        if n in rho:
            assert np.max(np.abs(py[n] - nat[n])) <= 1e-15, n
        else:
            np.testing.assert_array_equal(py[n], nat[n], err_msg=n)
    for i in (1, 2):
        for t in ("tau_l", "tau_r"):
            late, ctl = nat[f"follower{i}_delay.{t}"], nat[f"controller{i}.{t}"]
            np.testing.assert_array_equal(late[D:], ctl[:-D])
            assert np.all(late[:D] == 0.0) and np.any(ctl[:-D] != ctl[D:])


def _same_rows(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape
    for name in a.dtype.names:
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_the_fmi3_delayed_paper_system_equals_the_fmi2_native_one_bit_for_bit(delayed,
                                                                             delayed_runs,
                                                                             delay_fmus):
    """paper_delay2-fmi3.ssp (the FMI 3.0 FMUs, their TransportDelay among them) through the
    runner: every column of every row of the 20 s run the same double as the FMI 2.0 native
    system's, in the compiled loop; 2 s of it in the Python loop."""
    with zipfile.ZipFile(delayed["fmi3"]) as z:
        assert z.read("resources/TransportDelay.fmu") == delay_fmus["fmi3"].read_bytes()
        assert z.read("resources/RobotPlant.fmu") == (delayed["build"] / "fmus-fmi3" /
                                                      "RobotPlant.fmu").read_bytes()
    nat, fmi3 = delayed_runs["native"], delayed_runs["fmi3"]
    assert len(fmi3) == 20001 and "follower1_delay.tau_l" in fmi3.dtype.names
    _same_rows(fmi3, nat)
    lines = []
    _same_rows(simulate(delayed["fmi3"], stop_time=2.0, loop="python", echo=lines.append),
               nat[:2001])
    assert not any("notice" in line for line in lines), lines


def test_the_delay_study_and_the_link_comparison_run_the_written_system_on_either_kind(
        delayed, delayed_runs, delay_fmus):
    """studies.delay (``python -m formation_fmu.studies.delay [--native]``, 2 s): each kind's
    run is that of the system ``formation write-ssp --transport-delay`` wrote, bit for bit,
    and the robots' poses are the same on both kinds; ``compare.delayed_system`` (the link's
    offline run, ``--native``) is that system."""
    from formation_fmu.hil.netlink.compare import delayed_system
    from formation_fmu.studies.delay import run_delays
    build, runs = delayed["build"], {}
    for kind in ("python", "native"):
        native = kind == "native"
        (data, _, system, _), = run_delays((D,), build, stop_time=2.0, native=native).values()
        assert system.components["follower1_delay"].model == "TransportDelay"
        _same_rows(data, delayed_runs[kind][:2001])
        runs[kind] = data
        with zipfile.ZipFile(delayed_system(D + 1, build, native=native)) as z, \
                zipfile.ZipFile(delayed[kind]) as written:
            assert z.read("resources/TransportDelay.fmu") == delay_fmus[kind].read_bytes()
            assert sorted(z.namelist()) == sorted(written.namelist())
            for name in z.namelist():
                assert z.read(name) == written.read(name), name
    poses = [n for n in runs["python"].dtype.names if n.endswith((".x", ".y", ".theta"))]
    assert len(poses) == 9
    for n in poses:
        np.testing.assert_array_equal(runs["python"][n], runs["native"][n], err_msg=n)
    assert np.ptp(runs["native"]["follower1.x"]) > 0


@pytest.mark.slow
@pytest.mark.parametrize("tool", ["ecos", "libcosim"])
@pytest.mark.parametrize("system", ["python", "native"])
def test_libcosim_and_ecos_run_the_delayed_system(delayed, delayed_runs, system, tool):
    """2 s of each written .ssp: every output as in the runner's run of either kind."""
    theirs = run_isolated(tool, delayed[system], stop_time=2.0)
    assert theirs["time"][-1] == pytest.approx(2.0, abs=1e-9)
    for kind in ("python", "native"):
        ours = delayed_runs[kind][:len(theirs)]
        bad = {n: d for n, d in differences(theirs, ours).items() if not d <= TOL}
        assert not bad, f"{tool} on the {system} system against the runner's {kind} run: {bad}"
