"""Hardening (issue 9), the runner's options and its Python API.

* the ranges of ``real_time``, ``stop_time``, ``step_size`` (``simulate()``
  and ``formation run``): a value the runner cannot honour is bad input
  (SetupError, exit code 2) naming the value, before any FMU is instantiated;
* a :class:`formation_fmu.cosim.hook.Step` kept past its run refuses every call
  (``tune`` on it reached a freed FMU instance and crashed the process).
"""
import re
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from formation_fmu.cli import main
from formation_fmu.cosim import SetupError, simulate
from formation_fmu.cosim.hook import RunEndedError

BAD_OPTIONS = [
    # a 1 ms step would wait 1e297 s: time.sleep raised OverflowError inside the run
    ({"real_time": 1e-300}, r"real_time \(--real-time\) = 1e-300: .* wall clock"),
    ({"real_time": 5e-324}, r"real_time \(--real-time\) = 5e-324: .* inf s of wall clock"),
    # 1e303 and 2e301 steps: the result buffer's allocation failed with a ValueError
    ({"stop_time": 1e300}, r"\(1e\+300 - 0\.0\) / 0\.001 = 1e\+303 steps, more than"),
    ({"step_size": 1e-300}, r"\(20\.0 - 0\.0\) / 1e-300 = 2e\+301 steps, more than"),
    # near t = 1e16 s floats are 2 s apart: every row had the same time
    ({"start_time": 1e16, "stop_time": 1e16 + 4, "step_size": 1e-3},
     r"step_size = 0\.001 s is below the resolution of the times near t = 1e\+16 s"),
    ({"stop_time": float("inf")}, r"stop_time = inf is not a finite number"),
    ({"step_size": True}, r"step_size = True is not a finite number"),
]


@pytest.mark.parametrize("options, message", BAD_OPTIONS,
                         ids=[",".join(f"{k}={v!r}" for k, v in o.items()) for o, _ in BAD_OPTIONS])
def test_an_option_out_of_range_is_a_setup_error_naming_it(paper_ssp, tmp_path, options,
                                                           message):
    csv = tmp_path / "r.csv"
    with pytest.raises(SetupError, match=message):
        simulate(paper_ssp, csv_path=csv, echo=None, **options)
    assert not csv.exists()          # refused before the run began


def test_numpy_numbers_are_valid_times(paper_ssp):
    """A stop time read with numpy (np.int64) was refused as "not a finite number"."""
    data = simulate(paper_ssp, stop_time=np.int64(1), step_size=np.float64(0.01),
                    outputs=["leader.x"], echo=None)
    assert len(data) == 101 and data["time"][-1] == 1.0


BAD_CLI = [
    (["--real-time", "1e-300"], "1e-300"),
    (["--stop-time", "1e300"], "1e+300"),
    (["--step-size", "1e-300"], "1e-300"),
    (["--real-time", "nan"], "nan"),
    (["--real-time", "0"], "0"),
    (["--real-time", "-1"], "-1"),
    (["--step-size", "-0.001"], "-0.001"),
    (["--step-size", "inf"], "inf"),
    (["--stop-time", "nan"], "nan"),
    (["--output-interval", "0"], "0"),
]


@pytest.mark.parametrize("option, value", BAD_CLI, ids=[" ".join(o) for o, _ in BAD_CLI])
def test_formation_run_refuses_an_option_out_of_range_with_exit_2(paper_ssp, tmp_path, capsys,
                                                                 option, value):
    try:
        code = main(["run", str(paper_ssp), "--no-progress", "--out", str(tmp_path / "out"),
                     *option])
    except SystemExit as exc:          # refused by the option parser
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    # the option as given, or as simulate() names it (stop_time: also the SSD's stopTime)
    assert option[0] in err or option[0][2:].replace("-", "_") in err
    assert value in err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "results.csv").exists()


# -- a Step kept past its run ---------------------------------------------------------------

AFTER_THE_RUN = {
    "get": lambda s: s.get("leader.x"),
    "getitem": lambda s: s["leader.x"],
    "set": lambda s: s.set("follower1.f1_ext", 1.0),
    "setitem": lambda s: s.__setitem__("follower1.f1_ext", 1.0),
}


@pytest.mark.parametrize("call", list(AFTER_THE_RUN))
def test_a_step_kept_after_the_run_refuses_reads_and_overrides(paper_ssp, call):
    kept = []
    simulate(paper_ssp, stop_time=0.01, on_step=kept.append, echo=None)
    step = kept[-1]
    assert step.inputs and "follower1.f1_ext" in step.inputs
    with pytest.raises(RunEndedError, match=r"the run ended at t = 0\.01 s .* valid only while "
                                            "the on_step hook runs"):
        AFTER_THE_RUN[call](step)


def test_tune_on_a_step_kept_after_the_run_is_an_error_not_a_crash(paper_ssp, tmp_path):
    """The crash (a call on a freed instance) would end pytest itself: a child process runs it."""
    script = textwrap.dedent(f"""
        from formation_fmu.cosim import simulate
        from formation_fmu.cosim.hook import RunEndedError
        kept = []
        simulate({str(paper_ssp)!r}, stop_time=0.01, on_step=kept.append, echo=None)
        try:
            kept[-1].tune("controller1.rho_d", 3.0)
        except RunEndedError as exc:
            print(exc)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("cannot tune 'controller1.rho_d': the run ended at t = 0.01 s")


def test_the_step_works_inside_the_hook(paper_ssp):
    """The same calls inside the hook: the refusal is only after the run."""
    seen = []

    def hook(step):
        seen.append(step.get("leader.x"))
        step.set("follower1.f1_ext", 0.0)
        step.tune("controller1.rho_d", 2.0)
    simulate(paper_ssp, stop_time=0.01, on_step=hook, echo=None)
    assert len(seen) == 11


# -- issue 20 R19: simulate()'s arguments, each named; issue 19: silent by default ----------

BAD_ARGUMENTS = [
    ({"parameters": [1, 2]}, r"parameters = \[1, 2\]: a dict of \{'component.variable': value\} "
                             r"expected, got a list"),
    ({"parameters": {1: 2}}, r"parameters: the key 1 is not a 'component.variable' name"),
    ({"keep": "no"}, r"keep = 'no': True or False expected"),
    ({"outputs": 123}, r"outputs = 123: a list of 'component.variable' names expected"),
    ({"outputs": ["leader.x", 5]}, r"outputs: 5 is not a 'component.variable' name"),
    ({"csv_path": 123}, r"csv_path = 123: a path \(str or os.PathLike\) expected"),
    ({"npy_path": 1.5}, r"npy_path = 1.5: a path \(str or os.PathLike\) expected"),
    ({"progress": "yes"}, r"progress = 'yes': True, False or None expected"),
    ({"echo": 3}, r"echo = 3: a callable \(e.g. print\) or None expected"),
    ({"algorithm": 5}, r"algorithm 5 unknown; use one of jacobi, gauss-seidel"),
]


@pytest.mark.parametrize("options, message", BAD_ARGUMENTS,
                         ids=[",".join(f"{k}={v!r}" for k, v in o.items()) for o, _ in BAD_ARGUMENTS])
def test_a_bad_argument_of_simulate_is_a_setup_error_naming_it(paper_ssp, options, message):
    with pytest.raises(SetupError, match=message):
        simulate(paper_ssp, stop_time=0.01, **{"echo": None, **options})


@pytest.mark.parametrize("system", [123, None, 1.5, ["a.ssp"]])
def test_a_system_that_is_no_system_or_path_is_named(system):
    with pytest.raises(SetupError, match=rf"system = {re.escape(repr(system))}: a System or "
                       r"the path of an \.ssp, \.ssd or folder expected"):
        simulate(system, echo=None)


@pytest.mark.parametrize("path", ["/dev/full", "/proc/version"])
def test_an_output_file_that_cannot_be_written_is_a_setup_error(paper_ssp, path):
    """/dev/full: the .npy header's first write failed with a raw OSError before the run."""
    with pytest.raises(SetupError, match=rf"^{path}: cannot write it \(npy_path\): "):
        simulate(paper_ssp, stop_time=0.01, npy_path=path, echo=None)


def test_simulate_is_silent_by_default(paper_ssp, capsys):
    data = simulate(paper_ssp, stop_time=0.01, progress=False)
    assert len(data) == 11
    assert capsys.readouterr() == ("", "")
    simulate(paper_ssp, stop_time=0.01, progress=False, echo=print)
    assert "paper: jacobi, 5 FMUs" in capsys.readouterr().out
