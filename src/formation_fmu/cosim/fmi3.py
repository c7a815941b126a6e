"""FMI 3.0 co-simulation FMUs in the runner: their variables and functions in FMI 2.0's terms.

The runner (exchange buffers, steppers, initialization, reuse) speaks FMI 2.0: types
``Real``/``Integer``, functions ``fmi2DoStep(c, t, h, noSetPrior)``,
``fmi2GetReal(c, vr, n, values)``.  An FMI 3.0 FMU (loaded with fmpy's
:class:`fmpy.fmi3.FMU3Slave`) is seen through this module:

* :func:`formation_fmu.ssp.fmu_files.normalize` (the SSP reader's, and the runner's
  when it reads an FMU) names its ``Float64`` and ``Int32`` scalars ``Real`` and
  ``Integer`` (the same C types, ``double`` and ``int``), and refuses any other variable
  (other types, arrays, clocks): one line naming the variable;
* :func:`fmi2_view` gives the FMI 2.0 calls over its fmi3 functions: ``fmi2GetReal`` is
  ``fmi3GetFloat64(c, vr, n, values, n)`` (scalars: as many values as value
  references), ``fmi2DoStep`` is ``fmi3DoStep`` with its four flags read into
  preallocated ctypes (never used: the runner asks for no event mode and no early
  return), ``fmi2SetupExperiment`` keeps its arguments for ``fmi3EnterInitializationMode``;
* :data:`NAMES` gives the fmi3 name of each, for the messages.

The status numbers of the two standards are the same (ok ... fatal; FMI 3.0 has no
pending).  The compiled loop does the same in C (``_steploop.c``'s ``fl_fmi3_xfer`` and
``fl_fmi3_dostep`` over the raw fmi3 functions, :mod:`formation_fmu.cosim.compiled`).
"""
import ctypes
from ctypes import byref

#: FMI 2.0 function the runner calls -> the FMI 3.0 function that does it.
NAMES = {"fmi2Instantiate": "fmi3InstantiateCoSimulation",
         "fmi2SetupExperiment": "fmi3EnterInitializationMode",
         "fmi2EnterInitializationMode": "fmi3EnterInitializationMode",
         "fmi2ExitInitializationMode": "fmi3ExitInitializationMode",
         "fmi2DoStep": "fmi3DoStep", "fmi2Terminate": "fmi3Terminate", "fmi2Reset": "fmi3Reset",
         "fmi2FreeInstance": "fmi3FreeInstance",
         "fmi2GetReal": "fmi3GetFloat64", "fmi2SetReal": "fmi3SetFloat64",
         "fmi2GetInteger": "fmi3GetInt32", "fmi2SetInteger": "fmi3SetInt32",
         "fmi2SetString": "fmi3SetString"}


def fmi2_view(fn):
    """``{fmi2 name: callable}`` with FMI 2.0's signature over *fmi3*, fmpy's ctypes functions
    of one FMI 3.0 instance (``FMU3Slave._functions``); see the module's text."""
    get64, set64, get32, set32 = (fn["fmi3GetFloat64"], fn["fmi3SetFloat64"],
                                  fn["fmi3GetInt32"], fn["fmi3SetInt32"])
    set_string, do_step, enter = fn["fmi3SetString"], fn["fmi3DoStep"], fn["fmi3EnterInitializationMode"]
    flags = [ctypes.c_bool() for _ in range(3)]
    last = ctypes.c_double()
    out = (*map(byref, flags), byref(last))
    experiment = [(False, 0.0, 0.0, False, 0.0)]

    def setup_experiment(c, tolerance_defined, tolerance, start, stop_defined, stop):
        experiment[0] = (bool(tolerance_defined), tolerance, start, bool(stop_defined), stop)
        return 0

    return {
        "fmi2SetupExperiment": setup_experiment,
        "fmi2EnterInitializationMode": lambda c: enter(c, *experiment[0]),
        "fmi2ExitInitializationMode": fn["fmi3ExitInitializationMode"],
        "fmi2DoStep": lambda c, t, h, no_prior: do_step(c, t, h, bool(no_prior), *out),
        "fmi2Terminate": fn["fmi3Terminate"],
        "fmi2Reset": fn["fmi3Reset"],
        "fmi2FreeInstance": fn["fmi3FreeInstance"],
        "fmi2GetReal": lambda c, vr, n, values: get64(c, vr, n, values, n),
        "fmi2SetReal": lambda c, vr, n, values: set64(c, vr, n, values, n),
        "fmi2GetInteger": lambda c, vr, n, values: get32(c, vr, n, values, n),
        "fmi2SetInteger": lambda c, vr, n, values: set32(c, vr, n, values, n),
        "fmi2SetString": lambda c, vr, n, values: set_string(c, vr, n, values, n),
    }
