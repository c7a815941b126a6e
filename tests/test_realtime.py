"""The real-time configuration (formation_fmu.hil.realtime; --rt-priority, --cpu, --spin).

What the system grants is applied in child processes only (bounded, waited for): the
test process itself never runs at a real-time priority.  A refusal is simulated in
process by making the system calls fail.
"""
import json
import os
import subprocess
import sys
import textwrap

import pytest

from formation_fmu.hil import realtime

ROOT = os.geteuid() == 0 if hasattr(os, "geteuid") else False


def _python(code, timeout=60):
    p = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                       text=True, timeout=timeout)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("priority, cpu, message", [
    (0, None, "--rt-priority 0"), (100, None, "--rt-priority 100"),
    (1.5, None, "--rt-priority 1.5"), (True, None, "--rt-priority True"),
    (None, -1, "--cpu -1"), (None, os.cpu_count(), f"--cpu {os.cpu_count()}"),
    (None, "0", "--cpu '0'"),
])
def test_bad_values_name_the_option(priority, cpu, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(")):
        realtime.check(priority, cpu)


def test_every_refusal_is_a_notice_and_nothing_fails(monkeypatch):
    def refuse(*args):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "sched_setaffinity", refuse)
    monkeypatch.setattr(realtime, "_mlockall", lambda: 1)
    state = realtime.apply(50, 0)
    assert len(state["notices"]) == 3, state
    cpu, mem, prio = state["notices"]
    assert cpu.startswith("--cpu 0 not applied (Operation not permitted")
    assert mem.startswith("memory not locked (mlockall: Operation not permitted")
    assert prio.startswith("--rt-priority 50 not applied (Operation not permitted") \
        and prio.endswith("running at normal priority")
    assert all("\n" not in n for n in state["notices"])
    assert state["policy"] == "SCHED_OTHER"           # read back: nothing changed
    lines = []
    with realtime.RealTime(50, 0, echo=lines.append, who="formation run") as rt:
        assert rt.state["notices"] == state["notices"]
    assert lines == [f"formation run: {n}" for n in state["notices"]]


def test_nothing_asked_touches_nothing(monkeypatch):
    monkeypatch.setattr(os, "sched_setscheduler", None)      # a call would fail the test
    with realtime.RealTime() as rt:
        assert rt.state is None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SCHED_FIFO: Linux")
def test_applied_restored_and_not_inherited():
    """In a child: FIFO 5 on CPU 0 with memory locked (when permitted: root here and on CI),
    a grandchild started meanwhile at normal priority (SCHED_RESET_ON_FORK), and after the
    block the previous policy, CPUs and no locked memory."""
    got = _python("""
        import json, os, subprocess, sys
        from formation_fmu.hil import realtime
        def qos():   # the system's current CPU latency limit [us] (PM QoS), None if unreadable
            try:
                with open(realtime.CPU_LATENCY, "rb") as f:
                    return int.from_bytes(f.read(4), "little", signed=True)
            except OSError:
                return None
        def holds():  # this process holds a request: the device open (the limit is the least
            fds = []  # of every process's requests, so another rig's 0 may stand after ours)
            for fd in os.listdir("/proc/self/fd"):
                try:
                    fds.append(os.readlink(f"/proc/self/fd/{fd}"))
                except OSError:
                    pass
            return realtime.CPU_LATENCY in fds
        before = realtime.current()
        with realtime.RealTime(5, 0) as rt:
            inside, qos_inside, held = realtime.current(), qos(), holds()
            child = subprocess.run([sys.executable, "-c",
                                    "import os; print(os.sched_getscheduler(0))"],
                                   capture_output=True, text=True, timeout=30).stdout
        print(json.dumps({"before": before, "state": rt.state, "inside": inside,
                          "child": int(child), "after": realtime.current(),
                          "qos_inside": qos_inside, "held": held, "held_after": holds()}))
    """)
    if ROOT:
        assert got["state"]["notices"] == []
        assert got["inside"] == {"policy": "SCHED_FIFO", "priority": 5, "cpus": [0],
                                 "memory_locked": True, "idle_latency_held": True}
        assert got["qos_inside"] == 0 and got["held"]              # the request held,
        assert not got["held_after"]                                # then gone
    else:
        assert got["state"]["notices"] and got["inside"]["policy"] == "SCHED_OTHER"
    assert got["child"] == os.SCHED_OTHER
    assert got["after"] == got["before"] and got["after"]["memory_locked"] is False
    assert realtime.describe(got["inside"]).startswith(
        "real-time: SCHED_FIFO 5, CPU 0, memory locked, CPUs kept out of deep idle" if ROOT else "real-time: normal")


@pytest.mark.parametrize("args, message", [
    (["run", "paper", "--rt-priority", "5"], "for a paced run"),
    (["run", "paper", "--cpu", "0"], "for a paced run"),
    (["run", "paper", "--real-time", "--rt-priority", "0"], "--rt-priority 0"),
    (["run", "paper", "--robots", "udp://127.0.0.1:1", "--cpu", "99"], "--cpu 99"),
    (["run", "paper", "--robots", "udp://127.0.0.1:1", "--spin", "0.0003"], "--spin"),
    (["hil", "robot", "--id", "1", "--rt-priority", "100"], "--rt-priority 100"),
    (["hil", "robot", "--id", "1", "--spin", "0.0006"], "--spin 0.0006"),
    (["hil", "robot", "--id", "1", "--spin=-1e-4"], "--spin -0.0001"),
    (["hil", "proxy", "--robot", "udp://127.0.0.1:1", "--rt-priority", "100"],
     "--rt-priority 100"),
])
def test_bad_real_time_options_exit_2(paper_ssp, tmp_path, args, message):
    if args[0] == "run":
        args = ["run", str(paper_ssp), *args[2:], "--out", str(tmp_path)]
    elif args[1] == "proxy":
        args = [*args, "--duration", "1"]
    else:
        args = [*args, "--system", str(paper_ssp), "--port", "0", "--duration", "1"]
    p = subprocess.run([sys.executable, "-m", "formation_fmu.cli", *args], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 2 and message in p.stderr and p.stderr.count("\n") == 1, p.stderr


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="SCHED_FIFO: Linux")
def test_a_robot_at_real_time_priority_says_so_and_exits(paper_ssp, tmp_path):
    """formation hil robot --rt-priority 5 --cpu 0 --spin 1e-4: bounded by --duration; its
    log holds what was in effect (FIFO 5 on CPU 0 when permitted, else the notices)."""
    log = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "formation_fmu.cli", "hil", "robot", "--id", "1",
                        "--system", str(paper_ssp), "--port", "0", "--duration", "0.5",
                        "--rt-priority", "5", "--cpu", "0", "--spin", "1e-4", "--log", str(log)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    state = json.loads(log.read_text())["real_time"]
    line = [x for x in p.stdout.splitlines() if "real-time:" in x]
    assert line == [f"robot 1: {realtime.describe(state)}"]
    if ROOT:
        assert state["policy"] == "SCHED_FIFO" and state["priority"] == 5
        assert state["cpus"] == [0] and state["memory_locked"] and not state["notices"]
    else:
        assert state["notices"] and all(n in p.stderr for n in state["notices"])
