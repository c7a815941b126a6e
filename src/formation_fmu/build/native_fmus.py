"""Build the native FMUs: the same three models in C99, with their binaries and sources.

Binaries for linux64 (gcc), win64 (Debian's x86_64-w64-mingw32-gcc) and aarch64-linux
(aarch64-linux-gnu-gcc), each where its compiler is installed (:data:`PLATFORMS`; a missing
cross compiler is one line, and the FMU carries the other binaries); every binary from the
same sources and flags, byte for byte the same in every build (docs/native.md).

``formation build --native`` (``python build_fmus.py --native``) writes
``build/fmus-native/<Model>.fmu`` and ``build/ssp/<scenario>-native.ssp`` (the same
SystemStructure.ssd and .ssv files as ``<scenario>.ssp``, with the native FMUs), and the
FMI 3.0 co-simulation FMUs of the same sources, ``build/fmus-fmi3/<Model>.fmu`` and
``build/ssp/<scenario>-fmi3.ssp`` (:mod:`formation_fmu.build.fmi3_description`: the model
description rewritten in FMI 3.0's terms, FMI 3.0's platform folders; ``fmi3.c`` over the
same FMI layer).

One source for both model descriptions: the native FMU's modelDescription.xml is
made exactly as the Python FMU's is, from the ``VARIABLES`` tuple of
``fmu_sources/<Model>/<Model>.py`` (pythonfmu's writer on an instance of the slave
class, then :func:`formation_fmu.build.python_fmus.complete_model_description`); only the
implementation-specific attributes differ (:data:`NATIVE_ATTRIBUTES`: GUID,
generation tool and date, ``needsExecutionTool``) and ``CoSimulation`` lists the
``SourceFiles``.  The same tuple is written as C (``sources/model_variables.h``:
value references, kinds, start values, checks), so the binary and both
descriptions cannot disagree.

Sources (flat in the FMU's ``sources/``, as fmpy's and other tools' CMake builds
expect): the FMI 2.0 headers and the shared FMI layer (``fmu_sources/native_fmi/``),
the C port of the core modules the model needs (``fmu_sources/<Model>/c/``: e.g.
``plant.c`` for ``core/plant.py``) and the model's wrapper (``<Model>.c``).
"""
import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
import uuid
from datetime import datetime, timezone
import zipfile
from pathlib import Path
from typing import NamedTuple
from xml.etree import ElementTree as ET

from .._version import __version__
from .python_fmus import (EXTRA_MODELS, MODELS, _forget, _stage, build_ssps,
                          complete_model_description, documentation_html, source_digest,
                          validate_fmu_file)
from ..errors import BuildError
from ..paths import find_sources, native_kind

#: C modules (``.h`` + ``.c``, relative to fmu_sources/) each model's binary is made of,
#: besides the FMI layer and its wrapper ``<Model>/c/<Model>.c``.
CORE_MODULES = {
    "RobotPlant": ("RobotPlant/c/plant",),
    "FormationController": ("FormationController/c/formation", "RobotPlant/c/plant"),
    "LeaderTrajectory": ("LeaderTrajectory/c/trajectory",),
    "TransportDelay": ("TransportDelay/c/delay",),
}
#: The shared FMI layer: the FMI 2.0 headers (BSD-2-Clause, as shipped by fmpy), the
#: instance, state and log code (fmi.c; the FMU state in fmi_state.c, the refusals of what
#: the models do not have in fmi_refused.c), the parameter checks, and the leaves every module
#: includes (visibility and finiteness; Python's repr of a double, also the runner's).
FMI_LAYER = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h",
             "fmi.h", "fmi.c", "fmi_state.c", "fmi_refused.c", "params.h", "params.c", "native.h",
             "shortest_repr.h")
#: What an FMI 3.0 FMU adds to the layer: the FMI 3.0 headers (BSD-2-Clause, fmpy's copies),
#: fmi3.c (and fmi3_refused.c, what the models do not have) over fmi.c's fmi2 functions, and
#: their declarations without export (-DNATIVE_FMI3).
FMI3_LAYER = ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h", "fmi2_internal.h",
              "fmi3_layer.h", "fmi3.c", "fmi3_refused.c")
#: The FMI 3.0 binaries' flag on top of each platform's: fmi.c's fmi2 functions stay internal.
FMI3_CFLAGS = ("-DNATIVE_FMI3",)
#: Compiler flags of every shipped binary.  -ffp-contract=off: no fused multiply-add
#: (gcc emits FMA on aarch64 without it), so every operation rounds as in Python.
COMMON_CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror",
                 "-pedantic")
#: The linux64 binary's flags (ELF: position independent, internal symbols hidden).
CFLAGS = (*COMMON_CFLAGS, "-fPIC", "-fvisibility=hidden")
LDFLAGS = ("-shared", "-Wl,--no-undefined", "-lm")


class Platform(NamedTuple):
    """One binary of the FMU: ``binaries/<folder>/<Model><suffix>``."""
    folder: str
    compiler: str            # the compiler's name on PATH; "" = $CC or gcc (linux64)
    package: str             # the Debian package that installs it
    suffix: str
    cflags: tuple
    ldflags: tuple


#: The platforms, in the FMU's order.  win64: mingw's own C99 printf (the fmi.c messages'
#: %zu; the format attribute is gnu_printf there), libgcc linked in (the DLL imports only
#: KERNEL32 and msvcrt), no time stamp and a fixed image base (the same bytes every build).
#: aarch64-linux: the FMI 3.0 platform tuple, which FMI 2.0.5 names for platforms other
#: than x86 (docs/native.md).
PLATFORMS = (
    Platform("linux64", "", "gcc", ".so", CFLAGS, LDFLAGS),
    Platform("win64", "x86_64-w64-mingw32-gcc", "gcc-mingw-w64-x86-64-win32", ".dll",
             (*COMMON_CFLAGS, "-D__USE_MINGW_ANSI_STDIO=1"),
             ("-shared", "-static-libgcc", "-Wl,--no-insert-timestamp,--disable-auto-image-base",
              "-lm")),
    Platform("aarch64-linux", "aarch64-linux-gnu-gcc", "gcc-aarch64-linux-gnu libc6-dev-arm64-cross",
             ".so", CFLAGS, LDFLAGS),
)
#: Attributes of the model description that differ between the Python and the native FMU.
NATIVE_ATTRIBUTES = {
    "fmiModelDescription": ("guid", "generationTool", "generationDateAndTime"),
    "CoSimulation": ("needsExecutionTool",),
}
#: pythonfmu options of the Python build (build.build_fmu), for the same CoSimulation element.
_MODEL_OPTIONS = {"canGetAndSetFMUstate": True, "canSerializeFMUstate": True}
_KINDS = {"parameter": "KIND_PARAMETER", "tunable": "KIND_TUNABLE", "input": "KIND_INPUT",
          "output": "KIND_OUTPUT"}
#: Python check functions (core/params.py, LeaderTrajectory.py) -> their C counterparts.
_CHECKS = {None: "CHECK_FINITE", "check_finite": "CHECK_FINITE",
           "check_positive": "CHECK_POSITIVE", "check_nonnegative": "CHECK_NONNEGATIVE",
           "_check_nonzero": "CHECK_NONZERO"}


def native_files(model, sources, fmi=2):
    """The files of *model*'s ``sources/``: ``{name in sources/: path}`` (generated files excluded).

    *fmi* 3: an FMI 3.0 FMU's (:data:`FMI3_LAYER` added).
    """
    sources = Path(sources)
    files = {}
    for name in FMI_LAYER + (FMI3_LAYER if fmi == 3 else ()):
        files[name] = sources / "native_fmi" / name
    for module in CORE_MODULES[model]:
        for ext in (".h", ".c"):
            p = sources / f"{module}{ext}"
            files[p.name] = p
    files[f"{model}.c"] = sources / model / "c" / f"{model}.c"
    missing = [str(p) for p in files.values() if not p.is_file()]
    if missing:
        raise BuildError(f"{model}: native sources missing: {', '.join(missing)}")
    return files


def native_digest(model, sources, fmi=2):
    """Digest of everything the native FMU is made from (Python sources and C sources)."""
    h = hashlib.sha256(source_digest(sources).encode())
    if fmi == 3:
        h.update(b"FMI 3.0")
    for name, path in sorted(native_files(model, sources, fmi).items()):
        h.update(name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def native_guid(model, sources, fmi=2):
    """A GUID that changes with the sources (the binary checks it at fmi2Instantiate; FMI 3.0:
    the instantiationToken)."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL,
                          f"urn:formation-fmu:{model}:{native_digest(model, sources, fmi)}"))


def _c_string(text):
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_check(model, v):
    name = getattr(v.check, "__name__", None) if v.check is not None else None
    if name not in _CHECKS:
        raise BuildError(f"{model}: variable {v.name}: check {name!r} has no C counterpart "
                         f"(known: {', '.join(n for n in _CHECKS if n)})")
    return _CHECKS[name] if v.kind in ("parameter", "tunable") and v.type == "Real" else "CHECK_NONE"


def variables_header(model, variables, guid):
    """``model_variables.h``: the VARIABLES tuple as C (value reference = position)."""
    lines = [f"/* Generated by formation_fmu.build.native_fmus from the VARIABLES of "
             f"fmu_sources/{model}/{model}.py: do not edit. */",
             "#ifndef MODEL_VARIABLES_H", "#define MODEL_VARIABLES_H", "",
             '#include "fmi.h"', "",
             f"#define MODEL_IDENTIFIER {_c_string(model)}",
             f"#define MODEL_GUID {_c_string(guid)}", "",
             "enum {"]
    for vr, v in enumerate(variables):
        if not v.name.isidentifier() or not v.name.isascii():
            raise BuildError(f"{model}: variable name {v.name!r} is not a C identifier")
        lines.append(f"    VR_{v.name} = {vr},")
    lines += [f"    N_VARIABLES = {len(variables)}", "};", "",
              "static const Variable VARIABLES[N_VARIABLES] = {"]
    for v in variables:
        if v.type not in ("Real", "Integer"):
            raise BuildError(f"{model}: variable {v.name}: type {v.type} has no C counterpart")
        start = float(v.start)
        if v.type == "Integer" and start != int(v.start):
            raise BuildError(f"{model}: variable {v.name}: start {v.start!r} is not an integer")
        lines.append(f"    {{{_c_string(v.name)}, {_KINDS[v.kind]}, TYPE_{v.type.upper()}, "
                     f"{start!r}, {_c_check(model, v)}}},")
    lines += ["};", "", "#endif", ""]
    return "\n".join(lines)


def _slave_class(model, sources, tmp):
    """The Python FMU's slave class and VARIABLES, staged as the Python build stages them."""
    digest = source_digest(sources)
    script, core_dst = _stage(model, sources, digest, tmp)
    _forget((core_dst.name, script.stem))
    sys.path.insert(0, str(core_dst.parent))
    try:
        spec = importlib.util.spec_from_file_location(script.stem, script)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(core_dst.parent))
    return getattr(mod, model), mod.VARIABLES, (core_dst.name, script.stem)


def model_description(model, sources, guid, source_files):
    """The native FMU's modelDescription.xml (bytes) from the Python FMU's sources.

    Parameters
    ----------
    model : str
    sources : path
        The ``fmu_sources`` folder.
    guid : str
    source_files : list of str
        The ``.c`` files in ``sources/``, listed in ``CoSimulation/SourceFiles``.

    Returns
    -------
    (bytes, VARIABLES)
    """
    from pythonfmu.fmi2slave import FMI2_MODEL_OPTIONS

    from ..core.fmi import UNITS
    with tempfile.TemporaryDirectory(prefix="formation_native_md_") as tmpd:
        cls, variables, staged = _slave_class(model, sources, Path(tmpd))
        try:
            instance = cls(instance_name="dummyInstance", resources=tmpd)
            options = {o.name: _MODEL_OPTIONS.get(o.name, o.value) for o in FMI2_MODEL_OPTIONS}
            raw = ET.tostring(instance.to_xml(options), encoding="UTF-8", xml_declaration=True)
        finally:
            _forget(staged)
    root = ET.fromstring(complete_model_description(raw, variables, UNITS))
    root.set("guid", guid)
    # the same bytes from the same sources: the build's date only where the builder fixes it
    if os.environ.get("SOURCE_DATE_EPOCH", "").isdigit():
        stamp = datetime.fromtimestamp(int(os.environ["SOURCE_DATE_EPOCH"]), timezone.utc)
        root.set("generationDateAndTime", stamp.strftime("%Y-%m-%dT%H:%M:%SZ"))
    else:
        root.attrib.pop("generationDateAndTime", None)
    root.set("generationTool", f"formation-fmu {__version__} (native C99, build_native)")
    cs = root.find("CoSimulation")
    cs.set("needsExecutionTool", "false")
    files = ET.SubElement(cs, "SourceFiles")
    for name in source_files:
        ET.SubElement(files, "File", name=name)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True), variables


def compiler(platform=PLATFORMS[0]):
    """The C compiler of *platform*: for linux64 ``$CC`` or gcc; None for a missing cross compiler.

    Raises
    ------
    BuildError
        No compiler for linux64 (every FMU has that binary).
    """
    if platform.compiler:
        return shutil.which(platform.compiler)
    cc = os.environ.get("CC") or "gcc"
    path = shutil.which(cc)
    if path is None:
        raise BuildError(f"no C compiler: {cc!r} is not on PATH (install gcc, or set CC)")
    return path


def platforms(echo=print):
    """``[(Platform, compiler path)]`` of every platform whose compiler is installed.

    Each missing cross compiler is one line to *echo*: the platform, the compiler, the
    package that brings it.
    """
    found = []
    for platform in PLATFORMS:
        cc = compiler(platform)
        if cc is None:
            if echo:
                echo(f"no {platform.folder} binaries: {platform.compiler} is not on PATH "
                     f"(Debian: apt-get install {platform.package})")
        else:
            found.append((platform, cc))
    return found


def compile_binary(source_dir, out, cflags=CFLAGS, ldflags=LDFLAGS, cc=None):
    """Compile every ``.c`` file of *source_dir* into the shared library *out*.

    The compiler runs in *source_dir* on the files' names, so that no folder name of
    the build enters the binary (the same bytes from every build).

    Raises
    ------
    BuildError
        The compiler failed; the message holds its output.
    """
    source_dir, out = Path(source_dir), Path(out).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [cc or compiler(), *cflags, "-I", ".",
           *sorted(p.name for p in source_dir.glob("*.c")), "-o", str(out), *ldflags]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=source_dir)
    if proc.returncode != 0:
        raise BuildError(f"compiling {out.name} failed ({' '.join(cmd)}):\n{proc.stderr.strip()}")
    return out


def build_native_fmu(model, out_dir, sources=None, validate=True, targets=None, fmi=2):
    """Build the native FMU of *model* into *out_dir* and return its path.

    Parameters
    ----------
    model : str
        One of :data:`formation_fmu.build.python_fmus.MODELS` or ``EXTRA_MODELS``.
    out_dir : path
        Destination folder (created).
    sources : path, optional
        The ``fmu_sources`` folder (found automatically).
    validate : bool
        Run fmpy's validation and raise BuildError on problems.
    targets : list of (Platform, compiler), optional
        The binaries to build (default: :func:`platforms`, every installed compiler's).
    fmi : 2 or 3
        3: the FMI 3.0 co-simulation FMU (:mod:`formation_fmu.build.fmi3_description`; the
        platform folders FMI 3.0 names, ``sources/buildDescription.xml``).
    """
    from ..ssp.archive import zip_entry
    from .fmi3_description import PLATFORM_FOLDERS, build_description, fmi3_model_description
    if model not in MODELS + EXTRA_MODELS:
        raise BuildError(f"unknown model {model!r}; known: {', '.join(MODELS + EXTRA_MODELS)}")
    targets = platforms() if targets is None else targets
    sources = find_sources(sources)
    files = native_files(model, sources, fmi)
    guid = native_guid(model, sources, fmi)
    c_files = sorted(n for n in files if n.endswith(".c"))
    xml, variables = model_description(model, sources, guid, c_files)
    extra_cflags, folders = (), {p.folder: p.folder for p in PLATFORMS}
    if fmi == 3:
        xml, extra_cflags, folders = fmi3_model_description(xml), FMI3_CFLAGS, PLATFORM_FOLDERS
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="formation_native_") as tmpd:
        tmp = Path(tmpd)
        src = tmp / "sources"
        src.mkdir()
        for name, path in files.items():
            shutil.copyfile(path, src / name)
        (src / "model_variables.h").write_text(variables_header(model, variables, guid))
        binaries = {f"binaries/{folders[p.folder]}/{model}{p.suffix}":
                    compile_binary(src, tmp / p.folder / f"{model}{p.suffix}",
                                   (*p.cflags, *extra_cflags), p.ldflags, cc)
                    for p, cc in targets}
        if fmi == 3:
            (src / "buildDescription.xml").write_bytes(build_description(model, c_files))
        readme = Path(sources) / model / "README.md"
        if not readme.is_file():
            raise BuildError(f"{readme} is missing: every model states its equations there")
        built = ", ".join(folders[p.folder] for p, _ in targets)
        kind = "native" if fmi == 2 else "native, FMI 3.0"
        doc = documentation_html(model, readme.read_text(), variables,
                                 built_with=f"as C99 sources and binaries for {built} ({kind})")
        target = out_dir / f"{model}.fmu"
        part = target.with_name(target.name + ".part")
        with zipfile.ZipFile(part, "w") as z:
            z.writestr(zip_entry("modelDescription.xml"), xml)
            for name, path in binaries.items():
                z.writestr(zip_entry(name), path.read_bytes())
            for p in sorted(src.iterdir()):
                z.writestr(zip_entry(f"sources/{p.name}"), p.read_bytes())
            z.writestr(zip_entry("documentation/index.html"), doc)
        part.replace(target)
    if validate:
        problems = validate_fmu_file(target)
        if problems:
            raise BuildError(f"{target}: fmpy validate reports:\n  " + "\n  ".join(problems))
    return target


def built_guid(fmu_path):
    """The guid in the modelDescription.xml of the FMU at *fmu_path* (FMI 3.0: its
    instantiationToken); None if unreadable."""
    try:
        with zipfile.ZipFile(fmu_path) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return None
    return root.get("guid") or root.get("instantiationToken")


def built_platforms(fmu_path):
    """The platform folders under ``binaries/`` of the FMU at *fmu_path* (empty if unreadable)."""
    try:
        with zipfile.ZipFile(fmu_path) as z:
            return {n.split("/")[1] for n in z.namelist() if n.startswith("binaries/") and n.count("/") == 2}
    except (OSError, zipfile.BadZipFile):
        return set()


def _current(fmu, model, sources, targets, fmi=2):
    """Whether *fmu* is current: its guid is :func:`native_guid` of the *sources* now (the
    guid digests every source it is made from) and it has a binary for each of *targets*
    (the platforms whose compiler is installed now; FMI 3.0's folder names for *fmi* 3)."""
    from .fmi3_description import PLATFORM_FOLDERS
    folders = {PLATFORM_FOLDERS[p.folder] if fmi == 3 else p.folder for p, _ in targets}
    return built_guid(fmu) == native_guid(model, sources, fmi) and built_platforms(fmu) == folders


def ensure_native(build_dir="build", echo=print, fmi=2):
    """``<build_dir>/fmus-native`` (*fmi* 3: ``fmus-fmi3``), its FMUs built where missing or
    not :func:`_current`."""
    sources = find_sources()
    out = Path(build_dir) / native_kind(fmi).folder
    targets = platforms(echo=None)
    stale = tuple(m for m in MODELS if not _current(out / f"{m}.fmu", m, sources, targets, fmi))
    if stale:
        build_all_native(out, sources, models=stale, echo=echo, fmi=fmi)
    return out


def ensure_native_model(model, fmu_dir="build/fmus-native", echo=None, fmi=2):
    """``<fmu_dir>/<model>.fmu`` native (*fmi* 3: FMI 3.0), built when missing or not
    :func:`_current`: :func:`ensure_native` for one model, e.g. of ``EXTRA_MODELS``, which a
    system builds when it needs them."""
    fmu = Path(fmu_dir) / f"{model}.fmu"
    targets = platforms(echo)
    if not _current(fmu, model, find_sources(), targets, fmi):
        build_native_fmu(model, fmu_dir, targets=targets, fmi=fmi)
    return fmu


def build_all_native(out_dir="build/fmus-native", sources=None, models=MODELS, validate=True,
                     echo=print, ssp_dir=None, fmi=2):
    """Build every native FMU; with *ssp_dir*, also ``<ssp_dir>/<scenario>-native.ssp``.

    *fmi* 3: the FMI 3.0 FMUs (``formation build --native`` puts them in ``build/fmus-fmi3``)
    and ``<ssp_dir>/<scenario>-fmi3.ssp``.

    Returns
    -------
    list of Path
    """
    paths = []
    targets = platforms(echo)
    for model in models:
        p = build_native_fmu(model, out_dir, sources, validate, targets, fmi)
        if echo:
            echo(f"built {p}")
        paths.append(p)
    if ssp_dir is not None:
        paths += build_ssps(out_dir, ssp_dir, models, native_kind(fmi).suffix, echo)
    return paths
