"""The native FMUs in a minimal C host (tests/native/host.c): no Python, plain, under valgrind
memcheck, and built with -fsanitize=address,undefined.

The host loads the FMU's binary with dlopen (no LD_PRELOAD, no PYTHONHOME), runs it, saves,
serializes and restores its state, feeds it a NaN, a corrupt state, a bad parameter and calls
out of order (see host.c), and prints the outputs after the run; those must be the bits the
same FMU gives through fmpy.
"""
import math
import os
import shutil
import subprocess
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest

from formation_fmu.build.python_fmus import MODELS
from formation_fmu.build.native_fmus import CFLAGS, compile_binary
from formation_fmu.cosim.host import Slave

HOST = Path(__file__).parent / "native" / "host.c"
STEPS = 200
#: A Real parameter and a value its check refuses, per model.
BAD = {"RobotPlant": ("m", -1.0), "FormationController": ("kappa1", 0.0),
       "LeaderTrajectory": ("period", 0.0)}
#: Integer parameters set by the host (the leader in its input profile, so that it reads inputs).
INTEGER = {"LeaderTrajectory": ("profile", 4)}
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-g")


def clean_env():
    """The environment of a host that knows nothing of Python."""
    return {k: v for k, v in os.environ.items()
            if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}


def host_args(fmu, so):
    with zipfile.ZipFile(fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    svs = root.findall("ModelVariables/ScalarVariable")
    vr = {sv.get("name"): sv.get("valueReference") for sv in svs}
    ins = [sv.get("valueReference") for sv in svs if sv.get("causality") == "input"]
    outs = [sv.get("valueReference") for sv in svs if sv.get("causality") == "output"]
    model = root.get("modelName")
    name, value = BAD[model]
    extra = [f"{vr[INTEGER[model][0]]}={INTEGER[model][1]}"] if model in INTEGER else []
    return [str(so), root.get("guid"), ",".join(ins) or "-", ",".join(outs), vr[name], repr(value),
            str(STEPS), *extra]


@pytest.fixture(scope="module")
def built(native_fmus, tmp_path_factory):
    """Per model: the shipped binary and one built from its sources with the sanitizers;
    the host, plain and with the sanitizers."""
    d = tmp_path_factory.mktemp("host")
    cc = shutil.which("gcc")
    include = ["-I", str(d)]
    out = {}
    for model in MODELS:
        with zipfile.ZipFile(native_fmus[model]) as z:
            z.extractall(d / model)
        src = d / model / "sources"
        out[model] = {"plain": d / model / "binaries" / "linux64" / f"{model}.so",
                      "sanitized": compile_binary(src, d / f"{model}_san.so",
                                                  cflags=(*CFLAGS, *SANITIZE, "-O1"))}
    shutil.copy(d / MODELS[0] / "sources" / "fmi2Functions.h", d)
    for header in ("fmi2FunctionTypes.h", "fmi2TypesPlatform.h"):
        shutil.copy(d / MODELS[0] / "sources" / header, d)
    flags = ["-std=gnu99", "-Wall", "-Wextra", "-Werror", *include]
    for kind, extra in (("plain", ["-O2"]), ("sanitized", [*SANITIZE, "-O1"])):
        exe = d / f"host_{kind}"
        subprocess.run([cc, *flags, *extra, str(HOST), "-o", str(exe), "-ldl", "-lm"],
                       check=True, capture_output=True, text=True)
        out[kind] = exe
    return out


def run_host(cmd, timeout=300):
    proc = subprocess.run(cmd, capture_output=True, text=True, env=clean_env(), timeout=timeout)
    return proc, proc.stdout + proc.stderr


def fmpy_outputs(fmu, model):
    """The host's run through fmpy: input i at step k is 0.1 sin(0.01 k + i), 1 ms steps."""
    s = Slave(fmu, f"hostref_{model}")
    s.initialize(parameters=dict([INTEGER[model]]) if model in INTEGER else None)
    ins, outs = s.names("input"), s.names("output")
    for k in range(STEPS):
        s.set(**{n: 0.1 * math.sin(0.01 * k + i) for i, n in enumerate(ins)})
        s.fmu.doStep(k * 1e-3, 1e-3)
    y = s.get(*outs)
    s.close()
    return y


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_the_c_host_runs_each_fmu_as_fmpy_does(built, native_fmus, model):
    proc, text = run_host([str(built["plain"]), *host_args(native_fmus[model], built[model]["plain"])])
    assert proc.returncode == 0 and "host: ok" in text, text
    line = next(x for x in text.splitlines() if x.startswith("outputs "))
    assert [float(v) for v in line.split()[1:]] == fmpy_outputs(native_fmus[model], model)
    # the error paths reached the logger with their messages
    assert "input " in text and "is not finite; step discarded" in text
    assert f"{BAD[model][0]} = {BAD[model][1]!r}" in text
    assert "fmi2Instantiate: GUID {not-the-guid} does not match" in text


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_valgrind_memcheck_finds_nothing(built, native_fmus, model):
    if shutil.which("valgrind") is None:
        pytest.fail("valgrind is not installed (scripts/setup-env.sh installs it)")
    proc, text = run_host(["valgrind", "--error-exitcode=99", "--leak-check=full",
                           "--errors-for-leak-kinds=all", "--show-leak-kinds=all",
                           str(built["plain"]), *host_args(native_fmus[model], built[model]["plain"])])
    assert proc.returncode == 0 and "host: ok" in text, text
    assert "ERROR SUMMARY: 0 errors from 0 contexts" in text, text


@pytest.mark.slow
@pytest.mark.parametrize("model", MODELS)
def test_address_and_undefined_behaviour_sanitizers_find_nothing(built, native_fmus, model):
    env_opts = {"ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0",
                "UBSAN_OPTIONS": "print_stacktrace=1:halt_on_error=1"}
    cmd = [str(built["sanitized"]), *host_args(native_fmus[model], built[model]["sanitized"])]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                          env={**clean_env(), **env_opts})
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0 and "host: ok" in text, text
    assert "runtime error" not in text and "AddressSanitizer" not in text, text
