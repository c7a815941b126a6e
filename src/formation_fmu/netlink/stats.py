"""Latency statistics: median, p99, p99.9 and max of samples in nanoseconds, reported in us."""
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
