"""The runner on tiny purpose-built pythonfmu FMUs: coupling, initialization, loops, failures.

The FMUs are built into a temporary folder with pythonfmu's FmuBuilder (its linux64
library replaced by the fixed one, ``formation_fmu.build.wrapper``):

* ``MtRamp``  no input; ``y = offset + slope * t`` at the end of each step
  (``offset + slope * t0`` after initialization); ``y`` is NaN from ``t_nan``
  on; ``do_step`` raises (fmi2Error) from ``t_raise`` on.
* ``MtHold``  ``y`` (end of step) = ``u`` (held over the step): no direct
  feedthrough (``dependencies=""`` written into modelDescription.xml).
* ``MtGain``  ``y = k u`` at any time: direct feedthrough (no
  ``dependencies`` attribute, which FMI 2.0 reads as "every input").
"""
import json
import re
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest
# Imported before any FMU runs: a pythonfmu FMU puts its bundled copy of pythonfmu (without
# the builder's binaries) into sys.modules if pythonfmu is not imported yet.
from pythonfmu.builder import FmuBuilder

from formation_fmu.cosim import FMUError, SetupError, Simulation, simulate
from formation_fmu.cosim.instances import Instance as _Instance
from formation_fmu.build.wrapper import fix_fmu
from formation_fmu.ssp.model import Component, Connection, Experiment, System

SOURCES = {
    "MtRamp": '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real

class MtRamp(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.offset, self.slope = 0.0, 1.0
        self.t_nan, self.t_raise = 1e300, 1e300
        self.y = 0.0
        for n in ("offset", "slope", "t_nan", "t_raise"):
            self.register_variable(Real(n, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.fixed))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self.t0 = start_time

    def exit_initialization_mode(self):
        self.y = self.offset + self.slope * self.t0

    def do_step(self, t, h):
        if t >= self.t_raise:
            raise RuntimeError(f"purpose-built failure at t = {t}")
        te = t + h
        self.y = float("nan") if te >= self.t_nan else self.offset + self.slope * te
        return True
''',
    "MtHold": '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Real

class MtHold(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.y = -1.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        self.y = self.u
        return True
''',
    "MtGain": '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Real

class MtGain(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u, self.k = 0.0, 2.0
        self.register_variable(Real("k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed))
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output,
                                    getter=lambda: self.k * self.u))

    def do_step(self, t, h):
        return True
''',
}
MOORE = {"MtRamp", "MtHold"}      # outputs get dependencies="" (no direct feedthrough)


def _build(name, out):
    script = out / "src" / f"{name}.py"
    script.parent.mkdir(exist_ok=True)
    script.write_text(textwrap.dedent(SOURCES[name]))
    raw = FmuBuilder.build_FMU(script, dest=out / "raw")
    target = out / f"{name}.fmu"
    with zipfile.ZipFile(raw) as zin, zipfile.ZipFile(target, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml" and name in MOORE:
                data = re.sub(rb'(<Unknown index="\d+")', rb'\1 dependencies=""', data)
            zout.writestr(item, data)
    return fix_fmu(target)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny_fmus")
    return {name: _build(name, out) for name in SOURCES}


def _system(tiny, comps, cons, stop=1.0, h=0.1, start=0.0, fmus=None):
    fmus = {**tiny, **(fmus or {})}
    components = {name: Component(name, f"resources/{model}.fmu", fmus[model],
                                  parameters=dict(params))
                  for name, model, params in comps}
    connections = [Connection(*a.split("."), *b.split(".")) for a, b in cons]
    return System("tiny", components, connections, Experiment(start, stop, h))


# -- coupling ----------------------------------------------------------------------------------

@pytest.mark.parametrize("algorithm, lag", [("jacobi", 1), ("gauss-seidel", 0)])
def test_ramp_into_hold(tiny, algorithm, lag):
    """Jacobi: hold.y(t_k+1) = ramp.y(t_k); Gauss-Seidel: = ramp.y(t_k+1) (ramp steps first)."""
    # SSD order puts the hold first: Gauss-Seidel must reorder from the connections.
    sys_ = _system(tiny, [("hold", "MtHold", {}), ("ramp", "MtRamp", {"offset": 3.0})],
                   [("ramp.y", "hold.u")], start=0.5, stop=1.5, h=0.1)
    d = simulate(sys_, algorithm=algorithm, echo=None)
    assert len(d) == 11
    assert d["time"][0] == 0.5 and d["time"][-1] == 1.5
    np.testing.assert_array_equal(d["time"], np.r_[0.5 + 0.1 * np.arange(10), 1.5])
    ramp = 3.0 + d["time"]
    np.testing.assert_allclose(d["ramp.y"], ramp, rtol=0, atol=1e-12)
    assert d["hold.y"][0] == -1.0            # its own initial output, untouched
    np.testing.assert_allclose(d["hold.y"][1:], ramp[1 - lag:len(ramp) - lag], atol=1e-12)


def test_feedthrough_chain_initial_outputs(tiny):
    """ramp -> gain1 -> gain2: the row at t0 needs three propagation passes."""
    sys_ = _system(tiny, [("gain2", "MtGain", {"k": 3.0}), ("gain1", "MtGain", {}),
                          ("ramp", "MtRamp", {"offset": 1.0})],
                   [("ramp.y", "gain1.u"), ("gain1.y", "gain2.u")])
    sim = Simulation(sys_)
    assert sim.passes == 3
    d = sim.run().data
    np.testing.assert_allclose(d["gain2.y"], 6.0 * (1.0 + d["time"]), atol=1e-12)


@pytest.mark.parametrize("algorithm, gain_row", [("jacobi", 2.0), ("gauss-seidel", 1.0)])
def test_loop_reported(tiny, algorithm, gain_row):
    """hold <-> gain is a loop (reported) but not algebraic: hold has no feedthrough.

    hold.y(k+1) = gain.y = 2 hold.y(k), so hold.y = -2**k.  Jacobi records gain.y
    after the inputs are propagated (= 2 hold.y(k)); Gauss-Seidel steps gain (SSD
    order inside the loop) before hold, so its row holds 2 hold.y(k-1) = hold.y(k).
    """
    sys_ = _system(tiny, [("gain", "MtGain", {}), ("hold", "MtHold", {})],
                   [("gain.y", "hold.u"), ("hold.y", "gain.u")], stop=0.5)
    res = Simulation(sys_, algorithm=algorithm).run()
    assert res.summary.loops == [["gain", "hold"]]
    assert "loop: gain, hold" in res.summary.format()
    d = res.data
    np.testing.assert_array_equal(d["hold.y"], -2.0 ** np.arange(6))
    np.testing.assert_array_equal(d["gain.y"][1:], gain_row * d["hold.y"][1:])
    assert d["gain.y"][0] == -2.0


def test_algebraic_loop(tiny):
    sys_ = _system(tiny, [("g1", "MtGain", {}), ("g2", "MtGain", {}), ("r", "MtRamp", {})],
                   [("g1.y", "g2.u"), ("g2.y", "g1.u")])
    with pytest.raises(SetupError, match=r"algebraic loop between g1, g2"):
        Simulation(sys_, algorithm="gauss-seidel")
    sim = Simulation(sys_, algorithm="jacobi")
    assert any("algebraic loop between g1, g2" in n for n in sim.notices)


# -- grid and recording ------------------------------------------------------------------------

@pytest.mark.parametrize("start, stop, h, n", [(0.0, 0.3, 0.1, 3), (0.0, 1.0, 1e-3, 1000),
                                               (0.1, 0.7, 0.2, 3), (-1.0, 1.0, 0.25, 8)])
def test_integer_step_counting(tiny, start, stop, h, n):
    d = simulate(_system(tiny, [("r", "MtRamp", {})], [], start=start, stop=stop, h=h),
                 echo=None)
    assert len(d) == n + 1
    assert d["time"][-1] == stop                     # exactly, not accumulated
    np.testing.assert_array_equal(d["time"][:-1], start + h * np.arange(n))


@pytest.mark.parametrize("kw, message", [
    ({"step_size": 0.3}, r"is not an integer"),
    ({"step_size": -0.1}, r"step_size = -0.1 s must be > 0"),
    ({"stop_time": 0.0}, r"must be after start_time"),
    ({"output_interval": 0.25}, r"output_interval.*is not an integer"),
    ({"algorithm": "euler"}, r"algorithm 'euler' unknown"),
    ({"outputs": ["r.nope"]}, r"r \(MtRamp.fmu\) has no variable 'nope'"),
    ({"outputs": ["nobody.y"]}, r"no component of that name"),
    ({"parameters": {"r.slope": "steep"}}, r"r.slope = 'steep': not a valid Real value"),
    ({"parameters": {"r.y": 1.0}}, r"r.y = 1.0: a output cannot be set"),
    ({"parameters": {"r.wrong": 1.0}}, r"has no variable 'wrong'"),
])
def test_bad_options(tiny, kw, message):
    with pytest.raises(SetupError, match=message):
        simulate(_system(tiny, [("r", "MtRamp", {})], []), echo=None, **kw)


@pytest.mark.parametrize("cons, message", [
    ([("r.y", "h.y")], r"h.y is an output, not an input"),
    ([("h.u", "h.u")], r"h.u is an input, not an output"),
    ([("x.y", "h.u")], r"unknown component 'x'"),
    ([("r.z", "h.u")], r"r \(MtRamp.fmu\) has no variable 'z'"),
    ([("r.y", "h.u"), ("h.y", "h.u")], r"input h.u is already connected to r.y"),
])
def test_bad_connections(tiny, cons, message):
    with pytest.raises(SetupError, match=message):
        Simulation(_system(tiny, [("r", "MtRamp", {}), ("h", "MtHold", {})], cons))


def test_missing_fmu(tiny, tmp_path):
    with pytest.raises(SetupError, match=r"nothing.fmu: FMU not found"):
        Simulation(_system(tiny, [("r", "Nothing", {})], [],
                           fmus={"Nothing": tmp_path / "nothing.fmu"}))


def test_outputs_interval_and_csv(tiny, tmp_path):
    sys_ = _system(tiny, [("r", "MtRamp", {"slope": 2.0}), ("h", "MtHold", {})],
                   [("r.y", "h.u")], stop=1.0, h=0.01)
    csv = tmp_path / "out" / "run.csv"
    d = simulate(sys_, outputs=["h.y", "r.y", "h.u"], output_interval=0.1, csv_path=csv,
                 progress=False, echo=None)
    assert d.dtype.names == ("time", "h.y", "r.y", "h.u")
    np.testing.assert_allclose(d["time"], np.linspace(0, 1, 11), atol=1e-12)
    np.testing.assert_allclose(d["r.y"], 2 * d["time"], atol=1e-12)
    # an input can be recorded; it is read with the outputs, before the new inputs are
    # set: the value it held over the step that just ended, r.y one step (0.01 s) earlier
    np.testing.assert_allclose(d["h.u"][1:], 2 * (d["time"][1:] - 0.01), atol=1e-12)
    assert d["h.u"][0] == 0.0
    lines = csv.read_text().splitlines()
    assert lines[0] == "time,h.y,r.y,h.u"
    back = np.loadtxt(csv, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(back, d.view((np.float64, 4)))    # repr round-trips


# -- failures ----------------------------------------------------------------------------------

def test_discard_keeps_rows(tiny, fmus, tmp_path):
    """A NaN into a RobotPlant input: discard at the step that sees it; rows before kept."""
    sys_ = _system(tiny, [("robot", "RobotPlant", {}), ("src", "MtRamp", {"t_nan": 0.35})],
                   [("src.y", "robot.f1_ext")], fmus=fmus, stop=1.0, h=0.1)
    csv = tmp_path / "d.csv"
    with pytest.raises(FMUError) as info:
        simulate(sys_, csv_path=csv, echo=None)
    e = info.value
    # src.y is NaN from t = 0.4 on; the robot sees it in doStep(0.4, 0.1)
    assert (e.instance, e.function, e.status) == ("robot", "fmi2DoStep", "discard")
    assert e.time == pytest.approx(0.4)
    assert "robot: fmi2DoStep returned status discard at t = 0.4" in str(e)
    assert "input f1_ext = nan" in str(e)                     # the FMU's own message
    assert len(e.result) == 5 and e.result["time"][-1] == pytest.approx(0.4)
    back = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert back.shape[0] == 5
    np.testing.assert_array_equal(back[:, 0], e.result["time"])


_RAISE_SCRIPT = """
import json, sys
from formation_fmu.cosim import FMUError, simulate
from formation_fmu.ssp.model import Component, Connection, Experiment, System
ramp, hold, robot, csv = sys.argv[1:5]
comps = {{"hold": Component("hold", "", hold), "bad": Component("bad", "", ramp,
          parameters={{"t_raise": {t_raise}}}), "robot": Component("robot", "", robot)}}
cons = [Connection("bad", "y", "hold", "u")]
try:
    simulate(System("s", comps, cons, Experiment(0.0, 1.0, 0.1)), csv_path=csv, echo=None)
    print(json.dumps({{"ok": True}}))
except FMUError as e:
    print(json.dumps({{"instance": e.instance, "status": e.status, "function": e.function,
                      "time": e.time, "rows": len(e.result), "text": str(e)}}))
"""


@pytest.mark.parametrize("t_raise, rows", [(0.0, 1), (0.5, 6)])
def test_an_exception_in_do_step_stops_the_run(tiny, fmus, tmp_path, t_raise, rows):
    """do_step raising = fmi2Error: the run stops cleanly, only freeInstance follows.

    Run in a subprocess so that a forbidden call shows as a crash, not a dead test run.
    """
    csv = tmp_path / "f.csv"
    proc = subprocess.run(
        [sys.executable, "-c", _RAISE_SCRIPT.format(t_raise=t_raise), str(tiny["MtRamp"]),
         str(tiny["MtHold"]), str(fmus["RobotPlant"]), str(csv)],
        capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["instance"] == "bad" and out["status"] == "error"
    assert out["function"] == "fmi2DoStep"
    assert out["time"] == pytest.approx(t_raise)
    assert out["rows"] == rows
    assert "purpose-built failure" in out["text"]
    assert len(csv.read_text().splitlines()) == rows + 1


class _Recorder(dict):
    """Stands in for the raw FMI functions of an instance and records the calls."""

    def __init__(self):
        super().__init__()
        self.calls = []
        for name in ("fmi2Terminate", "fmi2FreeInstance"):
            self[name] = (lambda n: (lambda c: self.calls.append(n) or 0))(name)


class _FakeSlave:
    def freeLibrary(self):
        pass


@pytest.mark.parametrize("state, calls", [
    ("initialized", ["fmi2Terminate", "fmi2FreeInstance"]),
    ("failed-discard", ["fmi2Terminate", "fmi2FreeInstance"]),
    ("failed-error", ["fmi2FreeInstance"]),
    ("failed-pending", ["fmi2FreeInstance"]),
    ("failed-fatal", []),
    ("instantiated", ["fmi2FreeInstance"]),
    ("new", []),
])
def test_shutdown_calls_allowed_by_state(state, calls):
    inst = _Instance("x", unit=None)
    rec = _Recorder()
    inst.fn, inst.c, inst.slave, inst.state = rec, object(), _FakeSlave(), state
    inst.shutdown()
    assert rec.calls == calls
    assert inst.fn is None and inst.c is None and inst.slave is None   # no freed handle kept
    inst.shutdown()                                  # a second shutdown does nothing
    assert rec.calls == calls
