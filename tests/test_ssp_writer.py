"""The SSP writer: the committed ssp/ folder, schema validity, the paper's numbers."""
import math
import shutil
from pathlib import Path

import fmpy
import pytest
from lxml import etree

from formation_fmu.scenarios.model import ComponentSpec, ConnectionSpec, Scenario
from formation_fmu.scenarios.shipped import PAPER
from formation_fmu.ssp import SSPError
from formation_fmu.ssp.writer import (scenario_interfaces, source_variables, system_files,
                                      write_ssp_folder)

ROOT = Path(__file__).resolve().parents[1]
SSP_DIR = ROOT / "ssp"
SCHEMAS = Path(fmpy.__file__).parent / "ssp" / "schema"
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
COMMITTED = sorted(p.name for p in SSP_DIR.iterdir() if p.suffix in (".ssd", ".ssv"))


@pytest.fixture(scope="module")
def written():
    return system_files(PAPER)


def test_committed_folder_holds_exactly_the_writer_output(written):
    assert COMMITTED == sorted(written), "run `formation write-ssp paper ssp` and commit"
    for name, data in written.items():
        assert (SSP_DIR / name).read_bytes() == data, f"ssp/{name} differs from the writer"


def test_declarations_read_once_and_again_when_the_script_changes(tmp_path):
    """A model's script is executed once per content: the same declarations object while its
    bytes are unchanged, new ones (here a renamed unit) after an edit."""
    shutil.copytree(ROOT / "fmu_sources", tmp_path / "src", ignore=shutil.ignore_patterns(
        "__pycache__", "c"))
    script = tmp_path / "src" / "RobotPlant" / "RobotPlant.py"
    first = source_variables("RobotPlant", tmp_path / "src")
    assert source_variables("RobotPlant", tmp_path / "src") is first
    assert next(v for v in first if v.name == "x").unit == "m"
    text = script.read_text()
    script.write_text(text.replace('V("x", "output", "m"', 'V("x", "output", "km"'))
    again = source_variables("RobotPlant", tmp_path / "src")
    assert again is not first
    assert next(v for v in again if v.name == "x").unit == "km"


def test_writer_is_deterministic(tmp_path, written):
    write_ssp_folder(PAPER, tmp_path / "a")
    (tmp_path / "a" / "stale.ssv").write_text("old")
    write_ssp_folder(PAPER, tmp_path / "a")
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == sorted(written)
    for name, data in written.items():
        assert (tmp_path / "a" / name).read_bytes() == data


@pytest.mark.parametrize("name", COMMITTED)
def test_committed_file_validates_against_ssp10_schema(name):
    xsd = ("SystemStructureDescription.xsd" if name.endswith(".ssd")
           else "SystemStructureParameterValues.xsd")
    schema = etree.XMLSchema(etree.parse(str(SCHEMAS / xsd)))
    doc = etree.parse(str(SSP_DIR / name))
    assert schema.validate(doc), str(schema.error_log)


def _ssv(name):
    root = etree.parse(str(SSP_DIR / f"{name}.ssv")).getroot()
    out = {}
    for p in root.findall("ssv:Parameters/ssv:Parameter", NS):
        (v,) = list(p)
        text = v.get("value")
        out[p.get("name")] = int(text) if etree.QName(v).localname == "Integer" else float(text)
    return root, out


# Table 1 and section 4 of the paper, typed in here (not taken from the code)
EXPECTED = {
    "leader": {"profile": 0, "x0": 0.0, "y0": 0.0, "theta0": 0.0, "v_ref": 1.0},
    "follower1": {"x0": 0.0, "y0": -0.5, "theta0": 0.0, "f_m1": 0.5, "f_m2": 0.5, "seed": 1},
    "follower2": {"x0": 1.0, "y0": 0.5, "theta0": 0.0, "f_m1": 0.5, "f_m2": 0.5, "seed": 2},
    "controller1": {"rho_d": 2.0, "phi_d": math.pi / 4, "k1": 1.0, "k2": 1.0, "k3": 0.002,
                    "l1": 0.5, "l2": 0.5, "p1": 1.0, "p2": 1.0, "kappa1": 0.01},
    "controller2": {"rho_d": 2.0, "phi_d": -math.pi / 4, "k1": 1.0, "k2": 1.0, "k3": 0.002,
                    "l1": 0.5, "l2": 0.5, "p1": 1.0, "p2": 1.0, "kappa1": 0.01},
}


@pytest.mark.parametrize("component", sorted(EXPECTED))
def test_parameter_sets_hold_the_papers_values(component):
    root, values = _ssv(component)
    assert root.get("name") == "paper"          # ecos selects the set by this name
    for key, want in EXPECTED[component].items():
        assert values[key] == want, f"{component}.{key}"
        assert type(values[key]) is type(want)


def test_phi_d_is_written_with_full_precision():
    text = (SSP_DIR / "controller1.ssv").read_text()
    assert 'value="0.7853981633974483"' in text
    assert float("0.7853981633974483") == math.pi / 4


def _ssd():
    return etree.parse(str(SSP_DIR / "SystemStructure.ssd")).getroot()


def test_components_sources_and_bindings():
    comps = {c.get("name"): c for c in _ssd().findall("ssd:System/ssd:Elements/ssd:Component", NS)}
    assert list(comps) == ["leader", "follower1", "follower2", "controller1", "controller2"]
    models = {"leader": "LeaderTrajectory", "follower1": "RobotPlant", "follower2": "RobotPlant",
              "controller1": "FormationController", "controller2": "FormationController"}
    for name, el in comps.items():
        assert el.get("source") == f"resources/{models[name]}.fmu"
        (b,) = el.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS)
        assert b.get("source") == f"{name}.ssv"


PAPER_CONNECTIONS = (
    [("leader", a, f"controller{i}", a + "_l")
     for i in (1, 2) for a in ("x", "y", "theta", "v", "omega", "v_dot", "omega_dot")]
    + [(f"follower{i}", a, f"controller{i}", a + "_f")
       for i in (1, 2) for a in ("x", "y", "theta", "v", "omega")]
    + [(f"controller{i}", a, f"follower{i}", a) for i in (1, 2) for a in ("tau_l", "tau_r")])


def test_every_connection_of_the_paper():
    cons = {(c.get("startElement"), c.get("startConnector"), c.get("endElement"),
             c.get("endConnector"))
            for c in _ssd().findall("ssd:System/ssd:Connections/ssd:Connection", NS)}
    assert cons == set(PAPER_CONNECTIONS)
    assert len(PAPER_CONNECTIONS) == 28


@pytest.mark.parametrize("element, connector, kind, unit", [
    ("leader", "x", "output", "m"),
    ("leader", "omega_dot", "output", "rad/s2"),
    ("follower1", "tau_l", "input", "N.m"),
    ("follower1", "x0", "parameter", "m"),
    ("controller1", "phi_d", "parameter", "rad"),
    ("controller2", "k1", "parameter", "1/s"),
    ("controller2", "det_G", "output", "m"),
])
def test_connectors_have_kind_type_and_unit(element, connector, kind, unit):
    root = _ssd()
    c = root.find(f"ssd:System/ssd:Elements/ssd:Component[@name='{element}']/ssd:Connectors/"
                  f"ssd:Connector[@name='{connector}']", NS)
    assert c.get("kind") == kind
    assert c.find("ssc:Real", NS).get("unit") == unit
    assert root.find(f"ssd:Units/ssc:Unit[@name='{unit}']", NS) is not None


def test_unconnected_inputs_have_no_connector():
    # fmpy's simulate_ssp fails on an input connector without a connection
    root = _ssd()
    for comp, name in (("leader", "v_in"), ("follower1", "f1_ext")):
        assert root.find(f"ssd:System/ssd:Elements/ssd:Component[@name='{comp}']/"
                         f"ssd:Connectors/ssd:Connector[@name='{name}']", NS) is None


def test_seed_and_profile_are_integers():
    root = _ssd()
    for comp, name in (("leader", "profile"), ("follower2", "seed")):
        c = root.find(f"ssd:System/ssd:Elements/ssd:Component[@name='{comp}']/ssd:Connectors/"
                      f"ssd:Connector[@name='{name}']", NS)
        assert c.find("ssc:Integer", NS) is not None


def test_default_experiment_and_step_annotations():
    de = _ssd().find("ssd:DefaultExperiment", NS)
    assert float(de.get("startTime")) == 0.0 and float(de.get("stopTime")) == 20.0
    own = de.find("ssd:Annotations/ssc:Annotation[@type='org.formation-fmu.experiment']", NS)
    assert float(own[0].get("stepSize")) == 0.001
    osp = de.find("ssd:Annotations/ssc:Annotation[@type='com.opensimulationplatform']"
                  "/osp:Algorithm/osp:FixedStepAlgorithm", NS)
    assert float(osp.get("baseStepSize")) == 0.001


def test_root_declares_the_namespaces():
    nsmap = _ssd().nsmap
    for p in ("ssd", "ssc", "ssv", "ssb", "osp", "oms"):
        assert p in nsmap


def test_the_system_carries_omsimulators_annotation(written):
    """OMSimulator's program needs it (tests/test_omsimulator.py) and matches the prefixed
    names literally, reading the first ssc:Annotation only: these bytes, the System's one."""
    system = _ssd().find("ssd:System", NS)
    anns = system.findall("ssd:Annotations/ssc:Annotation", NS)
    assert [a.get("type") for a in anns] == ["org.openmodelica"]
    assert system[-1].tag == f"{{{NS['ssd']}}}Annotations"        # last, as the schema orders
    assert (b'    <ssd:Annotations>\n      <ssc:Annotation type="org.openmodelica">\n'
            b'        <oms:Annotations>\n          <oms:SimulationInformation>\n'
            b'            <oms:FixedStepMaster description="oms-ma" stepSize="0.001"/>\n'
            ) in written["SystemStructure.ssd"]


def _scenario(components, connections):
    return Scenario("bad", tuple(components), tuple(connections))


LEADER = ComponentSpec("leader", "LeaderTrajectory", {"v_ref": 1.0})
PLANT = ComponentSpec("plant", "RobotPlant", {})
CTRL = ComponentSpec("ctrl", "FormationController", {})


@pytest.mark.parametrize("scenario, needle", [
    (_scenario([ComponentSpec("leader", "LeaderTrajectory", {"nope": 1.0})], []), "'nope'"),
    (_scenario([ComponentSpec("leader", "LeaderTrajectory", {"x": 1.0})], []), "'x'"),
    (_scenario([ComponentSpec("leader", "LeaderTrajectory", {"profile": 0.5})], []),
     "Integer value expected"),
    (_scenario([ComponentSpec("leader", "LeaderTrajectory", {"v_ref": float("nan")})], []),
     "not finite"),
    (_scenario([LEADER, CTRL], [ConnectionSpec("ctrl", "x_l", "leader", "v_in")]),
     "the start is of kind 'input'"),
    (_scenario([LEADER, PLANT], [ConnectionSpec("leader", "x", "plant", "x")]),
     "the end of kind 'output'"),
    (_scenario([LEADER, CTRL], [ConnectionSpec("leader", "nope", "ctrl", "x_l")]),
     "no variable leader.nope"),
], ids=["unknown-parameter", "output-as-parameter", "integer", "nan", "from-input",
        "into-output", "unknown-connector"])
def test_writer_rejects_bad_scenarios(scenario, needle):
    with pytest.raises(SSPError, match="bad") as info:
        system_files(scenario, scenario_interfaces(scenario))
    assert needle in str(info.value)

