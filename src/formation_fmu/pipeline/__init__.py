"""The run path: build, read, run, metrics and report, for every kind of run."""
