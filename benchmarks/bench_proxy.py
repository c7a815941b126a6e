"""The emulation proxy's own added latency and what its profiles deliver (docs/hil.md,
"Emulated networks").

    python benchmarks/bench_proxy.py [--n 3000] [--profile wired wifi bad-wifi]

Sends N datagrams (the size of a state) one per millisecond from a client socket to an
echo socket, directly and through a ``FaultProxy`` (in a thread of this process, the
profile on the way there, nothing on the way back), and prints the one-way latency
through the proxy (send to arrival at the echo socket; the same clock) against the
profile's, median, p99 and max, and the share lost.
"""
import argparse
import socket
import struct
import threading
import time

import numpy as np

from formation_fmu.hil.netlink import protocol as P
from formation_fmu.hil.netlink.proxy import Faults, FaultProxy, profile


def measure(faults, n, silent=()):
    echo = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    echo.bind(("127.0.0.1", 0))
    echo.settimeout(0.5)
    proxy = FaultProxy(echo.getsockname(), to_robot=faults, silent=list(silent), seed=3)
    th = threading.Thread(target=proxy.run, kwargs={"duration": n * 1e-3 + 5}, daemon=True)
    th.start()
    cli = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    got = []

    def receive():
        while True:
            try:
                data = echo.recv(256)
            except socket.timeout:
                return
            got.append(time.perf_counter_ns() - struct.unpack_from("<q", data, 16)[0])
    rx = threading.Thread(target=receive, daemon=True)
    rx.start()
    t0 = time.perf_counter()
    for i in range(n):
        msg = bytearray(P.SIZE[P.STATE])
        msg[:4] = b"FMNL"
        msg[5] = 2 if i else 1        # the first one "starts the run" (silent windows count)
        struct.pack_into("<I", msg, 12, i + 1)
        struct.pack_into("<q", msg, 16, time.perf_counter_ns())
        cli.sendto(bytes(msg), proxy.address)
        target = t0 + (i + 1) * 1e-3
        while time.perf_counter() < target:
            time.sleep(max(0.0, target - time.perf_counter() - 2e-4))
    rx.join(10)
    proxy.stop_requested = True
    th.join(10)
    for s in (echo, cli):
        s.close()
    proxy.close()
    lat = np.array(got) * 1e-3                      # us
    return lat, 1 - len(lat) / n


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=3000)
    ap.add_argument("--profile", nargs="*", default=["wired", "wifi", "bad-wifi"])
    a = ap.parse_args(argv)
    rows = [("none (the proxy itself)", Faults(), ())]
    for name in a.profile:
        f, silent = profile(name)
        rows.append((name, f, silent))
    for name, f, silent in rows:
        lat, lost = measure(f, a.n, silent)
        print(f"{name}: one-way median {np.median(lat):.0f} us, p99 {np.percentile(lat, 99):.0f} "
              f"us, max {lat.max():.0f} us (profile {f.latency * 1e6:.0f} +- {f.jitter * 1e6:.0f}"
              f" us); lost {lost:.2%} of {a.n}")


if __name__ == "__main__":
    main()
