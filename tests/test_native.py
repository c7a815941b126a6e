"""The native (C) FMUs through fmpy: model description, binary, sources, state, error handling.

The numbers are held to the Python FMUs in tests/test_native_equivalence.py; the C host,
valgrind and the sanitizers are in tests/test_native_host.py.
"""
import importlib.util
import math
import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException

from formation_fmu.build.python_fmus import EXTRA_MODELS, MODELS
from formation_fmu.build.native_fmus import NATIVE_ATTRIBUTES, PLATFORMS, compiler, platforms
from formation_fmu.core.params import ParameterError
from formation_fmu.cosim.host import Slave

ROOT = Path(__file__).resolve().parents[1]
_count = iter(range(10**6))
ERROR, DISCARD = 3, 2


#: The shipped models and the TransportDelay (built when a system needs it).
ALL_MODELS = MODELS + EXTRA_MODELS


@pytest.fixture
def all_fmus(fmus, delay_fmus):
    """Model name -> Python FMU, the TransportDelay included."""
    return {**fmus, "TransportDelay": delay_fmus["python"]}


def native(native_fmus, model, **parameters):
    """A fresh, initialized native instance with a unique name."""
    s = Slave(native_fmus[model], f"n{model}_{next(_count)}")
    s.initialize(parameters=parameters)
    return s


def md_root(path):
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def comparable(el):
    """An element as nested tuples, without the implementation-specific attributes."""
    drop = NATIVE_ATTRIBUTES.get(el.tag, ())
    attrib = tuple(sorted((k, v) for k, v in el.attrib.items() if k not in drop))
    children = tuple(comparable(c) for c in el if c.tag != "SourceFiles")
    return el.tag, attrib, (el.text or "").strip(), children


def python_variables(model):
    """The VARIABLES tuple of fmu_sources/<model>/<model>.py (the source of both descriptions)."""
    spec = importlib.util.spec_from_file_location(f"_vars_{model}", ROOT / "fmu_sources" / model / f"{model}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return {v.name: v for v in mod.VARIABLES}


# ---------------------------------------------------------------- model description, binary
@pytest.mark.parametrize("model", ALL_MODELS)
def test_model_descriptions_are_equal_but_for_the_implementation(all_fmus, all_native_fmus, model):
    py, nat = md_root(all_fmus[model]), md_root(all_native_fmus[model])
    assert comparable(nat) == comparable(py)
    # what does differ
    assert nat.get("guid") != py.get("guid")
    assert nat.find("CoSimulation").get("needsExecutionTool") == "false"
    assert py.find("CoSimulation").get("needsExecutionTool") == "true"
    assert len(nat.findall("ModelVariables/ScalarVariable")) == len(python_variables(model))


@pytest.mark.parametrize("model", ALL_MODELS)
def test_sources_are_listed_and_shipped(all_native_fmus, model):
    with zipfile.ZipFile(all_native_fmus[model]) as z:
        names = set(z.namelist())
        listed = [f.get("name") for f in
                  ET.fromstring(z.read("modelDescription.xml")).findall("CoSimulation/SourceFiles/File")]
    assert listed and all(f"sources/{n}" in names for n in listed)
    assert {"sources/fmi2Functions.h", "sources/model_variables.h", f"sources/{model}.c"} <= names
    assert f"binaries/linux64/{model}.so" in names and "documentation/index.html" in names


@pytest.mark.parametrize("folder", [p.folder for p in PLATFORMS])
@pytest.mark.parametrize("model", ALL_MODELS)
def test_each_binary_exports_only_fmi2_and_imports_only_the_c_runtime(all_native_fmus, model, folder,
                                                                       tmp_path, linkage):
    platform = next(p for p in PLATFORMS if p.folder == folder)
    name = f"binaries/{folder}/{model}{platform.suffix}"
    with zipfile.ZipFile(all_native_fmus[model]) as z:
        if name not in z.namelist():
            assert compiler(platform) is None, f"{name} missing although its compiler is installed"
            pytest.skip(f"{folder}: {platform.compiler} not installed (apt-get install {platform.package})")
        binary = Path(z.extract(name, tmp_path))
    exported, needed = linkage(binary, folder)
    # the C runtime and nothing else (the TransportDelay, which calls no libm function,
    # does not import libm: the linker drops it)
    assert set(needed) <= set(linkage.RUNTIME[folder]) and needed[0] == linkage.RUNTIME[folder][0]
    assert len(exported) == 34 and all(n.startswith("fmi2") for n in exported), exported


@pytest.mark.parametrize("model", MODELS)
def test_the_aarch64_binary_has_no_fused_multiply_add(native_fmus, model, tmp_path):
    """-ffp-contract=off: gcc for aarch64 fuses a * b + c into fmadd in a GNU -std= mode."""
    objdump = shutil.which("aarch64-linux-gnu-objdump")
    with zipfile.ZipFile(native_fmus[model]) as z:
        name = f"binaries/aarch64-linux/{model}.so"
        if objdump is None or name not in z.namelist():
            pytest.skip("aarch64-linux-gnu-objdump or the aarch64 binary missing (gcc-aarch64-linux-gnu)")
        so = z.extract(name, tmp_path)
    text = subprocess.run([objdump, "-d", so], capture_output=True, text=True, check=True).stdout
    fused = re.findall(r"\sf(?:n)?m(?:add|sub)\s", text)
    assert "fmul" in text and not fused, f"{len(fused)} fused multiply-adds"


@pytest.mark.slow
def test_two_builds_give_the_same_fmu_byte_for_byte(tmp_path):
    """Every binary, the zip and its model description: the same bytes from the same sources."""
    env = {k: v for k, v in os.environ.items() if k != "SOURCE_DATE_EPOCH"}
    for d in ("a", "b"):
        subprocess.run([sys.executable, "-c", "import sys; from formation_fmu.build.native_fmus "
                        "import build_native_fmu; build_native_fmu('LeaderTrajectory', sys.argv[1])",
                        str(tmp_path / d)], check=True, env=env, capture_output=True, timeout=600)
    a, b = (tmp_path / d / "LeaderTrajectory.fmu" for d in ("a", "b"))
    assert a.read_bytes() == b.read_bytes()
    with zipfile.ZipFile(a) as z:
        assert "generationDateAndTime" not in md_root(a).attrib
        assert [i.date_time for i in z.infolist()] == [(1980, 1, 1, 0, 0, 0)] * len(z.infolist())


def test_a_missing_cross_compiler_is_one_line_and_the_other_binaries_are_built(tmp_path, monkeypatch):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "gcc").symlink_to(shutil.which("gcc"))
    monkeypatch.setenv("PATH", str(bin_dir))
    monkeypatch.delenv("CC", raising=False)
    lines = []
    found = platforms(echo=lines.append)
    assert [p.folder for p, _ in found] == ["linux64"]
    assert lines == [
        "no win64 binaries: x86_64-w64-mingw32-gcc is not on PATH (Debian: apt-get install "
        "gcc-mingw-w64-x86-64-win32)",
        "no aarch64-linux binaries: aarch64-linux-gnu-gcc is not on PATH (Debian: apt-get install "
        "gcc-aarch64-linux-gnu libc6-dev-arm64-cross)"]


@pytest.mark.slow
@pytest.mark.parametrize("fmi, folder", [(2, "linux64"), (3, "x86_64-linux")])
@pytest.mark.parametrize("model", MODELS)
def test_fmpy_compiles_the_sources_of_an_fmu_without_binary(request, model, fmi, folder,
                                                            tmp_path):
    """fmpy.build.build_platform_binary (fmpy 0.3.32's compile_platform_binary) on the sources
    of the FMI 2.0 and the FMI 3.0 FMU (the latter's C files and NATIVE_FMI3 read from
    sources/buildDescription.xml); its binary's results are the shipped binary's."""
    from fmpy import extract
    from fmpy.build import build_platform_binary
    fmu = (request.getfixturevalue("native_fmus")[model] if fmi == 2
           else request.getfixturevalue("fmi3_build")[0] / f"{model}.fmu")
    unzipped = Path(extract(str(fmu), unzipdir=str(tmp_path / "fmu")))
    shutil.rmtree(unzipped / "binaries")
    (tmp_path / "cmake").mkdir()
    build_platform_binary(unzipped, build_dir=tmp_path / "cmake")
    assert (unzipped / "binaries" / folder / f"{model}.so").is_file()
    start = {"LeaderTrajectory": {"profile": 3}, "RobotPlant": {"v0": 0.5},
             "FormationController": {"v_l": 1.0, "x_f": -1.0}}[model]
    theirs = simulate_fmu(str(unzipped), stop_time=0.5, step_size=1e-3, start_values=start)
    ours = simulate_fmu(str(fmu), stop_time=0.5, step_size=1e-3, start_values=start)
    assert len(theirs) == 501
    for name in ours.dtype.names:
        np.testing.assert_allclose(theirs[name], ours[name], rtol=1e-12, atol=0, err_msg=name)


# ---------------------------------------------------------------- FMU state
PARAMS = {"RobotPlant": {}, "FormationController": {}, "LeaderTrajectory": {"profile": 4}}


@pytest.mark.parametrize("model", MODELS)
def test_a_corrupt_or_foreign_state_is_refused_with_a_message(native_fmus, model):
    s = native(native_fmus, model, **PARAMS[model])
    data = bytes(s.fmu.serializeFMUstate(s.fmu.getFMUstate()))
    other = "RobotPlant" if model != "RobotPlant" else "LeaderTrajectory"
    o = native(native_fmus, other)
    foreign = bytes(o.fmu.serializeFMUstate(o.fmu.getFMUstate()))
    cases = {"truncated": data[:-8], "garbage": b"\0" * len(data), "foreign": foreign,
             "time NaN": data[:80] + struct_nan() + data[88:]}
    for what, blob in cases.items():
        with pytest.raises(FMICallException) as err:
            s.fmu.deSerializeFMUstate(blob)
        assert err.value.status == ERROR, what
    errors = " ".join(s.texts("error"))
    assert "not a serialized state" in errors and "another model or build" in errors
    assert "deSerializeFMUstate refused: state 'time' = nan is not a finite number" in errors
    for k in range(3):                             # the instance is unharmed
        s.fmu.doStep(k * 1e-3, 1e-3)
    s.close()
    o.close()


def struct_nan():
    import struct
    return struct.pack("<d", math.nan)


# ---------------------------------------------------------------- bad input
BAD_PARAMETERS = [
    ("RobotPlant", "m", 0.0), ("RobotPlant", "I", -1.0), ("RobotPlant", "r", math.nan),
    ("RobotPlant", "b", math.inf), ("RobotPlant", "h_max", 0.0), ("RobotPlant", "f_m1", -0.1),
    ("RobotPlant", "d", math.nan), ("RobotPlant", "h_d", 0.0), ("RobotPlant", "h_d", -1e-3),
    ("FormationController", "k1", 0.0), ("FormationController", "k3", -0.002),
    ("FormationController", "kappa1", -1.0), ("FormationController", "p2", math.nan),
    ("FormationController", "rho_d", 0.0), ("FormationController", "phi_d", math.inf),
    ("FormationController", "epsilon", -1e-3), ("FormationController", "m", -10.0),
    ("LeaderTrajectory", "wavelength", 0.0), ("LeaderTrajectory", "radius", 0.0),
    ("LeaderTrajectory", "radius", math.nan), ("LeaderTrajectory", "period", -30.0),
]


def python_message(model, name, value):
    """What the Python FMU's check (the specification) says about the value."""
    from formation_fmu.core.params import check_finite
    v = python_variables(model)[name]
    with pytest.raises(ParameterError) as err:
        (v.check or check_finite)(name, value)
    return str(err.value)


@pytest.mark.parametrize("model,name,value", BAD_PARAMETERS)
def test_bad_parameter_fails_initialization_with_the_python_message(native_fmus, model, name, value):
    s = Slave(native_fmus[model], f"nbad_{next(_count)}")
    s.fmu.setupExperiment(startTime=0.0)
    s.set(**{name: value})
    s.fmu.enterInitializationMode()
    with pytest.raises(FMICallException) as err:
        s.fmu.exitInitializationMode()
    assert err.value.status == ERROR
    assert s.texts("error") == [f"{s.fmu.instanceName}: {python_message(model, name, value)}"]
    with pytest.raises(FMICallException) as err:       # a host that goes on (ecos) gets errors
        s.fmu.doStep(0.0, 1e-3)
    assert err.value.status == ERROR and "an earlier call failed" in s.texts("error")[-1]
    s.fmu.freeInstance()


def test_unknown_profile_fails_initialization(native_fmus):
    s = Slave(native_fmus["LeaderTrajectory"], f"nprof_{next(_count)}")
    s.fmu.setupExperiment(startTime=0.0)
    s.set(profile=7)
    s.fmu.enterInitializationMode()
    with pytest.raises(FMICallException) as err:
        s.fmu.exitInitializationMode()
    assert err.value.status == ERROR
    assert "profile = 7 must be 0 (line), 1 (circle), 2 (sinusoid), 3 (eight) or 4 (input)" in s.texts("error")[0]
    s.fmu.freeInstance()


def test_a_discarded_step_reports_its_last_successful_time(native_fmus):
    """fmi2GetRealStatus(fmi2LastSuccessfulTime) after a non-finite input (the discard: test_fmu_kinds)."""
    s = native(native_fmus, "RobotPlant")
    s.fmu.doStep(0.0, 1e-3)
    s.set(tau_l=math.nan)
    with pytest.raises(FMICallException) as err:
        s.fmu.doStep(1e-3, 1e-3)
    assert err.value.status == DISCARD
    assert s.fmu.getRealStatus(2) == 1e-3         # fmi2LastSuccessfulTime
    s.close()


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("t, h, words", [
    (0.0, -1e-3, "communication step size = -0.001 s must be finite and > 0"),
    (0.0, 0.0, "communication step size = 0.0 s must be finite and > 0"),
    (0.0, math.nan, "communication step size = nan s must be finite and > 0"),
    (0.0, math.inf, "communication step size = inf s must be finite and > 0"),
    (math.nan, 1e-3, "current communication point = nan s is not finite"),
])
def test_a_bad_step_argument_is_an_error_and_changes_nothing(native_fmus, model, t, h, words):
    """fmi.py's check_step_arguments, with the standard's status for a bad argument."""
    s = native(native_fmus, model, **PARAMS[model])
    before = s.get(*s.names("output"))
    with pytest.raises(FMICallException) as err:
        s.fmu.doStep(t, h)
    assert err.value.status == ERROR
    assert s.texts("error") == [f"{s.fmu.instanceName}: doStep at t = {t!r} s refused: {words}; "
                                "the instance keeps its state"]
    assert s.get(*s.names("output")) == before
    s.fmu.doStep(0.0, 1e-3)                       # the instance is unharmed
    s.close()


def test_plant_discards_a_step_too_long_for_its_sub_steps(native_fmus):
    s = native(native_fmus, "RobotPlant")
    before = s.get(*s.names("output"))
    with pytest.raises(FMICallException) as err:
        s.fmu.doStep(0.0, 1e3)
    assert err.value.status == DISCARD
    assert s.texts("error") == [
        f"{s.fmu.instanceName}: doStep at t = 0.0 s refused: communication step size = 1000.0 s "
        "needs more than 100000 RK4 sub-steps or disturbance samples (h / min(h_max, h_d) = 1e+06); "
        "take steps of at most 100.0 s"]
    assert s.get(*s.names("output")) == before
    s.close()


@pytest.mark.parametrize("model, inputs, words", [
    ("RobotPlant", dict(tau_l=1e308, tau_r=1e308), "state became non-finite at t = 0.001 s "
     "(tau_l = 1e+308, tau_r = 1e+308); step discarded, the state and outputs keep their values"),
    ("FormationController", dict(x_l=1e308, x_f=-1e308, v_l=1.0), "outputs became non-finite ("),
])
def test_non_finite_outputs_discard_the_step_and_keep_the_outputs(native_fmus, model, inputs, words):
    s = native(native_fmus, model)
    before = s.get(*s.names("output"))
    s.set(**inputs)
    with pytest.raises(FMICallException) as err:
        s.fmu.doStep(0.0, 1e-3)
    assert err.value.status == DISCARD
    assert words in s.texts("error")[0]
    assert s.get(*s.names("output")) == before
    s.close()


@pytest.mark.parametrize("model, name, value, words", [
    ("RobotPlant", "m", -1.0, "state value m = -1.0 must be > 0"),
    ("RobotPlant", "x", math.nan, "state value x = nan is not a finite number"),
    ("RobotPlant", "seed", 0.5, "state value of seed = 0.5 is not a 32-bit integer"),
    ("LeaderTrajectory", "profile", 7.0, "state value of profile = 7 must be 0 to 4"),
    ("FormationController", "rho_d", 0.0, "state value rho_d = 0.0 must be > 0"),
])
def test_a_deserialized_state_is_validated_value_by_value(native_fmus, model, name, value, words):
    import struct
    s = native(native_fmus, model)
    data = bytearray(s.fmu.serializeFMUstate(s.fmu.getFMUstate()))
    offset = 80 + 8 * (3 + s.vr[name])          # header, then (time, phase, pending), variables
    data[offset:offset + 8] = struct.pack("<d", value)
    with pytest.raises(FMICallException) as err:
        s.fmu.deSerializeFMUstate(bytes(data))
    assert err.value.status == ERROR
    assert s.texts("error") == [f"{s.fmu.instanceName}: deSerializeFMUstate refused: {words}"]
    s.close()


def test_calls_out_of_order_are_errors_with_a_message(native_fmus):
    s = Slave(native_fmus["RobotPlant"], f"norder_{next(_count)}")
    calls = [("doStep", lambda: s.fmu.doStep(0.0, 1e-3), "not initialized"),
             ("exitInitializationMode", s.fmu.exitInitializationMode, "not allowed in the state instantiated"),
             ("terminate", s.fmu.terminate, "fmi2Terminate is not allowed in the state instantiated")]
    for what, call, words in calls:
        with pytest.raises(FMICallException) as err:
            call()
        assert err.value.status == ERROR, what
        assert words in s.texts("error")[-1], what
    s.initialize()
    for what, call in [("enterInitializationMode", s.fmu.enterInitializationMode),
                       ("setupExperiment", lambda: s.fmu.setupExperiment(startTime=0.0))]:
        with pytest.raises(FMICallException) as err:
            call()
        assert err.value.status == ERROR, what
        assert "is not allowed in the state step complete" in s.texts("error")[-1], what
    s.fmu.doStep(0.0, 1e-3)                     # the instance is unharmed
    s.close()


@pytest.mark.parametrize("value, text", [
    (0.1, "0.1"), (1e-05, "1e-05"), (10.0, "10.0"), (-0.0, "-0.0"), (1e16, "1e+16"),
    (1e15, "1000000000000000.0"), (123.456, "123.456"), (2.0 ** -60, repr(2.0 ** -60)),
    (math.pi, repr(math.pi)), (1.7976931348623157e308, "1.7976931348623157e+308"),
    (5e-324, "5e-324"), (0.0001, "0.0001"),
])
def test_messages_print_values_as_python_does(native_fmus, value, text):
    """The C layer's repr_real: the Python FMU's message, character for character."""
    assert repr(value) == text
    s2 = native(native_fmus, "FormationController")
    with pytest.raises(FMICallException):
        s2.set(k2=value)
    assert f"(value {text})" in s2.texts("error")[0]
    s2.fmu.freeInstance()


# ---------------------------------------------------------------- the command line
def test_formation_build_native_writes_the_fmus_and_the_native_ssp(tmp_path, capsys):
    from formation_fmu.cli import main
    assert main(["build", "--native", "--out", str(tmp_path)]) == 0
    for model in MODELS:
        assert (tmp_path / "fmus" / f"{model}.fmu").is_file()
        assert (tmp_path / "fmus-native" / f"{model}.fmu").is_file()
    assert (tmp_path / "ssp" / "paper.ssp").is_file() and (tmp_path / "ssp" / "paper-native.ssp").is_file()
    assert f"built {tmp_path / 'ssp' / 'paper-native.ssp'}" in capsys.readouterr().out


def test_a_missing_compiler_is_one_line_and_exit_1(tmp_path, monkeypatch, capsys):
    from formation_fmu.build.native_fmus import build_native_fmu
    from formation_fmu.cli import main
    from formation_fmu.errors import BuildError
    monkeypatch.setenv("CC", "no-such-cc")
    with pytest.raises(BuildError, match="no C compiler: 'no-such-cc' is not on PATH"):
        build_native_fmu("RobotPlant", tmp_path)
    assert main(["build", "--native", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no C compiler" in err[0]


@pytest.mark.slow
def test_ensure_native_rebuilds_an_fmu_that_lacks_an_installed_platform(tmp_path):
    from formation_fmu.build.native_fmus import build_native_fmu, built_platforms, ensure_native
    installed = platforms(echo=None)
    if len(installed) == 1:
        pytest.skip("no cross compiler installed (gcc-mingw-w64-x86-64-win32, gcc-aarch64-linux-gnu)")
    out = tmp_path / "fmus-native"
    for model in MODELS:
        build_native_fmu(model, out, targets=installed[:1])
    lines = []
    ensure_native(tmp_path, echo=lines.append)
    assert [line.split()[0] for line in lines] == ["built"] * len(MODELS)
    assert all(built_platforms(out / f"{m}.fmu") == {p.folder for p, _ in installed} for m in MODELS)
    ensure_native(tmp_path, echo=lines.append)                  # current now: nothing built
    assert len(lines) == len(MODELS)
