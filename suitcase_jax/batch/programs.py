"""The engine's compiled programs: a batch's initial-state program, one lane's recording
program, the chunk program of a batch spread over devices, and the fixed shapes they compile
for (a batch is a multiple of MIN_BATCH lanes; BLOCK, SLOW_BLOCK and INNER shape a step).

Each is compiled once per shape (or loaded: see `suitcase_jax.programs`) and kept for the
process; `inputs.prepare_rows` and `pool.run_stream` call them.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..integrate.initial import free_wheel_state, initial_carry
from ..integrate.lanes import Lane, const_width, lane_width, pack, unpack_const, unpack_lane
from ..integrate.schedule import record_lane, run_steps
from ..integrate.stepper import lane_cache
from ..model.derived import derive
from ..model.params import FIELD_NAMES, Params
from ..programs import on_default_device, program

# Lanes are computed in batches of a multiple of MIN_BATCH lanes, and every block of lanes
# inside a step has a fixed size (schedule.py), so a point gives the same numbers in any lane
# of a batch whatever the other lanes hold.  Without FMA contraction (integrate/xla_cpu.py) the
# vectorised and the scalar code agree bit for bit: `simulate` runs its lane alone
# (schedule.lane_step) and equals a sweep run with batch_size = 8 (tests/test_engine.py;
# docs/model.md, choice 9).
MIN_BATCH = 8
BLOCK = 64  # lanes per block of a motion-state class (schedule.py; at most 64: see there)
SLOW_BLOCK = 1  # lanes per block of the complete step (1: not vmapped, see schedule._slow_rows)
INNER = 16  # no-event steps of a block per gather (schedule._fast_rows)


def init_function(mode: int, angle_given: str = "psi0"):
    """(params, beta0, omega0, angle0) of a batch -> (constant rows, lane rows, free-wheel z):
    the initial-state program's function (`init_program`), angle0 being psi0 (the L/R
    coordinate) or chi0 (the heading), as `angle_given` says."""

    def one(p, b, o, s):
        der = derive(p)
        c = initial_carry(p, der, mode, b, o, s, angle_given)
        z, _ = free_wheel_state(p, der, mode, b, o, s, angle_given)
        return (p, der), c, z

    def init(p, b, o, s):
        const, c, z = jax.vmap(one)(p, b, o, s)
        # the cache a lane at a time: not vmapped, lane_cache's lax.switch is a real branch,
        # and the program compiles ~1 s faster than with all three states' RHS vmapped (the
        # same numbers)
        f0, g0 = jax.lax.map(lambda a: lane_cache(*a[0], a[1]), (const, c))
        return jax.vmap(pack)(const), jax.vmap(lambda *a: pack(Lane(*a)))(c, f0, g0), z

    return init


def init_specs(n_lanes: int = MIN_BATCH):
    """The argument shapes of `init_function`'s program for a batch of `n_lanes`."""
    lane = jax.ShapeDtypeStruct((int(n_lanes),), jnp.float64)
    params = jax.tree_util.tree_unflatten(  # the leaves of `lane_params`
        jax.tree_util.tree_structure(Params()),
        [
            jax.ShapeDtypeStruct((int(n_lanes),), bool) if name == "flight" else lane
            for name in FIELD_NAMES
        ],
    )
    return (params, lane, lane, lane)


@functools.cache
def init_program(mode: int, angle_given: str = "psi0", n_lanes: int = MIN_BATCH):
    """`init_function` for a batch of `n_lanes`, compiled on the default device (or loaded:
    see `programs`)."""
    return program(
        f"init-m{int(mode)}-{angle_given}-n{int(n_lanes)}",
        init_function(mode, angle_given),
        on_default_device(init_specs(n_lanes)),
    )


# lanes of the start-check program (`start_check_program`): one shape whatever the batch size
CHECK_LANES = 256


def start_check_function(mode: int, angle_given: str = "psi0"):
    """(params, beta0, omega0, angle0) of a batch -> the free wheel's height z at the start:
    the part of `init_function` that the start-height check reads (`inputs.check_starts`),
    without building the lanes' rows."""

    def one(p, b, o, s):
        return free_wheel_state(p, derive(p), mode, b, o, s, angle_given)[0]

    return jax.vmap(one)


@functools.cache
def start_check_program(mode: int, angle_given: str = "psi0"):
    """`start_check_function` for CHECK_LANES lanes, compiled on the default device (or
    loaded: see `programs`)."""
    return program(
        f"start-check-m{int(mode)}-{angle_given}-n{CHECK_LANES}",
        start_check_function(mode, angle_given),
        on_default_device(init_specs(CHECK_LANES)),
    )


def record_specs():
    """The argument shapes of one lane's recording program: (constant row, lane row)."""
    return (
        jax.ShapeDtypeStruct((const_width(),), jnp.float64),
        jax.ShapeDtypeStruct((lane_width(),), jnp.float64),
    )


@functools.cache
def record_program(n_steps: int):
    """One lane's recording program, compiled on the default device (or loaded: see
    `programs`): (constant row, lane row) -> (lane row, the rows after each of
    `n_steps` steps).  Not vmapped (`schedule.lane_step`): a step computes only its own
    class's fast step, and the complete step only where that one needs it."""
    fn = functools.partial(record_lane, n_steps=int(n_steps))
    return program(f"lane-n{int(n_steps)}", fn, on_default_device(record_specs()))


def mesh_program(
    n_lanes: int,
    width: int,
    const_width: int,
    block: int,
    slow_block: int,
    inner: int,
    devices: tuple,
):
    """The chunk program of a batch spread over `devices`, compiled (or loaded) once.

    (constant rows, lane rows, rounds) -> (lane rows, counts (devices, 4)): the rows are
    (len(devices) * n_lanes, .), device k holding lanes [k n_lanes, (k + 1) n_lanes), and each
    device runs `schedule.run_steps` on its own lanes, to its own end (no communication: a
    `shard_map`).  One program for every device: one compilation and one load (a program per
    device took a load per device, ~1 s each, docs/performance-log.md item 25).
    """
    key = (n_lanes, width, const_width, block, slow_block, inner, tuple(devices))
    if key not in _PROGRAMS:
        fn, specs, name = _chunk_spec(key[:-1])
        mesh = jax.sharding.Mesh(np.array(devices), ("lanes",))
        split = jax.sharding.PartitionSpec("lanes")
        whole = jax.sharding.PartitionSpec()

        def per_device(consts, rows, rounds):
            rows, counts = fn(consts, rows, rounds)
            return rows, counts[None]

        on_mesh = jax.shard_map(
            per_device,
            mesh=mesh,
            in_specs=(split, split, whole),
            out_specs=(split, split),
            check_vma=False,
        )
        D = len(devices)
        at = (
            jax.sharding.NamedSharding(mesh, split),
            jax.sharding.NamedSharding(mesh, split),
            jax.sharding.NamedSharding(mesh, whole),
        )
        specs = tuple(
            jax.ShapeDtypeStruct(
                (D * s.shape[0],) + s.shape[1:] if s.shape else (), s.dtype, sharding=sh
            )
            for s, sh in zip(specs, at)
        )
        _PROGRAMS[key] = (program(f"{name}-d{D}", on_mesh, specs), at)
    return _PROGRAMS[key]


_PROGRAMS: dict = {}  # program key -> (the chunk program on its devices, input shardings)


def _chunk_spec(key):
    """(chunk function, argument specs, stored-program name) for a program key."""
    n_lanes, width, const_width, block, slow_block, inner = key
    specs = (
        jax.ShapeDtypeStruct((n_lanes, const_width), jnp.float64),
        jax.ShapeDtypeStruct((n_lanes, width), jnp.float64),
        jax.ShapeDtypeStruct((), jnp.int32),
    )
    return (
        functools.partial(run_steps, block=block, slow_block=slow_block, inner=inner),
        specs,
        f"chunk-b{block}-s{slow_block}-i{inner}",
    )


@functools.cache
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
    return np.asarray(
        _set_state_fn()(
            jnp.asarray(crow),
            jnp.asarray(row),
            jnp.asarray(x, dtype=jnp.float64),
            jnp.asarray(mode),
        )
    )
