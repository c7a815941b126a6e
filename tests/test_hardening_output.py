"""Hardening (issue 9 items 4 and 12): bounded memory however long the run, full disks and I/O errors.

Child processes only (the limits and signals go to them, never to pytest):

* a file size limit (``RLIMIT_FSIZE``, SIGXFSZ ignored: writes then fail with
  EFBIG, as on a full disk with ENOSPC): exit 1, one line naming the file and
  the rows kept, the CSV ending in a complete line, the .npy file valid with
  exactly those rows, summary.json with the failure;
* summary.json or a figure that cannot be written: exit 1, named, the rest kept;
* peak memory (VmHWM) of ``formation run`` for two run lengths 10x apart;
* ``formation run paper --stop-time 1e7`` (10**10 steps; it used to die in a
  3.6 TiB allocation) runs, in flat memory, and stops cleanly on SIGINT.
"""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from formation_fmu.cosim.rowfile import RowFile

LIMITED = textwrap.dedent("""
    import resource, signal, sys
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    limit = int(sys.argv[1])
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    from formation_fmu.cli import console
    sys.exit(console(sys.argv[2:]))
""")

PEAK = textwrap.dedent("""
    import sys
    from formation_fmu.cli import main
    code = main(sys.argv[1:])
    status = open("/proc/self/status").read()
    print("VmHWM", [l.split()[1] for l in status.splitlines() if l.startswith("VmHWM")][0])
    sys.exit(code)
""")


def _child(script, *args, tmp_path, timeout=300):
    tmpdir = tmp_path / "tmp"
    tmpdir.mkdir(exist_ok=True)
    env = dict(os.environ, TMPDIR=str(tmpdir))
    proc = subprocess.run([sys.executable, "-c", script, *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=timeout)
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc


@pytest.mark.parametrize("fmt, limit", [("csv", 3_000_000), ("npy", 3_000_000),
                                        ("csv", 400_000), ("npy", 400_000)])
def test_file_size_limit(paper_native_ssp, tmp_path, fmt, limit):
    out = tmp_path / "out"
    proc = _child(LIMITED, limit, "run", paper_native_ssp, "--out", out, "--no-progress",
                  "--format", fmt, tmp_path=tmp_path)
    path = out / f"results.{fmt}"
    m = re.fullmatch(rf"formation run: {re.escape(str(path))}: File too large after (\d+) rows; "
                     r"kept (\d+) complete rows\n", proc.stderr)
    assert proc.returncode == 1 and m, proc.stderr
    recorded, kept = map(int, m.groups())
    assert 0 < kept < recorded < 20001
    raw = path.read_bytes()
    assert len(raw) <= limit
    # every complete row that fit is kept (issue 20 C10: it was cut back to the last complete
    # chunk of 1,000 rows: 0 rows at the smaller limit), so less than a row's bytes are left
    if fmt == "csv":
        assert raw.count(b"\n") == kept + 1 and raw.endswith(b"\n")      # the header, the rows
        longest = max(len(line) + 1 for line in raw.splitlines())
        assert limit - len(raw) < longest
    else:
        data = np.load(path)
        assert data.shape == (kept,)
        assert limit - len(raw) < data.dtype.itemsize
    if kept:
        rows = RowFile(path).read()
        assert len(rows) == kept and rows["time"][-1] == pytest.approx((kept - 1) * 1e-3)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failure"] == m.group(0)[len("formation run: "):-1]
    assert summary["rows"] == recorded
    assert "FAILED: " + summary["failure"] in proc.stdout
    assert not list((tmp_path / "tmp").iterdir())           # extracted FMUs removed


API_LIMITED = textwrap.dedent("""
    import json, resource, signal, sys
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    from formation_fmu.cosim import OutputError, Simulation
    sim = Simulation(sys.argv[1], stop_time=5.0)
    resource.setrlimit(resource.RLIMIT_FSIZE, (2_000_000, 2_000_000))
    try:
        sim.run(progress=False, **{sys.argv[2]: sys.argv[3]})
    except OutputError as exc:
        print(json.dumps({"path": exc.path, "rows": exc.rows, "kept": exc.kept,
                          "errno": exc.errno, "result": len(exc.result),
                          "summary_rows": exc.summary.rows, "failure": exc.summary.failure,
                          "states": [i.state for i in sim.instances]}))
        sys.exit(exc.exit_code)
""")


@pytest.mark.parametrize("fmt", ["csv", "npy"])
def test_file_size_limit_from_python_frees_the_fmus_and_keeps_the_rows(paper_native_ssp,
                                                                      tmp_path, fmt):
    import errno
    path = tmp_path / f"r.{fmt}"
    proc = _child(API_LIMITED, paper_native_ssp, f"{fmt}_path", path, tmp_path=tmp_path)
    assert proc.returncode == 1, proc.stderr
    report = json.loads(proc.stdout)
    assert report["states"] == ["freed"] * 5
    assert report["errno"] == errno.EFBIG and report["path"] == str(path)
    # the run stopped at the failing chunk; keep=True: every row it recorded is in memory
    assert report["result"] == report["summary_rows"] == report["rows"] <= 5001
    assert 0 < report["kept"] < report["rows"]
    assert len(RowFile(path).read()) == report["kept"]
    assert report["failure"].endswith(f"kept {report['kept']} complete rows")


@pytest.mark.parametrize("blocked, kept", [
    ("summary.json", ["results.csv"]),
    ("fig2_errors.png", ["results.csv", "summary.json", "fig1_trajectories.png"])])
def test_report_file_that_cannot_be_written(paper_native_ssp, tmp_path, blocked, kept):
    out = tmp_path / "out"
    stem, suffix = blocked.rsplit(".", 1)
    (out / f".{stem}.part.{suffix}").mkdir(parents=True)       # the temporary name: a folder
    proc = _child(LIMITED, 10 ** 12, "run", paper_native_ssp, "--out", out, "--no-progress",
                  "--stop-time", "2", tmp_path=tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr == (f"formation run: {out / blocked}: Is a directory (writing the report, "
                           "after the run); kept " + ", ".join(str(out / k) for k in kept) + "\n")
    assert (out / "results.csv").read_bytes().count(b"\n") == 2002
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == sorted(kept)


def _peak_kib(ssp, stop, tmp_path):
    out = tmp_path / f"soak{stop:g}"
    proc = _child(PEAK, "run", ssp, "--out", out, "--no-progress", "--format", "npy",
                  "--stop-time", stop, tmp_path=tmp_path, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert np.load(out / "results.npy", mmap_mode="r").shape == (round(stop * 1000) + 1,)
    assert json.loads((out / "summary.json").read_text())["followers"]
    shutil.rmtree(out)
    return int(re.search(r"VmHWM (\d+)", proc.stdout).group(1))


@pytest.mark.slow
def test_peak_memory_does_not_grow_with_the_run(paper_native_ssp, tmp_path):
    """``formation run`` 40 s and 400 s (40,001 and 400,001 rows of 58 columns; the old
    preallocated rows alone were 18.6 and 186 MB): the same peak within 16 MiB."""
    short = _peak_kib(paper_native_ssp, 40.0, tmp_path)
    long = _peak_kib(paper_native_ssp, 400.0, tmp_path)
    print(f"peak VmHWM {short} KiB (40 s), {long} KiB (400 s)")
    assert long - short < 16 * 1024, (short, long)


def _rss_kib(pid):
    with open(f"/proc/{pid}/status") as f:
        return int(re.search(r"VmRSS:\s+(\d+)", f.read()).group(1))


@pytest.mark.slow
def test_paper_for_ten_million_seconds_runs_in_flat_memory_and_stops_on_sigint(fmu_dir, tmp_path):
    build = tmp_path / "build"
    shutil.copytree(fmu_dir, build / "fmus")
    out = tmp_path / "out"
    env = dict(os.environ, TMPDIR=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-m", "formation_fmu.cli", "run", "paper",
                             "--stop-time", "1e7", "--build-dir", str(build), "--out", str(out),
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    csv = out / "results.csv"

    def rows():
        return csv.read_bytes().count(b"\n") - 1 if csv.exists() else 0
    try:
        samples, t_end = [], time.monotonic() + 240
        for want in (3000, 6000, 9000):            # progress: rows arrive chunk by chunk
            while rows() < want:
                assert proc.poll() is None, proc.communicate()
                assert time.monotonic() < t_end, f"{rows()} rows"
                time.sleep(0.05)
            samples.append(_rss_kib(proc.pid))
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert max(samples) - samples[0] < 8 * 1024, samples
    assert proc.returncode == 130, stderr
    m = re.fullmatch(r"formation run: interrupted at t = \S+ s \((\d+) rows kept\)\n", stderr)
    assert m, stderr
    assert rows() == int(m.group(1)) >= 9000
    assert csv.read_bytes().endswith(b"\n")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failure"].startswith("interrupted at t = ") and summary["steps"] > 8999


def test_npy_file_of_a_killed_run_is_valid(paper_native_ssp, tmp_path):
    """SIGKILL (nothing runs after it): the header counts the rows of the last complete chunk."""
    out = tmp_path / "out"
    env = dict(os.environ, TMPDIR=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-m", "formation_fmu.cli", "run",
                             str(paper_native_ssp), "--stop-time", "1e6", "--format", "npy",
                             "--out", str(out), "--no-progress"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=env)
    path = out / "results.npy"
    try:
        t_end = time.monotonic() + 120
        while not path.exists() or path.stat().st_size < 20_000_000:
            assert proc.poll() is None and time.monotonic() < t_end
            time.sleep(0.02)
        proc.kill()
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    rows = np.load(path, mmap_mode="r")
    assert len(rows) >= 20_000_000 // (58 * 8) - 1001 and (len(rows) - 1) % 1000 == 0
    assert rows["time"][-1] == pytest.approx((len(rows) - 1) * 1e-3)
    assert len(RowFile(path).read(["time"])) == len(rows)
