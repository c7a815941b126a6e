"""One planned :class:`~formation_fmu.cosim.Simulation` run again and again, its FMU instances kept.

The runs of a sweep differ in parameter values only.  A fresh run loads every
FMU, instantiates and frees it; :class:`Reuse` keeps each instance after a run
that ended well (``fmi2Terminate``, no ``fmi2FreeInstance``) and brings it back
for the next run with ``fmi2Reset``, which returns an FMU to its state right
after ``fmi2Instantiate`` (FMI 2.0, section 4.2.4); the run then sets that run's
parameters and start values, ``fmi2SetupExperiment`` and initialization as on a
fresh instance.  Where it cannot:

* an FMU that refuses the reset (status above warning) is freed and instantiated
  anew for that run;
* after a run that failed or was interrupted, every instance is freed (as
  without reuse) and the next run instantiates afresh.

So the rows are those of fresh instances, bit for bit, for the project's
pythonfmu FMUs (whose ``fmi2Reset`` builds the Python slave object anew) and its
native C FMUs (whose ``fmi2Reset`` restores every variable's start value and
clears the state): tests/test_reuse.py.

Example::

    sim = Simulation(read_system("build/ssp/paper-native.ssp"), stop_time=1.0)
    with Reuse(sim) as runs:
        for seed in (1, 2, 3):
            result = runs.run({"follower1.seed": seed})
"""
from .errors import SetupError


def same_structure(a, b):
    """Whether systems *a* and *b* differ in parameter values at most: the same components
    (names, FMU files by content, connectors), connections and default experiment."""
    def shape(system):
        return ([(n, c.fmu_digest or str(c.fmu), c.connectors)
                 for n, c in system.components.items()], system.connections, system.experiment)
    return shape(a) == shape(b)


class Reuse:
    """Runs of *sim* with its instances kept between them; close (or ``with``) to free them.

    Attributes
    ----------
    runs : int
        Runs made.
    resets : int
        Instances brought back with ``fmi2Reset`` (the others were instantiated).
    """

    def __init__(self, sim):
        self.sim = sim
        self.runs = 0

    @property
    def resets(self):
        return sum(inst.resets for inst in self.sim.instances)

    def run(self, parameters=None, system=None, **options):
        """One run with *parameters* (``{"component.variable": value}``, over the system's
        bindings) and, if given, the bindings of *system* (one with the same structure as
        the planned one, :func:`same_structure`); *options* as :meth:`Simulation.run`.

        Raises what :meth:`Simulation.run` raises; SetupError for a *system* of
        another structure or a bad parameter (nothing run).
        """
        sim = self.sim
        if system is not None:
            if not same_structure(system, sim.system):
                raise SetupError(f"system {system.name!r} differs from the planned "
                                 f"{sim.system.name!r} in more than parameter values; "
                                 "plan a Simulation of it")
            sim.system = system
        sim.bind(parameters or {})
        sim.keep_instances = True
        try:
            return sim.run(**options)
        finally:
            sim.keep_instances = False
            self.runs += 1

    def close(self):
        """Free every instance still kept."""
        for inst in reversed(self.sim.instances):
            inst.shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
