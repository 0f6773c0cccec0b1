"""The engine's compiled programs: traced once per process, exported for later processes.

Tracing the engine's chunk program takes seconds of Python; JAX's persistent compilation cache
(``jax_compilation_cache_dir``, which the CLI sets) keeps the compiled executable but needs the
traced program to find its key.  So each program is also kept as a `jax.export` artifact
(serialised StableHLO: data, a flatbuffer, never pickled or evaluated) under
``$cache_dir/suitcase_jax_exports``: a later process deserialises it, lowers it (no tracing of
the engine) and JAX's persistent cache serves the executable.

- Only when JAX's persistent cache is on; otherwise a process keeps its programs in memory
  (``SUITCASE_JAX_NO_PROGRAM_CACHE=1`` also turns the exports off, as benchmarks/warm_start.py
  does for its baseline).
- The key holds the program's name, its arguments' shapes and shardings, the JAX/jaxlib
  versions, the settings that applied (`runtime.settings`: XLA_FLAGS, x64), the platform and a
  digest of every source file of the package: an edited engine never runs a stale program.
  Nothing is stored when the backend started before `configure` ran (the flags that applied
  are then unknown).
- The folder is created 0700; an entry is used only if it is a regular file owned by this user
  and not writable by others.  An exported program is code in effect (it decides the numbers):
  the cache folder is trusted like the package itself (docs/engine.md).
- A damaged or unreadable entry is ignored and rewritten (written atomically, never half).
- Exported or traced, a program computes the same numbers: both are compiled from the
  exported module (tests/test_programs.py).
"""

from __future__ import annotations

import functools
import hashlib
import os
import stat
import threading
from pathlib import Path

import jax

from .runtime import UNKNOWN, settings

SUBDIR = "suitcase_jax_exports"


@functools.cache
def source_digest() -> str:
    """sha256 of every .py file of the package (paths and contents)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def cache_dir() -> str | None:
    """JAX's persistent cache directory, None when it is off (or
    SUITCASE_JAX_NO_PROGRAM_CACHE=1)."""
    if os.environ.get("SUITCASE_JAX_NO_PROGRAM_CACHE", "0") not in ("", "0"):
        return None
    return jax.config.jax_compilation_cache_dir or None


def _settings() -> dict:
    return settings()


def _key(name: str, specs) -> str:
    import jaxlib

    shapes = [
        (
            tuple(s.shape),
            str(s.dtype),
            repr(s.sharding),
            sorted(d.id for d in s.sharding.device_set) if s.sharding else None,
        )
        for s in jax.tree_util.tree_leaves(specs)
    ]
    applied = _settings()
    parts = [
        name,
        repr(shapes),
        jax.__version__,
        jaxlib.__version__,
        applied["xla_flags"],
        str(jax.config.jax_enable_x64),
        jax.default_backend(),
        source_digest(),
    ]
    return f"{name}-{hashlib.sha256(chr(0).join(parts).encode()).hexdigest()[:32]}"


def _storable() -> bool:
    """Stored programs only where the settings that applied are known."""
    return _settings()["xla_flags"] != UNKNOWN


def cache_path(name: str, specs) -> Path | None:
    """Where the exported program `name` at argument `specs` lives (None: not stored)."""
    where = cache_dir()
    if not where or not _storable():
        return None
    return Path(where) / SUBDIR / f"{_key(name, specs)}.jaxexport"


def _trusted(path: Path) -> bool:
    """A regular file of this user's, writable by no one else."""
    try:
        st = path.lstat()
    except OSError:
        return False
    return (
        stat.S_ISREG(st.st_mode)
        and st.st_uid == os.getuid()
        and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
    )


def _read(path: Path | None) -> bytes | None:
    if path is None or not _trusted(path):
        return None
    try:
        return path.read_bytes()
    except OSError:
        return None


def _write(path: Path, blob: bytes) -> None:
    try:
        path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as fh:
            fh.write(blob)
        os.replace(tmp, path)
    except OSError:  # read-only cache: run without storing
        pass


def export(fn, in_tree, leaves):
    """`fn` traced and exported for the argument leaves `leaves` (of structure `in_tree`): the
    export takes the leaves, so that no pytree type needs registering for serialisation."""

    def flat(*args):
        return fn(*jax.tree_util.tree_unflatten(in_tree, args))

    return jax.export.export(jax.jit(flat))(*leaves)


def _compile(exported, specs):
    """The exported program compiled for `specs` (JAX's persistent cache may serve it)."""
    return jax.jit(exported.call).lower(*specs).compile()


_MEMO: dict[str, object] = {}  # this process's compiled programs, by key
_LOCK = threading.Lock()


def program(name: str, fn, specs):
    """`fn` compiled for `specs` (ShapeDtypeStructs with shardings: the devices it runs on).

    Compiled before in this process: that program.  Exported by an earlier process (see the
    module docstring): deserialised and compiled, no tracing.  Otherwise traced, exported,
    stored, and compiled from the export (so that a later process finds the same entry in
    JAX's persistent cache)."""
    key = _key(name, specs)
    with _LOCK:
        if key in _MEMO:
            return _MEMO[key]
    path = cache_path(name, specs)
    blob = _read(path)
    exported = None
    if blob is not None:
        try:
            exported = jax.export.deserialize(bytearray(blob))
        except Exception:  # noqa: BLE001 - a damaged entry (or another version's format): export again
            exported = None
    leaves, in_tree = jax.tree_util.tree_flatten(specs)
    if exported is None:
        exported = export(fn, in_tree, leaves)
        if path is not None:
            _write(path, exported.serialize())
    prog = Program(key, _compile(exported, leaves))
    with _LOCK:
        _MEMO.setdefault(key, prog)
        return _MEMO[key]


class Program:
    """A compiled engine program: called with the arguments of `fn` (any pytrees)."""

    def __init__(self, key: str, compiled):
        self.key, self.compiled = key, compiled

    def __call__(self, *args):
        return self.compiled(*jax.tree_util.tree_leaves(args))

    def as_text(self) -> str:
        """The optimised HLO of the compiled program."""
        return self.compiled.as_text()


def on_default_device(specs):
    """`specs` placed on the default device (for `program`)."""
    sharding = jax.sharding.make_single_device_sharding(jax.devices()[0])
    return jax.tree_util.tree_map(
        lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding), specs
    )
