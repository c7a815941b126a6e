"""Small shared pieces of both sides: sessions, spinning, garbage collection while paced."""
import gc
import os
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
