"""Wake-up costs behind the robot link's step (docs/performance.md, "Robot link").

Two measurements, each at normal priority and at SCHED_FIFO (in a child process
on CPU --cpu, bounded in time; nothing of it stays behind):

wake        a process that sleeps in ``select`` until a deadline 1 ms ahead (as
            the robot's tick and the controller's wait do), spinning on the clock
            for the last S = 0, 100, 200, 300 us: how late it is at the deadline
sendto      one 68-byte datagram to 127.0.0.1, to a socket whose owner sleeps in
            ``select`` on it on the other CPU --cpu-receiver (as a robot does; the
            kernel wakes it inside ``sendto``; at SCHED_FIFO too in the rt runs) and
            to a socket nobody waits on: what the sender's ``sendto`` costs

    python benchmarks/bench_wakeup.py [--n 2000] [--cpu 1] [--cpu-receiver 0]
"""
import argparse
import json
import os
import select
import socket
import subprocess
import sys
import time


def _percentiles(samples_us):
    import numpy as np
    a = np.asarray(samples_us)
    return {"median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)),
            "max_us": float(a.max())}


def wake(n, spin):
    """Lateness [us] at n deadlines 1 ms apart, sleeping in select until spin before each."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    late = []
    t0 = time.perf_counter()
    for j in range(1, n + 1):
        target = t0 + j * 1e-3
        now = time.perf_counter()
        if now < target - spin:
            select.select([s], [], [], target - spin - now)
        while time.perf_counter() < target:      # bounded: at most spin
            pass
        late.append((time.perf_counter() - target) * 1e6)
    s.close()
    return _percentiles(late)


def waiter(port, seconds, priority, cpu):
    """Sleep in select on a socket at *port* for *seconds*, reading what arrives."""
    if cpu is not None:
        from formation_fmu.hil.realtime import apply
        apply(priority, cpu)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.setblocking(False)
    end = time.perf_counter() + seconds
    print("ready", flush=True)
    while time.perf_counter() < end:
        select.select([s], [], [], 0.05)
        try:
            while True:
                s.recv(2048)
        except BlockingIOError:
            pass


def sendto_cost(n, port):
    c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    c.setblocking(False)
    msg, out = b"x" * 68, []
    for _ in range(n):
        t = time.perf_counter_ns()
        c.sendto(msg, ("127.0.0.1", port))
        out.append((time.perf_counter_ns() - t) / 1e3)
        time.sleep(1e-3)
    c.close()
    return _percentiles(out)


def child(args):
    """One configuration, in this (child) process: print its figures as JSON."""
    from formation_fmu.hil.realtime import RealTime
    rt = args.mode == "rt"
    with RealTime(args.priority if rt else None, args.cpu if rt else None) as ctx:
        res = {"mode": args.mode, "real_time": ctx.state,
               "wake": {f"spin {int(sp * 1e6)} us": wake(args.n, sp)
                        for sp in (0.0, 1e-4, 2e-4, 3e-4)}}
        free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        free.bind(("127.0.0.1", 0))            # bound, never read: nobody to wake
        port = free.getsockname()[1]
        res["sendto, nobody waiting"] = sendto_cost(args.n, port)
        free.close()
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        w = subprocess.Popen([sys.executable, __file__, "--waiter", str(port),
                              "--seconds", str(args.n * 2e-3 + 5), "--mode", args.mode,
                              "--priority", str(args.priority),
                              "--cpu-receiver", str(args.cpu_receiver)],
                             stdout=subprocess.PIPE, text=True)
        try:
            w.stdout.readline()
            res["sendto, receiver sleeping in select"] = sendto_cost(args.n, port)
        finally:
            w.terminate()
            w.wait(10)
    print(json.dumps(res))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--cpu", type=int, default=1, help="the CPU of the SCHED_FIFO runs")
    ap.add_argument("--priority", type=int, default=50)
    ap.add_argument("--cpu-receiver", type=int, default=0, help="the receiver's CPU")
    ap.add_argument("--mode", choices=("normal", "rt"), help=argparse.SUPPRESS)
    ap.add_argument("--waiter", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--seconds", type=float, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.waiter is not None:
        return waiter(a.waiter, a.seconds, a.priority if a.mode == "rt" else None,
                      a.cpu_receiver)
    if a.mode:
        return child(a)
    print(f"load average {os.getloadavg()[0]:.1f}, {os.cpu_count()} CPUs")
    for mode in ("normal", "rt"):
        p = subprocess.run([sys.executable, __file__, "--mode", mode, "--n", str(a.n),
                            "--cpu", str(a.cpu), "--priority", str(a.priority),
                            "--cpu-receiver", str(a.cpu_receiver)],
                           capture_output=True, text=True, timeout=a.n * 0.02 + 120)
        if p.returncode:
            print(p.stderr, file=sys.stderr)
            return 1
        res = json.loads(p.stdout.strip().splitlines()[-1])
        for n in res["real_time"]["notices"] if res["real_time"] else []:
            print(f"  notice: {n}")
        for name, d in [*res["wake"].items(), *((k, v) for k, v in res.items()
                                                 if k.startswith("sendto"))]:
            what = "late at the deadline" if name.startswith("spin") else ""
            print(f"  [{mode}] {name:<38} {what:<21} median {d['median_us']:7.1f} us, "
                  f"p99 {d['p99_us']:7.1f}, max {d['max_us']:8.1f}")
    print(f"load average {os.getloadavg()[0]:.1f} after")
    return 0


if __name__ == "__main__":
    sys.exit(main())
