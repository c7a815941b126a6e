"""The compiled stepping loop (formation_fmu.cosim.compiled) against the Python loop, its reference.

Every run is made twice, ``loop="python"`` and ``loop="compiled"``, and the results must be
bit-identical: every column compared as raw 64-bit patterns (NaN included), on the paper
system with pythonfmu and native FMUs, the tiny test systems of test_master_tiny.py
(feedthrough passes, loops, output interval, selected outputs), a system moving Integer and
Boolean values, both algorithms, and runs stopped by an FMU error in the middle of a chunk
(same rows, same error, same CSV).
"""
import importlib.util
import textwrap
from pathlib import Path

import numpy as np
import pytest
from pythonfmu.builder import FmuBuilder

from formation_fmu.cosim import FMUError, SetupError, Simulation, compiled, simulate
from formation_fmu.build.wrapper import fix_fmu


def _tiny_module():
    """tests/test_master_tiny.py (its tiny FMUs and system builder; pytest imports by path)."""
    path = Path(__file__).with_name("test_master_tiny.py")
    spec = importlib.util.spec_from_file_location("_compiled_loop_master_tiny", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_master_tiny = _tiny_module()
_system, tiny = _master_tiny._system, _master_tiny.tiny

ALGORITHMS = ["jacobi", "gauss-seidel"]

COUNT = '''
from pythonfmu import Fmi2Slave, Fmi2Causality, Fmi2Variability, Boolean, Integer, Real

D = Fmi2Variability.discrete

class MtCount(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.m, self.n, self.b, self.odd, self.x = 0, 0, False, False, 0.0
        self.register_variable(Integer("m", causality=Fmi2Causality.input,
                                      variability=D))
        self.register_variable(Boolean("b", causality=Fmi2Causality.input,
                                      variability=D))
        self.register_variable(Integer("n", causality=Fmi2Causality.output,
                                      variability=D))
        self.register_variable(Boolean("odd", causality=Fmi2Causality.output,
                                      variability=D))
        self.register_variable(Real("x", causality=Fmi2Causality.output))

    def do_step(self, t, h):
        self.n = self.n + 1 + self.m
        self.odd = (self.n % 2 == 1) != self.b
        self.x = 0.5 * self.n + (1.0 if self.b else 0.0) + t
        return True
'''


@pytest.fixture(scope="module")
def count_fmu(tmp_path_factory):
    """MtCount.fmu: Integer and Boolean inputs and outputs, and a Real output."""
    out = tmp_path_factory.mktemp("count_fmu")
    script = out / "MtCount.py"
    script.write_text(textwrap.dedent(COUNT))
    return fix_fmu(FmuBuilder.build_FMU(script, dest=out))


def _bits(result):
    """Every column as its raw 64-bit patterns (so NaN compares too)."""
    return {name: result[name].view(np.uint64) for name in result.dtype.names}


def assert_identical(a, b):
    assert a.dtype.names == b.dtype.names
    assert len(a) == len(b)
    for name, bits in _bits(a).items():
        assert np.array_equal(bits, _bits(b)[name]), name


def _both(system, **kw):
    """``{loop: RunResult}`` of the same run with the Python and the compiled loop."""
    return {loop: Simulation(system, **kw).run(loop=loop) for loop in ("python", "compiled")}


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("which, interval", [("paper_ssp", None), ("paper_native_ssp", None),
                                             ("paper_native_ssp", 0.007)])
def test_paper_system_bit_identical(request, which, interval, algorithm):
    """2.5 s at 1 ms: three chunks of rows; with an interval, the last row off the interval."""
    ssp = request.getfixturevalue(which)
    res = _both(ssp, algorithm=algorithm, stop_time=2.5, output_interval=interval)
    assert_identical(res["python"].data, res["compiled"].data)
    assert len(res["compiled"].data) == (2501 if interval is None else 2500 // 7 + 2)
    for key in ("steps_done", "rows", "failure"):
        assert getattr(res["python"].summary, key) == getattr(res["compiled"].summary, key)


TINY = {
    "ramp into hold": ([("hold", "MtHold", {}), ("ramp", "MtRamp", {"slope": 0.3})],
                       [("ramp.y", "hold.u")]),
    "feedthrough chain": ([("gain2", "MtGain", {"k": 3.0}), ("gain1", "MtGain", {}),
                           ("ramp", "MtRamp", {"offset": 1.0})],
                          [("ramp.y", "gain1.u"), ("gain1.y", "gain2.u")]),
    "loop": ([("gain", "MtGain", {}), ("hold", "MtHold", {})],
             [("gain.y", "hold.u"), ("hold.y", "gain.u")]),
    "nan from t = 0.35": ([("ramp", "MtRamp", {"t_nan": 0.35}), ("hold", "MtHold", {})],
                          [("ramp.y", "hold.u")]),
}


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("case", list(TINY))
@pytest.mark.parametrize("kw", [{}, {"output_interval": 0.3, "outputs": ["hold.y", "ramp.y"]}],
                         ids=["every step", "interval, selected outputs"])
def test_tiny_systems_bit_identical(tiny, case, algorithm, kw):       # noqa: F811
    comps, cons = TINY[case]
    names = {c for c, _, _ in comps}
    outputs = [o for o in kw.get("outputs", []) if o.split(".")[0] in names] or None
    kw = {**kw, "outputs": outputs}
    res = _both(_system(tiny, comps, cons, stop=1.0, h=0.1), algorithm=algorithm, **kw)
    assert_identical(res["python"].data, res["compiled"].data)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("outputs", [None, ["b.n", "a.odd", "b.x"]])
def test_integer_and_boolean_exchange_bit_identical(tiny, count_fmu, algorithm,   # noqa: F811
                                                    outputs):
    sys_ = _system(tiny, [("b", "MtCount", {}), ("a", "MtCount", {})],
                   [("a.n", "b.m"), ("a.odd", "b.b")], fmus={"MtCount": count_fmu},
                   stop=0.05, h=1e-3)
    res = _both(sys_, algorithm=algorithm, outputs=outputs)
    assert_identical(res["python"].data, res["compiled"].data)
    if outputs is None:           # moved values are there, not zeros: b.m = a.n, b.n grows
        assert res["compiled"].data["b.n"][-1] > res["compiled"].data["a.n"][-1] > 0


FAILURES = {   # an error in doStep at step 1234 (the second chunk); a discard from a NaN input
    "raise": ([("robot", "RobotPlant", {}), ("bad", "MtRamp", {"t_raise": 1.234})], [],
              ("bad", "fmi2DoStep", "error")),
    "nan": ([("robot", "RobotPlant", {}), ("src", "MtRamp", {"t_nan": 1.0625})],
            [("src.y", "robot.f1_ext")], ("robot", "fmi2DoStep", "discard")),
}


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("robot", ["fmus", "native_fmus"])
@pytest.mark.parametrize("case", list(FAILURES))
def test_failure_mid_chunk_same_rows_and_message(request, tiny, tmp_path, case, robot,  # noqa: F811
                                                 algorithm):
    comps, cons, where = FAILURES[case]
    sys_ = _system(tiny, comps, cons, fmus=request.getfixturevalue(robot), stop=2.0, h=1e-3)
    err = {}
    for loop in ("python", "compiled"):
        with pytest.raises(FMUError) as info:
            Simulation(sys_, algorithm=algorithm).run(csv_path=tmp_path / f"{loop}.csv",
                                                      loop=loop)
        err[loop] = info.value
    p, c = err["python"], err["compiled"]
    assert (c.instance, c.function, c.status) == where
    assert (c.time, str(c), c.summary.steps_done) == (p.time, str(p), p.summary.steps_done)
    assert 1000 < len(c.result) < 2000
    assert_identical(p.result, c.result)
    assert (tmp_path / "compiled.csv").read_bytes() == (tmp_path / "python.csv").read_bytes()


def test_loop_selection(tiny, monkeypatch):       # noqa: F811
    """loop=, $FORMATION_LOOP, the hook's Python loop, the notice when the extension is missing."""
    ran = []
    chunk = compiled.CompiledStepper.run_chunk
    monkeypatch.setattr(compiled.CompiledStepper, "run_chunk",
                        lambda self, k0, k1: (ran.append((k0, k1)), chunk(self, k0, k1)))
    sys_ = _system(tiny, [("ramp", "MtRamp", {})], [], stop=0.3, h=0.1)
    simulate(sys_, echo=None)                                   # auto: compiled when built
    assert ran == [(0, 3)]
    simulate(sys_, echo=None, on_step=lambda step: None, loop="compiled")   # a hook: Python
    monkeypatch.setenv(compiled.ENV, "python")
    simulate(sys_, echo=None)
    assert ran == [(0, 3)]
    monkeypatch.setenv(compiled.ENV, "fast")
    with pytest.raises(SetupError, match=r"FORMATION_LOOP = 'fast' unknown; use one of auto"):
        simulate(sys_, echo=None)
    monkeypatch.delenv(compiled.ENV)
    with pytest.raises(SetupError, match=r"loop = 'C' unknown"):
        simulate(sys_, echo=None, loop="C")
    monkeypatch.setattr(compiled, "_functions", lambda: (None, "no compiler"))
    with pytest.raises(SetupError, match="the compiled stepping loop is not available: no comp"):
        simulate(sys_, echo=None, loop="compiled")
    res = Simulation(sys_).run()
    assert res.summary.notices == ["compiled stepping loop not available, the Python loop "
                                   "runs: no compiler"]
    assert ran == [(0, 3)] and len(res.data) == 4
