"""The controller side's timings of every point (entered, commands sent, wait ended, inputs
set) and the step latencies made of them, bounded however long the run (:class:`StepTimes`)."""
import numpy as np

from .peer import TIMING_BLOCK

#: The controller's latencies per step (:meth:`StepTimes.latencies`).
LATENCIES = ("step", "receive_set", "runner", "send")
ENTRY, SENT, WAKE, READY = range(4)


class StepTimes:
    """Per point: hook entered, commands sent, wait ended, inputs set [ns, perf_counter].

    The last :data:`TIMING_BLOCK` points are kept (every point with *history*); each
    point's latencies go to bounded statistics (:class:`.stats.Samples`) a block at a time.
    """

    def __init__(self, n_points, history=True):
        from .stats import Samples
        self.history = bool(history)
        self.raw = np.zeros((TIMING_BLOCK, 4), np.int64)     # the last TIMING_BLOCK points
        self.raw_blocks = []                                 # earlier ones (history)
        self.lat = np.zeros((TIMING_BLOCK, len(LATENCIES)), np.int64)
        self.n_lat = 0
        self.latency = {name: Samples(n_points) for name in LATENCIES}
        self.k = -1

    def begin(self, k, entry):
        """Point *k* entered at *entry* [ns]: its row of timings."""
        self.k = k
        i = k % TIMING_BLOCK
        if i == 0 and k and self.history:
            self.raw_blocks.append(self.raw.copy())
        raw = self.raw[i]
        raw[:] = (entry, 0, 0, 0)
        return raw

    def column(self, col):
        """Every point's timing *col* (:data:`ENTRY` ...) so far (``history`` only)."""
        if not self.history:
            raise RuntimeError("the link keeps every point's timings only with history=True "
                               "(run(..., keep=True)); report()['latency'] has their statistics")
        k = self.k
        parts = self.raw_blocks + [self.raw[:k % TIMING_BLOCK + 1]] if k >= 0 else []
        return (np.concatenate(parts)[:, col] if parts else np.zeros(0, np.int64))

    def step_done(self, k, entry, sent):
        """Point k - 1's latencies, now that point k's commands are sent; True when a block of
        them went to the statistics (between the commands and the wait: not inside a step)."""
        prev = self.raw[(k - 1) % TIMING_BLOCK]
        wake, ready = int(prev[WAKE]), int(prev[READY])
        self.lat[self.n_lat] = (sent - wake, ready - wake, entry - ready, sent - entry)
        self.n_lat += 1
        if self.n_lat == TIMING_BLOCK:
            self.flush()
            return True
        return False

    def flush(self):
        for i, name in enumerate(LATENCIES):
            self.latency[name].add(self.lat[:self.n_lat, i])
        self.n_lat = 0

    def latencies(self):
        """Per-step latency [ns] from the end of the wait of point k to the commands of point
        k+1 sent (receive, set, doStep, get, send), and its parts: every point's."""
        k = self.k
        if k < 1:
            return {}
        wake, ready = self.column(WAKE), self.column(READY)
        entry, sent = self.column(ENTRY), self.column(SENT)
        return {"step": sent[1:k + 1] - wake[:k],
                "receive_set": ready[:k] - wake[:k],
                "runner": entry[1:k + 1] - ready[:k],
                "send": sent[1:k + 1] - entry[1:k + 1]}

    def describe(self):
        """The latencies' statistics (:func:`.stats.describe_ns` per name)."""
        if self.n_lat:
            self.flush()
        return {name: s.describe() for name, s in self.latency.items()} if self.k >= 1 else {}
