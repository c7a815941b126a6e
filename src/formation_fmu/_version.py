"""The package's version (one place; the build puts it into every FMU's digest)."""
__version__ = "0.1.0"
