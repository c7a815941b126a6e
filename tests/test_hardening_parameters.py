"""Hardening, parameter values (issue 9): an Integer outside 32 bits is refused by name.

An fmi2Integer is a C ``int``: ``leader.profile = 2**32 + 1`` arrived as 1 (the
circle) and a seed of ``2**40 + 3`` as 3.  Every place a value enters refuses
it, naming the variable and the value: the runner's parameters, the on_step
hook and scenario files; in an SSP file the schema (xs:int) refuses it.
"""
from importlib import resources

import pytest

from formation_fmu.cli import main
from formation_fmu.core.params import INTEGER_MAX, INTEGER_MIN

TOO_LARGE = [INTEGER_MAX + 1, 2**32 + 1, 2**40 + 3, 2**60 + 1, INTEGER_MIN - 1]


@pytest.fixture(scope="module")
def paper_system(paper_ssp):
    from formation_fmu.ssp import read_system
    return read_system(paper_ssp)


@pytest.mark.parametrize("name", ["leader.profile", "follower1.seed"])
@pytest.mark.parametrize("value", TOO_LARGE)
def test_the_runner_refuses_an_integer_beyond_32_bits(paper_system, name, value):
    from formation_fmu.cosim import SetupError, Simulation
    with pytest.raises(SetupError, match=rf"{name} = {value} is outside the FMI 2.0 Integer "
                       rf"range \[-2147483648, 2147483647\]"):
        Simulation(paper_system, stop_time=0.01, parameters={name: value})


@pytest.mark.parametrize("value", [INTEGER_MAX, INTEGER_MIN, 7, "12"])
def test_the_runner_takes_every_32_bit_integer(paper_system, value):
    from formation_fmu.cosim import Simulation
    sim = Simulation(paper_system, stop_time=0.01, parameters={"follower1.seed": value})
    values = {vr: v for kind, vr, v in sim.param_values["follower1"] if kind == "Integer"}
    assert int(value) in values.values()


@pytest.mark.parametrize("value", TOO_LARGE)
def test_the_hook_refuses_an_integer_beyond_32_bits(value):
    from formation_fmu.cosim.hook import OverrideError, _convert
    with pytest.raises(OverrideError, match=rf"robot.n = {value} is outside the FMI 2.0 "
                       "Integer range"):
        _convert("robot.n", "Integer", value)
    assert _convert("robot.n", "Integer", INTEGER_MAX) == INTEGER_MAX


#: A shipped scenario file (two followers); the cases append to its last follower.
SCENARIO = (resources.files("formation_fmu") / "scenarios" / "circle.toml").read_text()


@pytest.mark.parametrize("edit, words", [
    ("seed = 1099511627779\n", ["followers[1].seed = 1099511627779", "outside the FMI 2.0 "
                                "Integer range"]),
    ("seed = -2147483649\n", ["followers[1].seed = -2147483649", "outside"]),
    ("[disturbance]\nseed = 2147483647\n", ["disturbance.seed = 2147483647",
                                            "followers[0] would get the seed 2147483648"]),
], ids=["2**40 + 3", "below", "derived seed"])
def test_a_scenario_file_refuses_an_integer_beyond_32_bits(tmp_path, capsys, edit, words):
    path = tmp_path / "big.toml"
    text = SCENARIO + edit if not edit.startswith("[") else SCENARIO.replace(
        "[[followers]]", edit + "[[followers]]", 1)
    path.write_text(text)
    assert main(["run", str(path), "--no-progress", "--out", str(tmp_path / "out")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0]
    for w in words:
        assert w in lines[0], lines[0]
    assert not (tmp_path / "out").exists()


def test_a_scenario_file_takes_the_largest_seed():
    from formation_fmu.scenarios.reader import loads
    sf = loads(SCENARIO + "seed = 2147483647\n")
    assert sf.scenario.component("follower2").parameters["seed"] == INTEGER_MAX


@pytest.mark.parametrize("ssv, name", [("leader.ssv", "profile"), ("follower1.ssv", "seed")])
@pytest.mark.parametrize("value", TOO_LARGE)
def test_the_ssp_reader_refuses_an_integer_beyond_32_bits(ssp_folder, tmp_path, ssv, name,
                                                           value):
    # the SSP 1.0 schema types an Integer value xs:int: the reader refuses it already there
    import re
    import shutil

    from formation_fmu.ssp import SSPError, read_system, validate_system
    d = tmp_path / "system"
    shutil.copytree(ssp_folder, d)
    path = d / ssv
    text, n = re.subn(rf'(<ssv:Parameter name="{name}">\s*<ssv:Integer value=")[-0-9]+"',
                      rf'\g<1>{value}"', path.read_text())
    assert n == 1
    path.write_text(text)
    message = f"'{value}' is not a valid value of the atomic type 'xs:int'"
    with pytest.raises(SSPError) as err:
        read_system(d)
    assert re.match(rf"{re.escape(str(path))}:\d+: ", str(err.value))
    assert message in str(err.value)
    assert any(message in p for p in validate_system(d))


@pytest.mark.parametrize("name", ["follower1.x0", "controller1.rho_d", "leader.v_ref"])
@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf"), "nan"])
def test_the_runner_refuses_a_real_that_is_not_finite(paper_system, name, value):
    from formation_fmu.cosim import SetupError, Simulation
    with pytest.raises(SetupError, match=rf"{name} = {float(value)!r} is not a finite number"):
        Simulation(paper_system, stop_time=0.01, parameters={name: value})
