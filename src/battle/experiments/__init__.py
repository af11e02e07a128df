"""Experiment sweeps: TOML grids of attack runs, their executor and the paper's specs."""

from battle.experiments.executor import execute_run, run_sweep, sweep_lock
from battle.experiments.spec import (
    RunSpec,
    SweepSpec,
    expand,
    load_spec,
    shipped_specs,
    spec_from_dict,
)

__all__ = [
    "RunSpec",
    "SweepSpec",
    "execute_run",
    "expand",
    "load_spec",
    "run_sweep",
    "shipped_specs",
    "spec_from_dict",
    "sweep_lock",
]
