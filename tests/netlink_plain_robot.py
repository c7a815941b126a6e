"""A robot side written from docs/hil.md's byte table alone: socket, struct, zlib, hmac, no
formation_fmu.

The "robot" drives on rails (x = x0 + 0.2 t, the other values fixed), answers
HELLO, follows the first controller session, applies nothing (it records each
command it takes) and stops at END or after --duration.  With --key FILE every
datagram is authenticated as docs/hil.md ("Authentication") says: a HELLO's tag
under the key, the answer and the session's commands under the session key of
that nonce exchange.  At exit it writes a JSON file: every state sent and every
command received, and its fault counts.

    python tests/netlink_plain_robot.py --id 1 --port 0 --out robot.json [--key FILE]
"""
import argparse
import hashlib
import hmac
import json
import os
import select
import socket
import struct
import time
import zlib

HEAD = struct.Struct("<4sBBHIIQIHHQdQ")       # magic .. nonce: 56 bytes
CRC = struct.Struct("<I")
TAG = 16                                     # bytes of the tag at the end
AUTH, HELLO, END = 16, 1, 4


def pack(kind, robot_id, session, seq, t, values, echo_seq=0, echo_ns=0, flags=0, nonce=0,
         key=None):
    flags |= AUTH if key else 0
    body = HEAD.pack(b"FMNL", 2, kind, robot_id, session, seq, time.monotonic_ns(), echo_seq,
                     flags, len(values), echo_ns, t, nonce) + \
        struct.pack("<%dd" % len(values), *values)
    body += CRC.pack(zlib.crc32(body))
    return body + (hmac.new(key, body, hashlib.sha256).digest()[:TAG] if key else bytes(TAG))


def unpack(data):
    """(header fields, values) or None for anything that is not a valid command (the tag is
    checked by the caller, who knows the key)."""
    if len(data) != HEAD.size + 2 * 8 + CRC.size + TAG or data[:4] != b"FMNL" or data[4] != 2 \
            or data[5] != 2:
        return None
    if zlib.crc32(data[:-4 - TAG]) != CRC.unpack(data[-4 - TAG:-TAG])[0]:
        return None
    head = HEAD.unpack(data[:HEAD.size])
    return head, struct.unpack("<2d", data[HEAD.size:HEAD.size + 16])


def tag_ok(key, data):
    return hmac.compare_digest(hmac.new(key, data[:-TAG], hashlib.sha256).digest()[:TAG],
                               data[-TAG:])


def session_key(key, robot_id, ctl_session, ctl_nonce, robot_session, robot_nonce):
    return hmac.new(key, b"FMNL session key" + struct.pack(
        "<HIQIQ", robot_id, ctl_session, ctl_nonce, robot_session, robot_nonce),
        hashlib.sha256).digest()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--id", type=int, default=1)
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--x0", type=float, default=0.0)
    ap.add_argument("--y0", type=float, default=-0.5)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--key", help="the pre-shared key file (32 bytes)")
    a = ap.parse_args()
    key = open(a.key, "rb").read() if a.key else None
    exchanges = {}                   # (controller session, its nonce) -> (our nonce, K_s)
    mine = None                      # the followed session's (nonce, K_s)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", a.port))
    print("plain robot listening on udp://127.0.0.1:%d" % sock.getsockname()[1], flush=True)
    h, seq, session, peer, ctl = 0.001, 0, 0x5EED, None, None
    sent, taken, bad = [], [], 0
    last = (0, 0)                    # echo: seq and sent_ns of the newest command
    t, tick, end = None, None, time.monotonic() + a.duration

    def state(t):
        return (a.x0 + 0.2 * t, a.y0, 0.0, 0.2, 0.0, 0.0, 0.0)

    while time.monotonic() < end:
        timeout = 0.05 if tick is None else max(0.0, tick - time.monotonic())
        if select.select([sock], [], [], timeout)[0]:
            data, addr = sock.recvfrom(2048)
            msg = unpack(data)
            if msg is None or msg[0][3] != a.id:
                bad += 1
                continue
            (_, _, _, _, sess, cseq, sent_ns, _, flags, _, _, ct, cnonce), tau = msg
            ex = None
            if key is not None:                         # authenticate before anything else
                ex = exchanges.get((sess, cnonce))
                k = key if flags & HELLO else (ex[1] if ex else None)
                if not flags & AUTH or k is None or not tag_ok(k, data):
                    bad += 1
                    continue
            elif flags & AUTH or data[-TAG:] != bytes(TAG):
                bad += 1
                continue
            if flags & HELLO:                           # HELLO: the state, not started
                if key is not None and ex is None:      # a nonce exchange: our fresh nonce
                    n = int.from_bytes(os.urandom(8), "little") or 1
                    ex = exchanges[(sess, cnonce)] = (n, session_key(key, a.id, sess, cnonce,
                                                                     session, n))
                seq += 1
                sock.sendto(pack(1, a.id, session, seq, ct, state(ct), nonce=ex[0] if ex else 0,
                                 key=ex[1] if ex else None), addr)
                sent.append((seq, ct) + state(ct))
                continue
            if ctl is None:
                ctl, peer, t, tick, mine = sess, addr, ct, time.monotonic(), ex
                exchanges = {(sess, cnonce): ex} if ex else {}    # only this session's now
            if sess != ctl or cseq <= last[0]:
                continue
            last = (cseq, sent_ns)
            taken.append((cseq, ct, tau[0], tau[1], flags))
            if flags & END:                             # END
                break
            continue
        if tick is not None and time.monotonic() >= tick:  # one tick: send the state at t
            seq += 1
            sock.sendto(pack(1, a.id, session, seq, t, state(t), *last,
                             nonce=mine[0] if mine else 0, key=mine[1] if mine else None), peer)
            sent.append((seq, t) + state(t))
            t, tick = t + h, tick + h
    sock.close()
    with open(a.out, "w") as f:
        json.dump({"sent": sent, "taken": taken, "bad": bad}, f)


if __name__ == "__main__":
    main()
