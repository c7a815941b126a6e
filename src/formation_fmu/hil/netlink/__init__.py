"""Hardware in the loop over a network: the robot link (docs/hil.md).

protocol
    The message: layout, encoding, validation (standard library only).
robot
    The robot side: one process per robot, a RobotPlant FMU standing in for it.
controller
    The controller side: the link that replaces robot plants in a system run by
    the project's runner, its fault handling and safe stop.
proxy
    A UDP proxy that injects faults between the two sides (tests, rehearsals).
"""
