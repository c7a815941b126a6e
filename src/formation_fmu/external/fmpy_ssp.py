"""Run an .ssp with fmpy's own SSP master, :func:`fmpy.ssp.simulation.simulate_ssp`.

fmpy 0.3.32's master is minimal (read in ``fmpy/ssp/simulation.py``, measured
in docs/importing.md):

* it ignores the SSD's ParameterBindings, so this adapter passes the
  parameter values by hand: a system-level ``ssv:ParameterSet`` whose names
  are ``component.parameter``, built from the project's SSP reader;
* it ignores DefaultExperiment: the stop time and step are passed;
* it sets every connector to 0.0 and never reads the initial outputs: over
  the first step every connected input is 0;
* Jacobi coupling; a row is written after each step with the time at the
  *start* of the step; the time is accumulated (``time += step``), which can
  give one row more than the grid.

:func:`simulate` returns fmpy's rows unchanged except for the columns kept
(the output connectors), so the differences stay visible.
"""
import numpy as np

from .common import ExternalToolError, experiment, module_main, result_array, select, summary


def parameter_set(system):
    """The SSP's bound parameter values as one fmpy ParameterSet named ``component.parameter``."""
    from fmpy.ssp.ssd import Parameter, ParameterSet
    params = []
    for comp in system.components.values():
        for name, value in comp.parameters.items():
            kind = "Integer" if isinstance(value, int) and not isinstance(value, bool) else "Real"
            params.append(Parameter(name=f"{comp.name}.{name}", type=kind, value=value))
    return ParameterSet(name="by-hand", parameters=params)


def simulate(ssp, stop_time=None, step_size=None, variables=None, with_parameters=True):
    """Run *ssp* with :func:`fmpy.ssp.simulation.simulate_ssp`.

    Parameters
    ----------
    ssp : path
        An .ssp archive (fmpy reads archives only).
    stop_time, step_size : float, optional
        Default: the SSD's DefaultExperiment and step-size annotation.
    variables : list of str, optional
        ``component.variable``; default every output connector.
    with_parameters : bool
        Pass the SSP's parameter values by hand (fmpy ignores the bindings).

    Returns
    -------
    numpy.ndarray
        fmpy's rows: ``time`` is the start of the step, the values are those
        after the step.
    """
    from fmpy.ssp.simulation import simulate_ssp

    from ..ssp import read_system

    s = summary(ssp)
    start, stop, step, _ = experiment(s, stop_time, step_size)
    pairs = select(s, variables)
    if not ssp or not str(ssp).endswith(".ssp"):
        raise ExternalToolError(f"{ssp}: fmpy's simulate_ssp reads .ssp archives only")
    pset = parameter_set(read_system(ssp)) if with_parameters else None
    raw = simulate_ssp(str(ssp), start_time=start, stop_time=stop, step_size=step,
                       parameter_set=pset)
    names = [f"{c}.{v}" for c, v in pairs]
    missing = [n for n in names if n not in raw.dtype.names]
    if missing:
        raise ExternalToolError(f"{ssp}: fmpy's result has no column {', '.join(missing)}")
    return result_array(raw["time"], pairs, np.column_stack([raw[n] for n in names]))


def main(argv=None):
    """``python -m formation_fmu.external.fmpy_ssp SSP --out result.npy``."""
    return module_main("fmpy_ssp", simulate, argv)


if __name__ == "__main__":
    raise SystemExit(main())
