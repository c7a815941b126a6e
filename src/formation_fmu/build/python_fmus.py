"""Build the FMUs of ``fmu_sources/`` with pythonfmu and complete their model description.

What pythonfmu 0.7.0 leaves out, this module adds (../shared/notes/toolchain-facts.md):

* ``UnitDefinitions`` and a ``unit`` on every Real variable;
* ``ModelStructure`` with ``Outputs`` and their true ``dependencies`` (none of
  the project's outputs depends directly on an input) and ``InitialUnknowns``;
* ``documentation/index.html`` with the model's equations and a variable table;
* ``binaries/linux64/<model>.so`` replaced by pythonfmu's wrapper library compiled
  from ``native/pythonfmu-export`` with fixes (:mod:`formation_fmu.build.wrapper`).

Bundling: pythonfmu copies project files into ``resources/`` and modules are
shared by name inside one process, so the core package is bundled as
``_formation_fmu_core_<hash>`` and the slave module as ``<model>_<hash>``, where
``<hash>`` is a digest of the sources.  FMUs from different versions of the
package can then be loaded side by side, and an installed ``formation_fmu`` in
the host Python is never used by an FMU.
"""
import hashlib
import html
import importlib.util
import os
import re
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

# Import the installed pythonfmu before any FMU runs in this process: an FMU
# puts its bundled copy of pythonfmu (without binaries) on sys.path, and a
# build that picked that copy up would make an FMU with no binaries.  (The
# runner does the same before it loads a pythonfmu FMU:
# formation_fmu.cosim.loader.installed_pythonfmu_first; this module is imported
# only by what builds.)
import pythonfmu.builder  # noqa: F401  (imported for its side effect on sys.modules)

from .._version import __version__
from ..errors import BuildError
from ..paths import CORE_DIR, find_sources  # noqa: F401  (part of this module's interface)

MODELS = ("RobotPlant", "FormationController", "LeaderTrajectory")
#: Models built when a system needs them, not by ``formation build``: the robot link's
#: transport delay offline (docs/hil.md, "Timing"; :func:`ensure_model`).
EXTRA_MODELS = ("TransportDelay",)


def source_digest(sources, core_dir=CORE_DIR):
    """Digest of the core package and the FMU sources (10 hex digits)."""
    h = hashlib.sha256(__version__.encode())
    for f in sorted(Path(core_dir).glob("*.py")) + sorted(Path(sources).glob("*/*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:10]


def _stage(model, sources, digest, tmp, core_dir=CORE_DIR):
    """Copy the core package and the model's script under version-specific names."""
    core_name = f"_formation_fmu_core_{digest}"
    core_dst = tmp / core_name
    core_dst.mkdir()
    for f in Path(core_dir).glob("*.py"):
        shutil.copy2(f, core_dst / f.name)
    text = (Path(sources) / model / f"{model}.py").read_text()
    if "formation_fmu.core" not in text:
        raise BuildError(f"{model}.py does not import formation_fmu.core")
    text = text.replace("formation_fmu.core", core_name)
    script = tmp / f"{model.lower()}_{digest}.py"
    script.write_text(text)
    return script, core_dst


def _load_variables(script, core_dst):
    """Import the staged script to read its ``VARIABLES`` table."""
    sys.path.insert(0, str(core_dst.parent))
    try:
        spec = importlib.util.spec_from_file_location(script.stem, script)
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
    finally:
        sys.path.remove(str(core_dst.parent))
    return mod.VARIABLES


def _forget(prefixes):
    """Drop staged modules from sys.modules (their folder is temporary)."""
    for name in [n for n in sys.modules if n.startswith(prefixes)]:
        del sys.modules[name]


def _units_xml(units):
    el = ET.Element("UnitDefinitions")
    for name, exps in units.items():
        u = ET.SubElement(el, "Unit", name=name)
        ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in exps.items()})
    return el


def complete_model_description(xml_bytes, variables, units):
    """Add units, dependencies and InitialUnknowns to pythonfmu's modelDescription.xml."""
    root = ET.fromstring(xml_bytes)
    by_name = {v.name: v for v in variables}
    used = {v.unit for v in variables if v.type == "Real"}
    missing = used - set(units)
    if missing:
        raise BuildError(f"units {sorted(missing)} are not in UNITS")
    # UnitDefinitions must come before LogCategories (fmpy's schema check)
    children = list(root)
    pos = next(i for i, c in enumerate(children) if c.tag not in ("CoSimulation", "ModelExchange"))
    root.insert(pos, _units_xml({k: units[k] for k in units if k in used}))
    outputs = []
    for index, sv in enumerate(root.find("ModelVariables"), start=1):
        v = by_name[sv.get("name")]
        real = sv.find("Real")
        if real is not None:
            real.set("unit", v.unit)
        if v.kind == "output":
            outputs.append(index)
    ms = root.find("ModelStructure")
    for child in list(ms):
        ms.remove(child)
    out_el = ET.SubElement(ms, "Outputs")
    for i in outputs:
        # No output depends directly on an input: empty dependency list.
        ET.SubElement(out_el, "Unknown", index=str(i), dependencies="")
    init_el = ET.SubElement(ms, "InitialUnknowns")
    for i in outputs:
        ET.SubElement(init_el, "Unknown", index=str(i), dependencies="")
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def documentation_html(model, readme_text, variables, built_with="with pythonfmu"):
    """index.html: the model's README (equations) and a table of its variables."""
    rows = "\n".join(
        f"<tr><td><code>{html.escape(v.name)}</code></td><td>{v.kind}</td>"
        f"<td>{html.escape(v.unit) or '-'}</td><td>{v.start!r}</td>"
        f"<td>{html.escape(v.description)}</td></tr>" for v in variables)
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{model}</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}
pre{{white-space:pre-wrap;background:#f6f6f6;padding:1em}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 6px}}</style>
</head><body>
<h1>{model}</h1>
<pre>{html.escape(readme_text)}</pre>
<h2>Variables</h2>
<table><tr><th>name</th><th>kind</th><th>unit</th><th>start</th><th>description</th></tr>
{rows}
</table>
<p>Built by formation-fmu {__version__} {built_with}.</p>
</body></html>
"""


def build_fmu(model, out_dir, sources=None, validate=True, core_dir=CORE_DIR):
    """Build one FMU into *out_dir* and return its path.

    Parameters
    ----------
    model : str
        One of :data:`MODELS`.
    out_dir : path
        Destination folder (created).
    sources : path, optional
        The ``fmu_sources`` folder (found automatically).
    validate : bool
        Run :func:`fmpy.validation.validate_fmu` and raise BuildError on problems.
    core_dir : path
        The core package to bundle (default: this package's ``core``); another
        folder builds an FMU of another version, as the bundling test does.
    """
    from pythonfmu.builder import FmuBuilder

    from ..core.fmi import UNITS

    sources = find_sources(sources)
    if model not in MODELS + EXTRA_MODELS:
        raise BuildError(f"unknown model {model!r}; known: {', '.join(MODELS + EXTRA_MODELS)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    digest = source_digest(sources, core_dir)
    with tempfile.TemporaryDirectory(prefix="formation_build_") as tmpd:
        tmp = Path(tmpd)
        script, core_dst = _stage(model, sources, digest, tmp, core_dir)
        _forget((core_dst.name, script.stem))
        variables = _load_variables(script, core_dst)
        doc = tmp / "doc"
        doc.mkdir()
        readme = Path(sources) / model / "README.md"
        if not readme.is_file():
            raise BuildError(f"{readme} is missing: every model states its equations there")
        (doc / "index.html").write_text(documentation_html(model, readme.read_text(), variables))
        raw = tmp / "raw" / f"{model}.fmu"
        raw.parent.mkdir()
        import logging
        logging.getLogger("pythonfmu").setLevel(logging.WARNING)
        FmuBuilder.build_FMU(script, dest=raw, project_files=[core_dst],
                             documentation_folder=doc,
                             canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        _forget((core_dst.name, script.stem))
        with zipfile.ZipFile(raw) as z:
            if not any(n.startswith("binaries/") for n in z.namelist()):
                raise BuildError(
                    f"{model}: pythonfmu copied no binaries: it was imported from "
                    f"{Path(sys.modules['pythonfmu'].__file__).parent}, an FMU's bundled copy "
                    "(an FMU ran in this process before formation_fmu.build.python_fmus was imported); "
                    "build in a fresh process")
        target = out_dir / f"{model}.fmu"
        # written under another name and renamed when complete: a build stopped
        # half-way (Ctrl-C) leaves no truncated FMU for the next run to trip over
        part = out_dir / f".{target.name}.part"
        try:
            with zipfile.ZipFile(raw) as zin, \
                    zipfile.ZipFile(part, "w", zipfile.ZIP_DEFLATED) as zout:
                for item in zin.infolist():
                    data = zin.read(item.filename)
                    if item.filename == "modelDescription.xml":
                        data = complete_model_description(data, variables, UNITS)
                    zout.writestr(item, data)
            # pythonfmu's linux64 library, replaced by the fixed one (clean exit, references)
            from .wrapper import fix_fmu
            fix_fmu(part)
            os.replace(part, target)
        finally:
            part.unlink(missing_ok=True)
    if validate:
        problems = validate_fmu_file(target)
        if problems:
            raise BuildError(f"{target}: fmpy validate reports:\n  " + "\n  ".join(problems))
    return target


def validate_fmu_file(path, display=None):
    """The problems of an FMU (an empty list when it is valid).

    The archive is checked first (:func:`formation_fmu.zipsafe.check_file`: a
    zip, confined, bounded): if that fails, its one problem is the list;
    otherwise fmpy's validation problems (among them fmpy's error when it
    cannot read the model description).  *display* names the FMU in the
    archive's message (default: *path*).
    """
    from fmpy.validation import validate_fmu

    from .. import zipsafe
    display = str(path) if display is None else display
    if not Path(path).is_dir():
        try:
            zipsafe.check_file(path, display)
        except zipsafe.ArchiveError as exc:
            return [str(exc)]
    return list(validate_fmu(str(path)))      # fmpy reports what it cannot read as problems


def build_all(out_dir="build/fmus", sources=None, models=MODELS, validate=True, echo=print,
              ssp_dir=None):
    """Build every FMU; return the list of paths.

    With *ssp_dir* (e.g. ``"build/ssp"``), also pack ``<ssp_dir>/<name>.ssp`` for
    every scenario of :data:`formation_fmu.scenarios.model.SCENARIOS` whose models were
    built (SystemStructure.ssd, .ssv files and resources/*.fmu); those paths
    are appended to the list.
    """
    paths = []
    for model in models:
        p = build_fmu(model, out_dir, sources, validate)
        if echo:
            echo(f"built {p}")
        paths.append(p)
    if ssp_dir is not None:
        paths += build_ssps(out_dir, ssp_dir, models, "", echo)
    return paths


def build_ssps(fmu_dir, ssp_dir, models, suffix="", echo=print):
    """``<ssp_dir>/<scenario><suffix>.ssp`` for every shipped scenario whose models are all
    among *models* (built in *fmu_dir*); the list of paths (both FMU kinds' builds)."""
    from ..scenarios.shipped import SCENARIOS
    from ..ssp.archive import build_ssp
    paths = []
    for scenario in SCENARIOS.values():
        if {c.model for c in scenario.components} <= set(models):
            p = build_ssp(scenario, ssp_dir, fmu_dir, name=scenario.name + suffix)
            if echo:
                echo(f"built {p}")
            paths.append(p)
    return paths


def bundled_digest(fmu_path):
    """The source digest an FMU was built from (read from its resources); None if unreadable."""
    try:
        with zipfile.ZipFile(fmu_path) as z:
            names = z.namelist()
    except zipfile.BadZipFile:          # e.g. truncated: built again
        return None
    for n in names:
        m = re.match(r"resources/_formation_fmu_core_([0-9a-f]+)/", n)
        if m:
            return m.group(1)
    return None


def ensure_built(build_dir="build", echo=print):
    """Build the FMUs and ``<build_dir>/ssp/paper.ssp`` if missing or built from other sources.

    Returns
    -------
    Path
        The paper's .ssp archive.
    """
    from ..scenarios.shipped import PAPER
    from ..ssp.archive import build_ssp
    build_dir = Path(build_dir)
    fmu_dir, ssp_dir = build_dir / "fmus", build_dir / "ssp"
    digest = source_digest(find_sources())
    stale = [m for m in MODELS if not (fmu_dir / f"{m}.fmu").is_file()
             or bundled_digest(fmu_dir / f"{m}.fmu") != digest]
    if stale:
        build_all(fmu_dir, models=tuple(stale), echo=echo)
    ssp = ssp_dir / f"{PAPER.name}.ssp"
    if stale or not ssp.is_file() or any(
            (fmu_dir / f"{m}.fmu").stat().st_mtime > ssp.stat().st_mtime for m in MODELS):
        build_ssp(PAPER, ssp_dir, fmu_dir)
        if echo:
            echo(f"built {ssp}")
    return ssp


def ensure_model(model, fmu_dir="build/fmus"):
    """``<fmu_dir>/<model>.fmu``, built when missing or built from other sources."""
    fmu = Path(fmu_dir) / f"{model}.fmu"
    if not fmu.is_file() or bundled_digest(fmu) != source_digest(find_sources()):
        build_fmu(model, fmu_dir)
    return fmu
