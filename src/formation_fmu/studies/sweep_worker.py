"""The sweep's plugin for the worker processes of its own LocalCluster.

A worker forked from the forkserver (:func:`formation_fmu.studies.sweep_cluster.worker_start_method`)
ends with ``os._exit``: its ``atexit`` handlers and ``weakref.finalize`` clean-ups do not
run, so the folders the runner keeps until the process ends (the FMUs extracted once per
content, :func:`formation_fmu.cosim.host.extracted`; the .ssp files read) would stay in the
temporary folder.  :class:`WorkerTemporaryFolder` points Python's temporary folder of each
worker at the worker's own dask folder, which dask removes when the worker closes and, after
a worker was killed, when the next worker starts.
"""
import tempfile

from distributed.diagnostics.plugin import WorkerPlugin


class WorkerTemporaryFolder(WorkerPlugin):
    """``tempfile.tempdir`` of each worker set to its ``local_directory`` (dask removes it)."""

    name = "formation-temporary-folder"

    def setup(self, worker):
        tempfile.tempdir = worker.local_directory
