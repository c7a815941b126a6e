"""Hardware in the loop over UDP on 127.0.0.1: robot sides in child processes, the controller side
in this process, faults injected by the proxy (docs/hil.md, section (d)).

Every child is bounded in time (``--duration``) and stopped by the test; every
socket is on 127.0.0.1.  Real time on a shared machine: the checks are the
link's rules, re-derived from its records (a late point may add a hold, never
a wrong command), and fault counts against what the proxy says it injected.
"""
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from formation_fmu.hil.netlink import launch
from formation_fmu.hil.netlink import protocol as P
from formation_fmu.hil.netlink.controller import MODES, LinkError, run
from formation_fmu.hil.netlink.timing import udp_receive_errors
from formation_fmu.ssp.reader import read_system

PLAIN_ROBOT = Path(__file__).resolve().parent / "netlink_plain_robot.py"
HOLD, MAX_AGE = 0.02, 0.002
CONTROLLER = {"follower1": "controller1", "follower2": "controller2"}


@pytest.fixture(scope="module")
def paper(paper_ssp):
    return read_system(paper_ssp)


def _check_rules(data, link):
    """The link's rules, from its records: what each command was, given the states it had."""
    wake = link.wake_ns[:link.k + 1] * 1e-9
    entry = link.entry_ns[:link.k + 1] * 1e-9
    for p in link.peers:
        f = p.spec.component
        mode = data[f"{f}.link_mode"][1:-1].astype(int)         # commands of points 1 .. n-1
        tau = np.column_stack([data[f"{f}.tau_l"], data[f"{f}.tau_r"]])[1:-1]
        ctl = np.column_stack([data[f"{CONTROLLER[f]}.tau_l"],
                               data[f"{CONTROLLER[f]}.tau_r"]])[1:-1]
        age = data[f"{f}.state_age"]
        fresh = age <= MAX_AGE + 1e-12
        good = None
        for i, m in enumerate(mode):
            k = i + 1
            if MODES[m] == "connected":           # the controller's torque, from a fresh state
                assert fresh[k - 1] and np.array_equal(tau[i], ctl[i]), k
                good = tau[i]
            else:
                assert not fresh[k - 1], k
                last_fresh = wake[np.flatnonzero(fresh[:k])[-1]]
                if MODES[m] == "holding":
                    assert np.array_equal(tau[i], good) and entry[k] - last_fresh <= HOLD, k
                else:
                    assert np.all(tau[i] == 0.0) and entry[k] - last_fresh > HOLD, k
        prev = "connected"
        for tr in p.transitions:
            assert tr["from"] == prev and tr["to"] != prev and tr["wall"] >= 0
            prev = tr["to"]
        assert data[f"{f}.tau_l"][-1] == 0.0               # END: zero torque


def modes_seen(rb):
    return {t["to"] for t in rb["transitions"]}


def _robot_log(path):
    return json.loads(Path(path).read_text())


def _trace(path):
    return np.genfromtxt(path, delimiter=",", names=True)


def _run(paper, urls, stop, **kw):
    return run(paper, urls, stop_time=stop, hold_time=HOLD, max_age=MAX_AGE, echo=None, **kw)


@pytest.mark.parametrize("keyed", [False, True], ids=["no key", "authenticated"])
def test_plain_robot_without_the_package_interoperates(paper, tmp_path, keyed):
    """A robot side written from the byte table (socket, struct, zlib, hmac) against the
    controller, without and with the authentication (docs/hil.md)."""
    from formation_fmu.hil.netlink.auth import keygen, load_key
    out = tmp_path / "plain.json"
    key_args, key = [], None
    if keyed:
        keygen(tmp_path / "k.key")
        key_args, key = ["--key", str(tmp_path / "k.key")], load_key(tmp_path / "k.key")
    with launch.children() as kids:
        kids.append(launch.Child([sys.executable, str(PLAIN_ROBOT), "--id", "1",
                                  "--duration", "20", "--out", str(out), *key_args]))
        res, link = _run(paper, [kids[0].url], 0.5, key=key)
        assert kids[0].wait(10) == 0
    got = json.loads(out.read_text())
    assert got["bad"] == 0
    assert link.report()["authenticated"] is keyed
    rep = link.report()["robots"][0]
    assert all(v == 0 for k, v in rep["faults"].items() if k not in ("stale", "lost")), rep
    sent = {}                  # ms -> the states sent for it (a tick's, and with a key the
    for row in got["sent"]:    # answer to a HELLO the controller sent in safe stop)
        sent.setdefault(round(row[1] * 1000), []).append(tuple(row[2:]))
    d = res.data
    k = np.rint((d["time"] - d["follower1.state_age"]) * 1000).astype(int)
    used = np.column_stack([d[f"follower1.{n}"] for n, _ in P.VALUES[P.STATE]])
    assert len(sent) > 300
    for i in range(len(d)):                 # every state used is bit for bit one it sent
        assert tuple(used[i]) in sent[k[i]], i
    taken = {c[0]: c for c in got["taken"]}
    sent_cmds = {round(t * 1000): (a, b) for t, a, b in zip(d["time"], d["follower1.tau_l"],
                                                            d["follower1.tau_r"])}
    # every point's command reached it, or was not sent because the robot had passed its tick
    # (a controller behind the wall clock, on a loaded machine: commands_dropped); loopback
    # loses nothing, so a machine's speed moves commands between the two, not out of both
    assert len(taken) + rep["commands_dropped"] > 300, (len(taken), rep["commands_dropped"])
    for _seq, t, a, b, flags in taken.values():     # every command it took is one we sent
        assert sent_cmds[round(t * 1000)] == (a, b) or flags & P.END
    _check_rules(d, link)


FAULTS = {
    "loss 1 %": ("loss=0.01", "loss=0.01", ()),
    "loss 10 %": ("loss=0.1", "loss=0.1", ()),
    "bursts": ("burst_every=400,burst_len=40", "burst_every=300,burst_len=30", ()),
    "duplicated, reordered, late": ("duplicate=0.03,reorder=0.03,late=0.01",
                                    "duplicate=0.03,reorder=0.03,late=0.01", ()),
    "malformed, foreign": (
        "truncate=0.01,oversize=0.01,bad_version=0.01,bad_magic=0.01,garbage=0.01,"
        "corrupt=0.01,foreign_id=0.01,stranger=0.01",
        "truncate=0.01,oversize=0.01,bad_version=0.01,bad_magic=0.01,garbage=0.01,"
        "corrupt=0.01,foreign_id=0.01,stranger=0.01", ()),
    "every state late": ("", "late=1,late_delay=0.3", ()),
    "silent peer that comes back": ("", "", ("--silent", "0.3-1.3")),
}
def _expect(report, kinds, first, last):
    """(low, high): datagrams the proxy spoilt with one of *kinds*: with a seq in
    [first, last] (the receiver saw them for sure), and all (some may come after the end)."""
    seqs = [s for k in kinds for s in report["seqs"].get(k, []) if s is not None]
    return sum(1 for s in seqs if first <= s <= last), len(seqs)


#: proxy faults -> the count they must show up in, controller side and robot side
COUNTED = {"truncated": ("truncate",), "oversized": ("oversize",), "bad_version": ("bad_version",),
           "bad_magic": ("bad_magic", "garbage"), "bad_crc": ("corrupt",),
           "foreign_id": ("foreign_id",)}
#: faults after which the datagram never arrives: lost
GONE = ("loss", "burst", "silent")
#: faults after which it arrives malformed: counted in its class (COUNTED), not lost
SPOILT = ("truncate", "oversize", "bad_version", "bad_magic", "garbage", "corrupt", "foreign_id")


@pytest.mark.parametrize("name", list(FAULTS))
def test_faults_through_the_proxy(paper, paper_ssp, tmp_path, name):
    to_robot, to_ctl, extra = FAULTS[name]
    stop = 2.5 if extra else 1.5
    with launch.children() as kids:
        robots = [launch.robot(paper_ssp, i, "--log", str(tmp_path / f"r{i}.json"),
                               "--trace", str(tmp_path / f"r{i}.csv")) for i in (1, 2)]
        kids += robots
        proxies = [launch.proxy(r.url, "--to-robot", to_robot, "--to-controller", to_ctl,
                                "--seed", str(i), "--report", str(tmp_path / f"p{i}.json"),
                                *extra) for i, r in enumerate(robots, 1)]
        kids += proxies
        drops = udp_receive_errors()
        res, link = _run(paper, [p.url for p in proxies], stop)
        time.sleep(0.1)                      # the END and the last states through the proxy
        for c in robots + proxies:
            assert launch.stop(c) == 0, c.lines[-3:]
    _check_rules(res.data, link)
    # datagrams the kernel dropped (full receive buffers of starved processes, anywhere on the
    # machine): an upper bound of the losses nobody injected
    drops = udp_receive_errors() - drops if drops is not None else 0
    rep = link.report()
    for i, (rb, peer) in enumerate(zip(rep["robots"], link.peers), 1):
        proxy = json.loads((tmp_path / f"p{i}.json").read_text())
        robot = _robot_log(tmp_path / f"r{i}.json")
        trace = _trace(tmp_path / f"r{i}.csv")
        # the robot applies zero torque whenever it flags a timeout or the end
        flagged = (trace["flags"].astype(int) & (P.TIMEOUT | P.END)) != 0
        assert np.all(trace["tau_l"][flagged] == 0) and np.all(trace["tau_r"][flagged] == 0)
        ctl_in, rob_in = proxy["to_controller"], proxy["to_robot"]
        ctl_seen = (peer.track.first, peer.track.last)
        rob_seen = (robot["seq_first"], robot["seq_last"])
        for count, kinds in COUNTED.items():
            lo, hi = _expect(ctl_in, kinds, *ctl_seen)
            assert lo - drops <= rb["faults"][count] <= hi, (count, rb["faults"],
                                                             ctl_in["injected"], drops)
            lo, hi = _expect(rob_in, kinds, *rob_seen)
            assert lo - drops <= robot["faults"][count] <= hi, (count, robot["faults"],
                                                                rob_in["injected"], drops)
        lo, hi = _expect(ctl_in, ("duplicate",), *ctl_seen)
        assert lo - drops <= rb["faults"]["duplicate"] <= hi
        lo, hi = _expect(ctl_in, ("stranger",), *ctl_seen)
        assert lo - drops <= rb["faults"]["foreign_source"] <= hi
        lo, hi = _expect(rob_in, ("duplicate", "stranger"), *rob_seen)   # the robot takes any
        assert lo - drops <= robot["faults"]["duplicate"] <= hi          # sender: a copy
        # every datagram between the first and the last one seen that never arrived is lost,
        # and only those: the ones the proxy dropped, and at most those the kernel dropped,
        # a sender or the proxy failed to send, or that were delayed past the end.  One that
        # arrived malformed is counted in its class only (lost is the gaps less those), so a
        # spoilt one outside the gaps seen (after the last one seen: unrevealed, no later
        # datagram shows the gap; before the first one seen the same) makes lost one less.
        for side, counted, report, seen, unsent in (
                ("controller", rb, ctl_in, ctl_seen,
                 robot["send_errors"] + ctl_in["forward_errors"]),
                ("robot", robot, rob_in, rob_seen,
                 rb["send_errors"] + rob_in["forward_errors"])):
            gone = _expect(report, GONE, *seen)[0]
            spoilt_in, spoilt = _expect(report, SPOILT, *seen)
            delayed = _expect(report, ("late", "reorder"), *seen)[0]
            assert gone - (spoilt - spoilt_in) <= counted["faults"]["lost"] \
                <= gone + delayed + drops + unsent, \
                (side, seen, counted["faults"], report["injected"], drops, unsent)
        if "reorder" in to_ctl:
            lo, hi = _expect(ctl_in, ("reorder",), *ctl_seen)
            late = _expect(ctl_in, ("late",), *ctl_seen)[1]
            # classified by sequence number before any age: timing cannot change it
            assert lo <= rb["faults"]["out_of_order"] <= hi + late and lo >= 1
        if name == "every state late":        # 0.3 s late: fresh only if we lag that much
            lag = (link.wake_ns[:link.k + 1] * 1e-9 - link.S0) - np.arange(link.k + 1) * 1e-3
            age = res.data[f"{peer.spec.component}.state_age"]
            behind = (lag < 0.25) & (np.arange(link.k + 1) >= 3)
            assert not np.any(age[behind] <= MAX_AGE) and rb["faults"]["stale"] > 0
            if np.any(behind[30:]):
                assert "safe_stop" in modes_seen(rb)
        if name == "silent peer that comes back":
            # 1 s without a datagram: safe stop; the robot's states come again, and once one
            # is fresh the link is connected again (on a starved machine the robot may lag
            # the controller by more than max_age all along: then it stays stopped)
            trs = rb["transitions"]
            ends = [b["wall"] for b in trs[1:]] + [math.inf]
            stops = [(end - a["wall"], i) for i, (a, end) in enumerate(zip(trs, ends))
                     if a["to"] == "safe_stop"]
            assert stops, trs
            _, i = max(stops)                                   # the silence's safe stop
            k_stop = int(round(trs[i]["t"] / 1e-3))
            age = res.data[f"{peer.spec.component}.state_age"][k_stop:]
            assert any(t["to"] == "connected" for t in trs[i:]) or np.all(age > MAX_AGE), trs
            events = [t["event"] for t in robot["transitions"]]
            assert any(e.startswith("timeout") for e in events)
            assert any(e.startswith("commanded: commands again") for e in events)
        if name.startswith("loss") or name == "bursts":
            # the robot sends a state every tick: the proxy's losses always fall among them
            assert rb["faults"]["lost"] > 0, (rb["faults"], ctl_in["injected"])
            # the controller sends only the commands the robot can still use: one behind its
            # deadline all along (starved: 3 of 1,500 sent) may send fewer than the seeded
            # proxy lets through before its first loss (faults go by datagram count), and the
            # robot then rightly counts none (test_netlink_fuzz, "...no gap for the robot");
            # whenever the proxy lost a command between its first and last, the robot counts
            # it (the bounds above)
            gone = _expect(rob_in, GONE, *rob_seen)[0]
            assert robot["faults"]["lost"] > 0 or (gone == 0 and rb["commands_dropped"] > 0), \
                (robot["faults"], rob_seen, rob_in["injected"], rb["commands_dropped"])
            assert rb["points"]["connected"] > 0


def test_the_sample_delay_applies_each_torque_d_ticks_after_its_state(paper, paper_ssp, tmp_path):
    """--delay-steps 20: the command a point computed from the state of tick k is applied by
    the robot at tick k + 20, chosen by its date: at every tick the robot applies the tick's
    own command or holds the one before, never one dated after the tick, never a late one
    (whatever the timing); ticks 0 .. 19 get the controller's initial torques (zero)."""
    d = 20
    with launch.children() as kids:
        robot = launch.robot(paper_ssp, 1, "--trace", str(tmp_path / "r.csv"),
                             "--log", str(tmp_path / "r.json"))
        kids.append(robot)
        res, link = _run(paper, [robot.url], 1.0, delay_steps=d)
        assert launch.stop(robot) == 0
    assert link.report()["delay_steps"] == d
    _check_rules(res.data, link)
    data, tr = res.data, _trace(tmp_path / "r.csv")
    sent = np.column_stack([data["follower1.tau_l"], data["follower1.tau_r"]])
    run_ticks = (tr["flags"].astype(int) & (P.TIMEOUT | P.END)) == 0
    t, ct = tr["t"][run_ticks], tr["command_t"][run_ticks]
    assert np.all(ct <= t + 0.5e-3) and np.all(np.diff(ct) >= 0)     # never early, in order
    changed = np.flatnonzero(np.diff(ct) != 0) + 1
    assert np.all(np.abs(t[changed] - ct[changed]) < 0.5e-3)         # a new one: the tick's own
    own = np.abs(tr["t"] - tr["command_t"]) < 0.5e-3
    later = [j for j in np.rint(tr["t"][own] / 1e-3).astype(int) if d <= j < len(sent) + d - 2]
    assert later, "no tick of the robot had its own command after the first d"
    for ti, a, b in zip(tr["t"][own], tr["tau_l"][own], tr["tau_r"][own]):
        j = int(round(ti / 1e-3))
        if j < d:                                   # the initial torques (zero)
            assert (a, b) == (0.0, 0.0)
        elif j - d + 1 < len(sent) - 1:             # sent at point j - d + 1
            assert (a, b) == tuple(sent[j - d + 1]), j
    log = _robot_log(tmp_path / "r.json")
    assert log["ticks_held"] >= int(np.sum(run_ticks & ~own)) - 1 and log["clamped"] == 0


@pytest.mark.parametrize("d", [3, 10])
def test_a_link_run_with_delay_d_is_the_offline_run_with_a_transport_delay(paper_ssp, tmp_path, d):
    """The link with --delay-steps d against the paper's system with a TransportDelay of d - 1
    steps (the written .ssp): bit for bit up to the first point where a message was late
    (at normal priority on a loaded machine that may be the first point; measured figures:
    docs/hil.md); d = 10 with the batched waits (docs/hil.md, "Behind the wall clock")."""
    from formation_fmu.hil.netlink.compare import compare, delayed_system
    offline, hil, link, s = compare(paper_ssp, 1.0, work=tmp_path, delay_steps=d,
                                    offline_path=delayed_system(d, tmp_path / "build"))
    assert link.batch == (1 if d < 8 else d // 4)
    assert s["bit_identical_before"] and s["exact_until_point"] >= 1, s["exact_until_point"]
    assert {c.name for c in read_system(delayed_system(d, tmp_path / "build")).components.values()} >= {
        "follower1_delay", "follower2_delay"}


def test_a_run_whose_robot_was_stopped_exits_3_naming_it(paper_ssp, tmp_path):
    """A proxy silent from 0.1 to 0.9 s of a 1 s run: robot 1 in safe stop most of the run;
    formation run --robots writes its files and exits 3 with one line naming robot 1 and
    why (it exited 0 before); summary.json says the same."""
    with launch.children() as kids:
        robots = [launch.robot(paper_ssp, i) for i in (1, 2)]
        kids += robots
        proxy = launch.proxy(robots[0].url, "--silent", "0.1-0.9")
        kids.append(proxy)
        p = subprocess.run([sys.executable, "-m", "formation_fmu.cli", "run", str(paper_ssp),
                            "--robots", f"{proxy.url},{robots[1].url}", "--stop-time", "1",
                            "--out", str(tmp_path / "out")], capture_output=True, text=True,
                           timeout=120)
    assert p.returncode == 3, (p.returncode, p.stderr)
    assert p.stderr.count("\n") == 1 and "robot 1 (follower1): " in p.stderr and \
        "of the points in hold or safe stop (more than 5%)" in p.stderr, p.stderr
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    v = summary["link"]["verdict"]
    assert not v["ok"] and not v["robots"][0]["ok"] and v["robots"][0]["degraded_share"] > 0.5
    assert (tmp_path / "out" / "results.csv").is_file()


@pytest.mark.parametrize("args, message", [
    (["--robots", "udp://10.1.2.3:47001"], "needs --bind"),
    (["--robots", "tcp://127.0.0.1:1"], "expected udp://HOST:PORT"),
    (["--robots", "udp://127.0.0.1:1,udp://127.0.0.1:2,udp://127.0.0.1:3"], "only 2 robot"),
    (["--robots", "udp://127.0.0.1:1#leader"], "not a robot plant"),
    (["--robots", "udp://127.0.0.1:1", "--real-time", "2"], "factor 1"),
    (["--robots", "udp://127.0.0.1:1", "--hold-time", "nan"], "--hold-time"),
    (["--robots", "udp://127.0.0.1:1", "--delay-steps", "0"], "--delay-steps 0"),
    (["--robots", "udp://127.0.0.1:1", "--delay-steps", "1001"], "--delay-steps 1001"),
    (["--robots", "udp://127.0.0.1:1", "--latency-budget", "nan"], "--latency-budget nan"),
    (["--robots", "udp://127.0.0.1:1", "--latency-budget", "2"], "2000 steps"),
])
def test_bad_link_options_exit_2(paper_ssp, tmp_path, args, message):
    p = subprocess.run([sys.executable, "-m", "formation_fmu.cli", "run", str(paper_ssp),
                        "--out", str(tmp_path), *args], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and message in p.stderr and p.stderr.count("\n") == 1, p.stderr


@pytest.mark.parametrize("args, message", [
    (["--id", "0"], "--id 0"), (["--id", "3"], "2 robot plant"),
    (["--id", "1", "--component", "leader"], "not a robot plant"),
    (["--id", "1", "--set", "x0"], "NAME=VALUE"), (["--id", "1", "--set", "nope=1"], "nope"),
    (["--id", "1", "--timeout", "0"], "timeout"),
    # R17: the FMU's refusal in one line, naming the value and the FMU file, not the folder
    # it was extracted to; a bad step size blamed on --step-size (it was blamed on --spin)
    (["--id", "1", "--set", "m=-1"], "follower1: m = -1.0 must be > 0 (RobotPlant.fmu)"),
    (["--id", "1", "--set", "m=x"], "m = 'x': not a number"),
    (["--id", "1", "--step-size", "nan"], "--step-size nan: must be a finite number > 0"),
    (["--id", "1", "--step-size", "-1"], "--step-size -1.0"),
    (["--id", "1", "--torque-limit", "0"], "--torque-limit 0.0"),
    (["--id", "1", "--torque-limit", "inf"], "--torque-limit inf"),
])
def test_bad_robot_options_exit_2(paper_ssp, args, message):
    import tempfile
    p = subprocess.run([sys.executable, "-m", "formation_fmu.cli", "hil", "robot", "--system",
                        str(paper_ssp), "--port", "0", "--duration", "1", *args],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and message in p.stderr, (p.returncode, p.stderr)
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr
    # no temporary folder (the .ssp's extracted FMUs) but the one the test's .ssp is in
    assert tempfile.gettempdir() not in p.stderr.replace(str(paper_ssp), "SSP"), p.stderr


def test_a_robot_that_does_not_answer_is_an_error(paper):
    import socket
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))                    # a port where nobody answers
    try:
        with pytest.raises(LinkError, match=r"no answer within 0.3 s from robot 1"):
            _run(paper, [f"udp://127.0.0.1:{s.getsockname()[1]}"], 0.1, connect_timeout=0.3)
    finally:
        s.close()


@pytest.mark.slow
def test_paper_scenario_through_the_link_gives_the_offline_answer(paper_ssp, tmp_path):
    """20 s at 1 kHz in real time: bit for bit until the first late message; after it, on the
    robots' time, within the paper's band of the offline errors when the controller side kept
    pace (measured), else bounded (docs/hil.md, "Same answer")."""
    import os
    from formation_fmu.hil.netlink.compare import compare
    # the rig's configuration where permitted (root here and on CI; restored afterwards,
    # the robots are bounded children): the controller side on the last CPU, the robots on 0
    rig = ({"rt_priority": 10, "cpu_controller": (os.cpu_count() or 1) - 1, "cpu_robots": 0}
           if os.geteuid() == 0 else {})
    offline, hil, link, s = compare(paper_ssp, 20.0, work=tmp_path, **rig)
    assert s["bit_identical_before"] and s["exact_until_point"] >= 1
    for f in ("follower1", "follower2"):
        assert s["offline"][f]["requirement_met"]
        d = s["difference"][f]
        assert np.isfinite(d["max_abs_diff_rho_error"]) and np.isfinite(d["max_abs_diff_phi_error"])
    r = s["link"]
    kept_pace = r["max_lateness"] <= HOLD and r["points_missed_deadline"] <= 0.05 * r["points"]
    if kept_pace and all(s["difference"][f]["rows_compared"] > 0.9 * r["points"]
                         for f in ("follower1", "follower2")):
        for f in ("follower1", "follower2"):
            d = s["difference"][f]
            assert d["max_abs_diff_rho_error_t_ge_12"] <= 0.01, d
            assert d["max_abs_diff_phi_error_t_ge_12"] <= 0.01, d
            assert s["hil"][f]["requirement_met"], s["hil"][f]
    else:                  # a starved machine: the link's rules held all the same
        _check_rules(hil, link)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SCHED_FIFO: Linux")
def test_the_real_time_configuration_end_to_end(paper_ssp, tmp_path):
    """A rig's configuration on both sides (docs/hil.md): the robots and `formation run
    --robots` at SCHED_FIFO 5 with --cpu and --spin, every process bounded and waited for;
    what was in effect is in the logs and summary.json (the notices when not permitted)."""
    import os
    cpu = (os.cpu_count() or 1) - 1
    rt = ["--rt-priority", "5", "--cpu", str(cpu), "--spin", "1e-4"]
    with launch.children() as kids:
        kids += [launch.robot(paper_ssp, i, "--log", str(tmp_path / f"r{i}.json"), *rt,
                              "--once", duration=60) for i in (1, 2)]
        p = subprocess.run([sys.executable, "-m", "formation_fmu.cli", "run", str(paper_ssp),
                            "--robots", ",".join(k.url for k in kids), "--stop-time", "1",
                            "--out", str(tmp_path / "out"), *rt], capture_output=True,
                           text=True, timeout=180)
        assert p.returncode == 0 or (p.returncode == 3 and "verdict failed: robot" in p.stderr), \
        p.stderr                         # 3: a robot degraded on a loaded machine (the verdict)
        for k in kids:
            assert k.wait(30) == 0, k.lines[-3:]           # --once: exits at END
    link = json.loads((tmp_path / "out" / "summary.json").read_text())["link"]
    states = [link["real_time"]] + [_robot_log(tmp_path / f"r{i}.json")["real_time"]
                                    for i in (1, 2)]
    for st in states:
        if os.geteuid() == 0:
            assert (st["policy"], st["priority"], st["cpus"], st["memory_locked"],
                    st["idle_latency_held"], st["notices"]) == ("SCHED_FIFO", 5, [cpu], True,
                                                                True, []), st
        else:
            assert st["notices"] and st["policy"] == "SCHED_OTHER"
    assert link["points"] == 1001
    for rb in link["robots"]:
        assert all(v == 0 for k, v in rb["faults"].items() if k not in ("stale", "lost"))
        assert rb["points"]["connected"] > 0
