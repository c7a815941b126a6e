"""The live view's two halves: the run's hook (:class:`LiveSource`) and the thread that turns
what it copied into updates for the page (:class:`Publisher`).

The stepping loop pays for the view in :meth:`LiveSource.__call__` only: one attribute
test at every communication point and, at most :data:`MAX_RATE` times a second (when the
publisher has taken the previous copy), a copy of the poses (``Step.get``) and of the
link's state into one slot (a tuple assignment: no lock, no queue, nothing to wait for).
Everything else, the errors, the virtual points, the JSON, the history and the sockets, is
done by the publisher's thread and the server's connection threads; a slow viewer holds up
only its own connection thread, which sends it what is newest when it can take it.
"""
import json
import math
import threading
import time
from collections import deque

from .linkstate import MODE_LABELS, link_state
from .model import History, number

#: Updates per second at most (the publisher takes the hook's slot at this rate).
MAX_RATE = 30.0
#: [s] of wall time over which the real-time factor shown is measured.
RTF_WINDOW = 1.0


class LiveSource:
    """The ``on_step`` hook of a viewed run: the latest poses copied when asked.

    Parameters
    ----------
    layout : formation_fmu.view.model.Layout

    Attributes
    ----------
    slot : tuple or None
        ``(t, k, wall, values, link, last)``, replaced (never changed) at each copy:
        the point's time and index, ``time.perf_counter()`` then, the poses of the
        bodies that are not robots (``Step.get``), :func:`.linkstate.link_state` (or
        None), and whether it is the last point.
    want : bool
        Set by the publisher when it has taken the slot: copy at the next point.
    """

    def __init__(self, layout=None):
        self.link = None
        self.pacer = None
        self.slot = None
        self.want = False
        self.names = []
        self.layout = None
        if layout is not None:
            self.configure(layout)

    def configure(self, layout):
        """Draw *layout*: the bodies that are not robots are read with ``Step.get``."""
        self.layout = layout
        robots = set(layout.robots)
        self.names = [f"{b}.{v}" for b in layout.bodies if b not in robots
                      for v in ("x", "y", "theta")]
        self.want = True

    def __repr__(self):
        return "the live view (formation_fmu.view)"

    def attach_link(self, link):
        """The run's robot link, read (:func:`.linkstate.link_state`) with each copy."""
        self.link = link

    def __call__(self, step):
        if self.want or (step.last and self.layout is not None):
            self.want = False
            if step.index == 0:
                self.pacer = getattr(step, "pacer", None)
            get = step.get
            self.slot = (step.time, step.index, time.perf_counter(), [get(n) for n in self.names],
                         link_state(self.link) if self.link is not None else None, step.last)


class Publisher:
    """The thread that takes the hook's slot at most *rate* times a second and publishes it.

    Parameters
    ----------
    source : LiveSource
    pairs_at : callable, optional
        ``pairs_at(t)`` -> ``[(rho_d, phi_d), ...]`` per pair at *t* (a scenario's
        schedule changes them); default: the layout's pairs.
    factor : float or None
        The run's target real-time factor (shown beside the one measured).
    rate : float
        Updates per second at most (<= :data:`MAX_RATE`).
    """

    def __init__(self, source, pairs_at=None, factor=None, rate=MAX_RATE, limit=None):
        if not 0 < rate <= MAX_RATE:
            raise ValueError(f"rate {rate!r}: 0 < rate <= {MAX_RATE:g} updates a second")
        self.source, self.layout = source, source.layout
        self.pairs_at, self.factor, self.period = pairs_at, factor, 1.0 / rate
        self.history = History() if limit is None else History(limit)
        self.texts = []                # the history's samples as JSON, one string each
        self.status = {"t": None, "ended": False}
        self.version = 0               # bumped at each publication
        self.cond = threading.Condition()
        self.closed = False
        self.updates = 0
        self._rtf = deque()
        self._wall0 = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="formation-view-publisher",
                                        daemon=True)

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        """Take the last slot, wake every connection thread so that it ends, join."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        with self.cond:
            self.closed = True
            self.cond.notify_all()

    def _loop(self):
        last = None
        while True:
            stopping = self._stop.is_set()
            slot = self.source.slot
            if slot is not None and slot is not last:
                last = slot
                self.source.want = True
                self.take(slot)
            if stopping:
                return
            self._stop.wait(self.period)

    def take(self, slot):
        """Publish *slot* (:attr:`LiveSource.slot`): a sample in the history, the status."""
        t, k, wall, values, link, ended = slot
        lay = self.layout
        robots = {r["component"]: r for r in link["robots"]} if link else {}
        poses, it = [], iter(values)
        for b in lay.bodies:
            if b in robots:
                pose = robots[b]["pose"]
                poses.append(pose if pose is not None else (math.nan,) * 3)
            else:
                poses.append((next(it), next(it), next(it)))
        modes = [robots[r]["mode"] for r in lay.robots] if robots else []
        desired = self.pairs_at(t) if self.pairs_at is not None else None
        sample = lay.sample(t, poses, modes, desired)
        status = self._status(t, k, wall, link, ended)
        text = json.dumps(sample, separators=(",", ":"), allow_nan=False)
        with self.cond:
            epoch = self.history.epoch
            self.history.append(sample)
            self.texts.append(text)
            if self.history.epoch != epoch:          # thinned: the same rows of the texts
                self.texts = self.texts[:-1:2] + [text]
            self.status = status
            self.version += 1
            self.updates += 1
            self.cond.notify_all()

    def _status(self, t, k, wall, link, ended):
        if self._wall0 is None:
            self._wall0 = (wall, t)
        q = self._rtf
        q.append((wall, t))
        while len(q) > 2 and wall - q[1][0] >= RTF_WINDOW:
            q.popleft()
        (w_a, t_a) = q[0]
        rtf = (t - t_a) / (wall - w_a) if wall > w_a else None
        st = {"t": number(t), "k": k, "wall": number(wall - self._wall0[0]),
              "rtf": number(rtf) if rtf is not None else None, "target": self.factor,
              "ended": bool(ended)}
        pacer = self.source.pacer
        if link is not None:
            st.update(late=link["late"], missed=link["missed"],
                      max_lateness=number(link["max_lateness"]))
            st["robots"] = [{"name": r["component"], "mode": r["mode"],
                             "label": MODE_LABELS[r["mode"]], "timeout": r["timeout"],
                             "silent": number(r["silent"]) if r["silent"] is not None else None,
                             "faults": r["faults"], "fault_total": sum(r["faults"].values())}
                            for r in link["robots"]]
        elif pacer is not None:
            st.update(late=pacer.late, max_lateness=number(pacer.max_lateness))
        return st

    # -- for the connection threads ---------------------------------------------------------
    def hello(self):
        """The first message of a viewer: the layout, the whole history, the status."""
        with self.cond:
            head = json.dumps({"type": "init", "mode": "live", **self.layout.describe(),
                               "status": self.status}, separators=(",", ":"))
            body = ",".join(self.texts)
            at = (self.history.epoch, self.history.position(), self.version)
        return head[:-1] + ',"samples":[' + body + "]}", at

    def next_message(self, at, timeout):
        """The update for a viewer at *at* = (epoch, position, version), waiting up to
        *timeout* [s] for one: ``(text, at)``; ``(None, at)`` on time-out or once closed."""
        epoch, position, version = at
        with self.cond:
            if self.version == version and not self.closed:
                self.cond.wait(timeout)
            if self.closed and self.version == version:
                return None, at
            if self.version == version:
                return None, at
            got = self.history.since(epoch, position)
            if got is not None:
                n = len(got[0])
                body = ",".join(self.texts[len(self.texts) - n:]) if n else ""
                new_at = (epoch, got[1], self.version)
                status = json.dumps(self.status, separators=(",", ":"))
                return ('{"type":"update","status":' + status + ',"samples":[' + body + "]}",
                        new_at)
        return self.hello()


class LiveView:
    """The live view of one run: the hook, the publisher and the server, started and
    stopped together (``formation run --view``).

    Parameters
    ----------
    system : formation_fmu.ssp.model.System
        Who follows whom (:func:`formation_fmu.analysis.metrics.formation_pairs`).
    host, port : str, int
        The server's address (checked by :func:`.server.check_bind` before).
    factor : float or None
        The run's target real-time factor.
    pairs : callable, optional
        ``pairs(value)`` -> ``pairs(time)``: the formation pairs with a scenario's
        schedule applied (``formation_fmu.pipeline.run``); default: the system's.
    echo : callable
        Told the page's address once it is served.

    Attributes
    ----------
    hook : LiveSource
        The run's ``on_step`` hook (configured at :meth:`start`).
    """

    def __init__(self, system, host="127.0.0.1", port=0, factor=None, pairs=None, echo=print):
        self.system, self.host, self.port = system, host, port
        self.factor, self.pairs, self.echo = factor, pairs, echo
        self.hook = LiveSource()
        self.publisher = self.server = None

    def start(self, value, robots=()):
        """Serve the page: *value* the run's ``value(component, name)``, *robots* the
        components on the link."""
        import numpy as np
        from ..analysis.metrics import formation_pairs
        from .model import Layout
        from .server import ViewServer, is_loopback
        base = formation_pairs(self.system, value)
        self.hook.configure(Layout(base, robots))
        at = None
        if self.pairs is not None:
            timed = self.pairs(value)
            if timed is not None:
                def at(t):
                    return [(p.rho_d, p.phi_d) for p in timed(np.array([t]))]
        self.publisher = Publisher(self.hook, pairs_at=at, factor=self.factor).start()
        self.server = ViewServer(self.publisher, self.host, self.port,
                                 remote=not is_loopback(self.host)).start()
        if self.echo is not None:
            self.echo(f"view: {self.server.url} (the run live; Ctrl-C stops the run)")
        return self

    def attach_link(self, link):
        """The robot link's run: serve the page with its robots, read them at each copy."""
        from .linkstate import robots_of
        self.start(link.simulation.value, robots_of(link))
        self.hook.attach_link(link)

    def close(self, drain=2.0):
        """Publish the last point, let each viewer take it (up to *drain* [s]), stop."""
        if self.publisher is not None:
            self.publisher.stop()
        if self.server is not None:
            end = time.monotonic() + drain
            while self.server.connections and time.monotonic() < end:
                time.sleep(0.02)
            self.server.stop()
