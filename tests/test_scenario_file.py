"""Scenario files: the shipped ones, the checks (one line, key path, value, exit 2), the
schedule, ``formation run FILE.toml`` and ``formation write-ssp FILE.toml DIR`` (libcosim, ecos)."""
import tomllib

import numpy as np
import pytest

from formation_fmu.cli import main
from formation_fmu.external import differences, run_isolated
from formation_fmu.cosim import simulate
from formation_fmu.ssp.reader import read_system
from formation_fmu.scenarios.reader import (ScenarioFileError, builtin, builtin_dir, builtin_names,
                                         loads)
from formation_fmu.scenarios.generate import wedge_toml
from formation_fmu.ssp.writer import system_files

SHIPPED = ["chain4", "circle", "column", "eight", "leader_stop", "line_to_wedge", "paper",
           "wedge50", "wedge6"]


def test_the_shipped_scenarios_are_there():
    assert builtin_names() == SHIPPED


def test_paper_file_holds_table_1():
    data = tomllib.loads((builtin_dir() / "paper.toml").read_text())
    poses = [(f["x0"], f["y0"], f["theta0"]) for f in data["followers"]]
    assert poses == [(0.0, -0.5, 0.0), (1.0, 0.5, 0.0)]
    assert [f["rho_d"] for f in data["followers"]] == [2.0, 2.0]
    assert [f["phi_d"] for f in data["followers"]] == [np.pi / 4, -np.pi / 4]
    assert data["disturbance"]["f_m1"] == data["disturbance"]["f_m2"] == 0.5


def test_wedge50_is_the_generator_output_and_has_101_instances():
    assert (builtin_dir() / "wedge50.toml").read_text() == wedge_toml(50)
    sf = builtin("wedge50")
    assert len(sf.scenario.components) == 101
    assert len(sf.scenario.connections) == 50 * 14


@pytest.mark.parametrize("name, trees", [
    ("wedge6", {"follower1": "leader", "follower3": "follower1", "follower6": "follower4"}),
    ("chain4", {"follower1": "leader", "follower2": "follower1", "follower4": "follower3"}),
])
def test_trees_and_chains_connect_each_controller_to_the_robot_it_follows(name, trees):
    sf = builtin(name)
    feeds = {c.end_element: c.start_element for c in sf.scenario.connections
             if c.end_connector == "x_l"}
    for f in sf.followers:
        assert feeds[f.controller] == f.follows
    for follower, leader in trees.items():
        assert next(f.follows for f in sf.followers if f.name == follower) == leader


BASE = """
name = "t"
[experiment]
stop_time = 1.0
step_size = 0.001
[leader]
profile = "line"
[[followers]]
rho_d = 2.0
phi_d = 0.7
x0 = 0.0
y0 = 0.0
[[followers]]
rho_d = 2.0
phi_d = -0.7
x0 = 1.0
y0 = 1.0
"""


def _edit(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


#: (name, edit of BASE, words the error line must hold: key path and value)
BAD = [
    ("unknown top key", lambda t: t + "colour = 'red'\n", ["colour = 'red'", "unknown key"]),
    ("unknown follower key", lambda t: t + "rho = 3.0\n", ["followers[1].rho = 3.0",
                                                           "unknown key"]),
    ("wrong type", lambda t: _edit(t, "rho_d = 2.0", 'rho_d = "2"'),
     ["followers[0].rho_d = '2'", "a number expected"]),
    ("integer seed", lambda t: t + "seed = 1.5\n", ["followers[1].seed = 1.5", "integer"]),
    ("self-following", lambda t: t + 'name = "follower2"\nfollows = "follower2"\n',
     ["followers[1].follows = 'follower2'", "itself"]),
    ("cycle", lambda t: _edit(_edit(t, "rho_d = 2.0", 'follows = "follower2"\nrho_d = 2.0'),
                              "phi_d = -0.7", 'follows = "follower1"\nphi_d = -0.7'),
     ["followers[0].follows = 'follower2'", "cycle", "follower1 -> follower2 -> follower1"]),
    ("unknown leader", lambda t: t + 'follows = "boss"\n', ["followers[1].follows = 'boss'",
                                                            "no such robot"]),
    ("missing leader", lambda t: _edit(t, '[leader]\nprofile = "line"\n', ""),
     ["leader: missing"]),
    ("NaN", lambda t: _edit(t, "phi_d = 0.7", "phi_d = nan"), ["followers[0].phi_d = nan",
                                                               "finite"]),
    ("infinite", lambda t: _edit(t, "x0 = 1.0", "x0 = inf"), ["followers[1].x0 = inf"]),
    ("negative step", lambda t: _edit(t, "step_size = 0.001", "step_size = -0.001"),
     ["experiment.step_size = -0.001", "> 0"]),
    ("stop before start", lambda t: _edit(t, "stop_time = 1.0", "stop_time = 1.0\nstart_time = 2.0"),
     ["experiment.stop_time = 1.0", "after"]),
    ("no whole number of steps", lambda t: _edit(t, "stop_time = 1.0", "stop_time = 1.0005"),
     ["experiment.stop_time = 1.0005", "whole number"]),
    ("unknown profile", lambda t: _edit(t, 'profile = "line"', 'profile = "spiral"'),
     ["leader.profile = 'spiral'"]),
    ("negative mass", lambda t: t.replace("[experiment]", "[plant]\nm = -3.0\n[experiment]"),
     ["plant.m = -3.0", "> 0"]),
    ("unknown plant key", lambda t: t + "[followers.plant]\nmass = 3.0\n",
     ["followers[1].plant.mass = 3.0", "unknown key"]),
    ("rho_d <= 0", lambda t: _edit(t, "rho_d = 2.0", "rho_d = 0.0"),
     ["followers[0].rho_d = 0.0"]),
    ("missing rho_d", lambda t: _edit(t, "rho_d = 2.0\n", ""), ["followers[0].rho_d: missing"]),
    ("duplicate name", lambda t: t + 'name = "follower1"\n', ["followers[1].name = 'follower1'",
                                                             "taken"]),
    ("schedule of an output", lambda t: t + '[[schedule]]\ntime = 0.5\nset = {"follower1.x" = 1.0}\n',
     ['schedule[0].set."follower1.x" = 1.0', "output"]),
    ("schedule of a connected input", lambda t: t + '[[schedule]]\ntime = 0.5\n'
     'set = {"controller1.x_f" = 1.0}\n', ['schedule[0].set."controller1.x_f" = 1.0', "connected"]),
    ("schedule after the stop", lambda t: t + '[[schedule]]\ntime = 5.0\n'
     'set = {"follower1.rho_d" = 1.0}\n', ["schedule[0].time = 5.0", "outside"]),
    ("not TOML", lambda t: t + "[[followers]\n", ["not valid TOML"]),
    ("followers not an array", lambda t: "followers = 3\n" + t.split("[[followers]]")[0].replace(
        'name = "t"', 'name = "t"'), ["followers = 3", "array"]),
]


@pytest.mark.parametrize("edit, words", [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_a_bad_file_is_one_error_line_with_key_path_and_value_exit_2(tmp_path, capsys, edit,
                                                                     words):
    path = tmp_path / "bad.toml"
    path.write_text(edit(BASE))
    code = main(["run", str(path), "--no-progress", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(path) in lines[0]
    for w in words:
        assert w in lines[0], lines[0]
    assert not (tmp_path / "out").exists()


def test_the_base_file_is_valid():
    sf = loads(BASE, "base.toml")
    assert [f.follows for f in sf.followers] == ["leader", "leader"]
    assert sf.scenario.component("follower2").parameters["seed"] == 2


def test_plant_and_controller_values_may_differ_model_mismatch():
    sf = loads(BASE.replace("[experiment]", "[plant]\nm = 13.0\n[controller]\nm = 10.0\n"
                            "[experiment]") + "[followers.plant]\nI = 0.5\n")
    sc = sf.scenario
    assert sc.component("follower1").parameters["m"] == 13.0
    assert sc.component("controller1").parameters["m"] == 10.0
    assert sc.component("follower2").parameters["I"] == 0.5
    assert sc.component("follower1").parameters["I"] == 0.34


SCHEDULED = BASE.replace('profile = "line"', 'profile = "input"\nv_in = 1.0').replace(
    "stop_time = 1.0", "stop_time = 0.03") + """
[[schedule]]
time = 0.01
ramp = 0.01
set = {"leader.v_in" = 0.0}
[[schedule]]
time = 0.015
set = {"follower1.rho_d" = 3.0}
"""


def test_schedule_ramps_an_input_and_steps_a_tunable(tmp_path, build_dir):
    """Row t_(k+1) shows the v_in set at t_k: 1 until 0.01 s (the file's start value, kept by
    the runner), 1 - (t_k - 0.01) / 0.01 on the ramp, 0 after; rho_d changes the torques from
    the step that starts at 0.015 s only."""
    from formation_fmu.pipeline import scenario as scenario_run
    sf = loads(SCHEDULED, "s.toml")
    res, _ = scenario_run.run(sf, tmp_path / "a", build_dir=build_dir, echo=None, progress=False)
    t, v = res.data["time"], res.data["leader.v"]
    t_set = np.maximum(t - 0.001, 0.0)
    want = np.clip(1.0 - (t_set - 0.01) / 0.01, 0.0, 1.0)
    np.testing.assert_allclose(v[1:], want[1:], atol=1e-9)
    unscheduled = loads(SCHEDULED.split("[[schedule]]")[0] + "[[schedule]]" +
                        SCHEDULED.split("[[schedule]]")[1], "u.toml")
    ref, _ = scenario_run.run(unscheduled, tmp_path / "b", build_dir=build_dir, echo=None,
                              progress=False)
    tau, tau_ref = res.data["controller1.tau_l"], ref.data["controller1.tau_l"]
    k = int(round(0.015 / 0.001))
    # tuned at t_k = 0.015 s: the law computed from t_k on shows from t_(k+1) on
    assert np.array_equal(tau[:k + 1], tau_ref[:k + 1])
    assert np.all(tau[k + 1:] != tau_ref[k + 1:])


def test_formation_run_file_writes_results_figures_and_summary(tmp_path, build_dir, capsys):
    out = tmp_path / "chain"
    code = main(["run", str(builtin_dir() / "chain4.toml"), "--stop-time", "0.2",
                 "--no-progress", "--out", str(out), "--build-dir", str(build_dir)])
    assert code == 0, capsys.readouterr().err
    for f in ("results.csv", "summary.json", "fig1_trajectories.png", "fig2_errors.png"):
        assert (out / f).is_file(), f
    import json
    summary = json.loads((out / "summary.json").read_text())
    assert sorted(summary["followers"]) == [f"follower{i}" for i in range(1, 5)]
    assert summary["followers"]["follower4"]["leader"] == "follower3"


@pytest.mark.slow
@pytest.mark.parametrize("tool", ["libcosim", "ecos"])
def test_write_ssp_output_runs_unmodified_in_libcosim_and_ecos(tmp_path, build_dir, tool):
    """chain4 with its plant/controller values: the .ssp from `formation write-ssp FILE DIR`
    gives in the tool what the runner computes from it (to 1e-9)."""
    text = (builtin_dir() / "chain4.toml").read_text().replace(
        "stop_time = 20.0", "stop_time = 0.1")
    text = text.replace("[leader]", "[plant]\nm = 12.0\n[leader]")
    path = tmp_path / "chain.toml"
    path.write_text(text)
    out = tmp_path / "ssp"
    assert main(["write-ssp", str(path), str(out), "--build-dir", str(build_dir)]) == 0
    assert (out / "SystemStructure.ssd").is_file() and (out / "follower4.ssv").is_file()
    ssp = out / "chain4.ssp"
    ours = simulate(ssp, echo=None)
    theirs = run_isolated(tool, ssp, stop_time=0.1)
    bad = {n: d for n, d in differences(theirs, ours).items() if not d <= 1e-9}
    assert not bad
    assert theirs["follower4.x"][0] == -6.0


@pytest.mark.parametrize("name", ["paper", "column", "wedge6"])
def test_write_ssp_by_name_is_the_same_for_every_scenario(tmp_path, build_dir, capsys, name):
    """`write-ssp paper DIR` wrote no .ssp while `write-ssp wedge6 DIR` did."""
    out = tmp_path / name
    assert main(["write-ssp", name, str(out), "--build-dir", str(build_dir)]) == 0
    scenario = builtin(name).scenario
    assert sorted(p.name for p in out.iterdir()) == sorted([*system_files(scenario),
                                                            f"{name}.ssp"])
    system = read_system(out / f"{name}.ssp")
    assert sorted(system.components) == sorted(c.name for c in scenario.components)
    assert capsys.readouterr().out.splitlines()[0].startswith(f"wrote {out / (name + '.ssp')}")


def test_write_ssp_refuses_an_unknown_name(tmp_path, capsys):
    assert main(["write-ssp", "nosuch", str(tmp_path / "q")]) == 2
    assert "nosuch" in capsys.readouterr().err
    assert not (tmp_path / "q").exists()
    with pytest.raises(ScenarioFileError, match="no built-in scenario 'nosuch'"):
        builtin("nosuch")
