"""Small shared pieces of both sides: sessions, spinning, garbage collection while paced."""
import gc
import os
import socket
from contextlib import contextmanager

#: [s] spent spinning on the clock before a deadline instead of sleeping: the runner's
#: (:data:`formation_fmu.cosim.pacing.SPIN`), whose Pacer paces the controller side too.
from ...cosim.pacing import SPIN  # noqa: F401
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
    """Datagrams the kernel dropped on their way in, machine-wide so far: UDP ``InErrors`` of
    /proc/net/snmp (full receive buffers, ``RcvbufErrors``, and the rest: memory pressure,
    ``MemErrors``, checksums) plus the per-CPU input backlog's drops (second column of
    /proc/net/softnet_stat; loopback datagrams pass through it).  None where there are no
    such files."""
    try:
        with open("/proc/net/snmp") as f:
            rows = [line.split() for line in f if line.startswith("Udp:")]
        errors = int(rows[1][rows[0].index("InErrors")])
    except (OSError, ValueError, IndexError):
        return None
    try:
        with open("/proc/net/softnet_stat") as f:
            errors += sum(int(line.split()[1], 16) for line in f if line.strip())
    except (OSError, ValueError, IndexError):
        pass
    return errors
