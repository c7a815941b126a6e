"""In-memory form of an SSP 1.0 system: what the reader returns and the runner consumes.

The reader (``formation_fmu.ssp.reader``) resolves every ParameterBinding
(inline and .ssv) and connector start value into ``Component.parameters`` and
every ``source`` into a local FMU file, so the runner needs no XML.
"""
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Union

Value = Union[float, int, bool, str]


@dataclass
class Connector:
    """A connector of a component (SSD ``Connector``)."""
    name: str
    kind: str                 # "input", "output", "parameter", "calculatedParameter", "inout"
    type: str = "Real"        # "Real", "Integer", "Boolean", "String"
    unit: Optional[str] = None


@dataclass
class Component:
    """A component: one FMU instance."""
    name: str
    source: str               # as written in the .ssd, e.g. "resources/RobotPlant.fmu"
    fmu: Path                 # the resolved local .fmu file (or extracted folder)
    connectors: List[Connector] = field(default_factory=list)
    parameters: Dict[str, Value] = field(default_factory=dict)   # name -> value, bindings applied
    model: Optional[str] = None   # the FMU's co-simulation modelIdentifier (None if not read)
    # how messages name the FMU: "paper.ssp!/resources/RobotPlant.fmu" inside an
    # archive (fmu is then a temporary path, gone after the run), else str(fmu)
    fmu_display: Optional[str] = None
    # the SHA-256 of the .fmu file the reader checked (None: not read); the runner
    # takes what it read of those bytes from its cache instead of hashing the file again
    fmu_digest: Optional[str] = field(default=None, compare=False)


@dataclass
class Connection:
    """A connection from an output (start) to an input (end)."""
    start_element: str
    start_connector: str
    end_element: str
    end_connector: str


@dataclass
class Experiment:
    """DefaultExperiment of the system; step_size from the project's annotation, if any."""
    start_time: float = 0.0
    stop_time: Optional[float] = None
    step_size: Optional[float] = None


@dataclass
class System:
    """A whole system read from an .ssd, a folder or an .ssp."""
    name: str
    components: Dict[str, Component]
    connections: List[Connection]
    experiment: Experiment = field(default_factory=Experiment)
    path: Optional[Path] = None           # the file it was read from
    # the temporary folder an .ssp was extracted to (removed when the System is
    # garbage collected): keeps Component.fmu paths valid while the System lives
    workdir: Optional[object] = field(default=None, repr=False, compare=False)
    # what the reader did that the user should know (an FMU taken from build/fmus, ...)
    notes: List[str] = field(default_factory=list, compare=False)
