"""Studies on many runs: Monte Carlo sweeps on dask, the paper's ablations, convergence."""
