"""Shared fixtures: the FMUs are built once per test session into a temporary folder.

The session ends normally: the FMUs' wrapper library exits cleanly
(native/pythonfmu-export/README.md, tests/test_clean_exit.py).
"""
import math
import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

from formation_fmu.build.python_fmus import MODELS, build_all


def pytest_configure(config):
    """Children get Ctrl-C as at a terminal, also when the suite itself was started in the background.

    A shell starts a background job (``cmd &``, ``nohup``) with SIGINT ignored, and every child
    inherits that: a ``formation run`` sent SIGINT by the signal tests would then, rightly, ignore
    it and run to its end. A handler (unlike SIG_IGN) is reset to the default at ``exec``, so
    Python's own handler here gives every child the disposition a user's terminal gives it.
    """
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


ROOT = Path(__file__).resolve().parents[1]


def _pin_hypothesis_constants():
    """Hypothesis draws the same examples whatever ran before: its pool of local constants is
    the project's own sources, not whatever modules the process has loaded.

    Hypothesis (6.131 on) also draws the literal constants of every "local" module in
    ``sys.modules`` at the time of a draw (now and then, instead of a random value), so which
    examples a derandomized test saw depended on the tests run before it in the process: the
    tiny FMUs test_master_tiny writes to a temporary folder (1e300 in MtRamp.py), the FMUs'
    extracted copies, the modules a test file imports. The pool is fixed here: the constants of
    src/formation_fmu and fmu_sources, read from the files in sorted order (plant.py's 9e15 is
    an edge the fuzz tests should try), kept in sorted sets as Hypothesis keeps its own (a
    plain set's order of strings changes with PYTHONHASHSEED).
    """
    from hypothesis.internal.conjecture import providers
    if not hasattr(providers, "_get_local_constants"):
        return                                  # a Hypothesis without local constants
    from hypothesis.internal.constants_ast import Constants, _constants_from_source
    from sortedcontainers import SortedSet

    pool = []

    def local_constants():
        if not pool:
            found = Constants()
            for path in sorted([*(ROOT / "src" / "formation_fmu").rglob("*.py"),
                                *(ROOT / "fmu_sources").rglob("*.py")]):
                found |= _constants_from_source(path.read_bytes(), limit=True)
            pool.append(Constants(integers=SortedSet(found.integers),
                                  floats=SortedSet(found.floats),
                                  bytes=SortedSet(found.bytes),
                                  strings=SortedSet(found.strings)))
        return pool[0]

    providers._get_local_constants = local_constants


_pin_hypothesis_constants()

# The model-description cache on disk (formation_fmu.diskcache): the session's own folder,
# empty at its start (not the user's ~/.cache), inherited by the processes tests start.
os.environ["FORMATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="formation_cache_")


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory):
    """Folder holding freshly built RobotPlant.fmu, FormationController.fmu, LeaderTrajectory.fmu."""
    out = tmp_path_factory.mktemp("fmus")
    build_all(out, echo=None)
    return out


@pytest.fixture(scope="module")
def build_dir(fmu_dir, tmp_path_factory):
    """A build folder (``<build_dir>/fmus``) holding the session's FMUs (nothing is rebuilt),
    one per test module."""
    d = tmp_path_factory.mktemp("build")
    shutil.copytree(fmu_dir, d / "fmus")
    return d


@pytest.fixture(scope="session")
def fmus(fmu_dir):
    """Model name -> path of the freshly built FMU."""
    return {m: fmu_dir / f"{m}.fmu" for m in MODELS}


@pytest.fixture(scope="session")
def paper_ssp(fmu_dir, tmp_path_factory):
    """build/ssp/paper.ssp made from the paper scenario and the freshly built FMUs (read only)."""
    from formation_fmu.scenarios.shipped import PAPER
    from formation_fmu.ssp.archive import build_ssp
    return build_ssp(PAPER, tmp_path_factory.mktemp("ssp"), fmu_dir)


@pytest.fixture(scope="session")
def native_build(tmp_path_factory):
    """The native FMUs and their .ssp archives, freshly built: ``(fmu folder, ssp folder)``."""
    from formation_fmu.build.native_fmus import build_all_native
    out = tmp_path_factory.mktemp("native")
    build_all_native(out / "fmus-native", ssp_dir=out / "ssp", echo=None)
    return out / "fmus-native", out / "ssp"


@pytest.fixture(scope="session")
def fmi3_build(tmp_path_factory):
    """The FMI 3.0 native FMUs and their .ssp archives, freshly built: ``(fmu folder, ssp folder)``."""
    from formation_fmu.build.native_fmus import build_all_native
    out = tmp_path_factory.mktemp("fmi3")
    build_all_native(out / "fmus-fmi3", ssp_dir=out / "ssp", echo=None, fmi=3)
    return out / "fmus-fmi3", out / "ssp"


@pytest.fixture(scope="session")
def fmi3_fmus(fmi3_build):
    """Model name -> path of the freshly built FMI 3.0 FMU."""
    return {m: fmi3_build[0] / f"{m}.fmu" for m in MODELS}


@pytest.fixture(scope="session")
def native_fmus(native_build):
    """Model name -> path of the freshly built native FMU."""
    return {m: native_build[0] / f"{m}.fmu" for m in MODELS}


@pytest.fixture(scope="session")
def delay_fmus(tmp_path_factory):
    """The TransportDelay FMUs (``build.python_fmus.EXTRA_MODELS``, built when a system needs
    them), freshly built in folders of their own: ``{"python": path, "native": path,
    "fmi3": path}`` (fmi3: the native FMU for FMI 3.0)."""
    from formation_fmu.build.targets import ensure_kind_model
    return {kind: ensure_kind_model("TransportDelay", tmp_path_factory.mktemp(f"delay-{kind}"), kind)
            for kind in ("python", "native", "fmi3")}


@pytest.fixture(scope="session")
def all_native_fmus(native_fmus, delay_fmus):
    """Model name -> native (FMI 2.0) FMU, the TransportDelay included."""
    return {**native_fmus, "TransportDelay": delay_fmus["native"]}


@pytest.fixture(scope="session")
def all_fmi3_fmus(fmi3_fmus, delay_fmus):
    """Model name -> FMI 3.0 FMU, the TransportDelay included."""
    return {**fmi3_fmus, "TransportDelay": delay_fmus["fmi3"]}


@pytest.fixture(scope="session")
def paper_native_ssp(native_build):
    """paper-native.ssp: the paper's SSD and .ssv files with the native FMUs (read only)."""
    return native_build[1] / "paper-native.ssp"


@pytest.fixture(scope="session")
def ssp_folder(fmus, tmp_path_factory):
    """The committed ssp/ folder with the freshly built FMUs in its resources/ (read only)."""
    import shutil
    d = tmp_path_factory.mktemp("ssp_folder") / "paper"
    shutil.copytree(ROOT / "ssp", d)
    (d / "resources").mkdir()
    for p in fmus.values():
        shutil.copy(p, d / "resources" / p.name)
    return d


def accumulating_clock(n, h=1e-3):
    """The start times of the steps of a master whose clock adds h to itself (ecos, fmpy's
    simulate_ssp)."""
    t, out = 0.0, []
    for _ in range(n):
        out.append(t)
        t += h
    return np.array(out)


@pytest.fixture(scope="session")
def master_clock():
    """:func:`accumulating_clock`: the start times of a master whose clock adds h to itself.

    Its drift (3.4e-12 s over 20 s at 1 ms) stays below the plant's sample-boundary
    tolerance (``core.plant.BOUNDARY_TOL`` h_d = 1 ns), so such a master's plants feel
    the runner's disturbance samples (tests/test_core_plant.py).
    """
    return accumulating_clock



def _built_host(locate):
    """*locate*'s result (:mod:`formation_fmu.external.hosts`); when the tool is not built,
    the test is skipped with one line, or fails if ``$FORMATION_HOSTS_REQUIRED`` is set
    (``scripts/test-hosts.sh`` sets it: there a missing tool is a failure)."""
    import os

    from formation_fmu.external import ExternalToolError
    try:
        return locate()
    except ExternalToolError as exc:
        if os.environ.get("FORMATION_HOSTS_REQUIRED"):
            pytest.fail(str(exc))
        pytest.skip(str(exc))


@pytest.fixture(scope="session")
def omsimulator():
    """OMSimulator's install prefix (scripts/build-hosts.sh); skips the test when not built."""
    from formation_fmu.external.hosts import omsimulator_prefix
    return _built_host(omsimulator_prefix)


@pytest.fixture(scope="session")
def fmusim():
    """The fmusim program (scripts/build-hosts.sh); skips the test when not built."""
    from formation_fmu.external.hosts import fmusim_program
    return _built_host(fmusim_program)


def _exports_and_imports(binary, folder):
    """(exported symbols, libraries needed) of a shipped binary, read with binutils."""
    if folder == "win64":
        objdump = shutil.which("x86_64-w64-mingw32-objdump")
        if objdump is None:
            pytest.skip("x86_64-w64-mingw32-objdump not installed (binutils-mingw-w64-x86-64)")
        text = subprocess.run([objdump, "-p", str(binary)], capture_output=True, text=True,
                              check=True).stdout
        needed = sorted(line.split(":", 1)[1].strip() for line in text.splitlines()
                        if "DLL Name:" in line)
        table = text[text.index("[Ordinal/Name Pointer] Table"):].split("\n\n")[0]
        exported = {line.split()[-1] for line in table.splitlines()[1:] if line.strip()}
        return exported, needed
    dyn = subprocess.run(["readelf", "-d", "--dyn-syms", "-W", str(binary)], capture_output=True,
                         text=True, check=True).stdout
    needed = sorted(line.split("[")[1].rstrip("]") for line in dyn.splitlines() if "(NEEDED)" in line)
    exported = {f[7] for f in (line.split() for line in dyn.splitlines())
                if len(f) >= 8 and f[3] in ("FUNC", "OBJECT") and f[6] != "UND"}
    return exported, needed


#: The C runtime each platform's binary may import (and nothing else).
_exports_and_imports.RUNTIME = {"linux64": ["libc.so.6", "libm.so.6"], "aarch64-linux": ["libc.so.6", "libm.so.6"],
           "win64": ["KERNEL32.dll", "msvcrt.dll"]}


@pytest.fixture(scope="session")
def linkage():
    """``linkage(binary, folder)``: (exported symbols, libraries needed) of a shipped binary
    (folder: its FMI 2.0 platform name), read with binutils; ``linkage.RUNTIME[folder]``: the
    C runtime it may import."""
    return _exports_and_imports


def _repr_edges():
    """Doubles where a shortest-repr formatter goes wrong if it can (shortest_repr.h's exact path,
    after Schubfach, and its fallbacks), each with its two neighbours, and the negatives.

    Every power of two (a quarter of an ulp below it, the other scale K) and the ends of the
    exact path (2**-33 and 2**51); subnormals, 5e-324 and the largest double; the values around
    every power of ten from 1e-12 to 1e18 (3 ulps each side), where the digits' count changes and
    repr's layout switches (1e16, 1e-4); 17 digits with the point at 15, 16 and 17; and exact
    ties: mantissas 2**52 + (2j + 1) 2**t in every binade of the exact path, among them the
    doubles whose exact decimal ends in a 5 one digit past repr's (``ties``, counted with
    Decimal), where the nearer of two shortest candidates is the even one.
    """
    from decimal import Decimal
    rng = np.random.default_rng(2026_12_25)
    parts = [2.0 ** np.arange(-1074, 1024), [2.0 ** -33, 2.0 ** 51],
             np.arange(1, 200) * 5e-324, 2.2250738585072014e-308 - np.arange(1, 50) * 5e-324,
             (rng.integers(1, 2 ** 52, 2000, dtype=np.uint64)).view(np.float64),
             [1.7976931348623157e308, 1e16 - 2, 9999999999999998.0, 1e-4, 1e-5, 9.9999e-5],
             rng.integers(10 ** 16, 10 ** 17, 3000) * 10.0 ** rng.integers(-18, 1, 3000)]
    for k in range(-12, 19):
        up, down = [10.0 ** k], [10.0 ** k]
        for _ in range(3):
            up.append(np.nextafter(up[-1], np.inf))
            down.append(np.nextafter(down[-1], 0))
        parts.append(up + down)
    ties = []
    for b in range(-33, 51):
        for t in range(53):
            for j in (0, 1, 3, 77):
                m = 2 ** 52 + (2 * j + 1) * 2 ** t
                if m < 2 ** 53:
                    x = math.ldexp(m, b - 52)
                    ties.append(x)
    parts.append(ties)
    x = np.concatenate([np.asarray(p, dtype=np.float64) for p in parts])
    with np.errstate(over="ignore"):
        x = np.concatenate([x, np.nextafter(x, np.inf), np.nextafter(x, -np.inf)])
    x = np.concatenate([x, -x])

    def shown(v):       # repr's significant digits
        return repr(v).split("e")[0].lstrip("-").replace(".", "").strip("0")

    exact_ties = 0
    for v in ties:
        digits = Decimal(v).normalize().as_tuple().digits
        exact_ties += len(digits) == len(shown(v)) + 1 and digits[-1] == 5
    return x, exact_ties


@pytest.fixture(scope="session")
def repr_edges():
    """``(doubles, ties)``: the edge cases of :func:`_repr_edges` (numpy array) and the count of
    exact ties among them."""
    return _repr_edges()
