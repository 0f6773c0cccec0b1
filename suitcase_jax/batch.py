"""The vectorised engine: many trajectories in the lanes of one fixed-shape batch.

`run_batch` integrates n trajectories (any Params field may vary per trajectory) in a batch of
`batch_size` lanes, whatever n: one compiled chunk program (a `lax.scan` of
`schedule.batch_step`) and one initial-state program per start state, so a sweep compiles the
same few programs for every tile.  Inside a step each lane costs only what it needs (its own
state's RHS; the complete hybrid step only where something happens; nothing once finished).
Between chunks the finished lanes are read out and replaced by waiting trajectories, so the
batch stays full.  Memory is bounded by n (the caller's tile): a lane is one row of ~50
numbers plus its ~70 constants.
"""
from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .integrate.initial import free_wheel_state, initial_carry, resolve_angle, start_error
from .integrate.lanes import Lane, lane_columns, pack, unpack_const, unpack_lane
from .integrate.schedule import run_steps
from .integrate.stepper import lane_cache
from .model.derived import derive
from .model.params import FIELD_NAMES, Params, ParamError
from .outcomes import RUNNING, UNDECIDED, state_code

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
BLOCK = 128        # lanes per block of a motion-state class (schedule.py)
TAIL_BLOCK = 8     # lanes per block of what is left over after the full blocks
SLOW_BLOCK = 8     # lanes per block of the complete step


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
def init_program(mode: int, angle_given: str = "psi0"):
    """(params, beta0, omega0, angle0) of a batch -> (constant rows, lane rows, free-wheel z).

    angle0 is psi0 (the L/R coordinate) or chi0 (the heading), as `angle_given` says.
    """
    def one(p, b, o, s):
        der = derive(p)
        c = initial_carry(p, der, mode, b, o, s, angle_given)
        z, _ = free_wheel_state(p, der, mode, b, o, s, angle_given)
        return pack((p, der)), pack(Lane(c, *lane_cache(p, der, c))), z

    return jax.jit(jax.vmap(one))


@functools.lru_cache(maxsize=None)
def _chunk_program(block: int, slow_block: int, tail, record_steps):
    if record_steps is None:
        return jax.jit(functools.partial(run_steps, block=block, slow_block=slow_block,
                                         tail=tail))
    return jax.jit(functools.partial(run_steps, n_steps=record_steps, block=block,
                                     slow_block=slow_block, record=True, tail=tail))


def chunk_program(n_steps: int, block: int, slow_block: int, record: bool = False,
                  tail: int | None = TAIL_BLOCK):
    """The compiled chunk: (constant rows, lane rows) -> (lane rows, counts) after `n_steps`.

    With `record`, it also returns lane 0's row after every step (`simulate`'s histories).
    The chunk length is a run-time argument of the non-recording program: one compilation per
    batch shape whatever `chunk_steps`.
    """
    if record:
        return _chunk_program(block, slow_block, tail, int(n_steps))
    fn = _chunk_program(block, slow_block, tail, None)
    steps = jnp.asarray(int(n_steps), dtype=jnp.int32)
    return lambda consts, rows: fn(consts, rows, steps)


@functools.lru_cache(maxsize=None)
def _set_state_fn():
    def f(crow, row, x, mode):
        p, der = unpack_const(crow)
        c = unpack_lane(row).c
        c = c._replace(x=x, d=c.d._replace(mode=mode.astype(c.d.mode.dtype)))
        return pack(Lane(c, *lane_cache(p, der, c)))

    return jax.jit(f)


def set_state(crow: np.ndarray, row: np.ndarray, x, mode: int) -> np.ndarray:
    """A lane row moved to coordinates `x` (6,) in motion state `mode` (cache recomputed).

    For tests and studies that start from a state no initial condition reaches (e.g. flight).
    """
    return np.asarray(_set_state_fn()(jnp.asarray(crow), jnp.asarray(row),
                                      jnp.asarray(x, dtype=jnp.float64), jnp.asarray(mode)))


def batch_lanes(batch_size) -> int:
    """The batch shape used for `batch_size`: a multiple of MIN_BATCH (see there)."""
    if isinstance(batch_size, bool) or int(batch_size) != batch_size or int(batch_size) < 1:
        raise ParamError(f"invalid batch_size={batch_size!r}: must be a positive integer")
    return -(-int(batch_size) // MIN_BATCH) * MIN_BATCH


def _inputs(params: Params, mode: str, beta0, omega0, psi0, chi0):
    try:
        code = state_code(mode) if isinstance(mode, str) else -1
    except ValueError:
        code = -1
    if code not in (1, 2, 0):
        raise ParamError(f"invalid start state {mode!r}: use L, R or B")
    given, angle0 = resolve_angle(psi0, chi0)
    arrs = []
    for name, a in (("beta0", beta0), ("omega0", omega0), (given, angle0)):
        try:
            a = np.atleast_1d(np.asarray(a, dtype=np.float64))
        except (TypeError, ValueError):
            raise ParamError(f"invalid initial condition {name}={a!r}: must be a number "
                             "or an array of numbers") from None
        if a.ndim != 1:
            raise ParamError(f"initial condition {name} has shape {a.shape}; expected a "
                             "scalar or a 1-d array")
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.nonzero(bad)[0][0])
            raise ParamError(f"invalid initial condition {name}={a[i]} (index {i}): must be "
                             "finite")
        arrs.append(a)
    try:
        b, o, s = np.broadcast_arrays(*arrs)
    except ValueError:
        raise ParamError(f"initial conditions beta0, omega0, {given} have shapes "
                         f"{[a.shape for a in arrs]} that do not broadcast") from None
    return code, given, b, o, s


def prepare_rows(params: Params, mode: str, beta0, omega0, psi0=None, batch_size=1024, *,
                 chi0=None):
    """Validate every start and build its rows: (constant rows, lane rows) as numpy, (n, .).

    psi0 is the paper's L/R coordinate, chi0 the heading: one of them (psi0 = 0 if neither).
    Runs the compiled initial-state program `batch_size` lanes at a time (one shape, compiled
    once); raises `ParamError` naming the first refused start before anything is integrated.
    """
    code, given, b, o, s = _inputs(params, mode, beta0, omega0, psi0, chi0)
    n = b.size
    # numpy leaves: picking a group's lanes must not compile a gather per group shape
    lanes = jax.tree_util.tree_map(np.asarray, lane_params(params, n))
    B = batch_lanes(batch_size)
    fn = init_program(code, given)
    consts, rows = [], []
    for lo in range(0, n, B):
        sel = np.minimum(np.arange(lo, lo + B), n - 1)   # the last group repeats its last lane
        p = jax.tree_util.tree_map(lambda a: a[sel], lanes)
        cr, lr, z = fn(p, b[sel], o[sel], s[sel])
        k = min(B, n - lo)
        z = np.asarray(z)[:k]
        zc = np.asarray(p.z_capture)[:k]
        bad = z < -zc
        if code != 0 and bad.any():
            i = int(np.nonzero(bad)[0][0])
            raise ParamError(start_error(code, b[lo + i], -z[i], zc[i], lo + i, n))
        consts.append(np.asarray(cr)[:k])
        rows.append(np.asarray(lr)[:k])
    return np.concatenate(consts), np.concatenate(rows)


def results_from_rows(rows: np.ndarray) -> dict[str, np.ndarray]:
    """The per-trajectory results (RESULT_KEYS) from final lane rows (n, width)."""
    col = lane_columns()
    r = lambda name: rows[:, col[name]]  # noqa: E731
    return {
        "outcome": r("status").astype(np.int8),
        "overturn_side": r("side").astype(np.int8),
        "t_outcome": r("t_out").astype(np.float64),
        "impacts_L": r("impacts")[:, 0].astype(np.int32),
        "impacts_R": r("impacts")[:, 1].astype(np.int32),
        "liftoffs": r("liftoffs").astype(np.int32),
        "captures": r("captures").astype(np.int32),
        "energy_jumps": r("energy_jumps").astype(np.float64),
        "max_roll": r("max_roll").astype(np.float64),
        "max_heading": r("max_heading").astype(np.float64),
        "time_in_state": r("time_in_state").astype(np.float64),
        "final_state": r("mode").astype(np.int8),
    }


def run_rows(consts: np.ndarray, rows: np.ndarray, *, batch_size=1024, chunk_steps=256,
             progress=None, block=BLOCK, slow_block=SLOW_BLOCK, stats=None) -> np.ndarray:
    """Integrate prepared lane rows to their outcomes; returns the final rows (n, width).

    The batch keeps `batch_size` lanes; after each chunk the finished ones are read out and
    refilled from the waiting rows (a lane that is not refilled stays finished and costs
    nothing).  `stats`, a dict, receives the lane-slot counts of `schedule.batch_step`.
    """
    if isinstance(chunk_steps, bool) or int(chunk_steps) != chunk_steps or int(chunk_steps) < 1:
        raise ParamError(f"invalid chunk_steps={chunk_steps!r}: must be a positive integer")
    n = rows.shape[0]
    B = batch_lanes(batch_size)
    fn = chunk_program(int(chunk_steps), min(int(block), B), min(int(slow_block), B))
    status = lane_columns()["status"]
    out = rows.copy()
    traj = np.full(B, -1)
    k = min(n, B)
    traj[:k] = np.arange(k)
    idx = np.concatenate([np.arange(k), np.zeros(B - k, dtype=int)])
    lane_rows = rows[idx].copy()
    lane_rows[k:, status] = UNDECIDED        # empty lanes: finished, never computed
    lane_consts = consts[idx].copy()
    waiting = k
    dev_rows, dev_consts = jnp.asarray(lane_rows), jnp.asarray(lane_consts)
    counts = np.zeros(4, dtype=np.int64)
    while (traj >= 0).any():
        dev_rows, c = fn(dev_consts, dev_rows)
        counts += np.asarray(c)
        st = np.asarray(dev_rows[:, status])
        done = (traj >= 0) & (st != RUNNING)
        if not done.any():
            continue
        lane_rows = np.array(dev_rows)
        out[traj[done]] = lane_rows[done]
        free = np.nonzero(done)[0]
        m = min(free.size, n - waiting)
        refill, empty = free[:m], free[m:]
        traj[empty] = -1
        if m:
            new = np.arange(waiting, waiting + m)
            traj[refill] = new
            lane_rows[refill] = rows[new]
            lane_consts[refill] = consts[new]
            waiting += m
            dev_consts = jnp.asarray(lane_consts)
        dev_rows = jnp.asarray(lane_rows)
        if progress is not None:
            progress(int(done.sum()))
    if stats is not None:
        stats.update(zip(("fast_slots", "fast_used", "slow_slots", "slow_used"),
                         (int(c) for c in counts)))
    return out


def run_batch(params: Params, beta0, omega0, psi0=None, mode="L", *, chi0=None,
              batch_size=1024, chunk_steps=256, progress=None,
              stats=None) -> dict[str, np.ndarray]:
    """Integrate every (params[i], beta0[i], omega0[i], psi0[i] or chi0[i]) to its outcome.

    psi0: the paper's L/R coordinate (MODEL.md §4 v4); chi0: the heading instead; not both.

    Returns numpy arrays keyed by `RESULT_KEYS` (see the sweep file schema for meanings).
    `batch_size` is the number of lanes computed side by side (the compiled shape, rounded up
    to a multiple of MIN_BATCH): keep it fixed across calls to reuse the compiled programs.
    """
    batch_lanes(batch_size)
    consts, rows = prepare_rows(params, mode, beta0, omega0, psi0, batch_size, chi0=chi0)
    final = run_rows(consts, rows, batch_size=batch_size, chunk_steps=chunk_steps,
                     progress=progress, stats=stats)
    return results_from_rows(final)
