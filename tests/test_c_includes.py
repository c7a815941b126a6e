"""The C sources' includes: no circle, and one copy of each header.

Every ``#include "..."`` of fmu_sources/**/*.c and *.h and of the package's C files
(the runner's ``cosim/_steploop.c``) is read and resolved to the file it names (the
native FMUs' sources are flat in the FMU's ``sources/``: a name is a file name).  Two
graphs must be free of circles: the files' (a header guard would hide such a circle)
and the modules' (``fmi.c`` and ``fmi.h`` are one module, ``native_fmi/fmi``), where a
circle is two C files that need each other (``fmi.c`` <-> ``params.c``, through
``params.h`` including ``fmi.h``, before this test).
"""
import re
import subprocess
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"', re.M)
COMMENT = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)


def c_files(root=ROOT):
    """The C sources checked: fmu_sources' and the package's."""
    files = sorted((root / "fmu_sources").rglob("*.[ch]"))
    files += sorted((root / "src").rglob("*.[ch]"))
    return [f for f in files if ".venv" not in f.parts]


def generated_headers():
    """Headers the build writes (not in the tree): name -> the text the generator writes."""
    from formation_fmu.build import native_fmus
    return {"model_variables.h": native_fmus.variables_header("Model", (), "guid")}


def include_graphs(files, root, generated):
    """(file graph, module graph, unresolved): {name: set of names} each.

    Files are named by their path relative to *root* (modules without the suffix); an
    include resolves by file name among *files*, then among *generated* ({name: text},
    whose own includes are read too).
    """
    texts = {str(Path(f).relative_to(root)): Path(f).read_text() for f in files}
    resolve = {Path(name).name: name for name in sorted(texts, reverse=True)}
    texts.update(generated)
    resolve.update({name: name for name in generated})
    graph, modules, unresolved = {}, {}, set()
    for name, text in texts.items():
        mod = str(Path(name).with_suffix(""))
        graph.setdefault(name, set())
        modules.setdefault(mod, set())
        for inc in INCLUDE.findall(COMMENT.sub("", text)):
            target = resolve.get(Path(inc).name)
            if target is None:
                unresolved.add(f"{name}: {inc}")
                continue
            graph[name].add(target)
            other = str(Path(target).with_suffix(""))
            if other != mod:
                modules[mod].add(other)
    return graph, modules, unresolved


def circle(graph):
    """A circle of *graph* as a list of names, or None."""
    try:
        tuple(TopologicalSorter(graph).static_order())
    except CycleError as e:
        return e.args[1]
    return None


def test_every_include_names_a_file_of_the_tree():
    _, _, unresolved = include_graphs(c_files(), ROOT, generated_headers())
    assert not unresolved, f"includes naming no file of the tree: {sorted(unresolved)}"


@pytest.mark.parametrize("which", ("files", "modules"))
def test_no_include_circle(which):
    files, modules, _ = include_graphs(c_files(), ROOT, generated_headers())
    found = circle(files if which == "files" else modules)
    assert found is None, f"include circle among the C {which}: {' -> '.join(found)}"


def test_the_check_finds_the_circle_the_sources_had(tmp_path):
    """The layout before the fix (params.h including fmi.h, fmi.c including params.h)."""
    d = tmp_path / "fmu_sources" / "native_fmi"
    d.mkdir(parents=True)
    (d / "fmi.h").write_text('#include "fmi2Functions.h"\n')
    (d / "fmi2Functions.h").write_text("")
    (d / "fmi.c").write_text('#include "fmi.h"\n#include "params.h"\n')
    (d / "params.h").write_text('#include "fmi.h"\n')
    (d / "params.c").write_text('#include "params.h"\n')
    files, modules, unresolved = include_graphs(c_files(tmp_path), tmp_path, {})
    assert not unresolved and circle(files) is None
    assert set(circle(modules)) == {"fmu_sources/native_fmi/fmi", "fmu_sources/native_fmi/params"}


def test_the_package_c_files_are_found():
    names = {f.name for f in c_files()}
    assert {"_steploop.c", "fmi.c", "params.c", "shortest_repr.h", "plant.c"} <= names


def test_each_header_is_in_the_repository_once():
    """One copy of each vendored or shared header (the FMI 2.0 headers, the repr formatter)."""
    tracked = subprocess.run(["git", "ls-files", "*.h", "*.hpp"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.split()
    names = {}
    for path in tracked:
        names.setdefault(Path(path).name, []).append(path)
    twice = {n: p for n, p in names.items() if len(p) > 1}
    assert not twice, f"headers in the repository more than once: {twice}"
