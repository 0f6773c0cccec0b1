"""Parameter sweeps (basin maps): TOML config -> grid -> tiles of `run_batch` -> HDF5/netCDF.

    from suitcase_jax.sweep import load_config, run_sweep
    cfg = load_config("sweeps/quick.toml", ["axes.v.num=4"])
    result = run_sweep(cfg)

The command-line front end is ``suitcase-jax run`` / ``suitcase-jax info``
(`suitcase_jax.cli.run`, `suitcase_jax.cli.info`); docs/sweeps.md is the reference for the
config format, the file layout and resuming.
"""

from __future__ import annotations

from .config import Axis, SweepConfig, config_hash, load_config, resolve_config
from .runner import SweepResult, notebook_output_dir, run_or_reuse, run_sweep

__all__ = [
    "Axis",
    "SweepConfig",
    "SweepResult",
    "config_hash",
    "load_config",
    "resolve_config",
    "run_sweep",
    "run_or_reuse",
    "notebook_output_dir",
]
