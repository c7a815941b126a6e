"""Pack an SSP archive: ``<name>.ssp`` = zip of SystemStructure.ssd, .ssv files, resources/*.fmu.

The archive is reproducible: entries in a fixed order with a fixed time stamp,
so two builds from the same FMUs give the same bytes.  The FMUs are deflated
unless the caller asks for them stored as they are (an archive written to be
read once and removed: see :func:`build_ssp`).
"""
import zipfile
from pathlib import Path

from .errors import SSPError
from .names import SSD_NAME
from .writer import system_files

#: Time stamp of every zip entry (the zip format's earliest date).
ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def zip_entry(name, compress=True):
    """A zip entry of a reproducible archive: fixed time stamp, mode 0644, deflated or stored."""
    info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    info.external_attr = 0o644 << 16
    return info


def pack(files, fmus, out_path, compress=True):
    """Write the archive *out_path*.

    Parameters
    ----------
    files : dict
        ``{name: bytes}`` of the SSP files (must hold ``SystemStructure.ssd``).
    fmus : dict
        ``{model: path}`` of the FMU files, stored as ``resources/<model>.fmu``.
    out_path : path
        The .ssp file to write (its folder is created).
    compress : bool
        Deflate the FMUs (default); False stores them as they are.

    Returns
    -------
    Path

    Raises
    ------
    OSError
        A file cannot be read or *out_path* cannot be written (no ``.part`` file is left).
    """
    if SSD_NAME not in files:
        raise SSPError(f"no {SSD_NAME} among the files to pack", out_path)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    try:
        with zipfile.ZipFile(tmp, "w") as z:
            for name, data in files.items():
                z.writestr(zip_entry(name), data)
            for model in sorted(fmus):
                z.writestr(zip_entry(f"resources/{model}.fmu", compress),
                           Path(fmus[model]).read_bytes())
        tmp.replace(out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out


def build_ssp(scenario, out_dir="build/ssp", fmu_dir="build/fmus", interfaces=None,
              compress=True, name=None):
    """Write ``<out_dir>/<name>.ssp`` (*name*: the scenario's name by default) from the
    writer's files and built FMUs.

    Parameters
    ----------
    scenario : Scenario
    out_dir : path
        Destination folder of the archive.
    fmu_dir : path
        Folder holding ``<Model>.fmu`` for every model of the scenario.
    interfaces : dict, optional
        Passed to :func:`formation_fmu.ssp.writer.system_files`.
    compress : bool
        Deflate the FMUs inside the archive (default).  False stores them:
        the paper's three FMUs (2.1 MB, their members stored) make a 0.69 MB
        archive written in 0.08 s and extracted in 0.014 s (CPU time) when
        deflated, a 2.15 MB archive written in 0.009 s and extracted in 0.003 s
        when stored: the choice for an archive read once and removed (a sweep's run).
    name : str, optional
        The archive's file name without ``.ssp`` (e.g. ``paper-native``).

    Returns
    -------
    Path
        The archive.
    """
    fmus = {}
    for comp in scenario.components:
        p = Path(fmu_dir) / f"{comp.model}.fmu"
        if not p.is_file():
            raise SSPError(f"component {comp.name!r} needs {p}, which does not exist "
                           "(run `formation build`)", fmu_dir)
        fmus[comp.model] = p
    files = system_files(scenario, interfaces)
    return pack(files, fmus, Path(out_dir) / f"{name or scenario.name}.ssp", compress)
