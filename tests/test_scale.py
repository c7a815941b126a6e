"""A formation of 50 followers (101 FMU instances) from the shipped wedge50.toml runs,
each controller wired to its own follower and the robot it follows."""
import math
import shutil
import tomllib

import numpy as np
import pytest

from formation_fmu.core.formation import formation_measures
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
    # who follows whom, as the run found it from the connections, is the file's tree
    follows = {f["name"]: f["follows"] for f in tomllib.loads(sf.path.read_text())["followers"]}
    assert {f: m["leader"] for f, m in summary["followers"].items()} == follows
    # every controller measures its own pair: its rho and phi at t_k+1 are the distance and
    # bearing of its leader from its follower at t_k (the recorded poses), for all 50
    d = res.data
    for follower, m in summary["followers"].items():
        leader, ctrl = m["leader"], m["controller"]
        for k in range(len(d) - 1):
            rho, phi = formation_measures(d[f"{leader}.x"][k], d[f"{leader}.y"][k],
                                          d[f"{leader}.theta"][k], d[f"{follower}.x"][k],
                                          d[f"{follower}.y"][k])
            assert d[f"{ctrl}.rho"][k + 1] == pytest.approx(rho, rel=1e-12), (ctrl, k)
            assert math.remainder(d[f"{ctrl}.phi"][k + 1] - phi, 2 * math.pi) == \
                pytest.approx(0.0, abs=1e-12), (ctrl, k)
    assert summary["followers"]["follower50"]["leader"] == "follower48"
