"""Small shared pieces of both sides: sessions, spinning, garbage collection while paced."""
import gc
import os
import socket
from contextlib import contextmanager

#: [s] spent spinning on the clock before a deadline instead of sleeping (controller side).
SPIN = 2e-4
#: Round-trip samples kept (the count goes on beyond it).
MAX_SAMPLES = 1_000_000


def new_session():
    """A random nonzero 32-bit session number."""
    while True:
        s = int.from_bytes(os.urandom(4), "little")
        if s:
            return s


@contextmanager
def quiet_gc():
    """No cyclic garbage collection while paced: a full collection of a process holding fmpy,
    numpy and the FMUs takes milliseconds.  Objects alive now are frozen out of it."""
    gc.collect()
    gc.freeze()
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()
        gc.unfreeze()


#: [bytes] asked for each socket's receive buffer: a process that was not scheduled for a
#: while finds what arrived meanwhile (the default, about 200 kB, holds some 270 datagrams).
RECEIVE_BUFFER = 1 << 22


def udp_socket(bind):
    """A non-blocking UDP socket bound to *bind* ``(host, port)`` with a large receive buffer
    (the system may grant less: Linux caps it at net.core.rmem_max)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
        s.bind(bind)
    except OSError:
        s.close()
        raise
    s.setblocking(False)
    return s


def udp_receive_errors():
    """Datagrams the kernel dropped for full receive buffers, machine-wide so far
    (``RcvbufErrors`` of /proc/net/snmp; None where there is no such file)."""
    try:
        with open("/proc/net/snmp") as f:
            rows = [line.split() for line in f if line.startswith("Udp:")]
        return int(rows[1][rows[0].index("RcvbufErrors")])
    except (OSError, ValueError, IndexError):
        return None
