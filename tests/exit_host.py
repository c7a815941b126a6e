"""A host for tests/test_clean_exit.py: each FMU loaded, stepped, saved/restored, freed; normal exit.

Usage: python tests/exit_host.py CASES_JSON [--no-failing-call]

CASES_JSON is a list of {"fmu": path, "bad": [parameter, value]}.  For each
FMU: one instance initialized, stepped 6 x 1 ms, its state saved, restored and
serialized, terminated and freed; five more instances made and freed while the
slave module dictionary's reference count is watched; unless
``--no-failing-call``, one instance whose exitInitializationMode fails on the
bad parameter, then freed.  Prints one JSON line (per model: references lost,
status and error texts of the failing call) and returns from the script, so the
process exits through exit() and the libraries' destructors.
"""
import gc
import json
import sys
from pathlib import Path


def check(fmu, bad, failing_call):
    from fmpy.fmi1 import FMICallException

    from formation_fmu.cosim.host import Slave

    s = Slave(fmu, f"{Path(fmu).stem}-run")
    module = (Path(s.unzip_dir) / "resources" / "slavemodule.txt").read_text().strip()
    outputs = s.names("output")
    s.initialize(start_time=0.0)
    for k in range(5):
        s.fmu.doStep(k * 1e-3, 1e-3)
    state = s.fmu.getFMUstate()
    before = s.get(*outputs)
    s.fmu.doStep(5e-3, 1e-3)
    s.fmu.setFMUstate(state)
    restored = s.get(*outputs)
    copy = s.fmu.deSerializeFMUstate(s.fmu.serializeFMUstate(state))
    s.fmu.setFMUstate(copy)
    s.fmu.freeFMUstate(copy)
    s.fmu.freeFMUstate(state)
    s.close()

    gc.collect()
    refs = sys.getrefcount(sys.modules[module].__dict__)
    for k in range(5):
        Slave(fmu, f"{Path(fmu).stem}-ref{k}").fmu.freeInstance()
    gc.collect()
    result = {"restored": restored == before,
              "lost_refs": refs - sys.getrefcount(sys.modules[module].__dict__)}

    if failing_call:
        b = Slave(fmu, f"{Path(fmu).stem}-bad")
        b.fmu.setupExperiment(startTime=0.0)
        b.set(**{bad[0]: bad[1]})
        b.fmu.enterInitializationMode()
        status = 0
        try:
            b.fmu.exitInitializationMode()
        except FMICallException as exc:
            status = exc.status
        b.fmu.freeInstance()
        result.update(status=status, errors=b.texts("error"))
    return result


def main(argv):
    cases = json.loads(argv[0])
    failing_call = "--no-failing-call" not in argv
    out = {Path(c["fmu"]).stem: check(c["fmu"], c["bad"], failing_call) for c in cases}
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
