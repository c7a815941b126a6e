"""Where the package's own files are: the core package, the FMU sources, the FMU kinds' folders
in a build directory."""
import re
from pathlib import Path
from typing import NamedTuple, Optional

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


class Kind(NamedTuple):
    """An FMU kind: its folder in a build directory, its .ssp files' suffix and, for the native
    FMUs, their FMI version (None: the pythonfmu FMUs)."""
    folder: str
    suffix: str
    fmi: Optional[int]


#: The FMU kinds (``formation build``, ``formation build --native``: docs/native.md).
KINDS = {"python": Kind("fmus", "", None), "native": Kind("fmus-native", "-native", 2),
         "fmi3": Kind("fmus-fmi3", "-fmi3", 3)}


def native_kind(fmi):
    """The :class:`Kind` of the native FMUs of FMI version *fmi* (2 or 3)."""
    return next(k for k in KINDS.values() if k.fmi == fmi)
