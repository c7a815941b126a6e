"""The FMI 3.0 co-simulation FMUs (``formation build --native``: build/fmus-fmi3/).

They are the native FMUs' C sources behind an FMI 3.0 interface (fmi3.c over fmi.c), with
the model description rewritten from the FMI 2.0 one: so each is checked against its FMI 2.0
twin built from the same sources: the same variables (units, start values, structure), the
same default experiment and documentation, the same results bit for bit under fmpy; the
FMI 3.0 platform folders; fmpy's validation; only the fmi3 functions exported; what the
models do not have refused with a message.
"""
import re
import shutil
import zipfile
from ctypes import byref, c_bool, c_double, c_uint

import numpy as np
import pytest

from formation_fmu.build.fmi3_description import PLATFORM_FOLDERS
from formation_fmu.build.native_fmus import PLATFORMS, compiler, platforms
from formation_fmu.build.python_fmus import EXTRA_MODELS, MODELS
from formation_fmu.paths import find_sources

#: The shipped models and the TransportDelay (built when a system needs it).
ALL_MODELS = MODELS + EXTRA_MODELS


def _md(path):
    from fmpy import read_model_description
    return read_model_description(str(path))


def test_platform_folders_are_fmi3s(all_fmi3_fmus):
    """binaries/<FMI 3.0 tuple>/ for every platform whose compiler is installed, nothing else."""
    want = {f"binaries/{PLATFORM_FOLDERS[p.folder]}/{{m}}{p.suffix}" for p, _ in platforms(echo=None)}
    assert "binaries/x86_64-linux/{m}.so" in want
    assert set(all_fmi3_fmus) == set(ALL_MODELS)
    for model, path in all_fmi3_fmus.items():
        with zipfile.ZipFile(path) as z:
            got = {n for n in z.namelist() if n.startswith("binaries/")}
        assert got == {w.format(m=model) for w in want}, model


@pytest.mark.parametrize("model", ALL_MODELS)
def test_fmpy_validates(all_fmi3_fmus, model):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(all_fmi3_fmus[model])) == []
    assert _md(all_fmi3_fmus[model]).fmiVersion == "3.0"


_TYPE = {"Real": "Float64", "Integer": "Int32"}


@pytest.mark.parametrize("model", ALL_MODELS)
def test_same_variable_table_experiment_and_documentation(all_fmi3_fmus, all_native_fmus, model):
    """Every FMI 2.0 variable with its type's FMI 3.0 name and the same attributes, plus the
    independent variable time; the same outputs and dependencies, default experiment, and
    documentation (but the line naming the build)."""
    md2, md3 = _md(all_native_fmus[model]), _md(all_fmi3_fmus[model])
    v3 = {v.name: v for v in md3.modelVariables}
    time = v3.pop("time")
    assert (time.causality, time.unit, time.valueReference) == ("independent", "s",
                                                              len(md2.modelVariables))
    assert list(v3) == [v.name for v in md2.modelVariables]
    for v in md2.modelVariables:
        w = v3[v.name]
        assert w.type == _TYPE[v.type], v.name
        for attr in ("valueReference", "causality", "variability", "initial", "description",
                     "unit", "start", "min", "max", "nominal"):
            assert getattr(w, attr) == getattr(v, attr), (v.name, attr)
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md2.outputs}
    assert {u.variable.name: sorted(d.name for d in u.dependencies) for u in md3.outputs} == deps
    assert deps
    for attr in ("startTime", "stopTime", "stepSize", "tolerance"):
        assert getattr(md3.defaultExperiment, attr) == getattr(md2.defaultExperiment, attr)
    assert md3.coSimulation.modelIdentifier == md2.coSimulation.modelIdentifier == model
    docs = []
    for path in (all_native_fmus[model], all_fmi3_fmus[model]):
        with zipfile.ZipFile(path) as z:
            text = z.read("documentation/index.html").decode()
        docs.append(re.sub(r"<p>Built by formation-fmu .*?</p>", "", text))
    assert docs[0] == docs[1] and "<table>" in docs[0]
    with zipfile.ZipFile(all_fmi3_fmus[model]) as z:
        assert "native, FMI 3.0" in z.read("documentation/index.html").decode()
        build = z.read("sources/buildDescription.xml").decode()
    assert f'modelIdentifier="{model}"' in build and "NATIVE_FMI3" in build


def _fmi3_exports():
    header = (find_sources() / "native_fmi" / "fmi3Functions.h").read_text()
    return set(re.findall(r"^FMI3_Export\s+\w+\s+(fmi3\w+);", header, re.M))


@pytest.mark.parametrize("platform", PLATFORMS, ids=[p.folder for p in PLATFORMS])
@pytest.mark.parametrize("model", ALL_MODELS)
def test_each_binary_exports_exactly_the_fmi3_functions_and_imports_the_c_runtime(
        all_fmi3_fmus, model, platform, tmp_path, linkage):
    """The 75 functions fmi3Functions.h declares, nothing else (fmi.c's fmi2 functions stay
    internal); the C runtime only."""
    name = f"binaries/{PLATFORM_FOLDERS[platform.folder]}/{model}{platform.suffix}"
    with zipfile.ZipFile(all_fmi3_fmus[model]) as z:
        if name not in z.namelist():
            assert compiler(platform) is None, f"{name} missing although its compiler is installed"
            pytest.skip(f"{name}: {platform.compiler} not installed")
        binary = z.extract(name, tmp_path)
    exported, needed = linkage(binary, platform.folder)
    assert len(_fmi3_exports()) == 75
    assert exported == _fmi3_exports()
    # the TransportDelay calls no libm function: the linker drops libm (as in FMI 2.0)
    runtime = [lib for lib in linkage.RUNTIME[platform.folder]
               if not (model == "TransportDelay" and lib.startswith("libm."))]
    assert needed == runtime


@pytest.mark.parametrize("model", MODELS)
def test_fmpy_simulate_is_the_fmi2_run_bit_for_bit(fmi3_fmus, native_fmus, model):
    """fmpy's own simulate_fmu (its FMI 3.0 and FMI 2.0 co-simulation drivers), 2 s at 1 ms."""
    from fmpy import simulate_fmu
    # no logger=: for an FMI 2.0 FMU fmpy would install it in its process-wide logger proxy,
    # and once it is garbage collected the next FMU message of any later test crashes the
    # process (formation_fmu.cosim.host.callbacks; seen: a segfault in test_fmu_hardening)
    runs = [simulate_fmu(str(p), stop_time=2.0, step_size=1e-3, output_interval=1e-3)
            for p in (native_fmus[model], fmi3_fmus[model])]
    assert runs[0].dtype.names == runs[1].dtype.names and len(runs[0]) == 2001
    for name in runs[0].dtype.names:
        assert np.array_equal(runs[0][name], runs[1][name]), name
    assert any(np.ptp(runs[1][n]) > 0 for n in runs[1].dtype.names[1:])   # something moves


class _Slave:
    """An FMI 3.0 instance through fmpy's FMU3Slave, its messages kept."""

    def __init__(self, path, **instantiate):
        from fmpy import extract
        from fmpy.fmi3 import FMU3Slave
        self.md = _md(path)
        self.dir = extract(str(path))
        self.messages = []
        self.fmu = FMU3Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName="t")
        self.log = lambda env, status, category, message: self.messages.append(
            (status, message.decode()))
        self.fmu.instantiate(logMessage=self.log, **instantiate)
        self.fn = self.fmu._functions

    def close(self):
        self.fmu.freeInstance()
        self.fmu.freeLibrary()
        shutil.rmtree(self.dir, ignore_errors=True)


def test_time_steps_and_what_the_models_do_not_have(fmi3_fmus):
    """The independent variable is the instance's time; doStep's flags are false and
    lastSuccessfulTime the step's end; a call of what the FMUs do not have (Boolean
    variables, event mode, clocks, arrays) is fmi3Error with a message naming it."""
    s = _Slave(fmi3_fmus["RobotPlant"])
    try:
        fn, c = s.fn, s.fmu.component
        assert fn["fmi3EnterInitializationMode"](c, False, 0.0, 0.5, False, 0.0) == 0
        assert fn["fmi3ExitInitializationMode"](c) == 0
        flags = [c_bool(True) for _ in range(3)]
        last = c_double(-1.0)
        assert fn["fmi3DoStep"](c, 0.5, 0.25, True, *map(byref, flags), byref(last)) == 0
        assert [f.value for f in flags] == [False, False, False] and last.value == 0.75
        vrs = {v.name: v.valueReference for v in s.md.modelVariables}
        vr = (c_uint * 2)(vrs["time"], vrs["x"])
        values = (c_double * 2)()
        assert fn["fmi3GetFloat64"](c, vr, 2, values, 2) == 0
        assert values[0] == 0.75
        assert fn["fmi3GetFloat64"](c, vr, 2, values, 3) == 3
        assert fn["fmi3GetBoolean"](c, vr, 1, (c_bool * 1)(), 1) == 3
        assert fn["fmi3GetBoolean"](c, vr, 0, (c_bool * 1)(), 0) == 0
        assert fn["fmi3EnterEventMode"](c) == 3
        assert fn["fmi3GetShiftDecimal"](c, vr, 1, values) == 3
        texts = [t for st, t in s.messages if st == 3]
        assert "t: fmi3GetFloat64: 3 values for 2 value references (every variable is a scalar)" in texts
        for name in ("fmi3GetBoolean", "fmi3EnterEventMode", "fmi3GetShiftDecimal"):
            assert any(name in t for t in texts), (name, texts)
        assert any("no clocks" in t for t in texts) and any("no event mode" in t for t in texts)
    finally:
        s.close()


def test_instantiation_refused_for_event_mode_and_model_exchange(fmi3_fmus):
    with pytest.raises(Exception, match="instantiate"):
        _Slave(fmi3_fmus["LeaderTrajectory"], eventModeUsed=True)
    s = _Slave(fmi3_fmus["LeaderTrajectory"])
    try:
        got = []
        from fmpy.fmi3 import fmi3LogMessageCallback
        cb = fmi3LogMessageCallback(lambda env, st, cat, msg: got.append(msg.decode()))
        assert not s.fn["fmi3InstantiateModelExchange"](b"me", s.md.guid.encode(), None, False,
                                                       False, None, cb)
        assert got == ["me: LeaderTrajectory is a co-simulation FMU (model exchange asked)"]
    finally:
        s.close()


# ------------------------------------------------------------------ the runner on FMI 3.0 FMUs

def _same_rows(a, b):
    assert a.dtype == b.dtype and a.shape == b.shape
    for name in a.dtype.names:
        assert np.array_equal(a[name], b[name]), name


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_paper_system_on_fmi3_is_the_fmi2_native_run_bit_for_bit(fmi3_build, paper_native_ssp,
                                                                  algorithm):
    """paper-fmi3.ssp (the paper's SSD and .ssv files, FMI 3.0 FMUs) through the runner, in
    the compiled loop (its FMI 3.0 adapters) and the Python loop: every column of every row
    of the 20 s run the same double as paper-native.ssp's."""
    from formation_fmu.cosim import simulate
    fmi2 = simulate(str(paper_native_ssp), algorithm=algorithm)
    for loop in ("compiled", "python"):
        lines = []
        fmi3 = simulate(str(fmi3_build[1] / "paper-fmi3.ssp"), algorithm=algorithm, loop=loop,
                        echo=lines.append)
        assert fmi3.shape == (20001,) and fmi3["time"][-1] == 20.0
        _same_rows(fmi3, fmi2)
        assert not any("notice" in line for line in lines), lines


def test_fmi3_run_equals_fmi2_run_in_both_loops(fmi3_build, paper_native_ssp):
    """2 s of the paper system: FMI 3.0 = FMI 2.0, compiled and Python loops each, bit for
    bit; parameters set by the run reach the FMI 3.0 FMUs."""
    from formation_fmu.cosim import simulate
    ssp = str(fmi3_build[1] / "paper-fmi3.ssp")
    change = {"follower1.f_m1": 0.0, "controller2.k1": 3.0}
    for loop in ("python", "compiled"):
        _same_rows(simulate(ssp, stop_time=2.0, parameters=change, loop=loop),
                   simulate(str(paper_native_ssp), stop_time=2.0, parameters=change, loop=loop))
    assert not np.array_equal(simulate(ssp, stop_time=2.0, parameters=change),
                              simulate(ssp, stop_time=2.0))


def test_an_extension_without_the_fmi3_adapters_steps_fmi3_in_python(fmi3_build, monkeypatch):
    """A _steploop built before the adapters: FMI 3.0 runs step in the Python loop, one notice."""
    from formation_fmu.cosim import compiled, simulate
    fns, why = compiled._functions()
    monkeypatch.setattr(compiled, "_functions", lambda: ({**fns, "fmi3": None}, why))
    lines = []
    ssp = str(fmi3_build[1] / "paper-fmi3.ssp")
    rows = simulate(ssp, stop_time=0.5, echo=lines.append)
    assert "notice: FMI 3.0 FMUs step in the Python loop" in "".join(lines)
    monkeypatch.undo()
    _same_rows(rows, simulate(ssp, stop_time=0.5, loop="python"))


def test_fmi3_failure_names_the_fmi3_function(fmi3_build):
    """A parameter the model refuses: the FMUError names fmi3ExitInitializationMode and
    carries the FMU's message."""
    from formation_fmu.cosim import FMUError, simulate
    with pytest.raises(FMUError) as info:
        simulate(str(fmi3_build[1] / "paper-fmi3.ssp"), stop_time=0.1,
                 parameters={"follower1.m": -1.0})
    err = info.value
    assert (err.instance, err.function, err.status) == ("follower1", "fmi3ExitInitializationMode",
                                                        "error")
    assert any("m" in m and "-1" in m for m in err.messages), err.messages


def test_reuse_resets_fmi3_instances(fmi3_build):
    """Runs with kept instances (fmi3Reset between them) give the rows of fresh instances."""
    from formation_fmu.cosim import Simulation, simulate
    from formation_fmu.cosim.reuse import Reuse
    from formation_fmu.ssp.reader import read_system
    ssp = str(fmi3_build[1] / "paper-fmi3.ssp")
    sim = Simulation(read_system(ssp), stop_time=0.5)
    with Reuse(sim) as runs:
        rows = [runs.run({"follower1.seed": seed}).data for seed in (1, 2, 1)]
        assert runs.resets > 0
    _same_rows(rows[0], rows[2])
    _same_rows(rows[1], simulate(ssp, stop_time=0.5, parameters={"follower1.seed": 2}))
    assert not np.array_equal(rows[0], rows[1])
