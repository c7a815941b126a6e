"""Ctrl-C during a run: the FMUs are shut down, the rows so far and the CSV are kept."""
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from formation_fmu.cosim import Interrupted, simulate


def test_keyboard_interrupt_keeps_rows_and_frees_the_fmus(paper_ssp, tmp_path):
    calls = []

    def interrupt_at_50_ms(step):
        calls.append(step.time)
        if step.time >= 0.05 - 1e-12:
            raise KeyboardInterrupt          # what Ctrl-C raises between two FMI calls

    csv = tmp_path / "r.csv"
    # a KeyboardInterrupt inside the hook is the user's Ctrl-C, not a hook bug
    with pytest.raises(Interrupted, match="interrupted at t = 0.05") as err:
        simulate(paper_ssp, stop_time=1.0, csv_path=csv, on_step=interrupt_at_50_ms, echo=None)
    rows = err.value.result
    assert 40 <= len(rows) <= 52 and rows["time"][0] == 0.0
    assert np.all(np.diff(rows["time"]) > 0)
    on_disk = np.genfromtxt(csv, delimiter=",", names=True)
    assert len(on_disk) == len(rows)


@pytest.mark.parametrize("pace", [["--real-time", "1"], []], ids=["real-time", "as-fast"])
def test_ctrl_c_on_the_command_line_exits_130_without_traceback(paper_ssp, tmp_path, pace):
    """Most of a run is spent inside the FMUs' Python code: Ctrl-C must not land there.

    Ctrl-C comes 0.5 s after the run has opened its CSV (it opens it once the
    runner catches Ctrl-C): a fixed delay from the start raced the imports,
    reading the .ssp and loading the FMUs, which took 1.0-1.4 s on the loaded
    test machine (measured), so the signal sometimes came before the run.
    """
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent(f"""
        import os, pathlib, signal, threading, sys, time
        from formation_fmu.cli import main
        def ctrl_c_once_running(csv=pathlib.Path({str(tmp_path / "out" / "results.csv")!r})):
            while not csv.exists():
                time.sleep(0.02)
            time.sleep(0.5)
            os.kill(os.getpid(), signal.SIGINT)
        threading.Thread(target=ctrl_c_once_running, daemon=True).start()
        sys.exit(main(["run", {str(paper_ssp)!r}, *{pace!r}, "--stop-time", "300",
                       "--no-progress", "--out", {str(tmp_path / "out")!r}]))
    """))
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 130, proc.stderr
    assert "interrupted at t =" in proc.stderr and "rows kept" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert (tmp_path / "out" / "results.csv").stat().st_size > 0
