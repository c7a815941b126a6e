"""Building the FMUs (pythonfmu and native C), their wrapper library, .ssp archives, the container FMU."""
