"""Hardening, paths (issue 9): a name read from a file never becomes a path unchecked.

The SSP's ``System/@name`` names the default output folder ``results/<name>``:
an absolute name or ``../`` wrote and overwrote results.csv, summary.json and
the figures outside ``results/``.  The name is now made into one safe folder
name (:func:`formation_fmu.paths.folder_name`); component names holding a
line break or another control character are refused when the SSP is read.
"""
import shutil

import pytest

from formation_fmu.cli import main
from formation_fmu.paths import folder_name


@pytest.fixture
def system_named(ssp_folder, tmp_path, monkeypatch):
    """A copy of the paper's folder whose System is named *name*, run from tmp_path."""
    def make(name):
        d = tmp_path / "system"
        shutil.copytree(ssp_folder, d)
        ssd = d / "SystemStructure.ssd"
        text = ssd.read_text()
        assert '<ssd:System name="paper"' in text
        ssd.write_text(text.replace('<ssd:System name="paper"', f'<ssd:System name="{name}"'))
        return d
    monkeypatch.chdir(tmp_path)
    return make


@pytest.mark.parametrize("name, folder", [
    ("../escape", "_escape"),
    ("../../../../../../tmp/escape", "_.._.._.._.._.._tmp_escape"),
    ("/abs/escape", "_abs_escape"),
    ("..", "system"),
    ("a/b", "a_b"),
    ("x" * 300, "x" * 100),
])
def test_the_system_name_becomes_one_folder_inside_results(system_named, tmp_path, capsys,
                                                           name, folder):
    if name.startswith("/"):
        name = str(tmp_path / name.lstrip("/"))     # outside results/, inside the test's folder
        folder = folder_name(name)
    system = system_named(name)
    before = set(tmp_path.iterdir())
    assert main(["run", str(system), "--stop-time", "0.002", "--no-progress"]) == 0
    assert set(tmp_path.iterdir()) - before == {tmp_path / "results"}
    assert [p.name for p in (tmp_path / "results").iterdir()] == [folder]
    assert (tmp_path / "results" / folder / "results.csv").is_file()
    out = capsys.readouterr().out
    assert f"wrote results/{folder}/" in out
    assert f"note: the system's name {name!r} is not a safe folder name; the results go to " \
           f"results/{folder}/" in out


@pytest.mark.parametrize("name, safe", [
    ("paper", "paper"), ("wedge_6-b.2", "wedge_6-b.2"), ("../x", "_x"), ("...", "system"),
    ("a\nb", "a_b"), ("a\\b", "a_b"), ("C:x", "C_x"), ("-rf", "-rf"), (".", "system"),
    ("  ", "_"), ("paper / copy", "paper_copy"), ("r\u00e9sum\u00e9", "r_sum_"),
])
def test_folder_name(name, safe):
    assert folder_name(name) == safe


@pytest.mark.parametrize("element, line", [("Component", 5), ("System", 3)])
@pytest.mark.parametrize("name", ["lead&#10;er", "lead&#13;er", "lead&#9;er", "lead\u0085er"])
def test_a_name_with_a_control_character_is_refused(system_named, capsys, element, line, name):
    from formation_fmu.ssp import validate_system
    system = system_named("paper")
    ssd = system / "SystemStructure.ssd"
    old = '="leader"' if element == "Component" else '<ssd:System name="paper"'
    new = f'="{name}"' if element == "Component" else f'<ssd:System name="{name}"'
    ssd.write_text(ssd.read_text().replace(old, new))
    problems = validate_system(system)
    assert problems and "control character" in problems[0]
    assert problems[0].startswith(f"{ssd}:{line}: {element} ")
    assert "\n" not in problems[0] and "\r" not in problems[0]
    assert main(["run", str(system), "--stop-time", "0.002", "--no-progress"]) == 2
