"""What the page draws: the bodies and pairs of a run (:class:`Layout`), one sample of the
formation (:meth:`Layout.sample`), the bounded history of samples (:class:`History`).

A sample is plain data, sent to the page as JSON::

    {"t": time [s],
     "p": [[x, y, theta], ...]          every body's pose, in Layout.bodies order,
     "e": [[rho_d - rho, phi_d - phi], ...]   every pair's errors (Fig. 2),
     "v": [[x_h, y_h, x_v, y_v], ...]   every pair's virtual follower R_h and leader R_v,
     "m": [mode, ...]}                  every robot's link mode (0 connected, 1 holding,
                                        2 safe stop; robots only, in Layout.robots order)

The errors are those of :func:`formation_fmu.analysis.metrics.formation_errors` (from the
poses, with :func:`formation_fmu.core.formation.formation_measures`), the virtual points
those of :func:`formation_fmu.core.formation.virtual_follower` and ``virtual_leader``
((5) and (7)), so the page shows what the report's figures show.
"""
import math

from ..core.formation import (formation_measures, offsets, virtual_follower, virtual_leader,
                              wrap_angle)

#: Samples kept for the paths and error curves; past it every other one is dropped
#: (the history keeps its whole span at half the resolution, so memory stays bounded).
MAX_SAMPLES = 4000
#: Decimal places of the numbers sent (0.01 mm, 0.00001 rad: far below a pixel).
DIGITS = 5


def number(v):
    """*v* rounded for the page; None (JSON null) for NaN and infinities."""
    v = float(v)
    return round(v, DIGITS) if math.isfinite(v) else None


class Layout:
    """The bodies and the formation pairs of a run.

    Parameters
    ----------
    pairs : list of formation_fmu.analysis.metrics.Pair
    robots : sequence of str
        The components that are robots on the link (none offline).

    Attributes
    ----------
    bodies : list of str
        Every leader (first, in pair order) and follower.
    leaders : set of str
        Bodies that follow nobody.
    """

    def __init__(self, pairs, robots=()):
        self.pairs = list(pairs)
        followers = [p.follower for p in self.pairs]
        lead = [p.leader for p in self.pairs if p.leader not in followers]
        self.bodies = list(dict.fromkeys(lead + followers))
        self.leaders = set(lead)
        self.robots = list(robots)
        self.index = {b: i for i, b in enumerate(self.bodies)}
        self._pi = [(self.index[p.leader], self.index[p.follower]) for p in self.pairs]

    def pose_names(self):
        """``component.x, .y, .theta`` of every body, in order."""
        return [f"{b}.{v}" for b in self.bodies for v in ("x", "y", "theta")]

    def describe(self):
        """The page's legend: bodies (name, leader or follower, robot or not) and pairs."""
        return {"bodies": [{"name": b, "leader": b in self.leaders, "robot": b in self.robots}
                           for b in self.bodies],
                "pairs": [{"follower": p.follower, "leader": p.leader, "controller": p.controller,
                           "rho_d": number(p.rho_d), "phi_d": number(p.phi_d)}
                          for p in self.pairs],
                "robots": list(self.robots)}

    def sample(self, t, poses, modes=(), desired=None):
        """One sample (module documentation) at *t* from *poses* ``[(x, y, theta), ...]``.

        *desired*: ``[(rho_d, phi_d), ...]`` per pair at *t* (default: the pairs' own).
        """
        e, v = [], []
        for j, (il, jf) in enumerate(self._pi):
            xl, yl, thl = poses[il]
            xf, yf, thf = poses[jf]
            p = self.pairs[j]
            rho_d, phi_d = desired[j] if desired is not None else (p.rho_d, p.phi_d)
            rho, phi = formation_measures(xl, yl, thl, xf, yf)
            e.append([number(rho_d - rho), number(wrap_angle(phi_d - phi))])
            d_f, d_l = offsets(rho_d, phi_d)
            xh, yh = virtual_follower(xf, yf, thf, 0.0, 0.0, d_f)[:2]
            xv, yv = virtual_leader(xl, yl, thl, 0.0, 0.0, d_l)[:2]
            v.append([number(xh), number(yh), number(xv), number(yv)])
        return {"t": number(t), "p": [[number(a) for a in pose] for pose in poses],
                "e": e, "v": v, "m": [int(m) for m in modes]}


class History:
    """The samples so far, bounded by *limit*: past it every other one is dropped.

    Attributes
    ----------
    samples : list of dict
    epoch : int
        Incremented at each thinning: a viewer holding samples of an older epoch
        takes the whole history again.
    count : int
        Samples added so far (the position of the next one in the stream).
    """

    def __init__(self, limit=MAX_SAMPLES):
        if limit < 2:
            raise ValueError(f"limit {limit!r}: at least 2 samples")
        self.limit = limit
        self.samples = []
        self.epoch = 0
        self.count = 0
        self._base = 0          # stream position of samples[0] in this epoch

    def append(self, sample):
        self.samples.append(sample)
        self.count += 1
        if len(self.samples) > self.limit:
            last = self.samples[-1]
            self.samples = self.samples[:-1:2] + [last]     # first and last kept
            self.epoch += 1
            self._base = self.count - len(self.samples)

    def since(self, epoch, position):
        """``(samples, position)``: the samples a viewer at (*epoch*, *position*) lacks,
        or None when it must take the whole history (another epoch)."""
        if epoch != self.epoch:
            return None
        start = max(0, position - self._base)
        return self.samples[start:], self._base + len(self.samples)

    def position(self):
        """The stream position after the last sample."""
        return self._base + len(self.samples)


def decimate(n, limit=MAX_SAMPLES):
    """Row indices of at most *limit* rows of *n*, evenly spread, the first and last included.

    Examples
    --------
    >>> decimate(5, 3)
    [0, 2, 4]
    >>> decimate(2, 3)
    [0, 1]
    """
    if n <= limit:
        return list(range(n))
    step = (n - 1) / (limit - 1)
    return sorted({round(i * step) for i in range(limit)})
