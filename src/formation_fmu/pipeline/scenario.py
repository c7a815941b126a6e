"""Running a scenario file: its .ssp, the run with its schedule, the report.

``formation run FILE.toml`` and ``formation write-ssp FILE.toml DIR`` call
these; so do the sweeps (:mod:`formation_fmu.studies.sweep`) and the ablations
(:mod:`formation_fmu.studies.ablations`).
"""
from pathlib import Path

from ..build.targets import ensure_kind_model, fmu_folder, kind_folder
from ..scenarios.schedule import ScheduleHook


def write_ssp(sf, out_dir, fmu_dir=None, build_dir="build", echo=None, native=False,
              transport_delay=0):
    """Write the scenario's SSP files into *out_dir* and the archive ``<out_dir>/<name>.ssp``.

    Parameters
    ----------
    sf : formation_fmu.scenarios.reader.ScenarioFile
    out_dir : path
        Gets ``SystemStructure.ssd``, one ``.ssv`` per component and the
        ``.ssp`` (those files and ``resources/<Model>.fmu``).
    fmu_dir : path, optional
        The built FMUs (default: ``<build_dir>/fmus``, built when missing or stale;
        with *native*, ``<build_dir>/fmus-native``, the native C FMUs, likewise).
    native : bool
        The archive holds the native FMUs (docs/native.md).
    transport_delay : int
        Steps of a TransportDelay between each controller and its plant
        (:func:`formation_fmu.scenarios.model.with_transport_delay`; the robot link's
        ``--delay-steps`` less one); with *native*, the native TransportDelay.

    Returns
    -------
    (list of Path, Path)
        The folder's files and the archive.
    """
    from ..ssp.archive import build_ssp
    from ..ssp.writer import write_ssp_folder
    from ..errors import InputError
    from ..scenarios.model import with_transport_delay
    if isinstance(transport_delay, bool) or not isinstance(transport_delay, int) or \
            not 0 <= transport_delay <= 100_000:
        raise InputError(f"--transport-delay {transport_delay!r}: whole steps in 0 .. 100000")
    scenario = with_transport_delay(sf.scenario, transport_delay)
    files = write_ssp_folder(scenario, out_dir)      # a folder that cannot be written: first
    kind = "native" if native else "python"
    if fmu_dir is None:
        fmu_dir = kind_folder(kind, build_dir, echo)
    if transport_delay:
        ensure_kind_model("TransportDelay", fmu_dir, kind)
    return files, build_ssp(scenario, out_dir, fmu_dir)


def simulation(sf, ssp_dir, fmu_dir, compress=True, **options):
    """A :class:`formation_fmu.cosim.Simulation` of the scenario, read from a fresh .ssp.

    *compress* False stores the FMUs in the .ssp undeflated
    (:func:`formation_fmu.ssp.archive.build_ssp`: for an archive in a
    temporary folder).  *options* go to the Simulation (``stop_time``, ``step_size``,
    ``algorithm`` (default: the file's), ``outputs``, ``output_interval``,
    ``parameters``); None values are dropped.
    """
    from ..cosim import Simulation
    from ..ssp.archive import build_ssp
    from ..ssp.reader import read_system
    system = read_system(build_ssp(sf.scenario, ssp_dir, fmu_dir, compress=compress))
    options = {k: v for k, v in options.items() if v is not None}
    options.setdefault("algorithm", sf.algorithm)
    return Simulation(system, **options)


def run(sf, out_dir=None, build_dir="build", progress=None, echo=print, real_time=None,
        csv_path=None, extra_schedule=(), output_format="csv", **options):
    """Run a scenario file as ``formation run paper`` runs the paper: CSV, figures, summary.

    Parameters
    ----------
    sf : formation_fmu.scenarios.reader.ScenarioFile
    out_dir : path, optional
        Default ``results/<name>``.
    build_dir : path
        FMUs in ``<build_dir>/fmus`` (built when missing), the scenario's
        archive written to ``<build_dir>/ssp/<name>.ssp``.
    extra_schedule : sequence of ScheduleEntry
        Changes added to the file's schedule.
    output_format : {"csv", "npy"}
        The rows' file (see :func:`formation_fmu.pipeline.jobs.run_system`).
    **options
        See :func:`simulation`.

    Returns
    -------
    (RunResult, dict)
        The run and the content of summary.json.
    """
    from ..analysis.metrics import formation_pairs
    from .jobs import run_and_report
    out = Path(out_dir or Path("results") / sf.scenario.name)
    fmu_dir = fmu_folder(build_dir, echo)
    sim = simulation(sf, Path(build_dir) / "ssp", fmu_dir, **options)
    hook = ScheduleHook(sf, extra_schedule) if (sf.schedule or extra_schedule) else None
    pairs = None
    if hook is not None:
        def pairs(time):
            return hook.pairs(formation_pairs(sim.system, sim.value), time)
    return run_and_report(sim, out, csv_path=csv_path, progress=progress, echo=echo,
                          real_time=real_time, on_step=hook, pairs=pairs,
                          output_format=output_format)


def structure(scenario):
    """What must be equal for two scenarios' runs to share FMU instances: every component's
    name, model and parameter names, the connections and the default experiment."""
    return (tuple((c.name, c.model, tuple(c.parameters)) for c in scenario.components),
            scenario.connections, scenario.experiment)


def parameters_of(scenario):
    """``{"component.variable": value}``: every parameter value of *scenario*."""
    return {f"{c.name}.{k}": v for c in scenario.components for k, v in c.parameters.items()}


class ScenarioRuns:
    """Runs of scenario files in one process (a sweep's worker), the FMU instances kept.

    The first run of a structure (:func:`structure`, the FMU folder and the run's
    options) writes and reads its .ssp and plans a Simulation, as
    :func:`simulation`; later runs of that structure reuse its instances
    (:class:`formation_fmu.cosim.reuse.Reuse`: ``fmi2Reset``, then the run's
    parameters, :func:`parameters_of`), so that a run costs about its stepping
    loop.  At most :attr:`capacity` structures are kept (the least recently used
    freed first); :meth:`close` frees them all.  The rows are those of
    ``simulation(...).run()`` (tests/test_reuse.py).  The .ssp files go to a
    temporary folder in *base* (default: the system's temporary folder).
    """

    capacity = 4

    def __init__(self, base=None):
        import collections
        import tempfile
        self._kept = collections.OrderedDict()
        self._dir = tempfile.TemporaryDirectory(prefix="formation-runs-", dir=base)

    def run(self, sf, fmu_dir, on_step=None, **options):
        """The RunResult of *sf* (``progress=False``); raises what ``Simulation.run`` raises."""
        from ..cosim.reuse import Reuse
        options = {k: v for k, v in options.items() if v is not None}
        options.setdefault("algorithm", sf.algorithm)
        key = (structure(sf.scenario), str(fmu_dir),
               tuple(sorted((k, tuple(v) if isinstance(v, list) else v)
                            for k, v in options.items())))
        reuse = self._kept.pop(key, None)
        parameters = parameters_of(sf.scenario)
        if reuse is None:
            folder = Path(self._dir.name) / str(len(self._kept)) / str(id(key))
            folder.mkdir(parents=True)
            reuse = Reuse(simulation(sf, folder, fmu_dir, compress=False, **options))
            parameters = {}                    # the .ssp's bindings are this run's
        self._kept[key] = reuse
        while len(self._kept) > self.capacity:
            self._kept.popitem(last=False)[1].close()
        return reuse.run(parameters, progress=False, on_step=on_step)

    def close(self):
        """Free every kept instance and the .ssp files."""
        while self._kept:
            self._kept.popitem()[1].close()
        self._dir.cleanup()
