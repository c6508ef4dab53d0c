"""Tuning jobs: grid sweeps, Optuna optimisation and robust studies by simulation, local or on Dask."""
