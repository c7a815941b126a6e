"""A formation of 50 followers (101 FMU instances) from the shipped wedge50.toml runs."""
import shutil

import numpy as np

from formation_fmu.pipeline import scenario as scenario_run
from formation_fmu.scenarios.reader import builtin


def test_wedge50_runs_101_instances(fmu_dir, tmp_path):
    shutil.copytree(fmu_dir, tmp_path / "build" / "fmus")
    sf = builtin("wedge50")
    res, summary = scenario_run.run(sf, tmp_path / "out", build_dir=tmp_path / "build",
                                    stop_time=0.05, echo=None, progress=False)
    assert res.summary.components == 101
    assert len(summary["followers"]) == 50
    assert res.data["time"][-1] == 0.05
    last = res.data[-1]
    assert all(np.isfinite(last[n]) for n in res.data.dtype.names)
    # the tip of each wing moved with the robot ahead of it: a torque was applied
    assert res.data["controller50.tau_l"][-1] != 0.0
    assert summary["followers"]["follower50"]["leader"] == "follower48"
