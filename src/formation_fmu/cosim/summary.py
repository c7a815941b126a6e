"""What a run did: :class:`RunSummary` (counts, times, loops, warnings) and :class:`RunResult`."""
import math
from dataclasses import dataclass, field
from typing import List, Optional



@dataclass
class RunSummary:
    """What a run did.  ``wall_time`` [s] covers loading, initialization, stepping and output.

    A real-time run (``real_time``: the target factor) also holds ``steps_late``
    (communication points computed after their wall-clock target),
    ``max_lateness`` [s] and ``paced_wall_time`` [s] (from the start of stepping
    to the last point); ``hook`` names the ``on_step`` hook, if any.
    """
    system: str
    algorithm: str
    start_time: float
    stop_time: float
    step_size: float
    steps: int
    steps_done: int
    rows: int
    components: int
    wall_time: float
    step_wall_time: float
    loops: List[List[str]] = field(default_factory=list)
    notices: List[str] = field(default_factory=list)
    warnings: List[str] = field(default_factory=list)
    order: List[str] = field(default_factory=list)
    csv_path: Optional[str] = None
    npy_path: Optional[str] = None
    failure: Optional[str] = None
    real_time: Optional[float] = None
    steps_late: int = 0
    max_lateness: float = 0.0
    paced_wall_time: Optional[float] = None
    hook: Optional[str] = None

    @property
    def real_time_factor(self):
        """Simulated time over wall time (> 1: faster than real time)."""
        simulated = self.steps_done * self.step_size
        return simulated / self.wall_time if self.wall_time > 0 else math.inf

    @property
    def achieved_real_time_factor(self):
        """Simulated time over paced wall time (real-time runs; else None)."""
        if self.paced_wall_time is None:
            return None
        simulated = self.steps_done * self.step_size
        return simulated / self.paced_wall_time if self.paced_wall_time > 0 else math.inf

    def format(self):
        """A few lines for the terminal."""
        lines = [
            f"{self.system}: {self.algorithm}, {self.components} FMUs, t = {self.start_time:g} .. "
            f"{self.stop_time:g} s, step {self.step_size:g} s",
            f"  steps {self.steps_done}/{self.steps}, rows {self.rows}, wall time "
            f"{self.wall_time:.3f} s (stepping {self.step_wall_time:.3f} s), "
            f"real-time factor {self.real_time_factor:.1f}",
        ]
        if self.real_time is not None:
            achieved = self.achieved_real_time_factor
            lines.append(
                f"  real time: target factor {self.real_time:g}, achieved "
                f"{'-' if achieved is None else format(achieved, '.4g')}; steps late "
                f"{self.steps_late}/{self.steps_done}, max lateness "
                f"{self.max_lateness * 1e3:.3f} ms")
        if self.hook is not None:
            lines.append(f"  on_step hook: {self.hook}")
        if self.algorithm == "gauss-seidel":
            lines.append("  order: " + ", ".join(self.order))
        for loop in self.loops:
            lines.append("  loop: " + ", ".join(loop))
        lines += ["  notice: " + n for n in self.notices]
        lines += ["  FMU warning: " + w for w in self.warnings]
        if self.csv_path:
            lines.append(f"  CSV: {self.csv_path}")
        if self.npy_path:
            lines.append(f"  NPY: {self.npy_path}")
        if self.failure:
            lines.append(f"  FAILED: {self.failure}")
        return "\n".join(lines)


class RunResult:
    """A finished run: its rows (``data``) and its :class:`RunSummary` (``summary``).

    Parameters
    ----------
    data : numpy.ndarray or None
        Structured array (``time`` and one field per recorded variable); None
        when the run kept no rows in memory (``keep=False``).
    summary : RunSummary
    rows : formation_fmu.cosim.rowfile.RowFile, optional
        The run's output file, read back block by block (``rows.blocks``).
        With ``data`` None, ``data`` reads the whole file back the first time
        it is used (memory as large as the run).
    """

    def __init__(self, data, summary, rows=None):
        self._data, self.summary, self.rows = data, summary, rows
        #: the rows were kept in memory by the run (``keep=True``), not read back from ``rows``
        self.kept = data is not None

    @property
    def data(self):
        if self._data is None and self.rows is not None:
            self._data = self.rows.read()
        return self._data
