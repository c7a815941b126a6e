"""A robot side written from docs/hil.md's byte table alone: socket, struct, zlib, no formation_fmu.

The "robot" drives on rails (x = x0 + 0.2 t, the other values fixed), answers
HELLO, follows the first controller session, applies nothing (it records each
command it takes) and stops at END or after --duration.  At exit it writes a
JSON file: every state sent and every command received, and its fault counts.

    python tests/netlink_plain_robot.py --id 1 --port 0 --out robot.json
"""
import argparse
import json
import select
import socket
import struct
import time
import zlib

HEAD = struct.Struct("<4sBBHIIQIHHQd")        # magic .. t: 48 bytes
CRC = struct.Struct("<I")


def pack(kind, robot_id, session, seq, t, values, echo_seq=0, echo_ns=0, flags=0):
    body = HEAD.pack(b"FMNL", 1, kind, robot_id, session, seq, time.monotonic_ns(), echo_seq,
                     flags, len(values), echo_ns, t) + struct.pack("<%dd" % len(values), *values)
    return body + CRC.pack(zlib.crc32(body))


def unpack(data):
    """(header fields, values) or None for anything that is not a valid command."""
    if len(data) != HEAD.size + 2 * 8 + CRC.size or data[:4] != b"FMNL" or data[4] != 1 \
            or data[5] != 2:
        return None
    if zlib.crc32(data[:-4]) != CRC.unpack(data[-4:])[0]:
        return None
    head = HEAD.unpack(data[:HEAD.size])
    return head, struct.unpack("<2d", data[HEAD.size:HEAD.size + 16])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--id", type=int, default=1)
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--x0", type=float, default=0.0)
    ap.add_argument("--y0", type=float, default=-0.5)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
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
            (_, _, _, _, sess, cseq, sent_ns, _, flags, _, _, ct), tau = msg
            if flags & 1:                               # HELLO: the state, not started
                seq += 1
                sock.sendto(pack(1, a.id, session, seq, ct, state(ct)), addr)
                sent.append((seq, ct) + state(ct))
                continue
            if ctl is None:
                ctl, peer, t, tick = sess, addr, ct, time.monotonic()
            if sess != ctl or cseq <= last[0]:
                continue
            last = (cseq, sent_ns)
            taken.append((cseq, ct, tau[0], tau[1], flags))
            if flags & 4:                               # END
                break
            continue
        if tick is not None and time.monotonic() >= tick:  # one tick: send the state at t
            seq += 1
            sock.sendto(pack(1, a.id, session, seq, t, state(t), *last), peer)
            sent.append((seq, t) + state(t))
            t, tick = t + h, tick + h
    sock.close()
    with open(a.out, "w") as f:
        json.dump({"sent": sent, "taken": taken, "bad": bad}, f)


if __name__ == "__main__":
    main()
