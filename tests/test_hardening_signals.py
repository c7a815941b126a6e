"""Hardening (issue 9), signals: SIGINT and SIGTERM at any stage of a run, in a paced wait.

Every case runs a child process (the signal goes to it, never to pytest) with
its own TMPDIR, so that extraction folders left behind are seen; the parent
waits for the rows the case needs in the CSV, sends the signal, and gives the
child a bounded time to end.  Then: the exit code, the rows kept (CSV rows ==
the rows the run reports), no traceback, no leftover temporary folder.
"""
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
import zipfile

import pytest

#: [s] the most a child may take after the signal; a run that ignores it takes far longer.
AFTER_SIGNAL = 60


def _data_rows(csv):
    """Data rows in the CSV so far (complete lines after the header)."""
    try:
        return max(csv.read_bytes().count(b"\n") - 1, 0)
    except FileNotFoundError:
        return 0


def _start(args, tmp_path, script=None):
    """The child: ``python -c script`` or ``python -m formation_fmu.cli args``, TMPDIR its own."""
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir()
    env = dict(os.environ, TMPDIR=str(tmpdir))
    cmd = [sys.executable, "-c", script] if script else [sys.executable, "-m",
                                                          "formation_fmu.cli", *args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env), tmpdir


def _signal_when(proc, csv, rows, signum, deadline=120):
    """Send *signum* to *proc* once *csv* holds *rows* data rows (fail if it ends before)."""
    t_end = time.monotonic() + deadline
    while _data_rows(csv) < rows:
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"the run ended (rc {proc.returncode}) before {rows} rows: {err}")
        if time.monotonic() > t_end:
            proc.kill()
            pytest.fail(f"no {rows} rows in {csv} after {deadline} s")
        time.sleep(0.05)
    proc.send_signal(signum)
    try:
        out, err = proc.communicate(timeout=AFTER_SIGNAL)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"still running {AFTER_SIGNAL} s after {signal.Signals(signum).name}")
    return proc.returncode, out, err


def _leftovers(tmpdir):
    return sorted(p.name for p in tmpdir.iterdir())


STOPS = [(signal.SIGINT, 130), (signal.SIGTERM, 143)]
STOP_IDS = ["SIGINT", "SIGTERM"]

# the Python API: simulate() stops at the next chunk, frees every FMU, raises Interrupted
API_RUN = """
import json, sys
from formation_fmu.cosim import Interrupted, Simulation
sim = Simulation({ssp!r}, stop_time=300.0)
try:
    sim.run(csv_path={csv!r}, progress=False, real_time={real_time!r})
except Interrupted as exc:
    print(json.dumps({{"signum": exc.signum, "exit_code": exc.exit_code, "message": str(exc),
                      "rows": len(exc.result), "summary_rows": exc.summary.rows,
                      "states": [i.state for i in sim.instances]}}))
    sys.exit(exc.exit_code)
"""


@pytest.mark.parametrize("signum, code", STOPS, ids=STOP_IDS)
def test_signal_in_the_stepping_loop_keeps_every_row_and_frees_the_fmus(paper_ssp, tmp_path,
                                                                         signum, code):
    """SIGTERM was not handled: the process died, unflushed rows and extraction folders lost."""
    csv = tmp_path / "r.csv"
    proc, tmpdir = _start(None, tmp_path, API_RUN.format(ssp=str(paper_ssp), csv=str(csv),
                                                         real_time=None))
    rc, out, err = _signal_when(proc, csv, 1000, signum)
    assert rc == code, err
    report = json.loads(out)
    assert report["signum"] == signum and report["exit_code"] == code
    assert report["message"].startswith("interrupted at t = ")
    assert report["states"] == ["freed"] * 5
    # every row computed is in the CSV, also those after the last chunk's flush
    assert report["rows"] == report["summary_rows"] == _data_rows(csv) >= 1000
    assert _leftovers(tmpdir) == []


@pytest.mark.parametrize("signum, code", STOPS, ids=STOP_IDS)
def test_signal_during_a_paced_wait_ends_it_at_once(paper_ssp, tmp_path, signum, code):
    """--real-time 1e-6: a 1 ms step waits 1000 s for its target; the signal must cut the wait."""
    csv = tmp_path / "r.csv"
    proc, tmpdir = _start(None, tmp_path, API_RUN.format(ssp=str(paper_ssp), csv=str(csv),
                                                         real_time=1e-6))
    # rows t = 0 and 1 ms are written while the run waits for the target of 1 ms
    rc, out, err = _signal_when(proc, csv, 2, signum)
    assert rc == code, err
    report = json.loads(out)
    assert report["message"].startswith("interrupted at t = 0.001 s")
    assert report["rows"] == _data_rows(csv) == 2
    assert report["states"] == ["freed"] * 5
    assert _leftovers(tmpdir) == []


@pytest.mark.parametrize("pace", [[], ["--real-time", "1e-6"]], ids=["as-fast", "paced"])
@pytest.mark.parametrize("signum, code", STOPS, ids=STOP_IDS)
def test_signal_on_the_command_line_exits_128_plus_signum(paper_ssp, tmp_path, signum, code,
                                                         pace):
    out_dir = tmp_path / "out"
    proc, tmpdir = _start(["run", str(paper_ssp), "--stop-time", "300", "--no-progress",
                           "--out", str(out_dir), *pace], tmp_path)
    out_dir.mkdir()
    (out_dir / "fig1_trajectories.png").write_text("an earlier run's figure")
    rc, out, err = _signal_when(proc, out_dir / "results.csv", 2 if pace else 1000, signum)
    assert rc == code, err
    assert "Traceback" not in err
    kept = _data_rows(out_dir / "results.csv")
    assert "interrupted at t = " in err and f"({kept} rows kept)" in err
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["rows"] == kept and summary["failure"].startswith("interrupted at t = ")
    assert sorted(p.name for p in out_dir.iterdir()) == ["results.csv", "summary.json"]
    assert _leftovers(tmpdir) == []


HUNG_HOOK = """
import time
from formation_fmu.cosim import simulate
def hook(step):
    if step.index == 3:
        print("hung", flush=True)
        time.sleep(100)
simulate({ssp!r}, stop_time=1.0, on_step=hook, echo=None)
"""


def test_a_second_sigterm_ends_a_hung_run(paper_ssp, tmp_path):
    """The first SIGTERM waits for the next communication point; the second one does not."""
    proc, _ = _start(None, tmp_path, HUNG_HOOK.format(ssp=str(paper_ssp)))
    assert proc.stdout.readline() == "hung\n"
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.5)
    assert proc.poll() is None          # the flag only: the hook is still sleeping
    proc.send_signal(signal.SIGTERM)
    proc.communicate(timeout=AFTER_SIGNAL)
    assert proc.returncode == -signal.SIGTERM


def test_an_ignored_sigint_stays_ignored(paper_ssp, tmp_path):
    """A run started with SIGINT ignored (a background job) is not made interruptible by it."""
    script = textwrap.dedent(f"""
        import os, signal
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        from formation_fmu.cosim import simulate
        def hook(step):
            if step.index == 3:
                os.kill(os.getpid(), signal.SIGINT)
        data = simulate({str(paper_ssp)!r}, stop_time=0.1, on_step=hook, echo=None)
        print(len(data))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=AFTER_SIGNAL)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["101"]


# -- outside the stepping loop: loading, the report ------------------------------------------

STAGE = """
import sys, time
import formation_fmu.{module} as m
real = m.{name}
def held(*args, **kwargs):
    print("{marker}", flush=True)
    time.sleep(100)
    return real(*args, **kwargs)
m.{name} = held
from formation_fmu.cli import main
sys.exit(main({argv!r}))
"""


def _signal_at(proc, marker, signum):
    """Send *signum* once *proc* printed *marker* (the stage it is held in); its rc, out, err."""
    watchdog = threading.Timer(120, proc.kill)
    watchdog.start()
    try:
        lines = []
        while True:
            line = proc.stdout.readline()
            if not line:
                pytest.fail(f"ended before {marker!r}: {''.join(lines)} {proc.stderr.read()}")
            lines.append(line)
            if line.strip() == marker:
                break
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=AFTER_SIGNAL)
    finally:
        watchdog.cancel()
    return proc.returncode, "".join(lines) + out, err


@pytest.mark.parametrize("signum, code", STOPS, ids=STOP_IDS)
def test_signal_while_loading_exits_without_traceback(paper_ssp, tmp_path, signum, code):
    """Ctrl-C while the system was read ended in a KeyboardInterrupt traceback."""
    out_dir = tmp_path / "out"
    argv = ["run", str(paper_ssp), "--no-progress", "--out", str(out_dir)]
    proc, tmpdir = _start(None, tmp_path, STAGE.format(module="ssp.reader", name="read_system",
                                                       marker="loading", argv=argv))
    rc, out, err = _signal_at(proc, "loading", signum)
    assert rc == code, err
    assert "Traceback" not in err
    assert "interrupted" in err and "before the run began; nothing written" in err
    assert not out_dir.exists()
    assert _leftovers(tmpdir) == []


@pytest.mark.parametrize("signum, code", STOPS, ids=STOP_IDS)
def test_signal_while_the_figures_are_drawn_keeps_the_csv_summary_and_done_figures(
        paper_ssp, tmp_path, signum, code):
    """Ctrl-C while the figures were written: a traceback, and summary.json was never written."""
    out_dir = tmp_path / "out"
    argv = ["run", str(paper_ssp), "--stop-time", "1", "--no-progress", "--out", str(out_dir)]
    proc, tmpdir = _start(None, tmp_path, STAGE.format(module="analysis.report", name="plot_errors",
                                                       marker="drawing", argv=argv))
    rc, out, err = _signal_at(proc, "drawing", signum)
    assert rc == code, err
    assert "Traceback" not in err
    assert "while writing the report, after the run; kept " in err
    # the CSV, summary.json (written first) and the first figure; the second one not begun
    assert sorted(p.name for p in out_dir.iterdir()) == [
        "fig1_trajectories.png", "results.csv", "summary.json"]
    assert _data_rows(out_dir / "results.csv") == 1001
    summary = json.loads((out_dir / "summary.json").read_text())
    assert summary["rows"] == 1001 and set(summary["followers"]) == {"follower1", "follower2"}
    assert _leftovers(tmpdir) == []


def _staging(tmpdir):
    """Whether a build's staging folder with content is in *tmpdir* (folders come and go)."""
    try:
        return any(any(p.iterdir()) for p in tmpdir.rglob("formation_build_*"))  # in the root
    except FileNotFoundError:
        return False


def test_sigterm_while_the_fmus_are_built_leaves_no_broken_fmu(tmp_path):
    """``formation run paper`` into an empty build folder: SIGTERM during the build."""
    build = tmp_path / "build"
    proc, tmpdir = _start(["run", "paper", "--build-dir", str(build), "--no-progress",
                           "--out", str(tmp_path / "out")], tmp_path)
    t_end = time.monotonic() + 120
    # once the build's staging folder has content (a signal in the microseconds between
    # mkdtemp's mkdir and the TemporaryDirectory taking it over would leak the folder)
    while not _staging(tmpdir):
        if proc.poll() is not None or time.monotonic() > t_end:
            proc.kill()
            pytest.fail(f"no build seen (rc {proc.returncode}): {proc.communicate()}")
        time.sleep(0.02)
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=AFTER_SIGNAL)
    assert proc.returncode == 143, err
    assert "Traceback" not in err, err
    for fmu in (build / "fmus").glob("*"):          # only complete FMUs, no part files
        assert fmu.suffix == ".fmu" and zipfile.is_zipfile(fmu), sorted(build.rglob("*"))
    assert _leftovers(tmpdir) == [], err
