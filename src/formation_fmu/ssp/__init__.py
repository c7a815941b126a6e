"""SSP 1.0: the system structure (writer, reader, archive) of the paper's system."""
