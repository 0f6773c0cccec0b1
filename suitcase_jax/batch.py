"""The vectorised engine: many trajectories of the same jitted step, finished lanes dropped.

`run_batch` integrates n trajectories (any Params field may vary per trajectory) in lanes of a
fixed batch: each call of the compiled chunk advances `batch_size` lanes by `chunk_steps` steps
(a `lax.scan` of the hybrid step, vmapped); between chunks the lanes whose outcome is decided
are dropped and replaced by waiting trajectories, so the cost follows the trajectories' real
lengths and a batch never waits for its slowest lane longer than one chunk.  Memory is bounded
by n (the caller's tile) — the per-lane carry is a few dozen numbers.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .integrate.initial import check_initial, initial_carry, resolve_angle
from .integrate.stepper import initial_record, run_chunk
from .model.derived import derive
from .model.params import FIELD_NAMES, Params, ParamError
from .outcomes import RUNNING, state_code

RESULT_KEYS = ("outcome", "overturn_side", "t_outcome", "impacts_L", "impacts_R", "liftoffs",
               "captures", "energy_jumps", "max_roll", "max_heading", "time_in_state",
               "final_state")
# Lanes are computed in batches of at least MIN_BATCH: XLA:CPU vectorises the lane axis, and a
# lane computed on the SIMD path can differ in the last bits from one on the scalar path (and a
# rocking trajectory amplifies that).  With every batch a multiple of 8, a point gives the same
# numbers in any lane of a batch of the same shape whatever the other lanes hold, and `simulate`
# (which pads its one lane to MIN_BATCH copies) equals a sweep run with batch_size = 8.  Other
# batch shapes compile differently and agree only to rounding (docs/model.md, choice 9).
MIN_BATCH = 8
SHRINK = 4


def lane_params(params: Params, n: int) -> Params:
    """Params with every leaf broadcast to shape (n,) (flight as bool, the rest float64)."""
    leaves = {}
    for name in FIELD_NAMES:
        a = np.asarray(getattr(params, name))
        if a.ndim > 1 or (a.ndim == 1 and a.size not in (1, n)):
            raise ParamError(f"parameter {name} has shape {a.shape}; expected a scalar or ({n},)")
        dtype = bool if name == "flight" else np.float64
        leaves[name] = jnp.asarray(np.broadcast_to(a.reshape(-1) if a.ndim else a, (n,)),
                                   dtype=dtype)
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(Params()),
                                        [leaves[k] for k in FIELD_NAMES])


@functools.lru_cache(maxsize=None)
def _derive_fn():
    return jax.jit(jax.vmap(derive))


@functools.lru_cache(maxsize=None)
def _init_fn(mode: int, angle_given: str = "psi0"):
    return jax.jit(jax.vmap(lambda p, d, b, o, s: initial_carry(p, d, mode, b, o, s,
                                                                angle_given)))


@functools.lru_cache(maxsize=None)
def record_fn():
    """The compiled, vmapped record of a carry as it stands (histories' first sample)."""
    return jax.jit(jax.vmap(initial_record))


@functools.lru_cache(maxsize=None)
def chunk_fn(n_steps: int, record: bool):
    """The compiled, vmapped chunk: (params, derived, carry) -> carry [, records]."""
    def f(p, d, c):
        c2, rec = run_chunk(p, d, c, n_steps, record)
        return (c2, rec) if record else c2

    return jax.jit(jax.vmap(f))


def prepare(params: Params, mode: str, beta0, omega0, psi0=None, *, chi0=None):
    """Validate and build the lane-batched inputs: (params, derived, initial carry, n).

    psi0 is the paper's L/R coordinate, chi0 the heading: give one of them (psi0 = 0 if
    neither).  The arrays have n_pad >= n lanes (a multiple of MIN_BATCH); lanes n.. repeat the
    last point.
    """
    code = state_code(mode)
    if code not in (1, 2, 0):
        raise ParamError(f"invalid start state {mode!r}: use L, R or B")
    given, angle0 = resolve_angle(psi0, chi0)
    b, o, s = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, dtype=np.float64))
                                    for a in (beta0, omega0, angle0)))
    n = b.size
    # pad to a multiple of MIN_BATCH lanes (repeating the last point) so that even the derived
    # quantities and initial states are computed on the SIMD path (see MIN_BATCH)
    n_pad = -(-n // MIN_BATCH) * MIN_BATCH
    pad = lambda a: np.concatenate([a, np.repeat(a[-1:], n_pad - n, axis=0)])  # noqa: E731
    b, o, s = pad(b), pad(o), pad(s)
    p = jax.tree_util.tree_map(lambda a: jnp.asarray(pad(np.asarray(a))), lane_params(params, n))
    der = _derive_fn()(p)
    check_initial(p, der, code, b, o, s, given)
    carry = _init_fn(code, given)(p, der, jnp.asarray(b), jnp.asarray(o), jnp.asarray(s))
    return p, der, carry, n


def results_from_carry(c) -> dict[str, np.ndarray]:
    d = c.d
    tis = np.asarray(c.time_in_state)
    return {
        "outcome": np.asarray(d.status).astype(np.int8),
        "overturn_side": np.asarray(d.side).astype(np.int8),
        "t_outcome": np.asarray(d.t_out, dtype=np.float64),
        "impacts_L": np.asarray(d.impacts[..., 0]).astype(np.int32),
        "impacts_R": np.asarray(d.impacts[..., 1]).astype(np.int32),
        "liftoffs": np.asarray(d.liftoffs).astype(np.int32),
        "captures": np.asarray(d.captures).astype(np.int32),
        "energy_jumps": np.asarray(d.energy_jumps, dtype=np.float64),
        "max_roll": np.asarray(c.max_roll, dtype=np.float64),
        "max_heading": np.asarray(c.max_heading, dtype=np.float64),
        "time_in_state": tis,
        "final_state": np.asarray(d.mode).astype(np.int8),
    }


def _next_pow2(k: int) -> int:
    return 1 << max(0, (k - 1).bit_length())


def run_batch(params: Params, beta0, omega0, psi0=None, mode="L", *, chi0=None, batch_size=1024,
              chunk_steps=256, progress=None) -> dict[str, np.ndarray]:
    """Integrate every (params[i], beta0[i], omega0[i], psi0[i] or chi0[i]) to its outcome.

    psi0: the paper's L/R coordinate (MODEL.md §4 v4); chi0: the heading instead; not both.

    Returns numpy arrays keyed by `RESULT_KEYS` (see the sweep file schema for meanings).
    """
    if int(batch_size) < 1 or int(chunk_steps) < 1:
        raise ParamError(f"batch_size={batch_size} and chunk_steps={chunk_steps} must be >= 1")
    p, der, carry, n = prepare(params, mode, beta0, omega0, psi0, chi0=chi0)
    step_fn = chunk_fn(int(chunk_steps), False)
    active = np.arange(n)   # the padding lanes are never run
    B = max(MIN_BATCH, min(_next_pow2(int(batch_size)), _next_pow2(n)))
    take = jax.jit(lambda tree, idx: jax.tree_util.tree_map(lambda a: a[idx], tree))
    put = jax.jit(lambda tree, idx, sub: jax.tree_util.tree_map(
        lambda a, s: a.at[idx].set(s), tree, sub))
    status = np.array(carry.d.status)
    while active.size:
        while B > MIN_BATCH and active.size <= B // SHRINK:
            B //= SHRINK   # few distinct batch shapes: each one is a compilation
        sel = active[:B]
        if sel.size < B:
            sel = np.concatenate([sel, np.full(B - sel.size, sel[0])])
        idx = jnp.asarray(sel)
        sub = step_fn(take(p, idx), take(der, idx), take(carry, idx))
        carry = put(carry, idx, sub)
        st = np.asarray(sub.d.status)
        status[sel] = st
        keep = status[active] == RUNNING
        if progress is not None and (~keep).any():
            progress(int((~keep).sum()))
        active = active[keep]
    return {k: a[:n] for k, a in results_from_carry(carry).items()}
