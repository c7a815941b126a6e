"""Latency statistics: median, p99, p99.9 and max of samples in nanoseconds, reported in us."""
import math

import numpy as np


def describe_ns(samples, count=None):
    """``{count, kept, median_us, p99_us, p999_us, max_us, mean_us}`` of *samples* [ns].

    *count*: how many there were (when only the first ones were kept).  Every
    figure is None without samples.  Percentiles interpolate linearly (numpy's
    default), so the p99.9 of 60,000 samples lies between its 60 largest.

    Examples
    --------
    >>> describe_ns([1000, 2000, 3000])["median_us"]
    2.0
    """
    a = np.asarray(samples, dtype=np.float64) / 1e3
    out = {"count": int(count if count is not None else len(a)), "kept": int(len(a))}
    if len(a) == 0:
        return {**out, "median_us": None, "p99_us": None, "p999_us": None, "max_us": None,
                "mean_us": None}
    p50, p99, p999 = np.percentile(a, [50, 99, 99.9])
    return {**out, "median_us": float(p50), "p99_us": float(p99), "p999_us": float(p999),
            "max_us": float(a.max()), "mean_us": float(a.mean())}


def format_us(d):
    """One line: ``median 41.2 us, p99 88.0, p99.9 412.3, max 2301.0 (n = 60000)``."""
    if d["median_us"] is None:
        return "no samples"
    return (f"median {d['median_us']:.1f} us, p99 {d['p99_us']:.1f}, p99.9 {d['p999_us']:.1f}, "
            f"max {d['max_us']:.1f} (n = {d['count']})")


#: Samples kept exactly per series; beyond that the percentiles come from a histogram.
EXACT_SAMPLES = 1 << 16
#: Relative width of a histogram bin: a percentile beyond :data:`EXACT_SAMPLES` samples
#: is within half of it (0.05 %) of the exact one.
BIN_WIDTH = 1e-3
_LOG_BIN = math.log1p(BIN_WIDTH)


class Samples:
    """Latency samples [ns] of a whole run in bounded memory, for :func:`describe_ns`.

    The first :data:`EXACT_SAMPLES` are kept as they are (their percentiles
    are numpy's, exactly those of :func:`describe_ns` over them); the
    count, the mean and the maximum are always exact.  Past that the
    percentiles come from a histogram of every sample in log-spaced bins of
    relative width :data:`BIN_WIDTH` (at most ~31,000 bins of int64 from 1 ns to
    1e13 ns): fixed memory however long the run, each percentile within
    ``BIN_WIDTH / 2`` of the exact value.

    Parameters
    ----------
    expected : int
        How many samples the run will give (sizes the exact part; never more
        than :data:`EXACT_SAMPLES`).

    Examples
    --------
    >>> s = Samples(3); s.add(np.array([1000, 2000, 3000])); s.describe()["median_us"]
    2.0
    """

    def __init__(self, expected, exact=None):
        cap = EXACT_SAMPLES if exact is None else exact
        self.exact = np.zeros(max(0, min(int(expected), cap)), np.int64)
        self.cap = cap
        self.count = 0
        self.total = 0.0
        self.max = None
        self.hist = None

    def add(self, values):
        """Take a block of samples (int64 ndarray [ns])."""
        n = len(values)
        if not n:
            return
        i = self.count
        if self.hist is None and i + n <= self.cap:
            if i + n > len(self.exact):            # more than expected: grow (rare)
                grown = np.zeros(min(self.cap, max(2 * len(self.exact), i + n)), np.int64)
                grown[:i] = self.exact[:i]
                self.exact = grown
            self.exact[i:i + n] = values
        else:
            if self.hist is None:
                self.hist = np.zeros(0, np.int64)
                self._bin(self.exact[:i])
                self.exact = self.exact[:0]
            self._bin(values)
        self.count += n
        self.total += float(np.sum(values, dtype=np.float64))
        top = int(np.max(values))
        self.max = top if self.max is None else max(self.max, top)

    def _bin(self, values):
        idx = np.floor(np.log(np.maximum(values, 1).astype(np.float64)) / _LOG_BIN)
        counts = np.bincount(idx.astype(np.intp))
        if len(counts) > len(self.hist):
            grown = np.zeros(len(counts), np.int64)
            grown[:len(self.hist)] = self.hist
            self.hist = grown
        self.hist[:len(counts)] += counts

    def describe(self):
        """:func:`describe_ns` of every sample taken (module documentation)."""
        if self.hist is None:
            return describe_ns(self.exact[:self.count])
        out = {"count": self.count, "kept": 0, "histogram_bin_width": BIN_WIDTH}
        cum = np.cumsum(self.hist)
        qs = []
        for q in (50, 99, 99.9):                # the bin of the sample of that rank, its middle
            b = int(np.searchsorted(cum, q / 100 * (self.count - 1), side="right"))
            qs.append(math.exp((b + 0.5) * _LOG_BIN) / 1e3)
        return {**out, "median_us": qs[0], "p99_us": qs[1], "p999_us": qs[2],
                "max_us": self.max / 1e3, "mean_us": self.total / self.count / 1e3}
