"""The vectorised engine: many trajectories in the lanes of one fixed-shape batch.

`run_batch` integrates n trajectories (any Params field may vary per trajectory) in a batch of
`batch_size` lanes, whatever n: one compiled chunk program (a `lax.scan` of
`schedule.batch_step`) and one initial-state program per start state, so a sweep compiles the
same few programs for every tile.  Inside a step each lane costs only what it needs (its own
state's RHS; the complete hybrid step only where something happens; nothing once finished).
Between chunks the finished lanes are read out and replaced by waiting trajectories, so the
batch stays full.  A prepared trajectory is one row of ~50 numbers plus its ~70 constants;
`run_batch` prepares them a piece (`PIECE_LANES`) at a time, so beyond its inputs and results
(~100 bytes a trajectory) its memory does not grow with n (benchmarks/batch_memory.py), and
`batch_size` is bounded (`MAX_BATCH_SIZE`) before anything is allocated.
"""
from __future__ import annotations

import functools
import threading

import jax
import jax.numpy as jnp
import numpy as np

from . import schema
from .programs import on_default_device, program
from .integrate.initial import free_wheel_state, initial_carry, resolve_angle, start_error
from .integrate.lanes import (Lane, const_width, lane_columns, lane_width, pack, unpack_const,
                              unpack_lane)
from .integrate.schedule import record_lane, run_steps
from .integrate.stepper import lane_cache
from .model.derived import derive
from .model.params import FIELD_NAMES, Params, ParamError
from .outcomes import RUNNING, UNDECIDED, state_code
from .runtime import require_x64

RESULT_KEYS = schema.RESULT_KEYS  # the result variables are declared in suitcase_jax/schema.py
# Lanes are computed in batches of a multiple of MIN_BATCH lanes, and every block of lanes
# inside a step has a fixed size (schedule.py), so a point gives the same numbers in any lane
# of a batch whatever the other lanes hold.  Without FMA contraction (integrate/xla_cpu.py) the vectorised
# and the scalar code agree bit for bit: `simulate` runs its lane alone (schedule.lane_step)
# and equals a sweep run with batch_size = 8 (tests/test_engine.py; docs/model.md, choice 9).
MIN_BATCH = 8
# The most lanes of one batch on one device (batch_size): a lane is ~1 kB of rows on the device
# and in host copies; a bigger batch is no faster and a typo (10^8) must be one line, not an
# allocation that ends in std::bad_alloc.
MAX_BATCH_SIZE = 1 << 16
# run_batch prepares and holds the rows of at most this many lanes at a time (a piece), so its
# memory is ~2 kB x PIECE_LANES (~35 MB) plus the caller's inputs and the results (~100 B a
# lane; benchmarks/batch_memory.py)
PIECE_LANES = 1 << 14
BLOCK = 64         # lanes per block of a motion-state class (schedule.py; at most 64: see there)
SLOW_BLOCK = 1     # lanes per block of the complete step (1: not vmapped, see schedule._slow_rows)
INNER = 16         # no-event steps of a block per gather (schedule._fast_rows)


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
    params = jax.tree_util.tree_unflatten(          # the leaves of `lane_params`
        jax.tree_util.tree_structure(Params()),
        [jax.ShapeDtypeStruct((int(n_lanes),), bool) if name == "flight" else lane
         for name in FIELD_NAMES])
    return (params, lane, lane, lane)


@functools.lru_cache(maxsize=None)
def init_program(mode: int, angle_given: str = "psi0", n_lanes: int = MIN_BATCH):
    """`init_function` for a batch of `n_lanes`, compiled on the default device (or loaded:
    see `programs`)."""
    return program(f"init-m{int(mode)}-{angle_given}-n{int(n_lanes)}",
                   init_function(mode, angle_given), on_default_device(init_specs(n_lanes)))


def record_specs():
    """The argument shapes of one lane's recording program: (constant row, lane row)."""
    return (jax.ShapeDtypeStruct((const_width(),), jnp.float64),
            jax.ShapeDtypeStruct((lane_width(),), jnp.float64))


@functools.lru_cache(maxsize=None)
def record_program(n_steps: int):
    """One lane's recording program, compiled on the default device (or loaded: see
    `programs`): (constant row, lane row) -> (lane row, the rows after each of
    `n_steps` steps).  Not vmapped (`schedule.lane_step`): a step computes only its own
    class's fast step, and the complete step only where that one needs it."""
    fn = functools.partial(record_lane, n_steps=int(n_steps))
    return program(f"lane-n{int(n_steps)}", fn, on_default_device(record_specs()))


def mesh_program(n_lanes: int, width: int, const_width: int, block: int, slow_block: int,
                 inner: int, devices: tuple):
    """The chunk program of a batch spread over `devices`, compiled (or loaded) once.

    (constant rows, lane rows, rounds) -> (lane rows, counts (devices, 4)): the rows are
    (len(devices) * n_lanes, .), device k holding lanes [k n_lanes, (k + 1) n_lanes), and each
    device runs `schedule.run_steps` on its own lanes, to its own end (no communication: a
    `shard_map`).  One program for every device: one compilation and one load (a program per
    device took a load per device, ~1 s each, docs/performance.md item 25).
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

        on_mesh = jax.shard_map(per_device, mesh=mesh, in_specs=(split, split, whole),
                                out_specs=(split, split), check_vma=False)
        D = len(devices)
        at = (jax.sharding.NamedSharding(mesh, split), jax.sharding.NamedSharding(mesh, split),
              jax.sharding.NamedSharding(mesh, whole))
        specs = tuple(jax.ShapeDtypeStruct((D * s.shape[0],) + s.shape[1:] if s.shape else (),
                                           s.dtype, sharding=sh) for s, sh in zip(specs, at))
        _PROGRAMS[key] = (program(f"{name}-d{D}", on_mesh, specs), at)
    return _PROGRAMS[key]


_PROGRAMS: dict = {}     # program key -> (the chunk program on its devices, input shardings)


def _chunk_spec(key):
    """(chunk function, argument specs, stored-program name) for a program key."""
    n_lanes, width, const_width, block, slow_block, inner = key
    specs = (jax.ShapeDtypeStruct((n_lanes, const_width), jnp.float64),
             jax.ShapeDtypeStruct((n_lanes, width), jnp.float64),
             jax.ShapeDtypeStruct((), jnp.int32))
    return (functools.partial(run_steps, block=block, slow_block=slow_block, inner=inner), specs,
            f"chunk-b{block}-s{slow_block}-i{inner}")


def resolve_devices(devices=None) -> tuple:
    """The JAX devices a batch runs on: None or "all" -> every local device of the default
    backend (on CPU, one per core after `configure()`); an int N -> the first N of them."""
    avail = tuple(jax.local_devices())
    if devices is None or (isinstance(devices, str) and devices.strip().lower() == "all"):
        return avail
    try:
        n = int(devices)
        if isinstance(devices, bool) or n != devices and str(n) != str(devices).strip():
            raise ValueError
    except (TypeError, ValueError):
        raise ParamError(f"invalid devices={devices!r}: use 'all' or a positive integer") \
            from None
    if not 1 <= n <= len(avail):
        raise ParamError(f"invalid devices={devices!r}: this process has {len(avail)} "
                         f"{avail[0].platform} device(s) (1..{len(avail)})")
    return avail[:n]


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
    """The batch shape used for `batch_size`: a multiple of MIN_BATCH (see there), at most
    MAX_BATCH_SIZE lanes."""
    try:
        ok = not isinstance(batch_size, bool) and int(batch_size) == batch_size \
            and int(batch_size) >= 1
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ParamError(f"invalid batch_size={batch_size!r}: must be a positive integer")
    if int(batch_size) > MAX_BATCH_SIZE:
        raise ParamError(f"invalid batch_size={batch_size!r}: more than the limit of "
                         f"{MAX_BATCH_SIZE} lanes on each device")
    return -(-int(batch_size) // MIN_BATCH) * MIN_BATCH


def check_chunk_steps(chunk_steps) -> int:
    """`chunk_steps` as a positive int of at most 2^20 (a device int32 counts its rounds)."""
    try:
        ok = not isinstance(chunk_steps, bool) and int(chunk_steps) == chunk_steps \
            and 1 <= int(chunk_steps) <= 1 << 20
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ParamError(f"invalid chunk_steps={chunk_steps!r}: must be a positive integer "
                         f"of at most {1 << 20}")
    return int(chunk_steps)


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
                 chi0=None, check: bool = True, first: int = 0, total: int | None = None):
    """Validate every start and build its rows: (constant rows, lane rows) as numpy, (n, .).

    psi0 is the paper's L/R coordinate, chi0 the heading: one of them (psi0 = 0 if neither).
    Runs the compiled initial-state program `batch_size` lanes at a time (one shape, compiled
    once); raises `ParamError` naming the first refused start before anything is integrated.
    `check=False` skips the start-height check (for starts already checked, as the sweep
    runner's pre-check does for every tile: one validation pass per tile).  `first`/`total`:
    these starts are trajectories first.. of total (for the message naming a refused one).
    """
    require_x64("prepare_rows")
    code, given, b, o, s = _inputs(params, mode, beta0, omega0, psi0, chi0)
    n = b.size
    # numpy leaves: picking a group's lanes must not compile a gather per group shape
    lanes = jax.tree_util.tree_map(np.asarray, lane_params(params, n))
    B = batch_lanes(batch_size)
    fn = init_program(code, given, B)
    consts, rows = [], []
    for lo in range(0, n, B):
        sel = np.minimum(np.arange(lo, lo + B), n - 1)   # the last group repeats its last lane
        p = jax.tree_util.tree_map(lambda a: a[sel], lanes)
        cr, lr, z = fn(p, b[sel], o[sel], s[sel])
        k = min(B, n - lo)
        z = np.asarray(z)[:k]
        zc = np.asarray(p.z_capture)[:k]
        bad = z < -zc
        if check and code != 0 and bad.any():
            i = int(np.nonzero(bad)[0][0])
            raise ParamError(start_error(code, b[lo + i], -z[i], zc[i], first + lo + i,
                                         n if total is None else total))
        consts.append(np.asarray(cr)[:k])
        rows.append(np.asarray(lr)[:k])
    return np.concatenate(consts), np.concatenate(rows)


def results_from_rows(rows: np.ndarray) -> dict[str, np.ndarray]:
    """The per-trajectory results (RESULT_KEYS) from final lane rows (n, width)."""
    return schema.results_from_rows(rows, lane_columns())


def run_rows(consts: np.ndarray, rows: np.ndarray, *, batch_size=1024, chunk_steps=256,
             progress=None, block=BLOCK, slow_block=SLOW_BLOCK, stats=None,
             devices=None) -> np.ndarray:
    """Integrate prepared lane rows to their outcomes; returns the final rows (n, width).

    One tile of `run_stream` (see there for the engine).  `stats`, a dict, receives the
    lane-slot counts of `schedule.batch_step`.
    """
    final = rows.copy()
    for _, out in run_stream([(None, consts, rows)], batch_size=batch_size,
                             chunk_steps=chunk_steps, progress=progress, block=block,
                             slow_block=slow_block, stats=stats, devices=devices):
        final = out
    return final


def run_stream(tiles, *, batch_size=1024, chunk_steps=256, progress=None, block=BLOCK,
               slow_block=SLOW_BLOCK, stats=None, devices=None):
    """Integrate a stream of tiles; yields (key, final rows) as each tile completes.

    `tiles` is an iterable of (key, constant rows, lane rows) (`prepare_rows`), read lazily, a
    tile at a time, as lanes become free.  Each device (`resolve_devices`) holds `batch_size`
    lanes of one batch, which one program runs on all of them at once (`mesh_program`), driven
    by a thread of its own; after each chunk the finished lanes are read out and refilled with
    the next waiting trajectories (dealt to the devices in turn), of this tile or the next, so
    the batch stays full from the first tile to the last (a tile's slow stragglers run beside
    the next tile's lanes, not alone).  Every device runs the same computation, and a lane's
    numbers depend on nothing but its own row: the results do not depend on the number of
    devices, the batch's other lanes or the tiling.  Tiles complete roughly
    in order, not exactly.  Stopping the generator (or Ctrl-C) stops the devices after the
    chunk in flight.
    """
    require_x64("run_stream")
    chunk_steps = check_chunk_steps(chunk_steps)
    devs = resolve_devices(devices)
    B = batch_lanes(batch_size)
    prog, shardings = mesh_program(B, lane_width(), const_width(), min(int(block), B),
                                   min(int(slow_block), B), INNER, devs)
    rounds = -(-int(chunk_steps) // INNER)        # a round is up to INNER steps of a lane
    queue = _Queue(iter(tiles), progress)
    pool = _Pool(prog, shardings, B, len(devs), queue, rounds)
    thread = threading.Thread(target=pool.run, daemon=True)
    try:
        thread.start()
        while True:
            with queue.cond:
                while not queue.completed and thread.is_alive():
                    queue.cond.wait(0.2)
                ready, queue.completed = queue.completed, []
            for tile in ready:
                yield tile.key, tile.out
            if not ready and not thread.is_alive():
                break
        if pool.error is not None:
            raise pool.error
        if queue.open or not queue.exhausted:      # pragma: no cover - a bug, never silent
            raise RuntimeError("run_stream: tiles left unfinished")
    finally:
        queue.stop = True                  # generator closed, Ctrl-C or error: stop the devices
    if stats is not None:
        stats.update(zip(("fast_slots", "fast_used", "slow_slots", "slow_used"),
                         (int(c) for c in pool.counts)))


def run_tiles(tiles, mode="L", *, angle_given="psi0", batch_size=1024, chunk_steps=256,
              progress=None, stats=None, devices=None, checked=False):
    """`run_batch` for a stream of tiles, the batches kept full across them (`run_stream`).

    `tiles`: an iterable of (key, params, beta0, omega0, angle0), angle0 being psi0 or chi0
    as `angle_given` says.  Yields (key, results keyed by RESULT_KEYS) as each tile completes,
    roughly in order.  Each tile is validated (unless `checked`: its starts were checked
    before, see `prepare_rows`) and prepared when the engine first needs its trajectories.
    """
    if angle_given not in ("psi0", "chi0"):
        raise ParamError(f"invalid angle_given={angle_given!r}: use psi0 or chi0")

    def prepared():
        for key, params, beta0, omega0, angle0 in tiles:
            consts, rows = prepare_rows(params, mode, beta0, omega0, batch_size=batch_size,
                                        check=not checked, **{angle_given: angle0})
            yield key, consts, rows

    for key, rows in run_stream(prepared(), batch_size=batch_size, chunk_steps=chunk_steps,
                                progress=progress, stats=stats, devices=devices):
        yield key, results_from_rows(rows)


class _Tile:
    def __init__(self, key, consts, rows):
        self.key, self.consts, self.rows = key, consts, rows
        self.out = rows.copy()
        self.next = 0
        self.remaining = rows.shape[0]


class _Queue:
    """The tiles being run: trajectories handed out to the batch in order, finished rows
    collected, completed tiles handed to the consumer.  Shared with the batch's thread."""

    def __init__(self, tiles, progress):
        self.tiles, self.progress = tiles, progress
        self.open: list[_Tile] = []          # tiles with trajectories not yet finished
        self.completed: list[_Tile] = []
        self.exhausted = self.stop = False
        self.lock = threading.Lock()
        self.cond = threading.Condition(self.lock)

    def take(self, k: int) -> list[tuple[_Tile, np.ndarray]]:
        """Up to k waiting trajectories, as (tile, indices) pieces."""
        out = []
        with self.lock:
            while k > 0 and not self.stop:
                tile = next((t for t in self.open if t.next < t.rows.shape[0]), None)
                if tile is None:
                    if self.exhausted:
                        break
                    self._open_one()
                    continue
                m = min(k, tile.rows.shape[0] - tile.next)
                out.append((tile, np.arange(tile.next, tile.next + m)))
                tile.next += m
                k -= m
        return out

    def _open_one(self) -> None:
        if not self.exhausted and not any(t.next < t.rows.shape[0] for t in self.open):
            try:
                key, consts, rows = next(self.tiles)
            except StopIteration:
                self.exhausted = True
                return
            tile = _Tile(key, consts, rows)
            if rows.shape[0] == 0:
                self.completed.append(tile)
                self.cond.notify_all()
            else:
                self.open.append(tile)

    def finish(self, tile: _Tile, idx: np.ndarray, rows: np.ndarray) -> None:
        tile.out[idx] = rows                 # each trajectory is finished once
        with self.lock:
            tile.remaining -= idx.size
            if tile.remaining == 0:
                self.open.remove(tile)
                self.completed.append(tile)
                self.cond.notify_all()
            if self.progress is not None:
                self.progress(int(idx.size))


class _Pool:
    """The batch: `per_device` lanes on each of `n_devices` devices, refilled from the queue
    between chunks."""

    def __init__(self, program, shardings, per_device, n_devices, queue, rounds):
        self.program, self.queue, self.per_device = program, queue, per_device
        self.rows_at, _, rounds_at = shardings
        self.B = per_device * n_devices
        self.rounds = jax.device_put(np.int32(rounds), rounds_at)
        self.counts = np.zeros(4, dtype=np.int64)
        self.error = None

    def run(self) -> None:
        try:
            self._run()
        except BaseException as exc:      # re-raised by the consumer's thread
            self.error = exc
            self.queue.stop = True
        finally:
            with self.queue.cond:
                self.queue.cond.notify_all()

    def _run(self) -> None:
        status = lane_columns()["status"]
        put = lambda a: jax.device_put(a, self.rows_at)  # noqa: E731
        tile = np.full(self.B, None, dtype=object)      # each lane's tile and index in it
        index = np.zeros(self.B, dtype=np.int64)
        lane_rows = lane_consts = None

        def fill(free):
            nonlocal lane_rows, lane_consts
            # the devices in turn (lane j of each device, then lane j + 1): a small run, or
            # the last trajectories, are shared out evenly
            free = free[np.lexsort((free // self.per_device, free % self.per_device))]
            taken = 0
            for t, idx in self.queue.take(free.size):
                lanes = free[taken:taken + idx.size]
                taken += idx.size
                if lane_rows is None:                   # shapes from the first tile
                    lane_rows = np.repeat(t.rows[:1], self.B, axis=0)
                    lane_rows[:, status] = UNDECIDED    # empty lanes: finished, never computed
                    lane_consts = np.repeat(t.consts[:1], self.B, axis=0)
                tile[lanes], index[lanes] = t, idx
                lane_rows[lanes] = t.rows[idx]
                lane_consts[lanes] = t.consts[idx]
            tile[free[taken:]] = None
            return taken

        if not fill(np.arange(self.B)):
            return
        dev_rows, dev_consts = put(lane_rows), put(lane_consts)
        while not self.queue.stop:
            dev_rows, c = self.program(dev_consts, dev_rows, self.rounds)
            self.counts += np.asarray(c).sum(axis=0)
            lane_rows = np.array(dev_rows)
            busy = tile != None  # noqa: E711
            done = busy & (lane_rows[:, status] != RUNNING)
            if not done.any():
                continue
            free = np.nonzero(done)[0]
            for t in {id(t): t for t in tile[free]}.values():
                mine = free[tile[free] == t]
                self.queue.finish(t, index[mine], lane_rows[mine])
            tile[free] = None
            if fill(free):
                dev_consts = put(lane_consts)
            if not (tile != None).any():  # noqa: E711
                return
            dev_rows = put(lane_rows)


def run_batch(params: Params, beta0, omega0, psi0=None, mode="L", *, chi0=None,
              batch_size=1024, chunk_steps=256, progress=None,
              stats=None, devices=None) -> dict[str, np.ndarray]:
    """Integrate every (params[i], beta0[i], omega0[i], psi0[i] or chi0[i]) to its outcome.

    psi0: the paper's L/R coordinate (docs/model.md §4, v4); chi0: the heading instead; not both.

    Returns numpy arrays keyed by `RESULT_KEYS` (see the sweep file schema for meanings).
    `batch_size` is the number of lanes computed side by side (the compiled shape, rounded up
    to a multiple of MIN_BATCH, at most MAX_BATCH_SIZE) on each of `devices` ("all", the
    default, or how many of the local devices): keep both fixed across calls to reuse the
    compiled programs.  Results do not depend on `devices`.

    Any number of trajectories: they are prepared and run in pieces of PIECE_LANES (streamed
    through one engine, `run_stream`, so the batch stays full across pieces), and only the
    results are kept, so the memory beyond the inputs and results (~100 bytes a trajectory)
    does not grow with their number.  Every start is checked before anything is integrated.
    """
    require_x64("run_batch")
    B = batch_lanes(batch_size)
    check_chunk_steps(chunk_steps)
    _, given, b, o, s = _inputs(params, mode, beta0, omega0, psi0, chi0)
    n = b.size
    check_param_shapes(params, n)
    piece = max(B, PIECE_LANES // B * B)
    if n <= piece:
        consts, rows = prepare_rows(params, mode, b, o, batch_size=batch_size,
                                    **{given: s})
        final = run_rows(consts, rows, batch_size=batch_size, chunk_steps=chunk_steps,
                         progress=progress, stats=stats, devices=devices)
        return results_from_rows(final)
    spans = [(lo, min(lo + piece, n)) for lo in range(0, n, piece)]

    def rows_of(lo, hi, check):
        return prepare_rows(param_slice(params, n, lo, hi), mode, b[lo:hi], o[lo:hi],
                            batch_size=batch_size, check=check, first=lo, total=n,
                            **{given: s[lo:hi]})

    for lo, hi in spans:            # every start checked (nothing kept) before any work
        rows_of(lo, hi, True)

    def pieces():
        for lo, hi in spans:
            yield (lo, hi), *rows_of(lo, hi, False)

    out: dict[str, np.ndarray] = {}
    for (lo, hi), rows in run_stream(pieces(), batch_size=batch_size, chunk_steps=chunk_steps,
                                     progress=progress, stats=stats, devices=devices):
        res = results_from_rows(rows)
        for k, v in res.items():
            if k not in out:
                out[k] = np.empty((n,) + v.shape[1:], dtype=v.dtype)
            out[k][lo:hi] = v
    return {k: out[k] for k in RESULT_KEYS}


def check_param_shapes(params: Params, n: int) -> None:
    """Every Params leaf a scalar or of shape (n,) (as `lane_params` requires)."""
    for name in FIELD_NAMES:
        a = np.asarray(getattr(params, name))
        if a.ndim > 1 or (a.ndim == 1 and a.size not in (1, n)):
            raise ParamError(f"parameter {name} has shape {a.shape}; expected a scalar or ({n},)")


def param_slice(params: Params, n: int, lo: int, hi: int) -> Params:
    """Trajectories lo..hi-1 of `params` (leaves of shape (n,) sliced, the others kept)."""
    def cut(a):
        a = np.asarray(a)
        return a[lo:hi] if a.ndim == 1 and a.size == n and n > 1 else a

    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(Params()),
                                        [cut(getattr(params, k)) for k in FIELD_NAMES])
