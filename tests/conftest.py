import os
import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")
# the CLI keeps XLA's compilation cache in the user's home; tests use a throw-away one
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="suitcase_jax_xla_"))
