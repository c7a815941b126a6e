"""Runs with the FMU instances kept and reset between them (issue 21): the rows of fresh instances.

:class:`formation_fmu.cosim.reuse.Reuse` keeps each instance after a run that ended
well and starts the next run with ``fmi2Reset``; these tests compare every run with
the same run on fresh instances (a new Simulation each), bit for bit, for the
pythonfmu FMUs and the native C FMUs, and check the fall-backs: an FMU that refuses
the reset, a run that failed, a system of another structure.
"""
import shutil

import pytest

from formation_fmu.cosim import FMUError, SetupError, Simulation
from formation_fmu.cosim.reuse import Reuse, same_structure
from formation_fmu.ssp.reader import read_system

#: Parameter sets that change the disturbance, the start and the gains: the runs differ.
SETS = (
    {"follower1.seed": 11, "follower2.x0": -1.25},
    {"follower1.seed": 12, "controller1.k1": 3.5, "follower2.theta0": 0.3},
    {},
    {"follower1.seed": 11, "follower2.x0": -1.25},     # the first again: the first's rows
)
STOP = {"python": 0.3, "native": 2.0}


@pytest.fixture(params=["python", "native"])
def kind_system(request, paper_ssp, paper_native_ssp):
    kind = request.param
    return kind, read_system(paper_ssp if kind == "python" else paper_native_ssp)


def fresh(system, stop, parameters):
    return Simulation(system, stop_time=stop, parameters=parameters).run(progress=False)


def test_reset_runs_equal_fresh_runs(kind_system):
    kind, system = kind_system
    stop = STOP[kind]
    want = [fresh(system, stop, p).data for p in SETS]
    assert want[0].tobytes() != want[1].tobytes() != want[2].tobytes()   # the sets matter
    sim = Simulation(system, stop_time=stop)
    with Reuse(sim) as runs:
        got = [runs.run(p, progress=False).data for p in SETS]
        assert runs.runs == len(SETS)
        assert runs.resets == (len(SETS) - 1) * len(sim.instances)     # every one reset
        assert {inst.state for inst in sim.instances} == {"terminated"}
    assert {inst.state for inst in sim.instances} == {"freed"}
    for p, a, b in zip(SETS, want, got):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes(), p
    assert got[0].tobytes() == got[3].tobytes()


def test_an_fmu_that_refuses_the_reset_gets_a_fresh_instance(kind_system, monkeypatch):
    kind, system = kind_system
    stop = STOP[kind]
    sim = Simulation(system, stop_time=stop)
    with Reuse(sim) as runs:
        runs.run(SETS[0], progress=False)
        leader = sim.instances[[i.name for i in sim.instances].index("leader")]
        real = leader.fn["fmi2Reset"]
        leader.fn = dict(leader.fn, fmi2Reset=lambda c: 3)          # fmi2Error
        got = runs.run(SETS[1], progress=False).data
        assert leader.resets == 0 and runs.resets == len(sim.instances) - 1
        assert leader.fn["fmi2Reset"] is real     # a new instance: the library's, not the patch
    assert got.tobytes() == fresh(system, stop, SETS[1]).data.tobytes()


def test_after_a_failed_run_the_next_run_starts_afresh(kind_system):
    kind, system = kind_system
    stop = STOP[kind]
    sim = Simulation(system, stop_time=stop)
    with Reuse(sim) as runs:
        runs.run(SETS[0], progress=False)

        def fail(step):
            if step.time > stop / 2:
                raise RuntimeError("the hook stops this run")
        with pytest.raises(Exception, match="the hook stops this run"):
            runs.run(SETS[1], progress=False, on_step=fail)
        assert {inst.state for inst in sim.instances} == {"freed"}
        before = runs.resets
        got = runs.run(SETS[2], progress=False).data
        assert runs.resets == before                      # instantiated, not reset
    assert got.tobytes() == fresh(system, stop, SETS[2]).data.tobytes()


def test_an_fmu_error_frees_the_instances(paper_native_ssp):
    system = read_system(paper_native_ssp)
    sim = Simulation(system, stop_time=0.5)
    with Reuse(sim) as runs:
        runs.run({}, progress=False)
        with pytest.raises((FMUError, SetupError)):
            runs.run({"follower1.m": -1.0}, progress=False)    # refused by the FMU
        assert all(inst.state in ("freed", "new") for inst in sim.instances)
        got = runs.run({"follower1.seed": 5}, progress=False).data
    assert got.tobytes() == fresh(system, 0.5, {"follower1.seed": 5}).data.tobytes()


def test_a_system_of_the_same_structure_gives_its_bindings(paper_native_ssp, tmp_path):
    system = read_system(paper_native_ssp)
    other = read_system(shutil.copy(paper_native_ssp, tmp_path / "again.ssp"))
    other.components["follower1"].parameters["seed"] = 77
    assert same_structure(system, other)
    sim = Simulation(system, stop_time=1.0)
    with Reuse(sim) as runs:
        runs.run({}, progress=False)
        got = runs.run(system=other, progress=False).data
    assert got.tobytes() == fresh(other, 1.0, {}).data.tobytes()
    other.connections = other.connections[:-1]
    assert not same_structure(system, other)
    with Reuse(Simulation(system, stop_time=0.1)) as runs, \
            pytest.raises(SetupError, match="differs from the planned"):
        runs.run(system=other)


def test_scenario_runs_equal_fresh_scenario_runs(fmu_dir, native_build, tmp_path):
    """A sweep worker's runs (pipeline.scenario.ScenarioRuns): drawn seeds and a Real gain,
    the rows of each run equal to those of its own fresh .ssp, both FMU kinds."""
    from formation_fmu.pipeline.scenario import ScenarioRuns, simulation
    from formation_fmu.scenarios.reader import builtin, from_data
    from formation_fmu.studies.draws import Vary, apply_draw, draw_runs
    data = builtin("paper").data
    draws = draw_runs(data, 3, [Vary.parse("followers[0].seed=uniform(1, 1000)"),
                                Vary.parse("controller.p1=uniform(0.5, 1.5)")], seed=7)
    for fmus, stop in ((fmu_dir, 0.2), (native_build[0], 1.0)):
        pool = ScenarioRuns()
        try:
            for i, draw in enumerate(draws):
                sf = from_data(apply_draw(data, draw), f"run {i}")
                got = pool.run(sf, fmus, stop_time=stop).data
                want = simulation(sf, tmp_path / f"{i}", fmus, compress=False,
                                  stop_time=stop).run(progress=False).data
                assert got.tobytes() == want.tobytes(), (fmus, draw)
            kept, = pool._kept.values()
            assert kept.runs == 3 and kept.resets == 2 * len(kept.sim.instances)
        finally:
            pool.close()


def test_a_sweep_workers_rows_are_those_of_fresh_runs(native_build):
    """studies.sweep_runs.run_one with the worker's kept instances (the default) and with fresh
    ones: every metric of every run equal, also across a failed run (a refused value)."""
    from formation_fmu.scenarios.reader import builtin
    from formation_fmu.studies import sweep_runs
    from formation_fmu.studies.draws import Vary, apply_draw, draw_runs
    data = builtin("paper").data
    draws = draw_runs(data, 4, [Vary.parse("followers[0].seed=uniform(1, 1000)"),
                                Vary.parse("controller.p1=list(1.0, -1.0, 0.5, 2.0)")], seed=3)
    fmus = {p.stem: p for p in native_build[0].glob("*.fmu")}
    rows = {}
    for reuse in (True, False):
        rows[reuse] = [sweep_runs.run_one(i, apply_draw(data, d), fmus, stop_time=1.0,
                                          t_from=0.5, reuse=reuse) for i, d in enumerate(draws)]
    kept = [r for r in sweep_runs._RUNS.values()]
    assert kept and sum(r._kept[k].resets for r in kept for k in r._kept) > 0
    for a, b in zip(rows[True], rows[False]):
        a = {k: v for k, v in a.items() if k != "wall_time"}
        b = {k: v for k, v in b.items() if k != "wall_time"}
        assert a.keys() == b.keys()
        assert all(a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]) for k in a), (a, b)
    assert [r["status"] for r in rows[True]] == [r["status"] for r in rows[False]]
