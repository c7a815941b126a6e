"""Hardening, fuzz section (issue 9): the SSP reader on mutated files and archives.

Property: whatever the mutation, :func:`~formation_fmu.ssp.validate_system`
returns a list of one-line messages that name the file (never raises), and
:func:`~formation_fmu.ssp.read_system` either returns a System or raises
:class:`~formation_fmu.ssp.SSPError`, and it raises exactly when the
validation found a problem.  The examples start from the paper's system
(the committed ``ssp/`` folder and the FMUs built for the session) and change
one to three things: an attribute set to a hostile value, an element removed
or duplicated, bytes cut or inserted, a zip entry renamed, corrupted or made a
bomb.  Hypothesis is derandomized (the same examples in every run).
"""
import shutil
import warnings
import zipfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st
from lxml import etree

from formation_fmu.ssp import SSPError, read_system, validate_system

ROOT = Path(__file__).resolve().parents[1]
SSP = ROOT / "ssp"
FILES = sorted(p.name for p in SSP.iterdir() if p.suffix in (".ssd", ".ssv"))

#: Values an attacker or a careless editor puts into an attribute.
HOSTILE = ["", " ", "0", "-1", "1e400", "nan", "inf", "-0", "2147483648", "1099511627779",
           "-2147483649", "9" * 400, "true", "yes", "../x.fmu", "../../etc/passwd",
           "/etc/passwd", "file:///etc/passwd", "file:resources/../../x.fmu",
           "http://127.0.0.1:9/x.fmu", "resources/Missing.fmu", "lead,er", "lead\ner",
           "\u202e", "x" * 5000, "leader", "follower1.x",
           "application/x-ssp-parameter-set", "SSD", "component", "Real", "Integer"]

SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture,
                                           HealthCheck.too_slow])


def _mutate_xml(data, ops):
    """Apply *ops* to the XML bytes *data*: (kind, element index, attribute index, value)."""
    try:
        root = etree.fromstring(data)
    except etree.XMLSyntaxError:
        return data
    for kind, i, j, value in ops:
        elements = list(root.iter())
        el = elements[i % len(elements)]
        if kind == "set" and el.attrib:
            el.set(sorted(el.attrib)[j % len(el.attrib)], value)
        elif kind == "add":
            el.set(["name", "source", "value", "kind", "type", "startTime", "stopTime",
                    "prefix", "unit"][j % 9], value)
        elif kind == "drop-attribute" and el.attrib:
            del el.attrib[sorted(el.attrib)[j % len(el.attrib)]]
        elif kind == "remove" and el.getparent() is not None:
            el.getparent().remove(el)
        elif kind == "duplicate" and el.getparent() is not None:
            el.addnext(etree.fromstring(etree.tostring(el)))
        elif kind == "text":
            el.text = value
    return etree.tostring(root, xml_declaration=True, encoding="UTF-8")


def _mutate_bytes(data, cut, insert):
    """Cut a slice out of *data* and insert bytes at its place."""
    a = cut[0] % (len(data) + 1)
    b = min(len(data), a + cut[1])
    return data[:a] + insert + data[b:]


#: Text an XML attribute can hold (no control character but tab and line feed).
TEXT = st.text(st.characters(blacklist_categories=("Cs", "Cc")) | st.sampled_from("\t\n"),
               max_size=30)
XML_OPS = st.lists(st.tuples(st.sampled_from(["set", "add", "drop-attribute", "remove",
                                              "duplicate", "text"]),
                             st.integers(0, 2000), st.integers(0, 20),
                             st.sampled_from(HOSTILE) | TEXT),
                   min_size=1, max_size=3)
BYTE_OPS = st.one_of(st.none(), st.tuples(st.tuples(st.integers(0, 40000), st.integers(0, 64)),
                                          st.binary(max_size=16)))


def check_property(path):
    """validate_system never raises; read_system raises SSPError exactly when it reports."""
    problems = validate_system(path)
    assert isinstance(problems, list)
    event("problems" if problems else "clean")
    for p in problems:
        assert isinstance(p, str) and p.startswith(str(path)), p      # it names the file
        assert "\n" not in p, p
        assert "Traceback" not in p
    try:
        system = read_system(path)
    except SSPError as exc:
        assert problems, f"read_system raised but validate_system found nothing: {exc}"
        assert "\n" not in str(exc)
        return problems
    if system.workdir is not None:
        system.workdir.cleanup()
    assert problems == [], problems
    return problems


@pytest.fixture
def folder(tmp_path, fmus):
    d = tmp_path / "system"
    shutil.copytree(SSP, d)
    (d / "resources").mkdir()
    for p in fmus.values():
        shutil.copy(p, d / "resources" / p.name)
    return d


@SETTINGS
@given(name=st.sampled_from(FILES), ops=XML_OPS, raw=BYTE_OPS)
def test_mutated_ssd_and_ssv_files(folder, name, ops, raw):
    path = folder / name
    original = path.read_bytes()
    try:
        mutated = _mutate_xml(original, ops)
        if raw is not None:
            mutated = _mutate_bytes(mutated, *raw)
        path.write_bytes(mutated)
        check_property(folder)
    finally:
        path.write_bytes(original)


#: An .ssp entry mutation: (what, entry index, bytes); applied to the paper's archive.
ZIP_OPS = st.lists(st.tuples(st.sampled_from(["rename", "drop", "corrupt", "truncate",
                                              "duplicate", "bomb"]),
                             st.integers(0, 100),
                             st.sampled_from(["../x", "/abs/x", "a\\b", "C:/x", "./SystemStructure.ssd",
                                              "resources/", "resources/../../x.fmu",
                                              "SystemStructure.ssd", "resources/RobotPlant.fmu",
                                              "x" * 300])),
                   min_size=1, max_size=2)


def _rebuild(src, dst, ops):
    with zipfile.ZipFile(src) as z:
        entries = [(i.filename, z.read(i)) for i in z.infolist()]
    bombs = []
    for what, i, text in ops:
        k = i % len(entries)
        name, data = entries[k]
        if what == "rename":
            entries[k] = (text, data)
        elif what == "drop":
            entries.pop(k)
        elif what == "corrupt":
            entries[k] = (name, _mutate_bytes(data, (i * 997, 8), b"\xff" * 8))
        elif what == "truncate":
            entries[k] = (name, data[:len(data) // 2])
        elif what == "duplicate":
            entries.append((name, data))
        elif what == "bomb":
            bombs.append(name)
        if not entries:
            break
    with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as z, warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)         # "Duplicate name": wanted here
        for name, data in entries:
            z.writestr(name, data)
    for name in bombs:       # declare 3 GiB for that entry in the central directory
        raw = bytearray(dst.read_bytes())
        pos = raw.find(b"PK\x01\x02")
        while pos >= 0:
            nlen = int.from_bytes(raw[pos + 28:pos + 30], "little")
            if bytes(raw[pos + 46:pos + 46 + nlen]) == name.encode():
                raw[pos + 24:pos + 28] = (3 * 2**30).to_bytes(4, "little")
            pos = raw.find(b"PK\x01\x02", pos + 4)
        dst.write_bytes(bytes(raw))
    return dst


@SETTINGS
@given(ops=ZIP_OPS, raw=BYTE_OPS)
def test_mutated_ssp_archives(paper_ssp, tmp_path, ops, raw):
    path = _rebuild(paper_ssp, tmp_path / "mutated.ssp", ops)
    if raw is not None:
        path.write_bytes(_mutate_bytes(path.read_bytes(), *raw))
    check_property(path)


# -- paths: a name from a file as a folder ---------------------------------------------------
@settings(max_examples=300, deadline=None, derandomize=True, database=None)
@given(name=st.text(max_size=300) | st.sampled_from(["..", ".", "../x", "/", "//x", "a/../..",
                                                      "\\..\\x", "C:\\x", "~", "$HOME"]))
def test_folder_name_stays_one_folder_inside(name):
    from formation_fmu.paths import MAX_FOLDER_NAME, folder_name
    safe = folder_name(name)
    assert 0 < len(safe) <= MAX_FOLDER_NAME and not safe.startswith(".")
    assert set(safe) <= set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_.-")
    root = Path("/results")
    assert (root / safe).resolve().parent == root


# -- archives: any bytes given to zipsafe ----------------------------------------------------
@SETTINGS
@given(cut=st.tuples(st.integers(0, 4000), st.integers(0, 64)), insert=st.binary(max_size=32))
def test_zipsafe_on_mutated_zips(tmp_path_factory, cut, insert):
    from formation_fmu import zipsafe
    d = tmp_path_factory.mktemp("z")
    good = d / "good.zip"
    with zipfile.ZipFile(good, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", b"<fmiModelDescription/>" * 20)
        z.writestr("resources/a.txt", b"a" * 3000)
        z.writestr("binaries/linux64/x.so", bytes(range(256)) * 4)
    bad = d / "bad.zip"
    bad.write_bytes(_mutate_bytes(good.read_bytes(), cut, insert))
    try:
        zipsafe.extract(bad, d / "out")
        zipsafe.read(bad, "modelDescription.xml")
    except zipsafe.ArchiveError as exc:
        assert str(exc).startswith(str(bad)) and "\n" not in str(exc)
    for p in (d / "out").rglob("*") if (d / "out").exists() else ():
        assert (d / "out").resolve() in p.resolve().parents
