"""SSP 1.0: the system structure (writer, reader, archive) of the paper's system.

``read_system(path)`` (reader) gives a :class:`~formation_fmu.ssp.model.System`
with every binding resolved; ``validate_system(path)`` lists its problems;
``SSPError`` is the one exception raised for bad input.
"""
from .errors import SSPError

__all__ = ["SSPError", "read_system", "validate_system"]


def __getattr__(name):
    # the reader imports fmpy: load it only when asked for
    if name in ("read_system", "validate_system"):
        from . import reader
        return getattr(reader, name)
    raise AttributeError(name)
