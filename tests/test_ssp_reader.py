"""The SSP reader: the paper's system read back, and every kind of bad input."""
import gc
import math
import re
import shutil
import stat
import time
import zipfile
from pathlib import Path

import pytest

from formation_fmu.scenarios.shipped import PAPER
from formation_fmu.ssp import SSPError, read_system, validate_system
from formation_fmu.ssp.archive import pack
from formation_fmu.ssp.writer import write_ssp_folder

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def paper_dir(tmp_path_factory, fmu_dir):
    """A folder with the paper's SSD, .ssv files and resources/*.fmu."""
    d = tmp_path_factory.mktemp("paper")
    write_ssp_folder(PAPER, d)
    (d / "resources").mkdir()
    for f in fmu_dir.glob("*.fmu"):
        shutil.copy2(f, d / "resources" / f.name)
    return d


def _zip_folder(folder, out):
    files = {p.relative_to(folder).as_posix(): p.read_bytes()
             for p in sorted(folder.rglob("*")) if p.is_file() and p.parent == folder}
    fmus = {p.stem: p for p in (folder / "resources").glob("*.fmu")}
    return pack(files, fmus, out)


@pytest.fixture(scope="module")
def paper_ssp(paper_dir, tmp_path_factory):
    return _zip_folder(paper_dir, tmp_path_factory.mktemp("ssp") / "paper.ssp")


# -- happy path ---------------------------------------------------------------
def _check_paper(system):
    assert system.name == "paper"
    assert list(system.components) == ["leader", "follower1", "follower2",
                                       "controller1", "controller2"]
    f2 = system.components["follower2"].parameters
    assert (f2["x0"], f2["y0"], f2["theta0"], f2["seed"]) == (1.0, 0.5, 0.0, 2)
    assert type(f2["seed"]) is int
    assert system.components["follower1"].parameters["y0"] == -0.5
    assert system.components["controller1"].parameters["phi_d"] == math.pi / 4
    assert system.components["controller2"].parameters["phi_d"] == -math.pi / 4
    assert system.components["controller2"].parameters["k3"] == 0.002
    assert system.components["leader"].parameters == {
        "profile": 0, "x0": 0.0, "y0": 0.0, "theta0": 0.0, "v_ref": 1.0}
    assert len(system.connections) == 28
    c = system.connections[0]
    assert (c.start_element, c.start_connector, c.end_element, c.end_connector) == (
        "leader", "x", "controller1", "x_l")
    assert system.experiment.start_time == 0.0
    assert system.experiment.stop_time == 20.0
    assert system.experiment.step_size == 0.001
    models = {n: c.model for n, c in system.components.items()}
    assert models == {"leader": "LeaderTrajectory", "follower1": "RobotPlant",
                      "follower2": "RobotPlant", "controller1": "FormationController",
                      "controller2": "FormationController"}
    for comp in system.components.values():
        assert Path(comp.fmu).is_file()
    tau = next(x for x in system.components["follower1"].connectors if x.name == "tau_l")
    assert (tau.kind, tau.type, tau.unit) == ("input", "Real", "N.m")


def test_reads_the_ssp_archive(paper_ssp):
    system = read_system(paper_ssp)
    _check_paper(system)
    assert system.path == paper_ssp
    assert validate_system(paper_ssp) == []


def test_reads_a_folder_and_an_ssd_file(paper_dir):
    _check_paper(read_system(paper_dir))
    _check_paper(read_system(paper_dir / "SystemStructure.ssd"))


def test_reads_the_committed_folder_with_fmu_search(fmu_dir):
    system = read_system(ROOT / "ssp", fmu_search=[fmu_dir])
    _check_paper(system)
    assert system.components["leader"].fmu == fmu_dir / "LeaderTrajectory.fmu"
    assert validate_system(ROOT / "ssp", fmu_search=[fmu_dir]) == []


def test_extraction_folder_lives_as_long_as_the_system(paper_ssp):
    system = read_system(paper_ssp)
    fmu = Path(system.components["leader"].fmu)
    assert fmu.is_file()
    folder = Path(system.workdir.name)
    del system
    gc.collect()
    assert not folder.exists()


def test_default_fmu_search_is_build_fmus_for_folders_only(paper_dir, fmu_dir, tmp_path,
                                                          monkeypatch):
    (tmp_path / "build").mkdir()
    shutil.copytree(fmu_dir, tmp_path / "build" / "fmus")
    monkeypatch.chdir(tmp_path)
    system = read_system(ROOT / "ssp")
    assert Path(system.components["leader"].fmu) == Path("build/fmus/LeaderTrajectory.fmu")
    with pytest.raises(SSPError, match="not found"):
        read_system(ROOT / "ssp", fmu_search=())
    # an archive without its FMUs does not silently pick up build/fmus
    ssp = pack({SSD: (ROOT / "ssp" / SSD).read_bytes()}, {}, tmp_path / "bare.ssp")
    with pytest.raises(SSPError, match="is not in the archive"):
        read_system(ssp)
    with pytest.raises(SSPError, match="is not in the archive"):
        read_system(ssp, fmu_search=["build/fmus"])


def test_without_fmu_checks_names_come_from_the_ssd(paper_dir):
    system = read_system(paper_dir, check_fmus=False)
    assert system.components["controller1"].parameters["rho_d"] == 2.0
    assert system.components["leader"].model is None


def _edit(folder, name, old, new, count=1):
    p = folder / name
    text = p.read_text()
    assert text.count(old) >= 1, (name, old)
    p.write_text(text.replace(old, new, count))


@pytest.fixture
def work(paper_dir, tmp_path):
    """A private copy of the paper folder to break."""
    d = tmp_path / "sys"
    shutil.copytree(paper_dir, d)
    return d


BINDING = '<ssd:ParameterBinding type="application/x-ssp-parameter-set" source="follower2.ssv"/>'


def test_inline_and_system_level_bindings_in_ssp_order(work):
    # component-level: file, then inline (later wins); system-level wins over both
    _edit(work, "SystemStructure.ssd", BINDING, BINDING + """
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="inline">
                <ssv:Parameters>
                  <ssv:Parameter name="x0"><ssv:Real value="3.5"/></ssv:Parameter>
                  <ssv:Parameter name="y0"><ssv:Real value="7.25"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>""")
    _edit(work, "SystemStructure.ssd", "    <ssd:Elements>", """    <ssd:ParameterBindings>
      <ssd:ParameterBinding prefix="follower2.">
        <ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="top">
            <ssv:Parameters>
              <ssv:Parameter name="y0"><ssv:Real value="-4.0"/></ssv:Parameter>
            </ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>
    <ssd:Elements>""")
    p = read_system(work).components["follower2"].parameters
    assert (p["x0"], p["y0"], p["seed"]) == (3.5, -4.0, 2)


def test_input_start_value_from_a_binding(work):
    # SSP 1.0 connectors have no start attribute: an input's start value is a binding
    _edit(work, "follower1.ssv", "  </ssv:Parameters>",
          '    <ssv:Parameter name="f1_ext"><ssv:Real value="0.25" unit="m/s2"/></ssv:Parameter>\n'
          "  </ssv:Parameters>")
    assert read_system(work).components["follower1"].parameters["f1_ext"] == 0.25


def test_osp_step_is_used_without_the_projects_annotation(work):
    _edit(work, "SystemStructure.ssd", 'type="org.formation-fmu.experiment"',
          'type="org.example.other"')
    _edit(work, "SystemStructure.ssd", 'baseStepSize="0.001"', 'baseStepSize="0.002"')
    assert read_system(work).experiment.step_size == 0.002


# -- bad input ----------------------------------------------------------------
SSD = "SystemStructure.ssd"
CON_X = 'startElement="leader" startConnector="x" endElement="controller1" endConnector="x_l"'


def _ssd_edit(old, new):
    return lambda d: _edit(d, SSD, old, new)


def _ssv_edit(name, old, new):
    return lambda d: _edit(d, name, old, new)


BILLION_LAUGHS = ('<?xml version="1.0"?>\n<!DOCTYPE lolz [\n <!ENTITY lol "lol">\n'
                  + "".join(f' <!ENTITY lol{i} "{("&lol%s;" % (i - 1 if i > 1 else "")) * 10}">\n'
                            for i in range(1, 10))
                  + ']>\n<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/'
                  'SystemStructureParameterValues" version="1.0" name="&lol9;">'
                  '<ssv:Parameters/></ssv:ParameterSet>\n')


def _replace_file(name, text):
    return lambda d: (d / name).write_text(text)


def _prepend_doctype(name, doctype):
    def f(d):
        text = (d / name).read_text()
        head, rest = text.split("\n", 1)
        (d / name).write_text(head + "\n" + doctype + "\n" + rest)
    return f


def _declare_connector(component, connector_xml):
    anchor = f'source="resources/{component}'
    def f(d):
        text = (d / SSD).read_text()
        i = text.index(anchor)
        j = text.index("<ssd:Connectors>", i) + len("<ssd:Connectors>")
        (d / SSD).write_text(text[:j] + connector_xml + text[j:])
    return f


FOLDER_CASES = [
    # (id, break the folder, read_system kwargs, file, needles)
    ("malformed-ssd", _ssd_edit("</ssd:Elements>", "</ssd:Elementz>"), {}, SSD,
     ["malformed XML"]),
    ("malformed-ssv", _ssv_edit("leader.ssv", "</ssv:Parameters>", ""), {}, "leader.ssv",
     ["malformed XML"]),
    ("billion-laughs-ssv", _replace_file("follower1.ssv", BILLION_LAUGHS), {}, "follower1.ssv",
     ["entity"]),
    ("billion-laughs-ssd", _prepend_doctype(SSD, '<!DOCTYPE x [<!ENTITY a "aaaa">'
                                            '<!ENTITY b "&a;&a;&a;&a;">]>'), {}, SSD,
     ["entity"]),
    ("external-entity", _prepend_doctype(SSD, '<!DOCTYPE x [<!ENTITY e SYSTEM '
                                         '"file:///etc/passwd">]>'), {}, SSD, ["entity"]),
    ("schema", _ssd_edit('kind="output"', 'kind="sideways"'), {}, SSD,
     ["not valid SSP 1.0", "sideways"]),
    ("wrong-root", _replace_file(SSD, '<?xml version="1.0"?>\n<fmiModelDescription/>\n'), {},
     SSD, ["not ssd:SystemStructureDescription"]),
    ("unknown-component", _ssd_edit(CON_X, CON_X.replace('"leader"', '"leeder"')), {}, SSD,
     ["unknown component 'leeder'"]),
    ("undeclared-connector", _ssd_edit(CON_X, CON_X.replace('"x"', '"v_in"')), {}, SSD,
     ["unknown connector leader.v_in"]),
    ("connector-not-in-fmu", _declare_connector(
        "LeaderTrajectory", '<ssd:Connector name="speed" kind="output"><ssc:Real/></ssd:Connector>'),
     {}, SSD, ["unknown connector", "'speed'"]),
    ("connector-causality", _declare_connector(
        "LeaderTrajectory", '<ssd:Connector name="v_in" kind="output"><ssc:Real/></ssd:Connector>'),
     {}, SSD, ["leader.v_in", "causality mismatch"]),
    ("connector-type", _declare_connector(
        "LeaderTrajectory", '<ssd:Connector name="v_in" kind="input"><ssc:Integer/></ssd:Connector>'),
     {}, SSD, ["leader.v_in", "type mismatch"]),
    ("connector-unit", _ssd_edit('<ssd:Connector name="x" kind="output">\n            '
                                 '<ssc:Real unit="m"/>',
                                 '<ssd:Connector name="x" kind="output">\n            '
                                 '<ssc:Real unit="rad"/>'), {}, SSD, ["leader.x", "'rad'"]),
    ("from-input", _ssd_edit(CON_X, 'startElement="controller1" startConnector="x_l" '
                             'endElement="follower1" endConnector="tau_l"'), {}, SSD,
     ["controller1.x_l", "not an output"]),
    ("into-output", _ssd_edit(CON_X, 'startElement="leader" startConnector="x" '
                              'endElement="follower1" endConnector="x"'), {}, SSD,
     ["follower1.x", "not an input"]),
    ("real-into-integer",
     lambda d: (_ssd_edit('<ssd:Connector name="tau_l" kind="input">\n            '
                          '<ssc:Real unit="N.m"/>',
                          '<ssd:Connector name="tau_l" kind="input">\n            '
                          '<ssc:Integer/>')(d)),
     {"check_fmus": False}, SSD, ["Real into Integer", "tau_l"]),
    ("input-connected-twice", _ssd_edit(f"<ssd:Connection {CON_X}/>", f"<ssd:Connection {CON_X}/>"
                                        f"<ssd:Connection {CON_X.replace('x', 'y', 1)}/>"), {}, SSD,
     ["controller1.x_l", "already connected"]),
    ("connection-transformation", _ssd_edit(
        f"<ssd:Connection {CON_X}/>",
        f'<ssd:Connection {CON_X}><ssc:LinearTransformation factor="2"/></ssd:Connection>'),
     {}, SSD, ["LinearTransformation", "not supported"]),
    ("unknown-parameter", _ssv_edit("controller1.ssv", 'name="k3"', 'name="k4"'), {},
     "controller1.ssv", ["'k4'", "unknown parameter"]),
    ("parameter-type", _ssv_edit("leader.ssv", '<ssv:Integer value="0"/>',
                                 '<ssv:Real value="0.0"/>'), {}, "leader.ssv",
     ["'profile'", "type mismatch"]),
    ("parameter-causality", _ssv_edit("follower1.ssv", 'name="y0"', 'name="y"'), {},
     "follower1.ssv", ["'y'", "causality 'output'"]),
    ("parameter-nan", _ssv_edit("follower1.ssv", 'value="-0.5"', 'value="NaN"'), {},
     "follower1.ssv", ["'y0'", "not a finite number"]),
    ("parameter-unit", _ssv_edit("follower1.ssv", '<ssv:Real value="-0.5" unit="m"/>',
                                 '<ssv:Real value="-0.5" unit="rad"/>'), {}, "follower1.ssv",
     ["'y0'", "'rad'"]),
    ("missing-ssv", lambda d: (d / "controller2.ssv").unlink(), {}, SSD,
     ["'controller2.ssv'", "not found"]),
    ("missing-fmu", lambda d: (d / "resources" / "RobotPlant.fmu").unlink(),
     {"fmu_search": ()}, SSD,
     ["'resources/RobotPlant.fmu'", "not found", "follower1"]),
    ("corrupt-fmu", lambda d: (d / "resources" / "LeaderTrajectory.fmu").write_bytes(b"junk" * 9),
     {}, SSD, ["leader", "not a zip archive"]),
    ("network-source", _ssd_edit('source="resources/LeaderTrajectory.fmu"',
                                 'source="http://example.com/LeaderTrajectory.fmu"'), {}, SSD,
     ["http://example.com/LeaderTrajectory.fmu", "no network"]),
    ("duplicate-component", _ssd_edit('name="follower2"', 'name="follower1"'), {}, SSD,
     ["'follower1'", "duplicate"]),
    ("system-binding-unknown-component", _ssd_edit("    <ssd:Elements>", """
    <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
      <ssv:ParameterSet version="1.0" name="top"><ssv:Parameters>
        <ssv:Parameter name="robot3.x0"><ssv:Real value="1.0"/></ssv:Parameter>
      </ssv:Parameters></ssv:ParameterSet>
    </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
    <ssd:Elements>"""), {}, SSD, ["'robot3.x0'", "unknown component"]),
    ("parameter-mapping", _ssd_edit(BINDING, BINDING.replace(
        "/>", "><ssd:ParameterMapping source='m.ssm'/></ssd:ParameterBinding>")), {}, SSD,
     ["ParameterMapping", "not supported"]),
    ("bad-step", _ssd_edit('<ffmu:Experiment stepSize="0.001"', '<ffmu:Experiment stepSize="-1"'),
     {}, SSD,
     ["stepSize='-1'", "positive"]),
    ("stop-before-start", _ssd_edit('stopTime="20.0"', 'stopTime="-1.0"'), {}, SSD,
     ["stopTime=-1.0", "not after"]),
    ("nested-system", _ssd_edit("    </ssd:Elements>",
                                '<ssd:System name="inner"/></ssd:Elements>'), {}, SSD,
     ["nested systems", "'inner'"]),
]


@pytest.mark.parametrize("case", FOLDER_CASES, ids=[c[0] for c in FOLDER_CASES])
def test_bad_folder_is_reported_with_file_line_and_name(work, case):
    _, breaker, kwargs, file, needles = case
    breaker(work)
    with pytest.raises(SSPError) as info:
        read_system(work, **kwargs)
    msg = str(info.value)
    assert msg.startswith(str(work / file) + ":"), msg
    assert re.match(re.escape(str(work / file)) + r":\d+: ", msg), f"no line number: {msg}"
    for needle in needles:
        assert needle in msg, msg
    problems = validate_system(work, **kwargs)
    assert problems and any(all(n in p for n in needles) for p in problems), problems


def test_validate_collects_several_problems(work):
    _ssv_edit("controller1.ssv", 'name="k3"', 'name="k4"')(work)
    _ssd_edit(CON_X, CON_X.replace('"leader"', '"leeder"'))(work)
    _ssv_edit("follower1.ssv", 'value="-0.5"', 'value="NaN"')(work)
    problems = validate_system(work)
    assert len(problems) == 3, problems
    assert any("'k4'" in p for p in problems)
    assert any("'leeder'" in p for p in problems)
    assert any("NaN" in p for p in problems)


def test_billion_laughs_is_refused_quickly(work):
    _replace_file("follower1.ssv", BILLION_LAUGHS)(work)
    t = time.perf_counter()
    with pytest.raises(SSPError, match="entity"):
        read_system(work)
    assert time.perf_counter() - t < 5.0


def test_external_entity_is_not_read(work, tmp_path):
    secret = tmp_path / "secret.txt"
    secret.write_text("TOPSECRET")
    _ssv_edit("leader.ssv", 'name="paper"', 'name="&s;"')(work)
    _prepend_doctype("leader.ssv", f'<!DOCTYPE x [<!ENTITY s SYSTEM "file://{secret}">]>')(work)
    problems = validate_system(work)
    assert problems and "TOPSECRET" not in " ".join(problems)


# -- archives ------------------------------------------------------------------
def _zip(path, entries):
    with zipfile.ZipFile(path, "w") as z:
        for name, data in entries:
            if isinstance(name, zipfile.ZipInfo):
                z.writestr(name, data)
            else:
                z.writestr(name, data)
    return path


def _symlink_entry():
    info = zipfile.ZipInfo("resources/link.fmu")
    info.external_attr = (stat.S_IFLNK | 0o777) << 16
    return info


@pytest.mark.parametrize("entry, needle", [
    ("../escaped.txt", "escape"),
    ("resources/../../escaped.txt", "escape"),
    ("/tmp/formation_abs_escaped.txt", "escape"),
    ("C:/escaped.txt", "escape"),
    ("resources\\..\\..\\escaped.txt", "escape"),
    (_symlink_entry(), "symbolic link"),
], ids=["dotdot", "nested-dotdot", "absolute", "drive", "backslash", "symlink"])
def test_zip_slip_is_refused(paper_dir, tmp_path, entry, needle):
    ssp = tmp_path / "a" / "evil.ssp"
    ssp.parent.mkdir()
    data = (paper_dir / SSD).read_bytes()
    _zip(ssp, [(SSD, data), (entry, b"x")])
    with pytest.raises(SSPError) as info:
        read_system(ssp)
    assert needle in str(info.value) and str(ssp) in str(info.value)
    assert not (tmp_path / "escaped.txt").exists()
    assert not Path("/tmp/formation_abs_escaped.txt").exists()
    assert validate_system(ssp)


def _truncated(paper_ssp, tmp_path):
    p = tmp_path / "truncated.ssp"
    p.write_bytes(paper_ssp.read_bytes()[: paper_ssp.stat().st_size // 2])
    return p


def _bit_flipped(paper_ssp, tmp_path):
    data = bytearray(paper_ssp.read_bytes())
    with zipfile.ZipFile(paper_ssp) as z:
        info = z.getinfo(SSD)
    start = info.header_offset + 30 + len(info.filename) + 10
    data[start:start + 40] = bytes(b ^ 0xFF for b in data[start:start + 40])
    p = tmp_path / "flipped.ssp"
    p.write_bytes(bytes(data))
    return p


@pytest.mark.parametrize("make, needle", [
    (lambda ssp, d: d / "nothing.ssp", "no such file"),
    (lambda ssp, d: (d / "junk.ssp").write_bytes(b"not a zip at all" * 100) and d / "junk.ssp",
     "not a valid .ssp"),
    (_truncated, "not a valid .ssp"),
    (_bit_flipped, "corrupt"),
    (lambda ssp, d: _zip(d / "empty.ssp", [("readme.txt", b"hi")]), "no SystemStructure.ssd"),
    (lambda ssp, d: (d / "folder").mkdir() or d / "folder", "no SystemStructure.ssd"),
], ids=["missing", "not-a-zip", "truncated", "corrupt-entry", "no-ssd", "empty-folder"])
def test_missing_or_corrupt_ssp(paper_ssp, tmp_path, make, needle):
    path = make(paper_ssp, tmp_path)
    with pytest.raises(SSPError) as info:
        read_system(path)
    assert str(path) in str(info.value) and needle in str(info.value), str(info.value)
    assert validate_system(path)


def test_problem_inside_an_archive_names_archive_and_member(paper_dir, tmp_path):
    d = tmp_path / "sys"
    shutil.copytree(paper_dir, d)
    _ssv_edit("controller1.ssv", 'name="k3"', 'name="k4"')(d)
    ssp = _zip_folder(d, tmp_path / "bad.ssp")
    with pytest.raises(SSPError) as info:
        read_system(ssp)
    assert re.match(re.escape(f"{ssp}!/controller1.ssv") + r":\d+: ", str(info.value))


def test_source_escaping_the_archive_is_refused(paper_dir, tmp_path):
    d = tmp_path / "sys"
    shutil.copytree(paper_dir, d)
    _ssd_edit('source="resources/LeaderTrajectory.fmu"',
              'source="../../LeaderTrajectory.fmu"')(d)
    ssp = _zip_folder(d, tmp_path / "bad.ssp")
    with pytest.raises(SSPError, match="outside the archive"):
        read_system(ssp)
