"""suitcase_jax: basins of attraction of the towed two-wheeled (rocking) suitcase, in JAX.

Importing the package changes nothing in the process (JAX's float64 switch, XLA_FLAGS, the CPU
device count) and starts no JAX backend.  The process owner applies the engine's settings
first, before any JAX computation::

    import suitcase_jax as sj
    sj.configure()      # float64, one CPU device per core, the engine's XLA flags

(`suitcase_jax.runtime`).  The CLI, the Dask worker set-up, the notebooks and the benchmarks
call it; the library's entry points refuse to run without float64, in one error naming it.
"""

from __future__ import annotations

from ._version import __version__
from .batch import run_batch
from .model.params import ParamError, Params
from .outcomes import OUTCOMES, STATES
from .runtime import ConfigError, configure, settings
from .simulation import simulate

__all__ = [
    "Params",
    "ParamError",
    "OUTCOMES",
    "STATES",
    "simulate",
    "run_batch",
    "configure",
    "settings",
    "ConfigError",
    "__version__",
]
