"""``formation view RESULTS_DIR``: a finished run on the page, with a time slider.

The folder's ``results.csv`` or ``results.npy`` is read back block by block
(:class:`formation_fmu.cosim.rowfile.RowFile`) and at most
:data:`.model.MAX_SAMPLES` rows, evenly spread, become the samples the page draws (the
same samples as the live view's); who follows whom and the desired ``rho_d``, ``phi_d``
come from its ``summary.json`` (``followers``), the robots and their modes from the
link's columns ``<robot>.link_mode`` of a ``--robots`` run.
"""
import json
import threading
from pathlib import Path

import numpy as np

from ..analysis.metrics import Pair
from ..errors import InputError
from ..inputs import read_regular
from .model import MAX_SAMPLES, Layout, decimate, number

#: summary.json larger than this is not a run's summary.
MAX_SUMMARY = 1 << 22


def _rows_file(folder):
    for name in ("results.npy", "results.csv"):
        if (folder / name).is_file():
            return folder / name
    raise InputError(f"{folder}: no results.csv or results.npy (a folder `formation run` wrote)")


def load(folder, limit=MAX_SAMPLES):
    """``(layout, samples, summary)`` of the run in *folder*.

    Raises
    ------
    formation_fmu.errors.InputError
        no such folder, no rows file or summary.json, or a summary without followers
        or whose poses the rows file lacks (exit 2).
    """
    from ..cosim.rowfile import RowFile
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: no such folder")
    path = _rows_file(folder)
    if not (folder / "summary.json").is_file():
        raise InputError(f"{folder}: no summary.json (who follows whom is read from it)")
    try:
        summary = json.loads(read_regular(folder / "summary.json", MAX_SUMMARY))
        pairs = [Pair(f, m["controller"], m["leader"], float(m["rho_d"]), float(m["phi_d"]))
                 for f, m in summary["followers"].items()]
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"{folder / 'summary.json'}: not a run's summary ({exc})") from None
    if not pairs:
        raise InputError(f"{folder}: the run has no followers to draw")
    rows = RowFile(path)
    robots = [n[:-len(".link_mode")] for n in rows.names if n.endswith(".link_mode")]
    layout = Layout(pairs, robots)
    columns = ["time"] + layout.pose_names() + [f"{r}.link_mode" for r in robots]
    missing = [c for c in columns if c not in rows.names]
    if missing:
        raise InputError(f"{path}: no column {missing[0]!r} (the poses the view draws)")
    keep = np.asarray(decimate(len(rows), limit), dtype=np.int64)
    samples, start = [], 0
    nb = len(layout.bodies)
    for block in rows.blocks(columns):
        end = start + len(block)
        lo, hi = np.searchsorted(keep, [start, end])
        for row in block[keep[lo:hi] - start].tolist():
            poses = [row[1 + 3 * i:4 + 3 * i] for i in range(nb)]
            modes = [0 if m != m else int(m) for m in row[1 + 3 * nb:]]
            samples.append(layout.sample(row[0], poses, modes))
        start = end
    return layout, samples, summary


class Replay:
    """The feed of a finished run for :class:`.server.ViewServer`: everything at once."""

    def __init__(self, folder, limit=MAX_SAMPLES):
        self.folder = Path(folder)
        self.layout, self.samples, self.summary = load(folder, limit)
        s = self.summary
        rt = s.get("real_time") or {}
        link = s.get("link") or {}
        self.status = {"t": self.samples[-1]["t"] if self.samples else None, "ended": True,
                       "wall": number(s.get("wall_time", float("nan"))),
                       "rtf": number(rt.get("achieved_factor", s.get("real_time_factor",
                                                                     float("nan")))),
                       "target": rt.get("target_factor"),
                       "late": rt.get("steps_late", link.get("points_late")),
                       "max_lateness": rt.get("max_lateness", link.get("max_lateness")),
                       "missed": link.get("points_missed_deadline")}
        if link.get("robots"):
            self.status["robots"] = [
                {"name": r["component"], "faults": r["faults"],
                 "fault_total": sum(r["faults"].values())} for r in link["robots"]]
        self.closed = False
        self._closed = threading.Event()

    def hello(self):
        text = json.dumps({"type": "init", "mode": "replay", "folder": str(self.folder),
                           **self.layout.describe(), "status": self.status,
                           "samples": self.samples}, separators=(",", ":"))
        return text, None

    def next_message(self, at, timeout):
        self._closed.wait(timeout)
        return None, at

    def close(self):
        self.closed = True
        self._closed.set()


def serve(folder, host="127.0.0.1", port=0, allow_remote=False, duration=None, echo=print):
    """Serve the replay of *folder* until Ctrl-C, SIGTERM or *duration* [s]: exit 0.

    Raises
    ------
    formation_fmu.errors.InputError
        a bad folder or address, a *duration* not > 0 (exit 2).
    formation_fmu.view.server.ViewError
        the port cannot be served (exit 1).
    """
    import math
    from .server import ViewServer, check_bind, is_loopback
    check_bind(host, port, allow_remote)
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise InputError(f"--duration {duration!r}: a number of seconds > 0")
    feed = Replay(folder)
    server = ViewServer(feed, host, port, remote=not is_loopback(host)).start()
    try:
        echo(f"view: {server.url} (replay of {feed.folder}, {len(feed.samples)} samples; "
             "Ctrl-C stops)", flush=True)
        threading.Event().wait(duration)      # Ctrl-C and SIGTERM raise out of it
    finally:
        feed.close()
        server.stop()
    return 0
