"""Errors shared by several layers (the bottom of the package: imports nothing of it).

Each layer keeps its own errors where only it raises them
(:class:`formation_fmu.ssp.SSPError`, :class:`formation_fmu.cosim.FMUError`, ...);
this module holds the ones a lower layer raises on behalf of a higher one.
"""


class BuildError(RuntimeError):
    """The FMU could not be built or does not validate, or its sources were not found."""
