"""Hardware in the loop: a rig's real-time configuration and the robot link over UDP.

The ``on_step`` hook's view of a run and its pacer are the runner's
(:mod:`formation_fmu.cosim.hook`); they are named here too, where rig code looks for them.
"""
from ..cosim.hook import HookError, Step
from ..cosim.pacing import Pacer

__all__ = ["HookError", "Pacer", "Step"]
