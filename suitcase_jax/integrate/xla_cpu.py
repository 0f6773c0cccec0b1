"""Every XLA:CPU-specific setting and trick of the engine, in one place, each with its measurement.

The physics (model/) and the integrator's logic know nothing of the compiler.  What the engine
does only because of how XLA:CPU compiles it lives here, is applied only on the CPU platform
and, for the process-wide XLA flags, only for the jaxlib versions it was measured on
(`FLAGS`).  Each entry names the test that pins it.  Check every entry again on each JAX
release: what 0.10 needed, 0.12 does not (docs/engine.md, "The compiler seam").

Process-wide flags (XLA_FLAGS, read once when the backend starts) are written by
`suitcase_jax.configure()` through `write_flags`, never at import.  Trace-time tricks
(`keep`, `SMALL_BYTES`, `not_hoisted`) are asked for by the integrator through the functions
below, which do nothing on another platform (`target_platform`).
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import MutableMapping
from dataclasses import dataclass

import jax
import jax.numpy as jnp


def _version(text: str) -> tuple[int, ...]:
    out = []
    for part in text.split(".")[:3]:
        digits = "".join(ch for ch in part if ch.isdigit())
        out.append(int(digits or 0))
    return tuple(out)


@dataclass(frozen=True)
class Flag:
    """One XLA flag the engine writes, for jaxlib versions in [since, until)."""

    flag: str  # as written in XLA_FLAGS
    since: str  # first jaxlib version it was measured on (inclusive)
    until: str  # first jaxlib version it is not written for (exclusive)
    why: str  # what it does for the engine
    measured: str  # the measurement behind it
    pinned_by: str  # the test that checks it
    arch: str | None = None  # the only processor architecture it is for (None: any)

    @property
    def name(self) -> str:
        return self.flag.split("=")[0]

    def applies(self, jaxlib_version: str, arch: str | None = None) -> bool:
        arch = arch or _machine()
        return _version(self.since) <= _version(jaxlib_version) < _version(self.until) and (
            self.arch is None or self.arch == arch
        )


def _machine() -> str:
    import platform

    m = platform.machine().lower()
    return {"amd64": "x86_64"}.get(m, m)


# (every loop below this many bytes accessed is compiled as one function; jaxlib 0.10 only)
HOIST_BYTES = 10**15
BACKEND_OPTIONS = (
    f"xla_cpu_small_while_loop_byte_threshold={HOIST_BYTES}",
    "xla_cpu_disable_loop_unrolling",
)

FLAGS: tuple[Flag, ...] = (
    Flag(
        flag="--xla_cpu_use_fusion_emitters=false",
        since="0.10.0",
        until="0.11.0",
        why="XLA:CPU's newer fusion emitters (default since jaxlib 0.5) recompute a large "
        "fusion's shared terms once per use: the flight RHS ran 15x slower with them",
        measured="jaxlib 0.10.2, 64x64 Fig. 9 map warm: 1.17-1.31 s with the engine's flags, "
        "2.92-3.21 s without (issue 24); the flag does not exist in jaxlib 0.12 "
        "(XLA aborts: 'Unknown flag in XLA_FLAGS')",
        pinned_by="tests/test_runtime.py::test_table_flags_are_known_to_the_running_xla",
    ),
    Flag(
        flag="--xla_cpu_max_isa=AVX",
        since="0.10.0",
        until="0.13.0",
        arch="x86_64",
        why="no FMA contraction: a lane's last bits do not depend on how the program around "
        "it was fused, so `simulate` equals a sweep lane, and a run on N devices a run "
        "on one, bit for bit (a correctness flag: it costs speed)",
        measured="jaxlib 0.10.2: ~15 % of engine throughput (docs/model.md choice 9). "
        "jaxlib 0.12.1 without it: t_outcome of a 40-lane batch differs between 1 "
        "and 2 devices in 27 lanes by up to 4.3e-5 s, `simulate` from the batch by "
        "up to 8.3e-8 in a state after 2 s; with it, 64 x 64 map warm CPU time "
        "2.12-2.13 s against 1.79-1.84 s (docs/performance-log.md, item 30)",
        pinned_by="tests/test_engine.py (bit identity across devices and with simulate)",
    ),
    Flag(
        flag="--xla_backend_extra_options=" + ",".join(BACKEND_OPTIONS),
        since="0.10.0",
        until="0.11.0",
        why="every loop of a step compiled as one function (no per-kernel cost inside it); "
        "LLVM's loop unrolling off (shorter compilation)",
        measured="jaxlib 0.10.2: 64x64 map 2.2x faster on 2 devices, simulate 2.3-2.9x "
        "(docs/performance-log.md items 21, 28)",
        pinned_by="tests/test_hoisting.py",
    ),
)


def engine_flags(jaxlib_version: str, platform: str = "cpu") -> tuple[Flag, ...]:
    """The table's flags for this jaxlib on this platform (none but on the CPU)."""
    if platform != "cpu":
        return ()
    return tuple(f for f in FLAGS if f.applies(jaxlib_version))


def write_flags(
    environ: MutableMapping[str, str], jaxlib_version: str, platform: str = "cpu"
) -> tuple[str, ...]:
    """Add the engine's flags to environ["XLA_FLAGS"] (a flag whose name the user already set
    is left as the user set it); returns the engine's flags now in XLA_FLAGS: those written,
    and those already there exactly as the table has them (e.g. inherited from a parent
    process that configured itself)."""
    have = environ.get("XLA_FLAGS", "")
    tokens = have.split()
    names = {tok.split("=")[0] for tok in tokens}
    table = engine_flags(jaxlib_version, platform)
    new = tuple(f.flag for f in table if f.name not in names)
    if new:
        environ["XLA_FLAGS"] = " ".join([have, *new]).strip()
    return tuple(f.flag for f in table if f.flag in tokens or f.flag in new)


def device_count_flag_set(environ) -> bool:
    """Whether XLA_FLAGS sets the host platform's device count (the user's choice)."""
    return "xla_force_host_platform_device_count" in environ.get("XLA_FLAGS", "")


def planned_platform(jax_module=jax) -> str:
    """The platform the process's default backend will be, without starting it: the first of
    ``jax_platforms`` when set, else "cpu" unless a GPU/TPU plugin is installed."""
    import importlib.util

    chosen = (jax_module.config.jax_platforms or "").split(",")[0].strip().lower()
    if chosen:
        return "cuda" if chosen == "gpu" else chosen
    for plugin, platform in (
        ("jax_cuda13_plugin", "cuda"),
        ("jax_cuda12_plugin", "cuda"),
        ("jax_rocm60_plugin", "rocm"),
        ("libtpu", "tpu"),
    ):
        try:
            if importlib.util.find_spec(plugin) is not None:
                return platform
        except (ImportError, ValueError):  # pragma: no cover
            continue
    return "cpu"


# ------------------------------------------------------------------ trace-time tricks
_TARGET: contextvars.ContextVar[str | None] = contextvars.ContextVar("target", default=None)


def target_platform() -> str:
    """The platform the program being traced is for: `for_platform`'s, else the default
    backend's."""
    return _TARGET.get() or jax.default_backend()


@contextlib.contextmanager
def for_platform(platform: str):
    """Trace programs for `platform` (e.g. to export them for a GPU on a CPU machine)."""
    token = _TARGET.set(platform)
    try:
        yield
    finally:
        _TARGET.reset(token)


def on_cpu() -> bool:
    return target_platform() == "cpu"


# XLA:CPU runs a program's kernels one after another while no buffer exceeds this many bytes,
# else through its dataflow executor with a fixed ~0.5 us per kernel (docs/performance-log.md
# item 20): the complete step's operands are cut into pieces of at most this size
# (lanes.const_pieces).  Pinned by tests/test_small_buffers.py.
SMALL_BYTES = 512


def small_bytes() -> int | None:
    """The largest operand the complete step should have on this platform (None: no limit)."""
    return SMALL_BYTES if on_cpu() else None


def keep(one, values):
    """`values` (nested tuples of arrays) divided by `one` (= 1.0, exactly, as data).

    XLA:CPU has no multi-output fusion: a value that several outputs use is computed again
    inside each output's fused loop (the flight RHS's three angular accelerations each
    recomputed the pose's trigonometry, both wheels' forces and the inertia, ~400 operations
    apiece).  It does not duplicate an expensive operation such as a division by a per-lane
    array, so the quotient is computed once, stored, and read by every user.  x / 1.0 == x
    (subnormals are flushed, as by every XLA:CPU operation), so the numbers do not change.
    `one` must be data XLA cannot see is 1 (`share_for`).
    """

    def div(v):
        return tuple(div(a) for a in v) if isinstance(v, tuple) else v / one

    return div(values)


@jax.tree_util.register_pytree_node_class
class Store:
    """The model's `share` hook (`model/vec.py: shared`) on XLA:CPU: the values several outputs
    of a RHS use are computed once and stored (`keep`).  A pytree (its leaf: `one`), so that it
    passes through the model's jitted functions."""

    def __init__(self, one):
        self.one = one

    def __call__(self, values):
        return keep(self.one, values)

    def tree_flatten(self):
        return (self.one,), None

    @classmethod
    def tree_unflatten(cls, aux, children):
        return cls(*children)


# where storing the shared values was measured to pay (64 x 64 Fig. 9 map, t_end 10, CPU
# seconds of a warm run on the loaded 2-core box; docs/performance-log.md item 30):
# jaxlib 0.10.2 2.32-2.37 with, 5.91-5.99 without; jaxlib 0.12.1 1.84-1.86 with, 4.47-4.60
# without.  Pinned by tests/test_xla_cpu.py.
STORE_SHARED = ("0.10.0", "0.13.0")


def share_for(p):
    """The `share` hook for a vmapped block of lanes with parameters `p` (None: no hook).

    `one` = (dt == dt) as float64: exactly 1.0 for the (validated, finite) step, per-lane data
    that XLA cannot fold.  A lane computed alone gets None (scalar code pays a kernel launch
    per stored value: `simulate` was 10-20 % slower with the stores)."""
    import jaxlib

    lo, hi = STORE_SHARED
    if not on_cpu() or not (_version(lo) <= _version(jaxlib.__version__) < _version(hi)):
        return None
    return Store((p.dt == p.dt).astype(jnp.float64))


def not_hoisted(i, n):
    """i + 1 for a loop counter i < n; on the CPU through a sort (min(i + 1, n)).

    XLA:CPU compiles a while loop whole into one function when its bytes accessed are below
    ``xla_cpu_small_while_loop_byte_threshold`` (raised by `FLAGS` on jaxlib 0.10), except a
    loop that holds a sort.  The rounds of a chunk must stay in pieces: their inner loops each
    become one function, but the whole chunk as one took ~75 s to compile, against ~25 s
    (docs/performance-log.md item 21; tests/test_hoisting.py)."""
    if not on_cpu():
        return jnp.minimum(i + 1, n)
    return jax.lax.sort(jnp.stack([i + 1, n]))[0]
