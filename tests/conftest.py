import os
import sys
import tempfile

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
# the CLI keeps XLA's compilation cache in the user's home; tests use a throw-away one
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="suitcase_jax_xla_"))


@pytest.fixture(autouse=True)
def _close_figures():
    """Every test that drew figures leaves none open (matplotlib only if it was imported)."""
    yield
    if "matplotlib.pyplot" in sys.modules:
        sys.modules["matplotlib.pyplot"].close("all")
