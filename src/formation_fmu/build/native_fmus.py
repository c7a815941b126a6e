"""Build the native FMUs: the same three models in C99, with a linux64 binary and their sources.

``formation build --native`` (``python build_fmus.py --native``) writes
``build/fmus-native/<Model>.fmu`` and ``build/ssp/<scenario>-native.ssp`` (the same
SystemStructure.ssd and .ssv files as ``<scenario>.ssp``, with the native FMUs).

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
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from .._version import __version__
from .python_fmus import (MODELS, _forget, _stage, complete_model_description, documentation_html,
                    source_digest, validate_fmu_file)
from ..errors import BuildError
from ..paths import find_sources

#: C modules (``.h`` + ``.c``, relative to fmu_sources/) each model's binary is made of,
#: besides the FMI layer and its wrapper ``<Model>/c/<Model>.c``.
CORE_MODULES = {
    "RobotPlant": ("RobotPlant/c/plant",),
    "FormationController": ("FormationController/c/formation", "RobotPlant/c/plant"),
    "LeaderTrajectory": ("LeaderTrajectory/c/trajectory",),
}
#: The shared FMI layer: the FMI 2.0 headers (BSD-2-Clause, as shipped by fmpy), the
#: instance, state and log code, the parameter checks, and the leaves every module
#: includes (visibility and finiteness; Python's repr of a double, also the runner's).
FMI_LAYER = ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h",
             "fmi.h", "fmi.c", "params.h", "params.c", "native.h", "shortest_repr.h")
#: Compiler flags of the shipped binary.  -ffp-contract=off: no fused multiply-add,
#: so every operation rounds as in Python (the results are the Python FMU's bits).
CFLAGS = ("-std=c99", "-O2", "-fPIC", "-fvisibility=hidden", "-ffp-contract=off",
          "-Wall", "-Wextra", "-Werror", "-pedantic")
LDFLAGS = ("-shared", "-Wl,--no-undefined", "-lm")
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


def native_files(model, sources):
    """The files of *model*'s ``sources/``: ``{name in sources/: path}`` (generated header excluded)."""
    sources = Path(sources)
    files = {}
    for name in FMI_LAYER:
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


def native_digest(model, sources):
    """Digest of everything the native FMU is made from (Python sources and C sources)."""
    h = hashlib.sha256(source_digest(sources).encode())
    for name, path in sorted(native_files(model, sources).items()):
        h.update(name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def native_guid(model, sources):
    """A GUID that changes with the sources (the binary checks it at fmi2Instantiate)."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL,
                          f"urn:formation-fmu:{model}:{native_digest(model, sources)}"))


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
    root.set("generationTool", f"formation-fmu {__version__} (native C99, build_native)")
    cs = root.find("CoSimulation")
    cs.set("needsExecutionTool", "false")
    files = ET.SubElement(cs, "SourceFiles")
    for name in source_files:
        ET.SubElement(files, "File", name=name)
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True), variables


def compiler():
    """The C compiler: ``$CC`` or gcc."""
    cc = os.environ.get("CC") or "gcc"
    path = shutil.which(cc)
    if path is None:
        raise BuildError(f"no C compiler: {cc!r} is not on PATH (install gcc, or set CC)")
    return path


def compile_binary(source_dir, out, cflags=CFLAGS, ldflags=LDFLAGS):
    """Compile every ``.c`` file of *source_dir* into the shared library *out*.

    Raises
    ------
    BuildError
        The compiler failed; the message holds its output.
    """
    source_dir, out = Path(source_dir), Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [compiler(), *cflags, "-I", str(source_dir),
           *sorted(str(p) for p in source_dir.glob("*.c")), "-o", str(out), *ldflags]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"compiling {out.name} failed ({' '.join(cmd)}):\n{proc.stderr.strip()}")
    return out


def build_native_fmu(model, out_dir, sources=None, validate=True):
    """Build the native FMU of *model* into *out_dir* and return its path.

    Parameters
    ----------
    model : str
        One of :data:`formation_fmu.build.python_fmus.MODELS`.
    out_dir : path
        Destination folder (created).
    sources : path, optional
        The ``fmu_sources`` folder (found automatically).
    validate : bool
        Run fmpy's validation and raise BuildError on problems.
    """
    if model not in MODELS:
        raise BuildError(f"unknown model {model!r}; known: {', '.join(MODELS)}")
    sources = find_sources(sources)
    files = native_files(model, sources)
    guid = native_guid(model, sources)
    c_files = sorted(n for n in files if n.endswith(".c"))
    xml, variables = model_description(model, sources, guid, c_files)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="formation_native_") as tmpd:
        tmp = Path(tmpd)
        src = tmp / "sources"
        src.mkdir()
        for name, path in files.items():
            shutil.copyfile(path, src / name)
        (src / "model_variables.h").write_text(variables_header(model, variables, guid))
        so = compile_binary(src, tmp / "binaries" / "linux64" / f"{model}.so")
        readme = Path(sources) / model / "README.md"
        if not readme.is_file():
            raise BuildError(f"{readme} is missing: every model states its equations there")
        doc = documentation_html(model, readme.read_text(), variables,
                                 built_with="as C99 sources and a linux64 binary (native)")
        target = out_dir / f"{model}.fmu"
        part = target.with_name(target.name + ".part")
        with zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as z:
            z.writestr("modelDescription.xml", xml)
            z.write(so, f"binaries/linux64/{model}.so")
            for p in sorted(src.iterdir()):
                z.write(p, f"sources/{p.name}")
            z.writestr("documentation/index.html", doc)
        part.replace(target)
    if validate:
        problems = validate_fmu_file(target)
        if problems:
            raise BuildError(f"{target}: fmpy validate reports:\n  " + "\n  ".join(problems))
    return target


def built_guid(fmu_path):
    """The guid in the modelDescription.xml of the FMU at *fmu_path*; None if unreadable."""
    try:
        with zipfile.ZipFile(fmu_path) as z:
            return ET.fromstring(z.read("modelDescription.xml")).get("guid")
    except (OSError, KeyError, zipfile.BadZipFile, ET.ParseError):
        return None


def ensure_native(build_dir="build", echo=print):
    """``<build_dir>/fmus-native``, its FMUs built where missing or built from other sources.

    An FMU is current when its guid is :func:`native_guid` of the sources now (the guid
    digests every source it is made from).
    """
    sources = find_sources()
    out = Path(build_dir) / "fmus-native"
    stale = tuple(m for m in MODELS if built_guid(out / f"{m}.fmu") != native_guid(m, sources))
    if stale:
        build_all_native(out, sources, models=stale, echo=echo)
    return out


def build_all_native(out_dir="build/fmus-native", sources=None, models=MODELS, validate=True,
                     echo=print, ssp_dir=None):
    """Build every native FMU; with *ssp_dir*, also ``<ssp_dir>/<scenario>-native.ssp``.

    Returns
    -------
    list of Path
    """
    paths = []
    for model in models:
        p = build_native_fmu(model, out_dir, sources, validate)
        if echo:
            echo(f"built {p}")
        paths.append(p)
    if ssp_dir is not None:
        from ..scenarios.shipped import SCENARIOS
        from ..ssp.archive import pack
        from ..ssp.writer import system_files
        for scenario in SCENARIOS.values():
            used = {c.model for c in scenario.components}
            if used <= set(models):
                p = pack(system_files(scenario), {m: Path(out_dir) / f"{m}.fmu" for m in used},
                         Path(ssp_dir) / f"{scenario.name}-native.ssp")
                if echo:
                    echo(f"built {p}")
                paths.append(p)
    return paths
