"""The ablation cases: each is a valid scenario, and the parts that are not the paper's
(P = 0, a constant disturbance through f1_ext/f2_ext, plant values off the nominal ones)
reach the FMUs. Short runs only; the full study is `formation ablations` (docs/results.md)."""
import math

import pytest

from formation_fmu.pipeline import scenario as scenario_run
from formation_fmu.studies.ablations import GROUPS, case_data, cases, heading_gap, table
from formation_fmu.scenarios.reader import from_data


def test_every_group_has_cases_and_every_case_is_a_valid_scenario():
    cs = cases()
    assert [g for g in GROUPS if any(c.group == g for c in cs)] == list(GROUPS)
    for c in cs:
        from_data(case_data(c, (11, 12) if c.random else None), c.label)


def _case(label_part):
    return next(c for c in cases() if label_part in c.label)


def _short(case, build_dir, tmp_path, stop=0.02):
    sf = from_data(case_data(case, (1, 2) if case.random else None), case.label)
    res, _ = scenario_run.run(sf, tmp_path, build_dir=build_dir, stop_time=stop, echo=None,
                              progress=False)
    return sf, res.data


def test_constant_disturbance_reaches_the_plants_through_f_ext(build_dir, tmp_path):
    _, d = _short(_case("constant, f1 = f2 = 2"), build_dir, tmp_path)
    for f in ("follower1", "follower2"):
        assert (d[f"{f}.f1"][1:] == 2.0).all() and (d[f"{f}.f2"][1:] == 2.0).all()


def test_p_zero_is_accepted_and_changes_the_torques(build_dir, tmp_path):
    _, off = _short(_case("P = 0"), build_dir, tmp_path / "a")
    _, on = _short(_case("P = diag"), build_dir, tmp_path / "b")
    assert (off["controller1.tau_l"][2:] != on["controller1.tau_l"][2:]).all()


def test_mismatch_sets_the_plant_not_the_controller():
    c = _case("plant m +30 %, I -30 %")
    sc = from_data(case_data(c, (1, 2)), "m").scenario
    assert sc.component("follower1").parameters["m"] == pytest.approx(13.0)
    assert sc.component("follower1").parameters["I"] == pytest.approx(0.238)
    assert sc.component("controller1").parameters["m"] == 10.0
    assert sc.component("controller1").parameters["I"] == 0.34


@pytest.mark.parametrize("d_f, d_l, radius, want", [
    (1.5, 0.0, 10.0, -math.asin(0.15)),                   # docs/control-law.md section 7
    (math.sqrt(2), math.sqrt(2), 5.0, -math.asin(math.sqrt(2) / (5 + math.sqrt(2)))),
])
def test_heading_gap(d_f, d_l, radius, want):
    assert heading_gap(d_f, d_l, radius) == pytest.approx(want, abs=1e-15)


def test_table_gives_median_and_range_and_counts_unsettled():
    c = _case("P = 0")
    rows = [{"status": "ok", "worst.rms_rho_error": v, "worst.rms_phi_error": 0.1,
             "worst.settling_time": s, "worst.chattering": 5.0}
            for v, s in ((1e-3, 9.0), (3e-3, math.nan), (2e-3, 10.0))]
    text = table("switching", [(c, rows)])
    assert "2.00e-03 [1.00e-03, 3.00e-03]" in text
    assert "9.50 [9.00, 10.00] (1 of 3: none)" in text


@pytest.mark.parametrize("args, message", [
    (["--groups", "switching", "nonsense"],
     "--groups nonsense: known switching, boundary, mismatch, disturbance, circle"),
    (["--seeds", "0"], "--seeds 0: need >= 1"),
])
def test_bad_options_exit_2_in_one_line(args, message, capsys, tmp_path):
    from formation_fmu import cli
    assert cli.main(["ablations", *args, "--docs", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err == f"formation ablations: {message}\n"
    assert list(tmp_path.iterdir()) == []


def test_a_failed_run_is_named_the_docs_written_and_the_exit_1(capsys, tmp_path, monkeypatch):
    from formation_fmu import cli
    from formation_fmu.studies import ablations
    case = next(c for c in ablations.cases() if c.group == "switching")
    runs = [{"status": "ok"}, {"status": "failed", "error": "FMU error at t = 3 s"}]
    monkeypatch.setattr(ablations, "run", lambda *a, **k: [(case, runs)])
    written = []
    monkeypatch.setattr(ablations, "write_docs",
                        lambda results, docs: written.append(results) or tmp_path / "results.md")
    assert cli.main(["ablations", "--groups", "switching", "--docs", str(tmp_path)]) == 1
    out, err = capsys.readouterr()
    assert written == [[(case, runs)]]
    assert out.splitlines() == [f"wrote {tmp_path / 'results.md'} and {tmp_path / 'results'}/ (1 cases)"]
    assert err.splitlines() == [f"formation ablations: {case.label}: FMU error at t = 3 s",
                                "formation ablations: 1 of 2 runs failed (each named above); "
                                "the docs show the others"]
