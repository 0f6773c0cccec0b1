import os
import sys
import tempfile

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
# the CLI keeps XLA's compilation cache in the user's home; tests use a throw-away one
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="suitcase_jax_xla_"))

# the test process owns its JAX, as the CLI does: the engine's settings before any computation
# (importing suitcase_jax changes nothing: tests/test_runtime.py checks that in fresh processes)
import suitcase_jax

suitcase_jax.configure(
    xla="none" if os.environ.get("SUITCASE_JAX_XLA_DEFAULTS") == "0" else "engine"
)


@pytest.fixture(autouse=True)
def _close_figures():
    """Every test that drew figures leaves none open (matplotlib only if it was imported)."""
    yield
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")
