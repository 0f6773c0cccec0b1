"""Compiled programs kept on disk beside XLA's persistent compilation cache (warm starts), and
one compilation shared by every device.

XLA's persistent cache keeps compiled executables, but JAX must trace and lower a program to
find its cache key (several seconds of Python for the engine's chunk program), and its key holds
the device: with one CPU device per core, each device compiled the chunk program again (~20 s
each, cold).  This module compiles a program once, on the first device, and keeps the
executable itself, serialised, under ``$cache_dir/suitcase_jax_programs``; every other device,
and every later process, loads that (`load`, ~1–2 s, no tracing; the devices side by side).

- Only when JAX's persistent cache is on (`jax_compilation_cache_dir`, which the CLI sets);
  otherwise the devices still share one compilation, in memory.
- The key holds the program's name and argument shapes, the JAX/jaxlib versions, XLA_FLAGS,
  the x64 setting, the CPU (model and flags: the machine code is the host's) and a digest of
  every source file of the package, so an edited engine never runs a stale program.
- A damaged or unreadable entry is ignored and rewritten (written atomically, never half).
- XLA:CPU cannot serialise an executable that JAX itself loaded from its persistent cache (the
  copy fails at run time: "Function ... not found"), so a compilation that JAX's cache served
  is never copied or stored: each device then compiles (or loads from JAX's cache) its own.
- Loaded or compiled, a program computes the same numbers (tests/test_program_cache.py).
"""
from __future__ import annotations

import functools
import hashlib
import io
import os
import pickle
import platform
import threading
import zlib
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import numpy as np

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

    parts = [name, repr([(tuple(s.shape), str(s.dtype)) for s in specs]), jax.__version__,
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


def compile_for(fn, specs, device):
    """Jitted `fn` compiled for `specs` on `device`: (compiled, whether JAX's persistent cache
    served it instead of compiling)."""
    _listening()
    sharding = jax.sharding.SingleDeviceSharding(device)
    on_device = [jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding) for s in specs]
    _HITS.on, _HITS.count = True, 0
    try:
        compiled = fn.lower(*on_device).compile()
    finally:
        _HITS.on = False
    return compiled, _HITS.count > 0


def dumps(compiled, device) -> bytes:
    """A freshly compiled program (never one JAX loaded from its cache), serialised."""
    from jax.experimental import serialize_executable as se

    payload, in_tree, out_tree = se.serialize(compiled)
    return zlib.compress(pickle.dumps((device.id, payload, in_tree, out_tree)), 1)


def load(blob: bytes, device):
    """The program of `dumps` loaded onto `device` (any device of the same kind): no compilation.

    jax.experimental.serialize_executable's round trip, with the source device's id mapped to
    `device` (its public loader only maps devices to themselves)."""
    from jax.experimental import serialize_executable as se

    from jax._src.lib import xla_client as xc

    src_id, payload, in_tree, out_tree = pickle.loads(zlib.decompress(blob))
    options = xc.CompileOptions()
    options.device_assignment = xc.DeviceAssignment.create(np.array([[device.id]]))

    class Loader(se._JaxPjrtUnpickler):
        def persistent_load(self, pid):
            if pid[0] == "exec":
                return self.backend.deserialize_executable(pid[1], self.execution_devices,
                                                           options)
            return super().persistent_load(pid)

    loader = Loader(io.BytesIO(payload), device.client, [device])
    loader.devices_by_id = {src_id: device, device.id: device}
    unloaded, args_info_flat, no_kwargs = loader.load()
    return jax.stages.Compiled(unloaded.load(), [], in_tree.unflatten(args_info_flat), out_tree,
                               no_kwargs=no_kwargs)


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


def programs_on(name: str, fn, specs, devices) -> list:
    """Jitted `fn` at `specs` on each of `devices` (a list of compiled programs, in order).

    Compiled or loaded before (in this process, or stored: see the module docstring): every
    device loads it, side by side (C++ work that releases the GIL).  Otherwise the first device
    compiles, the others load a copy of its executable, and it is kept for later calls and
    stored for later processes.
    """
    key, path = _key(name, specs), cache_path(name, specs)
    blob = _MEMO.get(key)
    if blob is None:
        blob = _read(path)
    elif path is not None and not path.exists():    # compiled here while the cache was off
        _write(path, blob)
    if blob is not None:
        try:
            if len(devices) == 1:
                return [load(blob, devices[0])]
            with ThreadPoolExecutor(len(devices)) as pool:
                return list(pool.map(lambda device: load(blob, device), devices))
        except Exception:   # damaged entry (or another version's format): compile again
            _MEMO.pop(key, None)
    first, from_jax_cache = compile_for(fn, specs, devices[0])
    if from_jax_cache:      # not serialisable (see the module docstring): no copies
        return [first] + [compile_for(fn, specs, device)[0] for device in devices[1:]]
    _MEMO[key] = blob = dumps(first, devices[0])
    if path is not None:
        _write(path, blob)
    return [first] + [load(blob, device) for device in devices[1:]]
