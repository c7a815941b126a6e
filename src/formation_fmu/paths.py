"""Where the package's own files are: the core package and the FMU sources."""
import re
from pathlib import Path

from .errors import BuildError

#: The core package (the mathematics), bundled into every FMU.
CORE_DIR = Path(__file__).parent / "core"


def find_sources(start=None):
    """Locate the ``fmu_sources`` folder.

    Looked for: *start*; the checkout the package lives in (an editable
    install); the copy a wheel carries inside the package; the working directory.

    Raises
    ------
    BuildError
        No candidate holds ``RobotPlant/RobotPlant.py``.
    """
    candidates = []
    if start is not None:
        candidates.append(Path(start))
    here = Path(__file__).resolve()
    candidates += [p / "fmu_sources" for p in here.parents[1:3]]
    candidates.append(here.parent / "fmu_sources")
    candidates.append(Path.cwd() / "fmu_sources")
    for c in candidates:
        if (c / "RobotPlant" / "RobotPlant.py").is_file():
            return c
    raise BuildError("fmu_sources/ not found (looked beside the package and in the "
                     "working directory); run from a checkout of formation-fmu")


#: Longest folder name made from a name read from a file.
MAX_FOLDER_NAME = 100


def folder_name(name):
    """A name read from a file (an SSP's ``System/@name``) as one safe folder name.

    Every run of characters other than ASCII letters, digits, ``_``, ``-`` and
    ``.`` becomes one ``_``; leading dots go (no ``..``, no hidden folder); at
    most :data:`MAX_FOLDER_NAME` characters; nothing left gives ``"system"``.
    The result never holds a separator, so ``Path("results") / folder_name(x)``
    stays inside ``results/``.

    Examples
    --------
    >>> folder_name("paper"), folder_name("../../etc"), folder_name("/tmp/x"), folder_name("..")
    ('paper', '_.._etc', '_tmp_x', 'system')
    """
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).lstrip(".")[:MAX_FOLDER_NAME]
    return safe or "system"
