"""What the authentication costs per datagram (docs/hil.md, "Authentication").

    python benchmarks/bench_auth.py [--n 20000] [--rounds 7]

Per datagram, in one process and interleaved round by round: a command encoded and
decoded without a key, and encoded with a session key, decoded and its tag verified
(:func:`formation_fmu.hil.netlink.auth.verify`); and one session key derived.  Prints
the median and the spread (min-max) over the rounds of the mean time per datagram [us],
side by side.
"""
import argparse
import statistics
import time

from formation_fmu.hil.netlink import auth as A
from formation_fmu.hil.netlink import protocol as P


def plain(n):
    t0 = time.perf_counter()
    for seq in range(1, n + 1):
        P.decode(P.encode(P.COMMAND, 1, 7, seq, seq, seq * 1e-3, (0.5, -0.5), nonce=3))
    return (time.perf_counter() - t0) / n


def tagged(n, ks):
    t0 = time.perf_counter()
    for seq in range(1, n + 1):
        d = P.encode(P.COMMAND, 1, 7, seq, seq, seq * 1e-3, (0.5, -0.5), nonce=3, key=ks)
        P.decode(d)
        if not A.verify(ks, d):
            raise AssertionError("a tag that does not verify")
    return (time.perf_counter() - t0) / n


def derive(n, key):
    t0 = time.perf_counter()
    for i in range(n):
        A.session_key(key, 1, 7, 3, 9, i)
    return (time.perf_counter() - t0) / n


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--rounds", type=int, default=7)
    a = ap.parse_args()
    key = bytes(range(32))
    ks = A.session_key(key, 1, 7, 3, 9, 11)
    rows = {"no key: encode + decode": [], "key: encode + decode + verify": [],
            "session key derived": []}
    for _ in range(a.rounds):
        rows["no key: encode + decode"].append(plain(a.n))
        rows["key: encode + decode + verify"].append(tagged(a.n, ks))
        rows["session key derived"].append(derive(a.n // 4, key))
    for name, v in rows.items():
        print(f"{name:34s} median {statistics.median(v) * 1e6:6.2f} us "
              f"({min(v) * 1e6:.2f}-{max(v) * 1e6:.2f}) per datagram, {a.rounds} rounds")


if __name__ == "__main__":
    main()
