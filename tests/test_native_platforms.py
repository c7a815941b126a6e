"""The native FMUs' win64 and aarch64-linux binaries, run on recorded inputs of a closed loop.

The paper's system (paper-native.ssp, 20 s at 1 ms) runs once on the linux64 binaries through
fmpy, Jacobi-coupled, and every instance's inputs and outputs at every step are recorded.
tests/native/replay.c, compiled for each platform, then runs each instance's binary on its
recorded inputs: natively (linux64, the control: bit for bit fmpy's run), under wine64
(win64) and under qemu-aarch64 (aarch64-linux).  Outputs are bit-identical where the
platform's libm gives glibc x86_64's results, and else within :data:`BOUND` (relative to the
output's largest magnitude in the run); docs/native.md gives the measured figures and why
(run with ``-s`` to see them).  A missing cross compiler, wine64 or qemu-aarch64 skips its
platform with one line; scripts/setup-env.sh installs them on CI.  The FMI 3.0 FMUs' binaries
run the same recording through replay.c as an FMI 3.0 host: bit for bit their FMI 2.0 twins'.
"""
import os
import shutil
import struct
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from formation_fmu.build.fmi3_description import PLATFORM_FOLDERS
from formation_fmu.build.native_fmus import PLATFORMS
from formation_fmu.cosim.host import Slave
from formation_fmu.ssp.reader import read_system

HERE = Path(__file__).resolve().parent
#: The largest difference allowed where a platform's libm differs from glibc x86_64's,
#: relative to the largest magnitude of the output over the run.
BOUND = 1e-13
PLATFORM = {p.folder: p for p in PLATFORMS}


def wine64():
    """wine64's program: on PATH, or where Debian's wine64 package puts it."""
    return shutil.which("wine64") or next(
        (p for p in ("/usr/lib/wine/wine64",) if os.access(p, os.X_OK)), None)


#: Per platform: its compiler, and how its programs run here (None: natively).
RUNNERS = {
    "linux64": (shutil.which("gcc"), []),
    "win64": (shutil.which(PLATFORM["win64"].compiler), [wine64()]),
    "aarch64-linux": (shutil.which(PLATFORM["aarch64-linux"].compiler),
                      [shutil.which("qemu-aarch64"), "-L", "/usr/aarch64-linux-gnu"]),
}
TOOL_PACKAGES = {"win64": "gcc-mingw-w64-x86-64-win32 wine64",
                 "aarch64-linux": "gcc-aarch64-linux-gnu libc6-dev-arm64-cross qemu-user"}


def missing(folder):
    """One line naming what is missing to run *folder*'s binaries here, or None."""
    cc, runner = RUNNERS[folder]
    if cc is None or (runner and runner[0] is None):
        return (f"{folder}: compiler or emulator not installed "
                f"(apt-get install --no-install-recommends {TOOL_PACKAGES[folder]})")
    return None


@pytest.fixture(scope="module")
def recording(paper_native_ssp, native_fmus):
    """The closed loop on linux64 through fmpy: {instance: (fmu, guid, case bytes, outputs)}."""
    system = read_system(paper_native_ssp)
    h = system.experiment.step_size
    n = round((system.experiment.stop_time - system.experiment.start_time) / h)
    slaves = {name: Slave(c.fmu, f"rec_{name}") for name, c in system.components.items()}
    for name, s in slaves.items():
        s.initialize(start_time=0.0, parameters=system.components[name].parameters)
    feeds = {name: [(c.end_connector, c.start_element, c.start_connector)
                    for c in system.connections if c.end_element == name] for name in slaves}
    outputs = {name: s.names("output") for name, s in slaves.items()}
    ins = {name: np.empty((n, len(feeds[name]))) for name in slaves}
    outs = {name: np.empty((n, len(outputs[name]))) for name in slaves}
    for k in range(n):
        now = {name: dict(zip(outputs[name], s.get(*outputs[name]))) for name, s in slaves.items()}
        for name, s in slaves.items():
            values = [now[src][var] for _, src, var in feeds[name]]
            s.set(**{dst: v for (dst, _, _), v in zip(feeds[name], values)})
            ins[name][k] = values
        for s in slaves.values():
            s.fmu.doStep(k * h, h)
        for name, s in slaves.items():
            outs[name][k] = s.get(*outputs[name])
    cases = {}
    for name, s in slaves.items():
        comp = system.components[name]
        params = [(s.vr[p], s.types[p] == "Integer", float(v)) for p, v in comp.parameters.items()]
        head = [len(params), len(feeds[name]), len(outputs[name]), n, h]
        spec = [x for p in params for x in p] + [s.vr[dst] for dst, _, _ in feeds[name]]
        spec += [x for o in outputs[name] for x in (s.vr[o], 0.0)]
        data = struct.pack(f"<{len(head) + len(spec)}d", *head, *map(float, spec))
        data += np.ascontiguousarray(ins[name], "<f8").tobytes()
        cases[name] = (native_fmus[comp.model], s.md.guid, comp.model, data, outs[name], outputs[name])
        s.close()
    return cases


def replay(folder, case, work, fmi=2):
    """Run *case* (an instance of the recording) on *folder*'s binary; its outputs.

    *fmi* 3: *case* names an FMI 3.0 FMU (its instantiationToken for the GUID), run by
    replay.c compiled with -DREPLAY_FMI3 on its binary in FMI 3.0's platform folder.
    """
    fmu, guid, model, data, expected, _ = case
    cc, runner = RUNNERS[folder]
    platform = PLATFORM[folder]
    tag = folder if fmi == 2 else f"{folder}-fmi3"
    d = work / tag / model
    if not d.is_dir():
        with zipfile.ZipFile(fmu) as z:
            z.extractall(d)
    exe = work / tag / ("replay.exe" if folder == "win64" else "replay")
    if not exe.is_file():
        libs = [] if folder == "win64" else ["-ldl"]
        subprocess.run([cc, "-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-I", str(d / "sources"),
                        *(["-DREPLAY_FMI3"] if fmi == 3 else []),
                        str(HERE / "native" / "replay.c"), "-o", str(exe), *libs],
                       check=True, capture_output=True, text=True)
    binaries = folder if fmi == 2 else PLATFORM_FOLDERS[folder]
    lib = d / "binaries" / binaries / f"{model}{platform.suffix}"
    case_file, out_file = work / tag / f"{model}_{id(case)}.bin", work / tag / f"{model}_{id(case)}.out"
    case_file.write_bytes(data)
    args = [exe, lib, guid, case_file, out_file]
    env = dict(os.environ)
    if folder == "win64":
        args = [args[0]] + ["Z:" + str(a).replace("/", "\\") if i != 1 else a
                            for i, a in enumerate(args[1:], 0)]
        args[2] = guid
        env.update(WINEPREFIX=str(work / "wineprefix"), WINEDEBUG="-all", WINEDLLOVERRIDES="mscoree,mshtml=")
    proc = subprocess.run([*runner, *map(str, args)], capture_output=True, text=True, env=env,
                          timeout=600)
    assert proc.returncode == 0, f"{folder} {model}: {proc.stderr[-2000:]}"
    got = np.frombuffer(out_file.read_bytes(), "<f8").reshape(expected.shape)
    return got


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("platforms")


def differences(got, expected, names):
    """Per output: (bit-identical values, largest difference relative to the output's scale)."""
    out = {}
    for j, name in enumerate(names):
        a, b = got[:, j], expected[:, j]
        same = int(np.sum(a.view("<u8") == b.view("<u8")))
        scale = np.max(np.abs(b)) or 1.0
        out[name] = (same, float(np.max(np.abs(a - b)) / scale))
    return out


@pytest.mark.slow
@pytest.mark.parametrize("folder", ["linux64", "win64", "aarch64-linux"])
def test_each_binary_on_the_recorded_inputs_of_the_closed_loop(recording, work, folder, native_fmus):
    reason = missing(folder)
    if reason:
        pytest.skip(reason)
    with zipfile.ZipFile(native_fmus["RobotPlant"]) as z:
        assert f"binaries/{folder}/RobotPlant{PLATFORM[folder].suffix}" in z.namelist(), \
            "the FMU lacks this platform's binary although its compiler is installed"
    worst, lines, differ = 0.0, [], set()
    for name, case in recording.items():
        got = replay(folder, case, work)
        diff = differences(got, case[4], case[5])
        n = got.shape[0]
        for out, (same, rel) in diff.items():
            worst = max(worst, rel)
            if same < n:
                differ.add(out)
                lines.append(f"  {name}.{out}: {same} of {n} bit-identical, largest {rel:.2e}")
        if folder == "linux64":          # the control: the same binary in C as through fmpy
            assert np.array_equal(got.view("<u8"), case[4].view("<u8")), name
    values = sum(case[4].size for case in recording.values())
    print(f"\n{folder}: {values} values of {len(recording)} instances, largest relative "
          f"difference {worst:.2e}" + ("".join("\n" + line for line in lines) or ", all bit-identical"))
    assert worst <= BOUND, "\n".join(lines)
    if folder == "aarch64-linux":       # glibc's aarch64 libm: only its hypot differs (rho)
        assert differ <= {"rho"}, differ


@pytest.mark.slow
@pytest.mark.parametrize("folder", ["linux64", "win64", "aarch64-linux"])
def test_each_fmi3_binary_is_its_fmi2_twin_on_the_recorded_inputs(recording, work, folder,
                                                                   fmi3_fmus):
    """The FMI 3.0 FMU's binary of each platform (x86_64-linux, x86_64-windows under wine64,
    aarch64-linux under qemu), through replay.c as an FMI 3.0 host, gives the outputs of the
    FMI 2.0 binary of that platform bit for bit: the same code behind the other interface."""
    from fmpy import read_model_description
    reason = missing(folder)
    if reason:
        pytest.skip(reason)
    for name, case in recording.items():
        fmu, _, model, data, expected, names = case
        token = read_model_description(str(fmi3_fmus[model])).guid
        fmi3 = replay(folder, (fmi3_fmus[model], token, model, data, expected, names), work, fmi=3)
        assert np.array_equal(fmi3.view("<u8"), replay(folder, case, work).view("<u8")), name
