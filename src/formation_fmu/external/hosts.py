"""Where the hosts built from source are: OMSimulator and fmusim.

``scripts/build-hosts.sh`` builds them into the cache folder
(``$FORMATION_HOSTS_CACHE``, default ``~/.cache/formation-hosts``) from the pinned
commits (docs/importing.md, "Hosts built from source"); nothing here builds or
fetches anything.  Each install holds ``BUILT_FROM``, the commits it was built from.
"""
import os
from pathlib import Path

from .common import ExternalToolError

CACHE_ENV = "FORMATION_HOSTS_CACHE"
BUILD_COMMAND = "bash scripts/build-hosts.sh"


def cache_dir():
    """The cache folder: ``$FORMATION_HOSTS_CACHE`` or ``~/.cache/formation-hosts``."""
    return Path(os.environ.get(CACHE_ENV) or Path.home() / ".cache" / "formation-hosts")


def _installed(tool, folder, program):
    if not (folder / "BUILT_FROM").is_file() or not program.is_file():
        raise ExternalToolError(f"{tool} is not built in {folder} (build it with "
                                f"`{BUILD_COMMAND} {tool.lower()}`, docs/importing.md)")
    return program


def omsimulator_prefix():
    """OMSimulator's install prefix (``bin/OMSimulator``, the Python package in
    ``lib/x86_64-linux-gnu``); ExternalToolError if it is not built."""
    prefix = cache_dir() / "omsimulator"
    _installed("OMSimulator", prefix, prefix / "bin" / "OMSimulator")
    return prefix


def fmusim_program():
    """The fmusim program; ExternalToolError if it is not built."""
    folder = cache_dir() / "fmusim"
    return _installed("fmusim", folder, folder / "bin" / "fmusim")

