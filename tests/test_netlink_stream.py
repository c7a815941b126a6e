"""A robot-link run streams its rows (issue 9 item 4 for ``--robots``): the system's and the
link's columns go to the output file chunk by chunk through the runner's sinks, in memory
that does not grow with the run; an interrupted or failed run keeps every complete chunk.

Robots on 127.0.0.1 only, each a child bounded by ``--duration`` and stopped by the test;
the controller side in this process or in a child bounded by a timeout.
"""
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from formation_fmu.cosim import FMUError, SetupError, Simulation
from formation_fmu.cosim.rowfile import RowFile
from formation_fmu.cosim.hook import HookError
from formation_fmu.analysis.metrics import formation_metrics, formation_pairs
from formation_fmu.hil.netlink import launch
from formation_fmu.hil.netlink.controller import run
from formation_fmu.ssp.reader import read_system

PLAIN_ROBOT = Path(__file__).resolve().parent / "netlink_plain_robot.py"
#: The link's columns per robot, in order, as the file has had them since the link exists.
LINK_COLUMNS = ("x", "y", "theta", "v", "omega", "v_dot", "omega_dot", "tau_l", "tau_r",
                "link_mode", "state_age")


@pytest.fixture(scope="module")
def paper(paper_ssp):
    return read_system(paper_ssp)


def _header(paper, robots):
    """time, every output of the components the link keeps (SSD order), the link's columns."""
    sim = Simulation(paper)
    kept = [f"{c}.{v}" for c, v in sim.recorded if c not in robots]
    return ["time"] + kept + [f"{r}.{c}" for r in robots for c in LINK_COLUMNS]


def _bits(a):
    return np.ascontiguousarray(a).view(np.uint8).tobytes()


@pytest.mark.parametrize("stop, interval, times", [
    (1.5, None, np.arange(1501) * 1e-3),                         # 2 chunks: the ring wraps
    (0.5, 0.03, np.append(np.arange(17) * 0.03, 0.5)),          # the stop time off the grid
])
def test_rows_are_the_recorded_points_with_their_own_values(paper, tmp_path, stop, interval,
                                                            times):
    """Every step, and an output interval of 30 ms at a 1 ms step: the rows are the
    recorded points, each with the link's values of its own point: the state used (one the
    robot sent, bit for bit, stamped time - state_age) and the command sent (the one the
    robot took for that time); the .npy file holds exactly the rows returned in memory."""
    out = tmp_path / "plain.json"
    npy = tmp_path / "r.npy"
    with launch.children() as kids:
        kids.append(launch.Child([sys.executable, str(PLAIN_ROBOT), "--id", "1",
                                  "--duration", "20", "--out", str(out)]))
        res, link = run(paper, [kids[0].url], stop_time=stop, output_interval=interval,
                        echo=None, npy_path=npy)
        assert kids[0].wait(10) == 0
    d = res.data
    assert list(d.dtype.names) == _header(paper, ["follower1"])
    assert np.allclose(d["time"], times, rtol=0, atol=1e-12) and len(d) == len(times)
    back = RowFile(npy).read()
    assert back.dtype == d.dtype and _bits(back) == _bits(d)
    got = json.loads(out.read_text())
    sent = {round(row[1] * 1000): row[2:] for row in got["sent"]}
    taken = {round(c[1] * 1000): (c[2], c[3]) for c in got["taken"]}
    age = d["follower1.state_age"]
    assert np.all(np.isfinite(age))
    used = np.column_stack([d[f"follower1.{n}"] for n in LINK_COLUMNS[:7]])
    for i in range(len(d)):
        assert tuple(used[i]) == tuple(sent[round((d["time"][i] - age[i]) * 1000)]), i
    modes = d["follower1.link_mode"]
    assert set(np.unique(modes)) <= {0.0, 1.0, 2.0}
    for i in range(1, len(d) - 1):       # the command of that point (taken unless it was lost)
        k = round(d["time"][i] * 1000)
        if k in taken:
            assert taken[k] == (d["follower1.tau_l"][i], d["follower1.tau_r"][i]), i
    assert d["follower1.tau_l"][-1] == d["follower1.tau_r"][-1] == 0.0      # END
    rep = link.report()["robots"][0]
    assert sum(rep["points"].values()) == link.k + 1 == round(stop * 1000) + 1   # every point


def test_latency_statistics_are_bounded_and_exact_as_long_as_they_can_be():
    """Samples: numpy's percentiles over the first EXACT_SAMPLES; past them, count, mean and
    max exact and the percentiles within half a bin (0.05 %) of numpy's, in fixed memory."""
    from formation_fmu.hil.netlink.stats import BIN_WIDTH, Samples, describe_ns
    rng = np.random.default_rng(3)
    a = np.rint(rng.lognormal(11, 0.8, 5000)).astype(np.int64)        # ~60 us, long tail
    s = Samples(10, exact=4000)
    for part in np.array_split(a[:4000], 7):
        s.add(part)
    assert s.describe() == describe_ns(a[:4000])
    for part in np.array_split(a[4000:], 3):
        s.add(part)
    got, want = s.describe(), describe_ns(a)
    assert got["count"] == 5000 and got["max_us"] == want["max_us"]
    assert got["mean_us"] == pytest.approx(want["mean_us"], rel=1e-12)
    for q in ("median_us", "p99_us", "p999_us"):
        rank = int({"median_us": 0.5, "p99_us": 0.99, "p999_us": 0.999}[q] * 4999)
        exact = np.sort(a)[rank] / 1e3        # the sample at that rank (numpy: next to it)
        assert abs(got[q] / exact - 1) <= BIN_WIDTH / 2 + 1e-12, (q, got[q], exact, want[q])
    assert len(s.exact) == 0 and s.hist.nbytes < 300_000


def test_bounded_mode_needs_a_file(paper):
    with pytest.raises(SetupError, match="keep=False keeps the rows nowhere"):
        run(paper, ["udp://127.0.0.1:9"], stop_time=0.1, keep=False, echo=None)


def _raise_at(t_fail, action):
    def hook(step):
        if step.time >= t_fail:
            action(step)
    return hook


def _boom(step):
    raise RuntimeError("pose sensor lost")


def _bad_tune(step):
    step.tune("controller1.rho_d", -1.0)


@pytest.mark.parametrize("what, error, keep, fmt", [
    ("hook error", HookError, False, "csv"),
    ("FMU error", FMUError, True, "npy"),
])
def test_a_failure_mid_run_keeps_every_row_in_the_file(paper, paper_ssp, tmp_path, what, error,
                                                       keep, fmt):
    """Another hook raising, an FMU refusing a value (controller1.rho_d = -1 at 1.2 s): the
    error names it; the file holds every row computed (more than one chunk), with the
    link's columns; every robot was sent END."""
    path = tmp_path / f"r.{fmt}"
    action = _boom if what == "hook error" else _bad_tune
    with launch.children() as kids:
        kids += [launch.robot(paper_ssp, i, "--once") for i in (1, 2)]
        with pytest.raises(error) as info:
            run(paper, [k.url for k in kids], stop_time=30.0, echo=None, keep=keep,
                on_step=_raise_at(1.2, action), **{f"{fmt}_path": path})
        for k in kids:
            assert k.wait(10) == 0, k.lines[-3:]           # --once: exits at END
    exc = info.value
    assert exc.link is not None and exc.summary.failure
    rows = RowFile(path)
    assert rows.names == _header(paper, ["follower1", "follower2"])
    back = rows.read()
    assert len(back) == exc.summary.rows > 1001
    assert back["time"][-1] == pytest.approx(1.2)
    assert np.array_equal(back["time"], np.arange(len(back)) * 1e-3)
    assert np.all(np.isfinite(back["follower1.state_age"][1:]))
    if keep:
        assert _bits(exc.result) == _bits(back)
    else:
        assert exc.result is None


def _rows_in(path):
    if not path.exists():
        return 0
    if path.suffix == ".npy":
        try:
            return len(np.load(path, mmap_mode="r"))
        except ValueError:              # between the rows and the header's new count
            return 0
    return path.read_bytes().count(b"\n") - 1


def _rss_kib(pid):
    with open(f"/proc/{pid}/status") as f:
        return int(re.search(r"VmRSS:\s+(\d+)", f.read()).group(1))


@pytest.mark.parametrize("signum, fmt", [(signal.SIGINT, "csv"), (signal.SIGTERM, "npy")])
def test_an_interrupted_long_run_keeps_its_rows_in_small_memory(paper_ssp, tmp_path, signum,
                                                                fmt):
    """``formation run --robots --stop-time 3600`` (3.6 million points; the link used to
    preallocate ~430 MB of columns and timings for them, and keep every row): RSS stays small,
    the rows arrive chunk by chunk, SIGINT/SIGTERM ends it with the usual line and exit code,
    every row in the file, summary.json with the failure and the link's report."""
    out = tmp_path / "out"
    path = out / f"results.{fmt}"
    env = dict(os.environ, TMPDIR=str(tmp_path))
    with launch.children() as kids:
        kids.append(launch.robot(paper_ssp, 1, duration=90))
        ctl = subprocess.Popen([sys.executable, "-m", "formation_fmu.cli", "run", str(paper_ssp),
                                "--robots", kids[0].url, "--stop-time", "3600", "--format", fmt,
                                "--out", str(out), "--no-progress"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, env=env)
        try:
            t_end = time.monotonic() + 60
            while _rows_in(path) < 2001:
                assert ctl.poll() is None, ctl.communicate()
                assert time.monotonic() < t_end, _rows_in(path)
                time.sleep(0.05)
            rss = _rss_kib(ctl.pid)
            ctl.send_signal(signum)
            stdout, stderr = ctl.communicate(timeout=60)
        finally:
            if ctl.poll() is None:
                ctl.kill()
                ctl.communicate()
    print(f"VmRSS {rss} KiB at {_rows_in(path)} rows of 3,600,001")
    assert rss < 250 * 1024, rss
    assert ctl.returncode == 128 + signum, stderr
    by = " by SIGTERM" if signum == signal.SIGTERM else ""
    m = re.fullmatch(rf"formation run: interrupted at t = \S+ s{by} \((\d+) rows kept\)\n", stderr)
    assert m, stderr
    rows = RowFile(path)
    assert len(rows) == int(m.group(1)) > 2001
    assert rows.names[-len(LINK_COLUMNS):] == [f"follower1.{c}" for c in LINK_COLUMNS]
    if fmt == "csv":
        assert path.read_bytes().endswith(b"\n")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failure"].startswith("interrupted at t = ")
    assert summary["link"]["points"] >= len(rows) - 1
    assert "link: 1 robot(s)" in stdout


LIMITED = textwrap.dedent("""
    import resource, signal, sys
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    limit = int(sys.argv[1])
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    from formation_fmu.cli import console
    sys.exit(console(sys.argv[2:]))
""")


def test_an_io_error_mid_run_keeps_the_complete_chunks(paper_ssp, tmp_path):
    """A file size limit (EFBIG, as a full disk) during a robot run: exit 1, the usual line,
    the CSV cut back to its last complete row (C10: every complete row that reached it, not
    only its complete chunks), summary.json with the failure."""
    out = tmp_path / "out"
    with launch.children() as kids:
        kids.append(launch.robot(paper_ssp, 1, duration=90))
        p = subprocess.run([sys.executable, "-c", LIMITED, "3000000", "run", str(paper_ssp),
                            "--robots", kids[0].url, "--stop-time", "30", "--out", str(out),
                            "--no-progress"], capture_output=True, text=True, timeout=120,
                           env=dict(os.environ, TMPDIR=str(tmp_path)))
    assert p.returncode == 1, p.stderr
    m = re.fullmatch(r"formation run: \S+results\.csv: File too large after (\d+) rows; kept "
                     r"(\d+) complete rows\n", p.stderr)
    assert m, p.stderr
    kept = int(m.group(2))
    assert kept >= 1001 and kept <= int(m.group(1))
    csv = (out / "results.csv").read_bytes()
    assert csv.endswith(b"\n") and csv.count(b"\n") == kept + 1
    assert json.loads((out / "summary.json").read_text())["failure"].startswith(
        f"{out / 'results.csv'}: File too large")


def test_formation_run_with_robots_writes_npy_and_reports_from_it(paper, paper_ssp, tmp_path):
    """``--format npy`` with ``--robots``: results.npy with the header of the CSV, and
    summary.json's figures those of the rows read back from it."""
    out = tmp_path / "out"
    with launch.children() as kids:
        kids += [launch.robot(paper_ssp, i) for i in (1, 2)]
        p = subprocess.run([sys.executable, "-m", "formation_fmu.cli", "run", str(paper_ssp),
                            "--robots", ",".join(k.url for k in kids), "--stop-time", "1.5",
                            "--format", "npy", "--out", str(out), "--no-progress"],
                           capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 or (p.returncode == 3 and "verdict failed: robot" in p.stderr), \
        p.stderr                         # 3: a robot degraded on a loaded machine (the verdict)
    assert "results.npy, summary.json, fig1" in p.stdout
    data = np.load(out / "results.npy")
    assert list(data.dtype.names) == _header(paper, ["follower1", "follower2"])
    assert len(data) == 1501
    summary = json.loads((out / "summary.json").read_text())
    pairs = formation_pairs(paper, Simulation(paper).value)
    assert summary["followers"] == json.loads(json.dumps(formation_metrics(data, pairs)))
    assert summary["rows"] == 1501 and summary["link"]["points"] == 1501
    assert (out / "fig1_trajectories.png").exists() and not (out / "results.csv").exists()


#: A robot-link run alone (the report's figures grow with the rows up to their bound, 50,000:
#: tests/test_hardening_output.py), its rows to a .npy file; then its peak memory.
RUN_PEAK = textwrap.dedent("""
    import sys
    from formation_fmu.hil.netlink.controller import run
    from formation_fmu.ssp.reader import read_system
    ssp, stop, out, *urls = sys.argv[1:]
    res, link = run(read_system(ssp), urls, stop_time=float(stop), echo=None, keep=False,
                    npy_path=out)
    link.report()
    status = open("/proc/self/status").read()
    print("VmHWM", [l.split()[1] for l in status.splitlines() if l.startswith("VmHWM")][0])
""")


def _peak_kib(ssp, stop, tmp_path):
    out = tmp_path / f"peak{stop:g}.npy"
    with launch.children() as kids:
        kids += [launch.robot(ssp, i, duration=stop + 90) for i in (1, 2)]
        p = subprocess.run([sys.executable, "-c", RUN_PEAK, str(ssp), str(stop), str(out),
                            *(k.url for k in kids)], capture_output=True, text=True,
                           timeout=stop + 120)
    assert p.returncode == 0, p.stderr
    assert len(np.load(out, mmap_mode="r")) == round(stop * 1000) + 1
    return int(re.search(r"VmHWM (\d+)", p.stdout).group(1))


@pytest.mark.slow
def test_peak_memory_of_a_robot_run_does_not_grow_with_the_run(paper_ssp, tmp_path):
    """2 s and 20 s through the link at 1 kHz (2,001 and 20,001 points, two robots): the same
    peak within 4 MiB (before: about 1 kB more per point, the rows kept and merged with the
    link's preallocated columns, 18 MB more for the longer run)."""
    short = _peak_kib(paper_ssp, 2.0, tmp_path)
    long = _peak_kib(paper_ssp, 20.0, tmp_path)
    print(f"peak VmHWM {short} KiB (2 s), {long} KiB (20 s)")
    assert long - short < 4 * 1024, (short, long)
