"""Traced programs kept on disk beside XLA's persistent compilation cache (warm starts).

XLA's persistent cache keeps compiled executables, but JAX must still trace and lower a
program to find its cache key: for the engine's chunk program that is several seconds of
Python on every start.  This module keeps the traced program itself (a `jax.export.Exported`,
serialised StableHLO) under ``$cache_dir/suitcase_jax_exported``; a later process deserialises
it and compiles ``jax.jit(exported.call)``, which XLA's cache then serves.

- Only when JAX's persistent cache is on (`jax_compilation_cache_dir`, which the CLI sets) and
  the `flatbuffers` package is importable; otherwise `exported` returns None and the caller
  traces as usual.
- The key holds the program's name and argument shapes, the JAX/jaxlib versions, XLA_FLAGS,
  the x64 setting and a digest of every source file of the package, so an edited engine never
  runs a stale program.
- A damaged or unreadable entry is ignored and rewritten (written atomically, never half).
- Both routes compile the same operations: `simulate` and sweeps give the same numbers with the
  cache on or off (tests/test_engine.py).
"""
from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

import jax

SUBDIR = "suitcase_jax_exported"


@functools.lru_cache(maxsize=None)
def source_digest() -> str:
    """sha256 of every .py file of the package (paths and contents)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _available() -> bool:
    try:
        import flatbuffers  # noqa: F401  (jax.export's serialisation needs it)
    except ImportError:
        return False
    return True


def cache_dir() -> str | None:
    """JAX's persistent cache directory, None when it is off (or SUITCASE_JAX_NO_EXPORT_CACHE=1:
    trace every process, as benchmarks/warm_start.py does for its baseline)."""
    if os.environ.get("SUITCASE_JAX_NO_EXPORT_CACHE", "0") not in ("", "0"):
        return None
    return jax.config.jax_compilation_cache_dir or None


def cache_path(name: str, specs) -> Path | None:
    """Where the exported program `name` at argument `specs` lives (None: no cache)."""
    cache_dir_ = cache_dir()
    if not cache_dir_ or not _available():
        return None
    import jaxlib

    parts = [name, repr([(tuple(s.shape), str(s.dtype)) for s in specs]), jax.__version__,
             jaxlib.__version__, os.environ.get("XLA_FLAGS", ""),
             str(jax.config.jax_enable_x64), source_digest()]
    key = hashlib.sha256("\0".join(parts).encode()).hexdigest()[:32]
    return Path(cache_dir_) / SUBDIR / f"{name}-{key}.jaxexport"


def exported(name: str, fn, specs):
    """`jax.export.Exported` of jitted `fn` at `specs` (ShapeDtypeStructs), from the cache or
    traced now and stored; None when the cache is off (see the module docstring)."""
    path = cache_path(name, specs)
    if path is None:
        return None
    if path in _LOADED:
        return _LOADED[path]
    _LOADED[path] = exp = _load_or_export(path, fn, specs)
    return exp


_LOADED: dict[Path, object] = {}


def _load_or_export(path: Path, fn, specs):
    from jax import export

    try:
        return export.deserialize(bytearray(path.read_bytes()))
    except FileNotFoundError:
        pass
    except Exception:   # damaged entry (e.g. another version's format): trace again
        pass
    plain = [jax.ShapeDtypeStruct(s.shape, s.dtype) for s in specs]
    exp = export.export(fn)(*plain)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(exp.serialize())
        os.replace(tmp, path)
    except OSError:     # read-only cache: run without storing
        pass
    return exp


def compile_on(name: str, fn, specs, device):
    """`fn` (jitted) compiled for `specs` on `device`, through the exported program when the
    cache is on (the same route cold and warm, so XLA's cache key is the same)."""
    exp = exported(name, fn, specs)
    target = fn if exp is None else jax.jit(exp.call)
    sharding = jax.sharding.SingleDeviceSharding(device)
    on_device = [jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding) for s in specs]
    return target.lower(*on_device).compile()
