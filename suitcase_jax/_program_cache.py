"""Compiled programs kept on disk beside XLA's persistent compilation cache (warm starts).

XLA's persistent cache keeps compiled executables, but JAX must trace and lower a program to
find its cache key (several seconds of Python for the engine's chunk program).  This module
keeps the executable itself, serialised, under ``$cache_dir/suitcase_jax_programs``; a later
process loads it (`load`, ~1 s for the chunk program, no tracing).  The engine's chunk program
is one program for all the devices of a batch (`batch.mesh_program`), so it is compiled once
and loaded once, whatever the number of devices.

- Only when JAX's persistent cache is on (`jax_compilation_cache_dir`, which the CLI sets);
  otherwise a process keeps its compilations in memory.
- The key holds the program's name, its arguments' shapes and devices, the JAX/jaxlib
  versions, XLA_FLAGS, the x64 setting, the CPU (model and flags: the machine code is the
  host's) and a digest of every source file of the package, so an edited engine never runs a
  stale program.
- A damaged or unreadable entry is ignored and rewritten (written atomically, never half).
- XLA:CPU cannot serialise an executable that JAX itself loaded from its persistent cache (the
  copy fails at run time: "Function ... not found"), so a compilation that JAX's cache served
  is never stored.  Each program is named after its key, and compiled again under a fresh name
  where JAX's cache served it anyway (`program`).
- Loaded or compiled, a program computes the same numbers (tests/test_program_cache.py).
"""
from __future__ import annotations

import functools
import hashlib
import os
import pickle
import platform
import re
import threading
import zlib
from pathlib import Path

import jax

SUBDIR = "suitcase_jax_programs"


@functools.lru_cache(maxsize=None)
def source_digest() -> str:
    """sha256 of every .py file of the package (paths and contents)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=None)
def machine() -> str:
    """The host CPU: model name and feature flags (the executables are its machine code)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
        keep = [ln for ln in text.splitlines() if ln.split(":")[0].strip() in
                ("model name", "flags", "Features", "CPU part")]
        cpu = "\n".join(sorted(set(keep)))
    except OSError:   # pragma: no cover - not Linux
        cpu = platform.processor()
    return f"{platform.machine()}\n{cpu}"


def cache_dir() -> str | None:
    """JAX's persistent cache directory, None when it is off (or SUITCASE_JAX_NO_PROGRAM_CACHE=1:
    compile in every process, as benchmarks/warm_start.py does for its baseline)."""
    if os.environ.get("SUITCASE_JAX_NO_PROGRAM_CACHE", "0") not in ("", "0"):
        return None
    return jax.config.jax_compilation_cache_dir or None


def _key(name: str, specs) -> str:
    import jaxlib

    shapes = [(tuple(s.shape), str(s.dtype), repr(s.sharding),
               sorted(d.id for d in s.sharding.device_set) if s.sharding else None)
              for s in jax.tree_util.tree_leaves(specs)]
    parts = [name, repr(shapes), jax.__version__,
             jaxlib.__version__, os.environ.get("XLA_FLAGS", ""),
             str(jax.config.jax_enable_x64), machine(), source_digest()]
    return f"{name}-{hashlib.sha256(chr(0).join(parts).encode()).hexdigest()[:32]}"


def cache_path(name: str, specs) -> Path | None:
    """Where the compiled program `name` at argument `specs` lives (None: no cache)."""
    cache_dir_ = cache_dir()
    if not cache_dir_:
        return None
    return Path(cache_dir_) / SUBDIR / f"{_key(name, specs)}.xla"


_HITS = threading.local()      # JAX persistent-cache hits seen by this thread's compilation


@functools.lru_cache(maxsize=None)
def _listening() -> None:
    """One process-wide listener for JAX's cache-hit event, registered once."""
    from jax import monitoring

    def listen(event, **kw):
        if event == "/jax/compilation_cache/cache_hits" and getattr(_HITS, "on", False):
            _HITS.count += 1

    monitoring.register_event_listener(listen)


def compile_for(fn, specs):
    """Jitted `fn` compiled for `specs` (ShapeDtypeStructs with their shardings: the devices it
    runs on): (compiled, whether JAX's persistent cache served it instead of compiling)."""
    _listening()
    _HITS.on, _HITS.count = True, 0
    try:
        compiled = fn.lower(*specs).compile()
    finally:
        _HITS.on = False
    return compiled, _HITS.count > 0


def _devices(specs) -> list:
    """The devices a program for `specs` runs on, in its order (a mesh's, or the one device)."""
    sharding = jax.tree_util.tree_leaves(specs)[0].sharding
    if isinstance(sharding, jax.sharding.NamedSharding):
        return list(sharding.mesh.devices.flat)
    return sorted(sharding.device_set, key=lambda d: d.id)


def dumps(compiled, devices) -> bytes:
    """A freshly compiled program (never one JAX loaded from its cache) for `devices`,
    serialised."""
    from jax.experimental import serialize_executable as se

    return zlib.compress(pickle.dumps(([d.id for d in devices], *se.serialize(compiled))), 1)


@functools.lru_cache(maxsize=None)
def _lapack_ready() -> None:
    """Set up jaxlib's LAPACK kernels, as lowering a program with a LAPACK call does (e.g.
    `jnp.linalg.inv` in the initial-state program): a loaded program skips the lowering, and
    its LAPACK calls then crashed the process (segmentation fault)."""
    try:
        from jaxlib import lapack
        lapack._lapack.initialize()
    except (ImportError, AttributeError):   # pragma: no cover - another jaxlib layout
        pass


def load(blob: bytes):
    """The program of `dumps` loaded onto the devices it was compiled for: no compilation."""
    from jax.experimental import serialize_executable as se

    ids, payload, in_tree, out_tree = pickle.loads(zlib.decompress(blob))
    _lapack_ready()
    by_id = {d.id: d for d in jax.devices()}
    return se.deserialize_and_load(payload, in_tree, out_tree,
                                   execution_devices=[by_id[i] for i in ids])


def _read(path: Path | None) -> bytes | None:
    if path is None:
        return None
    try:
        return path.read_bytes()
    except OSError:
        return None


def _write(path: Path, blob: bytes) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        tmp.write_bytes(blob)
        os.replace(tmp, path)
    except OSError:     # read-only cache: run without storing
        pass


_MEMO: dict[str, bytes] = {}    # this process's serialised programs, by key


def _named(fn, name: str):
    """`fn` jitted as a program called `name` (an identifier made of it)."""
    def program(*args):
        return fn(*args)

    program.__name__ = program.__qualname__ = re.sub(r"\W", "_", name)
    return jax.jit(program)


def program(name: str, fn, specs):
    """`fn` compiled for `specs` (ShapeDtypeStructs with shardings: the devices it runs on).

    Compiled or loaded before (in this process, or stored: see the module docstring), it is
    loaded; otherwise compiled, kept for later calls and stored for later processes.

    The program is named after its key, so that JAX's persistent cache cannot serve an
    edited package an executable of the same HLO compiled before (such an executable cannot be
    copied, and the store would never be filled again).  Where JAX's cache serves it anyway
    (the store lost its entry), it is compiled once more under a fresh name, to be stored;
    with the store off (SUITCASE_JAX_NO_PROGRAM_CACHE=1), JAX's executable is used as it is.
    """
    key, path = _key(name, specs), cache_path(name, specs)
    blob = _MEMO.get(key)
    if blob is None:
        blob = _read(path)
    elif path is not None and not path.exists():    # compiled here while the cache was off
        _write(path, blob)
    if blob is not None:
        try:
            return load(blob)
        except Exception:   # damaged entry (or another version's format): compile again
            _MEMO.pop(key, None)
    compiled, from_jax_cache = compile_for(_named(fn, key), specs)
    if from_jax_cache and path is None:    # nothing to store: JAX's cache is all there is
        return compiled
    if from_jax_cache:
        compiled, from_jax_cache = compile_for(_named(fn, f"{key}-{os.urandom(4).hex()}"),
                                               specs)
    if from_jax_cache:      # pragma: no cover - not serialisable: not stored
        return compiled
    _MEMO[key] = blob = dumps(compiled, _devices(specs))
    if path is not None:
        _write(path, blob)
    return compiled


def on_default_device(specs):
    """`specs` placed on the default device (for `program`)."""
    sharding = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    return jax.tree_util.tree_map(
        lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding), specs)
