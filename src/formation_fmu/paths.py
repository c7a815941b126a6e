"""Where the package's own files are: the core package and the FMU sources."""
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
