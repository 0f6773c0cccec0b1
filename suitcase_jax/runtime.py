"""The JAX settings the engine needs, applied by the process owner: `configure`.

Importing suitcase_jax changes nothing in the process: not ``jax_enable_x64``, not
``os.environ["XLA_FLAGS"]``, not the number of CPU devices, and it starts no backend.  The
script, notebook, CLI or Dask worker that owns the process calls `configure` first::

    import suitcase_jax as sj
    sj.configure()          # float64, one CPU device per core, the engine's XLA flags

`configure` returns what it applied; `settings` tells later what is in effect (the results
files record it).  The library's entry points (`simulate`, `run_batch`, sweeps, basins) need
float64 and say so in one error naming `configure()` when it is off (`require_x64`).

The XLA flags come from one table by jaxlib version (`integrate/xla_cpu.py`, each entry with
its measurement); a flag is written only for the XLA versions it was measured on, and only
while the CPU backend has not started (XLA reads XLA_FLAGS once, when a backend starts:
flags written later would never apply, and are then neither written nor recorded).
"""

from __future__ import annotations

import os
import threading
from typing import Any

from .errors import InputError
from .integrate import xla_cpu

_LOCK = threading.Lock()
# what `configure` did in this process: the flags it wrote (and that applied: written before
# the backend started), the device count it set; None until it runs
_APPLIED: dict[str, Any] | None = None


class ConfigError(InputError):
    """The process's JAX is not configured the way the engine needs (see `configure`)."""


def backend_started() -> bool:
    """Whether JAX has started a backend in this process (then XLA_FLAGS and the CPU device
    count can no longer change)."""
    try:
        from jax._src import xla_bridge

        return bool(xla_bridge.backends_are_initialized())
    except (ImportError, AttributeError):  # pragma: no cover - another JAX layout
        import jax

        return bool(getattr(jax._src.xla_bridge, "_backends", {}))


def cpu_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _user_chose_devices(environ) -> bool:
    import jax

    return (
        "JAX_NUM_CPU_DEVICES" in environ
        or xla_cpu.device_count_flag_set(environ)
        or jax.config.jax_num_cpu_devices != -1
    )


def configure(
    *, x64: bool = True, cpu_devices: int | str | None = "cores", xla: str = "engine", environ=None
) -> dict[str, Any]:
    """Apply the engine's JAX settings to this process and return what was applied.

    x64: switch on ``jax_enable_x64`` (the physics is float64; the library refuses to run
        without it).
    cpu_devices: ``"cores"`` makes one XLA CPU device per core (a batch's lanes are split over
        them; XLA:CPU runs the engine's small loops on one thread per device), an int that
        many, None leaves JAX's default.  Left alone where the user chose
        (``JAX_NUM_CPU_DEVICES``, XLA's host device count flag, ``jax_num_cpu_devices``) or
        the backend already started.
    xla: ``"engine"`` writes the engine's XLA flags for the running jaxlib and platform
        (`integrate/xla_cpu.py`; none on a GPU/TPU platform, none for an XLA they were not
        measured on; a flag the user already set is kept as the user set it); ``"none"``
        writes none.  Flags are written only while no backend has started.

    Call it before any JAX computation: afterwards the device count and the flags can no
    longer change (they are then reported as not applied, never as applied).
    """
    global _APPLIED
    import jax
    import jaxlib

    if xla not in ("engine", "none"):
        raise ConfigError(f"configure(xla={xla!r}): expected 'engine' or 'none'")
    if not (
        cpu_devices is None
        or cpu_devices == "cores"
        or (isinstance(cpu_devices, int) and not isinstance(cpu_devices, bool) and cpu_devices >= 1)
    ):
        raise ConfigError(
            f"configure(cpu_devices={cpu_devices!r}): expected 'cores', a positive int or None"
        )
    environ = os.environ if environ is None else environ
    with _LOCK:
        started = backend_started()
        if x64:
            jax.config.update("jax_enable_x64", True)
        devices = None
        if cpu_devices is not None and not started and not _user_chose_devices(environ):
            devices = cpu_cores() if cpu_devices == "cores" else int(cpu_devices)
            jax.config.update("jax_num_cpu_devices", devices)
        written: tuple[str, ...] = ()
        platform = xla_cpu.planned_platform(jax)
        if xla == "engine" and not started:
            written = xla_cpu.write_flags(environ, jaxlib.__version__, platform)
        prev = _APPLIED or {}
        _APPLIED = {
            "jax_enable_x64": bool(jax.config.jax_enable_x64),
            "cpu_devices": devices if devices is not None else prev.get("cpu_devices"),
            "engine_xla_flags": written if not started else prev.get("engine_xla_flags", ()),
            # XLA reads XLA_FLAGS when its backend starts: known only if that is still to come
            "xla_flags": (
                environ.get("XLA_FLAGS", "") if not started else prev.get("xla_flags", UNKNOWN)
            ),
            "backend_was_started": started,
            "platform": platform,
        }
        return dict(_APPLIED)


UNKNOWN = "unknown: the backend started before suitcase_jax.configure() ran"


def settings() -> dict[str, str | bool]:
    """What is in effect in this process, for results files and program keys: float64, the
    XLA flags the engine wrote (``engine_xla_flags``: exactly those written before the backend
    started) and the whole XLA_FLAGS the backend started with (``xla_flags``; `UNKNOWN` when
    the backend started before `configure` ran: the environment may say what never applied),
    and whether `configure` ran."""
    import jax

    applied = _APPLIED or {}
    return {
        "configured": _APPLIED is not None,
        "jax_enable_x64": bool(jax.config.jax_enable_x64),
        "engine_xla_flags": " ".join(applied.get("engine_xla_flags", ())),
        "xla_flags": str(applied.get("xla_flags", UNKNOWN)),
    }


def require_x64(what: str) -> None:
    """Raise one clear error when float64 is off (the physics needs it)."""
    import jax

    if not jax.config.jax_enable_x64:
        raise ConfigError(
            f"{what} needs float64, which is off in this process: call "
            "suitcase_jax.configure() first (or set jax.config.update('jax_enable_x64', True) "
            "yourself before any JAX computation)"
        )
