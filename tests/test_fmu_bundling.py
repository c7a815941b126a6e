"""The FMUs carry their own copy of the mathematics under a version-specific name.

* the same results whether or not formation_fmu is importable in the host Python
  (or a different formation_fmu is);
* two FMUs built from different versions of the package run side by side in one
  process, each with its own code.

Each case runs in a fresh interpreter: modules loaded by an FMU stay in
sys.modules for the life of the process.
"""
import json
import shutil
import subprocess
import sys
import textwrap
import zipfile


from formation_fmu.build.python_fmus import CORE_DIR, build_fmu, bundled_digest

# Drives one plant and one controller in closed loop for 300 steps with fmpy
# only (no formation_fmu import) and prints the plant's final outputs as JSON.
DRIVER = textwrap.dedent("""
    import json, sys
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    def open_(path, name):
        md = read_model_description(path)
        f = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        f.instantiate(); f.setupExperiment(startTime=0.0)
        f.enterInitializationMode(); f.exitInitializationMode()
        return f, {v.name: v.valueReference for v in md.modelVariables}

    results = {}
    for label, plant_path, ctrl_path in json.loads(sys.argv[1]):
        p, pv = open_(plant_path, label + "_p")
        c, cv = open_(ctrl_path, label + "_c")
        P = ["x", "y", "theta", "v", "omega"]
        C = ["x_f", "y_f", "theta_f", "v_f", "omega_f"]
        c.setReal([cv["v_l"], cv["x_l"]], [1.0, 2.0])
        for k in range(300):
            y = p.getReal([pv[n] for n in P])
            c.setReal([cv[n] for n in C], y)
            tau = c.getReal([cv["tau_l"], cv["tau_r"]])
            p.setReal([pv["tau_l"], pv["tau_r"]], tau)
            p.doStep(k * 1e-3, 1e-3); c.doStep(k * 1e-3, 1e-3)
        results[label] = p.getReal([pv[n] for n in P])
        for f in (p, c):        # FMI: every instance is freed (see docs/importing.md)
            f.terminate()
            f.freeInstance()
        import sys as _s
        results[label + "_modules"] = sorted(m for m in _s.modules if "formation_fmu" in m)
    print(json.dumps(results))
""")

BLOCKER = textwrap.dedent("""
    import sys
    class _Block:
        def find_spec(self, name, path=None, target=None):
            if name == "formation_fmu" or name.startswith("formation_fmu."):
                raise ImportError("formation_fmu is not installed here (blocked by the test)")
    sys.meta_path.insert(0, _Block())
""")


def run_driver(tmp_path, cases, mode):
    """Run DRIVER in a fresh interpreter; mode: 'installed', 'blocked' or 'decoy'."""
    env_dir = tmp_path / f"site_{mode}"
    env_dir.mkdir(exist_ok=True)
    script = env_dir / "driver.py"
    script.write_text(DRIVER)
    pre = []
    if mode == "blocked":
        (env_dir / "sitecustomize.py").write_text(BLOCKER)
    elif mode == "decoy":
        # a different formation_fmu first on the path, whose mathematics is wrong
        decoy = env_dir / "formation_fmu" / "core"
        decoy.mkdir(parents=True)
        (env_dir / "formation_fmu" / "__init__.py").write_text("")
        (decoy / "__init__.py").write_text("")
        (decoy / "plant.py").write_text("def integrate(*a, **k):\n    raise RuntimeError('decoy')\n")
    import os
    env = dict(os.environ)
    env["PYTHONPATH"] = str(env_dir) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, str(script), json.dumps(cases), *pre],
                         capture_output=True, text=True, env=env, timeout=300, cwd=env_dir)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_same_results_with_formation_fmu_installed_blocked_or_replaced(fmus, tmp_path):
    cases = [["a", str(fmus["RobotPlant"]), str(fmus["FormationController"])]]
    installed = run_driver(tmp_path, cases, "installed")
    blocked = run_driver(tmp_path, cases, "blocked")
    decoy = run_driver(tmp_path, cases, "decoy")
    assert installed["a"] == blocked["a"] == decoy["a"]
    assert installed["a"][0] != 0.0                       # the robot moved
    # only the bundled, version-specific package was imported
    digest = bundled_digest(fmus["RobotPlant"])
    for res in (installed, blocked, decoy):
        assert all(m.startswith(f"_formation_fmu_core_{digest}") for m in res["a_modules"])


def test_two_versions_of_the_package_run_side_by_side(fmus, tmp_path):
    """A plant built from a modified core (twice the torque gain) next to the current one."""
    core2 = tmp_path / "core_v2"
    shutil.copytree(CORE_DIR, core2, ignore=shutil.ignore_patterns("__pycache__"))
    src = (core2 / "plant.py").read_text()
    marker = "a0 = (tau_l + tau_r) / (m * r) - f1"
    assert marker in src
    (core2 / "plant.py").write_text(src.replace(marker, "a0 = 2.0 * (tau_l + tau_r) / (m * r) - f1"))
    v2 = build_fmu("RobotPlant", tmp_path / "v2", core_dir=core2)
    assert bundled_digest(v2) != bundled_digest(fmus["RobotPlant"])

    ctrl = str(fmus["FormationController"])
    v1 = str(fmus["RobotPlant"])
    solo1 = run_driver(tmp_path, [["one", v1, ctrl]], "installed")["one"]
    solo2 = run_driver(tmp_path, [["two", str(v2), ctrl]], "installed")["two"]
    assert solo1 != solo2                                   # the versions really differ
    both = run_driver(tmp_path, [["one", v1, ctrl], ["two", str(v2), ctrl]], "installed")
    assert both["one"] == solo1 and both["two"] == solo2
    reverse = run_driver(tmp_path, [["two", str(v2), ctrl], ["one", v1, ctrl]], "installed")
    assert reverse["one"] == solo1 and reverse["two"] == solo2


def test_fmu_needs_no_numpy(fmus):
    """The bundled code imports only the standard library and pythonfmu."""
    with zipfile.ZipFile(fmus["RobotPlant"]) as z:
        sources = [z.read(n).decode() for n in z.namelist()
                   if n.startswith("resources/_formation_fmu_core_") and n.endswith(".py")]
    assert sources
    assert not any("import numpy" in s or "from numpy" in s for s in sources)


def test_building_after_an_fmu_ran_fails_clearly_instead_of_making_a_broken_fmu(fmus, tmp_path):
    """An FMU's bundled pythonfmu (no binaries) must not be used to build FMUs."""
    script = tmp_path / "late_build.py"
    script.write_text(textwrap.dedent(f"""
        from fmpy import simulate_fmu
        simulate_fmu({str(fmus['LeaderTrajectory'])!r}, stop_time=0.01)   # pythonfmu from the FMU
        from formation_fmu.build.python_fmus import BuildError, build_fmu
        try:
            build_fmu("RobotPlant", {str(tmp_path / 'out')!r})
        except BuildError as exc:
            print("BuildError:", exc)
    """))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "BuildError: RobotPlant: pythonfmu copied no binaries" in out.stdout
    assert not (tmp_path / "out" / "RobotPlant.fmu").exists()


def test_the_runner_imports_the_installed_pythonfmu_before_an_fmu_made_with_it(
        paper_ssp, paper_native_ssp, tmp_path):
    """Through the runner the order above cannot go wrong: before it loads an FMU made with
    pythonfmu it imports the installed pythonfmu (cosim.loader.installed_pythonfmu_first), so a
    build later in the same process makes an FMU with its binaries; a run of native FMUs only
    imports no pythonfmu at all (15-40 ms of a process's start, docs/performance.md)."""
    script = tmp_path / "run_then_build.py"
    script.write_text(textwrap.dedent(f"""
        import sys, zipfile
        import formation_fmu
        formation_fmu.simulate({str(paper_native_ssp)!r}, stop_time=0.01)
        print("after native:", "pythonfmu" in sys.modules)
        formation_fmu.simulate({str(paper_ssp)!r}, stop_time=0.01)   # pythonfmu FMUs ran
        print("pythonfmu from:", sys.modules["pythonfmu"].__file__)
        from formation_fmu.build.python_fmus import build_fmu
        out = build_fmu("LeaderTrajectory", {str(tmp_path / 'out')!r})
        with zipfile.ZipFile(out) as z:
            print("binaries:", any(n.startswith("binaries/") for n in z.namelist()))
    """))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(": ", 1) for line in out.stdout.splitlines() if ": " in line)
    assert lines["after native"] == "False"
    installed = __import__("pythonfmu").__file__
    assert lines["pythonfmu from"] == installed
    assert lines["binaries"] == "True"
