"""formation-fmu: formation control of mobile robots with disturbances, as FMUs.

Layout
------
core/
    The mathematics (plant, formation geometry, sliding surface, control law),
    plain functions on floats; bundled into every FMU.
build
    Builds the FMUs of ``fmu_sources/`` with pythonfmu and completes their
    modelDescription.xml (units, dependencies, documentation).
"""
__version__ = "0.1.0"
