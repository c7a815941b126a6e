"""The mathematics of the paper, as plain functions on Python floats.

This sub-package is the single implementation of the plant (eqs. 1-4), the
formation geometry (5)-(9), the sliding surface (10), (14), the control law and
the computed torque (15).  It depends on the Python standard library only, so it
can be bundled into each FMU (under a version-specific name, see
``formation_fmu.build.python_fmus``) and run inside any host that embeds CPython, with or
without numpy.

Modules
-------
plant
    Robot dynamics, RK4 integration, computed torque, wheel speeds, disturbance.
formation
    Virtual follower / leader, errors, sliding surface, control law, rho and phi.
trajectory
    Leader profiles with exact velocities and accelerations.
delay
    The robot link's sample delay offline: the TransportDelay's shift register.
params
    Defaults (the paper's numbers) and range checks.
fmi
    The thin pythonfmu glue shared by the three FMU classes in ``fmu_sources/``.
"""
