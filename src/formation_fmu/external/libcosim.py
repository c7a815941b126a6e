"""Run an .ssp in libcosim (Open Simulation Platform) through libcosimpy.

libcosim reads the SSD itself: components, connections, the component
ParameterBindings (.ssv files, applied during initialization) and the
DefaultExperiment start time.  This adapter passes only the communication step
(libcosim counts time in integer nanoseconds) and the stop time, records every
output with a time-series observer and returns the runner's result layout.

What libcosim does, measured and read in its sources (fixed_step_algorithm.cpp):

* initialization: ``setup`` (enterInitializationMode, start values and
  parameter sets), N rounds of get-outputs / set-inputs in initialization
  mode, ``exitInitializationMode``, then one more transfer: the inputs see the
  initial outputs before the first step, and the step-0 sample of the observer
  holds the initial outputs;
* stepping: Jacobi, every FMU stepped from t_k (in parallel threads), then
  outputs copied to inputs;
* time: t_k = k * step in integer nanoseconds, so a step must be a whole
  number of nanoseconds.

Examples
--------
>>> from formation_fmu.external import libcosim
>>> res = libcosim.simulate("build/ssp/paper.ssp", stop_time=1.0)   # doctest: +SKIP
>>> res["follower1.x"][-1]                                            # doctest: +SKIP
"""
from ctypes import POINTER, c_double, c_int, c_int64, c_size_t, c_uint32

import numpy as np

from .common import ExternalToolError, experiment, module_main, result_array, select, summary

NS = 1_000_000_000


def _ns(seconds, what, path):
    ns = int(round(seconds * NS))
    if ns <= 0 or abs(ns - seconds * NS) > 1e-3:
        raise ExternalToolError(f"{path}: libcosim counts time in integer nanoseconds; "
                                f"{what} = {seconds!r} s is not a whole number of them")
    return ns


def simulate(ssp, stop_time=None, step_size=None, variables=None):
    """Run *ssp* in libcosim with the parameters libcosim takes from the SSP.

    Parameters
    ----------
    ssp : path
        An .ssp archive (or a folder with SystemStructure.ssd).
    stop_time : float, optional
        [s]; default: the SSD's DefaultExperiment stopTime (libcosim ignores it).
    step_size : float, optional
        Communication step [s]; default: the SSD's step-size annotation.
    variables : list of str, optional
        ``component.variable`` names; default: every output connector.

    Returns
    -------
    numpy.ndarray
        Structured array: ``time`` [s] (from libcosim's nanosecond clock) and one
        float64 field per ``component.variable``; row 0 holds the initial outputs.
    """
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy._internal import libcosimc, wrap_function

    s = summary(ssp)
    start, stop, step, n = experiment(s, stop_time, step_size)
    pairs = select(s, variables)
    step_ns = _ns(step, "step_size", ssp)
    stop_ns = _ns(start, "start time", ssp) + n * step_ns if start else n * step_ns
    log_output_level(CosimLogLevel.WARNING)
    try:
        ex = CosimExecution.from_ssp_file(str(ssp), step_size=step_ns)
    except AssertionError:
        raise ExternalToolError(f"{ssp}: libcosim could not load the SSP "
                                "(see its log above)") from None
    obs = CosimObserver.create_time_series(buffer_size=n + 1)
    ex.add_observer(obs)
    index = {i.name.decode(): i.index for i in ex.slave_infos()}
    refs = {}
    for comp, var in pairs:
        if comp not in index:
            raise ExternalToolError(f"{ssp}: libcosim has no instance {comp!r}")
        vrs = {v.name.decode(): v.reference for v in ex.slave_variables(index[comp])}
        if var not in vrs:
            raise ExternalToolError(f"{ssp}: instance {comp!r} has no variable {var!r}")
        refs[comp, var] = (index[comp], vrs[var])
        obs.start_time_series(index[comp], vrs[var], CosimVariableType.REAL)
    if not ex.simulate_until(stop_ns):
        raise ExternalToolError(f"{ssp}: libcosim failed before {stop!r} s (see its log)")
    # libcosimpy's time_series_real_samples drops the last sample when the first
    # has step number 0; call the C function directly.
    get = wrap_function(lib=libcosimc(), funcname="cosim_observer_slave_get_real_samples",
                        argtypes=[POINTER(CosimObserver), c_int, c_uint32, c_int64, c_size_t,
                                  POINTER(c_double), POINTER(c_int64), POINTER(c_int64)],
                        restype=c_int64)
    cols = np.empty((n + 1, len(pairs)))
    times = None
    for j, key in enumerate(pairs):
        values, steps, tps = (c_double * (n + 1))(), (c_int64 * (n + 1))(), (c_int64 * (n + 1))()
        got = get(obs.ptr(), refs[key][0], refs[key][1], 0, n + 1, values, steps, tps)
        if got != n + 1 or list(steps[:2]) != [0, 1]:
            raise ExternalToolError(f"{ssp}: libcosim recorded {got} samples of "
                                    f"{key[0]}.{key[1]}, expected {n + 1}")
        cols[:, j] = values
        if times is None:
            times = np.array(tps[:], dtype=np.int64)
    return result_array(times / NS, pairs, cols)


def main(argv=None):
    """``python -m formation_fmu.external.libcosim SSP --out result.npy``."""
    return module_main("libcosim", simulate, argv)


if __name__ == "__main__":
    raise SystemExit(main())
