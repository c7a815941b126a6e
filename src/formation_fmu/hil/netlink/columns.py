"""The link's columns of the rows (the state used, the command sent, the mode and the
state's age per robot) as the runner's *extra columns* (:mod:`formation_fmu.cosim.output`):
kept only for the rows not yet handed to the sinks, one chunk (:class:`LinkColumns`)."""
import numpy as np


class LinkColumns:
    """``names``, :meth:`open`, :meth:`fill` of the runner's extra columns; :meth:`_slot`
    the ring row of a point (a row every *every* points and the last, *n*)."""

    def __init__(self, names, n, every):
        self.names = names
        self.n, self.every = n, int(every)
        self.ring = None                          # the columns of the rows not handed over

    def open(self, capacity):
        """Hold the link's columns of *capacity* rows (the runner's row buffer)."""
        self.ring = np.full((capacity, len(self.names)), np.nan)

    def fill(self, block, row):
        """Write the link's columns of rows ``row ..`` into *block*; forget them."""
        ring = self.ring
        slots = np.arange(row, row + len(block)) % len(ring)
        block[:] = ring[slots]
        ring[slots] = np.nan

    def _slot(self, k):
        """The ring row of point *k*'s row, or None (a point without a row, no ring)."""
        if self.ring is None:
            return None
        every = self.every
        if k % every == 0:
            row = k // every
        elif k == self.n:
            row = k // every + 1
        else:
            return None
        return self.ring[row % len(self.ring)]

