"""The package's layers (docs/architecture.md): no import circle, no import upwards.

Every ``import`` and ``from ... import`` of every module of ``src/formation_fmu``
and ``fmu_sources`` is read with :mod:`ast` (also the ones inside functions),
resolved to the module file it names, and checked against :data:`LAYERS`: a
module may import modules of its own unit (``ssp.reader`` -> ``ssp.writer``)
and of lower layers, nothing else.  A module missing from the table fails the
test, so a new module is placed in a layer when it is added.
"""
import ast
import sys
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "formation_fmu"

#: Lowest first: (units, what the layer does).  A unit is a top-level module or
#: subpackage of formation_fmu; "__init__" is the package itself (its lazy
#: ``simulate``).  docs/architecture.md's diagram is drawn from this table
#: (:func:`mermaid`; ``python tests/test_layers.py --write`` rewrites it).
LAYER_TABLE = (
    (("core",), "the mathematics: plant, law, leader (stdlib; pythonfmu glue in fmi.py)"),
    (("_version", "errors", "signals", "timegrid"), "the version; the error model; stop signals; the time grid"),
    (("inputs",), "files from outside: regular files only, every read bounded"),
    (("paths", "zipsafe", "diskcache"), "where the package's files are; zips from outside, bounded; the disk cache"),
    (("ssp",), "SSP 1.0 files to and from a System"),
    (("cosim", "scenarios"), "the co-simulation runner; systems as data and scenario files"),
    (("analysis", "build"), "formation metrics, figures; building the FMUs and .ssp archives"),
    (("external",), "other tools: libcosim, ecos, fmpy's master, the python-control model"),
    (("hil",), "hardware in the loop: real-time rigs, robots over UDP"),
    (("view",), "the live view in the browser and the replay of a run (websockets)"),
    (("pipeline",), "the run path of formation run: build, read, run, metrics, report"),
    (("studies",), "many runs: sweeps on dask, the paper's ablations, convergence"),
    (("cli", "__init__"), "the formation command; formation_fmu.simulate"),
)
LAYERS = tuple(units for units, _ in LAYER_TABLE)
LAYER = {unit: i for i, units in enumerate(LAYERS) for unit in units}
#: The only third-party package core may import (core/fmi.py, the FMU glue).
CORE_THIRD_PARTY = {"pythonfmu"}


def _module_name(path):
    """``src/formation_fmu/ssp/reader.py`` -> ``formation_fmu.ssp.reader``."""
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def _is_module(dotted):
    """Whether ``formation_fmu.x.y`` is a module file or a package of the source tree."""
    p = PACKAGE.parent.joinpath(*dotted.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def _imports(path, name):
    """Every module *path* (module *name*) imports: ``[(dotted name, line)]``."""
    is_pkg = path.name == "__init__.py"
    tree = ast.parse(path.read_text(), str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            subs = [f"{mod}.{a.name}" for a in node.names if _is_module(f"{mod}.{a.name}")]
            out += [(s, node.lineno) for s in subs]
            if len(subs) < len(node.names):
                out.append((mod, node.lineno))
    return out


def _unit(dotted):
    parts = dotted.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _package_graph():
    graph = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        name = _module_name(path)
        graph[name] = (path, [(m, line) for m, line in _imports(path, name)
                              if m == "formation_fmu" or m.startswith("formation_fmu.")])
    return graph


GRAPH = _package_graph()


def test_every_module_has_a_layer():
    missing = sorted({_unit(n) for n in GRAPH} - set(LAYER))
    assert not missing, (f"modules without a layer: {missing}; add them to LAYERS in "
                         "tests/test_layers.py and to docs/architecture.md")


def test_no_import_upwards_or_sideways():
    wrong = []
    for name, (path, imports) in GRAPH.items():
        unit = _unit(name)
        for target, line in imports:
            other = _unit(target)
            if other != unit and LAYER.get(other, -1) >= LAYER.get(unit, -1):
                wrong.append(f"{path.relative_to(ROOT)}:{line}: {name} (layer "
                             f"{LAYER.get(unit)}) imports {target} (layer {LAYER.get(other)})")
    assert not wrong, "\n".join(wrong)


def mermaid():
    """The layer diagram of docs/architecture.md, drawn from :data:`LAYER_TABLE`."""
    lines = ["```mermaid", "flowchart BT"]
    ids = []
    for i, (units, job) in enumerate(LAYER_TABLE):
        names = ", ".join(f"{u}/" if (PACKAGE / u).is_dir() else u for u in units)
        ids.append(f"L{i}")
        lines.append(f'    L{i}["<b>{names}</b><br/>{job}"]')
    lines += [f"    {upper} --> {lower}" for lower, upper in zip(ids, ids[1:])]
    lines.append("```")
    return "\n".join(lines) + "\n"


ARCHITECTURE = ROOT / "docs" / "architecture.md"


def _docs_diagram(text):
    start = text.index("```mermaid")
    return start, text.index("```\n", start + 3) + 4


def test_the_docs_diagram_is_the_layer_table():
    text = ARCHITECTURE.read_text()
    start, end = _docs_diagram(text)
    assert text[start:end] == mermaid(), ("docs/architecture.md's diagram differs from "
                                          "LAYER_TABLE: run python tests/test_layers.py --write")


def test_no_import_circle():
    sorter = TopologicalSorter({n: {m for m, _ in imps} for n, (_, imps) in GRAPH.items()})
    try:
        sorter.prepare()
    except CycleError as exc:
        pytest.fail(f"import circle: {' -> '.join(exc.args[1])}")


def test_core_imports_only_the_standard_library():
    wrong = []
    for path in sorted((PACKAGE / "core").glob("*.py")):
        for target, line in _imports(path, _module_name(path)):
            top = target.split(".")[0]
            if target.startswith("formation_fmu."):
                ok = target.startswith("formation_fmu.core")
            else:
                ok = top in sys.stdlib_module_names or top in CORE_THIRD_PARTY
            if not ok:
                wrong.append(f"{path.relative_to(ROOT)}:{line}: {target}")
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("script", sorted((ROOT / "fmu_sources").glob("*/*.py")),
                         ids=lambda p: p.stem)
def test_fmu_sources_import_only_core(script):
    """An FMU bundles core only: its script may import no other part of formation_fmu."""
    names = [m for m, _ in _imports(script, "fmu_sources." + script.stem)]
    ours = [m for m in names if m.split(".")[0] == "formation_fmu"]
    assert ours and all(m.startswith("formation_fmu.core") for m in ours), ours


@pytest.mark.parametrize("source, expected", [
    ("from . import reader\n", {"formation_fmu.ssp.reader"}),
    ("from .errors import SSPError\n", {"formation_fmu.ssp.errors"}),
    ("from ..paths import find_sources\n", {"formation_fmu.paths"}),
    ("from .. import __version__\n", {"formation_fmu"}),
    ("def f():\n    from ..cosim import simulate\n", {"formation_fmu.cosim"}),
    ("import formation_fmu.core.plant\n", {"formation_fmu.core.plant"}),
])
def test_imports_are_resolved(tmp_path, source, expected):
    """The checker itself: relative, lazy and package imports land on the right module."""
    path = tmp_path / "mod.py"
    path.write_text(source)
    assert {m for m, _ in _imports(path, "formation_fmu.ssp.mod")} == expected


def _module_file(dotted):
    """The source file of the package's module ``formation_fmu.x.y``, or None."""
    p = PACKAGE.parent.joinpath(*dotted.split("."))
    for f in (p.with_suffix(".py"), p / "__init__.py"):
        if f.is_file():
            return f
    return None


def _defined_names(path):
    """The names *path* binds at its top level (in ``if``/``try`` blocks too), or None when it
    cannot say (``import *``, a module ``__getattr__``)."""
    names = set()

    def walk(body):
        for node in body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(node.name)
            elif isinstance(node, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
                for target in (node.targets if isinstance(node, ast.Assign) else [node.target]):
                    names.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
            elif isinstance(node, (ast.Import, ast.ImportFrom)):
                for a in node.names:
                    names.add(a.asname or a.name.split(".")[0])
            elif isinstance(node, (ast.If, ast.Try, ast.With, ast.For)):
                walk(node.body + node.orelse + getattr(node, "finalbody", [])
                     + [n for h in getattr(node, "handlers", []) for n in h.body])
    walk(ast.parse(path.read_text(), str(path)).body)
    return None if "*" in names or "__getattr__" in names else names


def _missing_names(path, name):
    """``from formation_fmu.X import n`` in *path* (module *name*; lazy imports too) where X does
    not define n and has no submodule n: ``[(line, "X.n")]``."""
    is_pkg = path.name == "__init__.py"
    missing = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level:
            base = name.split(".") if is_pkg else name.split(".")[:-1]
            base = base[:len(base) - (node.level - 1)]
            mod = ".".join(base + ([node.module] if node.module else []))
        else:
            mod = node.module or ""
        source = _module_file(mod) if mod.split(".")[0] == "formation_fmu" else None
        defined = _defined_names(source) if source else None
        if defined is None:
            continue
        missing += [(node.lineno, f"{mod}.{a.name}") for a in node.names
                    if a.name not in defined and not _module_file(f"{mod}.{a.name}")]
    return missing


@pytest.mark.parametrize("path", sorted(PACKAGE.rglob("*.py")) + sorted(
    (ROOT / "tests").glob("*.py")) + sorted((ROOT / "benchmarks").glob("*.py")),
    ids=lambda p: str(p.relative_to(ROOT)))
def test_every_imported_name_is_defined(path):
    """Every ``from formation_fmu... import name``, lazy ones inside functions too, names what
    that module defines: a function moved to another module leaves no caller behind (an
    import inside a function fails only when the function runs)."""
    name = _module_name(path) if PACKAGE in path.parents else path.stem
    assert _missing_names(path, name) == []


def test_a_name_that_moved_is_found(tmp_path):
    """The checker itself: a lazy import of a name its module no longer has is reported."""
    path = tmp_path / "mod.py"
    path.write_text("def f():\n    from ..scenarios.reader import ScenarioFileError, nothing_here\n"
                    "from ..ssp import names\nfrom ..ssp.names import NS\n")
    assert _missing_names(path, "formation_fmu.hil.mod") == [
        (2, "formation_fmu.scenarios.reader.nothing_here")]


#: Rows of docs/architecture.md's module table that are not modules of the package.
OUTSIDE = (
    ("fmu_sources/<Model>/", "one FMU: `<Model>.py` (thin wrapper) and `README.md` (equations)"),
    ("fmu_sources/<Model>/c/", "the native FMU: the C port of its core module(s) and `<Model>.c` "
     "(docs/native.md)"),
    ("fmu_sources/native_fmi/", "the native FMUs' shared FMI 2.0 layer (fmi2 headers, fmi.c, "
     "fmi_state.c, fmi_refused.c, params.c); `shortest_repr.h`, the one C formatter of doubles (also `_steploop.c`'s); "
     "the FMI 3.0 FMUs' layer over it (fmi3 headers, fmi3.c, fmi3_refused.c)"),
)


def _job(path):
    """A module's job: the first sentence of its docstring, on one line."""
    doc = ast.get_docstring(ast.parse(path.read_text())) or ""
    first = " ".join(doc.split("\n\n", 1)[0].split())
    return first.replace("|", "\\|")


def module_table():
    """docs/architecture.md's module table: every module and its docstring's first paragraph."""
    lines = ["| module | its job |", "|---|---|"]
    for path in sorted(PACKAGE.rglob("*.py")):
        lines.append(f"| `{path.relative_to(PACKAGE)}` | {_job(path)} |")
    lines += [f"| `{name}` | {job} |" for name, job in OUTSIDE]
    return "\n".join(lines) + "\n"


def _docs_table(text):
    start = text.index("| module | its job |")
    end = text.index("\n\n", start) + 1
    return start, end


def test_the_docs_module_table_is_every_module_and_its_docstring():
    text = ARCHITECTURE.read_text()
    start, end = _docs_table(text)
    assert text[start:end] == module_table(), ("docs/architecture.md's module table differs "
                                               "from the modules' docstrings: run python "
                                               "tests/test_layers.py --write")


# -- sizes: modules that fit their job (issue 19) -----------------------------------------
#: [lines] at most in a module, and in one class or function of it.
MAX_MODULE, MAX_DEFINITION = 600, 250
SIZED = sorted(p for root in (PACKAGE, ROOT / "fmu_sources") for p in root.rglob("*.py"))
#: The FMI standard's headers, vendored as published (not the project's modules).
VENDORED = {f"fmi{v}{name}.h" for v in "23"
            for name in ("Functions", "FunctionTypes", "TypesPlatform", "PlatformTypes")}
#: The project's own C modules: the line limit only.
C_SIZED = sorted(p for root in (PACKAGE, ROOT / "fmu_sources", ROOT / "tests" / "native")
                 for ext in ("*.c", "*.h") for p in root.rglob(ext) if p.name not in VENDORED)


def _too_long(path):
    """The module's own length and each definition longer than the limits, as readable lines
    (a C file: its length only)."""
    text = path.read_text(encoding="utf-8")
    where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
    found = []
    if text.count("\n") > MAX_MODULE:
        found.append(f"{where}: {text.count(chr(10))} lines (at most {MAX_MODULE})")
    if path.suffix != ".py":
        return found
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            length = node.end_lineno - node.lineno + 1
            if length > MAX_DEFINITION:
                found.append(f"{where}:{node.lineno}: {node.name} {length} lines "
                             f"(at most {MAX_DEFINITION})")
    return found


def test_modules_classes_and_functions_within_the_limits():
    assert len(SIZED) > 50 and len(C_SIZED) > 15     # the package and the FMU sources found
    assert [line for path in SIZED + C_SIZED for line in _too_long(path)] == []


def test_the_limits_catch_a_long_module_and_a_long_function(tmp_path):
    body = "".join(f"    x{i} = {i}\n" for i in range(MAX_DEFINITION))
    path = tmp_path / "sample.py"
    path.write_text("def f():\n" + body + "\n" * (MAX_MODULE - MAX_DEFINITION))
    found = _too_long(path)
    assert [line.split(": ", 1)[1] for line in found] == [
        f"{MAX_MODULE + 1} lines (at most {MAX_MODULE})",
        f"f {MAX_DEFINITION + 1} lines (at most {MAX_DEFINITION})"]


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    text = ARCHITECTURE.read_text()
    start, end = _docs_diagram(text)
    text = text[:start] + mermaid() + text[end:]
    start, end = _docs_table(text)
    ARCHITECTURE.write_text(text[:start] + module_table() + text[end:])
    print(f"wrote {ARCHITECTURE}")
