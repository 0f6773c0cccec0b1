"""suitcase_jax: basins of attraction of the towed two-wheeled (rocking) suitcase, in JAX.

Importing the package switches JAX to float64 (``jax_enable_x64``): the physics needs it and
every output file records it.
"""
from __future__ import annotations

import os

from ._xla import configure_devices, configure_xla

configure_xla(os.environ)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
configure_devices(jax, os.environ)

from ._version import __version__  # noqa: E402

from .model.params import Params, ParamError  # noqa: E402
from .outcomes import OUTCOMES, STATES  # noqa: E402

__all__ = ["Params", "ParamError", "OUTCOMES", "STATES", "simulate", "run_batch", "__version__"]


def __getattr__(name):  # lazy: keep `import suitcase_jax` cheap
    if name == "simulate":
        from .simulation import simulate

        return simulate
    if name == "run_batch":
        from .batch import run_batch

        return run_batch
    raise AttributeError(name)
