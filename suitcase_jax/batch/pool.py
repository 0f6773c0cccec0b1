"""The tile pool: a stream of tiles of prepared lane rows run through one batch that stays full
(`run_stream`), a thread driving the devices' chunk program, finished lanes read out and
refilled between chunks.
"""

from __future__ import annotations

import threading

import jax
import numpy as np

from ..integrate.lanes import const_width, lane_columns, lane_width
from ..outcomes import RUNNING, UNDECIDED
from ..runtime import require_x64
from . import programs
from .inputs import batch_lanes, check_chunk_steps, resolve_devices
from .programs import BLOCK, INNER, SLOW_BLOCK


def run_rows(
    consts: np.ndarray,
    rows: np.ndarray,
    *,
    batch_size=1024,
    chunk_steps=256,
    progress=None,
    block=BLOCK,
    slow_block=SLOW_BLOCK,
    stats=None,
    devices=None,
) -> np.ndarray:
    """Integrate prepared lane rows to their outcomes; returns the final rows (n, width).

    One tile of `run_stream` (see there for the engine).  `stats`, a dict, receives the
    lane-slot counts of `schedule.batch_step`.
    """
    final = rows.copy()
    for _, out in run_stream(
        [(None, consts, rows)],
        batch_size=batch_size,
        chunk_steps=chunk_steps,
        progress=progress,
        block=block,
        slow_block=slow_block,
        stats=stats,
        devices=devices,
    ):
        final = out
    return final


def run_stream(
    tiles,
    *,
    batch_size=1024,
    chunk_steps=256,
    progress=None,
    block=BLOCK,
    slow_block=SLOW_BLOCK,
    stats=None,
    devices=None,
):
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
    prog, shardings = programs.mesh_program(
        B, lane_width(), const_width(), min(int(block), B), min(int(slow_block), B), INNER, devs
    )
    rounds = -(-int(chunk_steps) // INNER)  # a round is up to INNER steps of a lane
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
        if queue.open or not queue.exhausted:  # pragma: no cover - a bug, never silent
            raise RuntimeError("run_stream: tiles left unfinished")
    finally:
        queue.stop = True  # generator closed, Ctrl-C or error: stop the devices
    if stats is not None:
        stats.update(
            zip(
                ("fast_slots", "fast_used", "slow_slots", "slow_used"),
                (int(c) for c in pool.counts),
            )
        )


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
        self.open: list[_Tile] = []  # tiles with trajectories not yet finished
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
        tile.out[idx] = rows  # each trajectory is finished once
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
        except BaseException as exc:  # noqa: BLE001 (any error, Ctrl-C included: re-raised by the consumer's thread)
            self.error = exc
            self.queue.stop = True
        finally:
            with self.queue.cond:
                self.queue.cond.notify_all()

    def _run(self) -> None:
        status = lane_columns()["status"]
        put = lambda a: jax.device_put(a, self.rows_at)  # noqa: E731
        tile = np.full(self.B, None, dtype=object)  # each lane's tile and index in it
        index = np.zeros(self.B, dtype=np.int64)
        lane_rows = lane_consts = None

        def fill(free):
            nonlocal lane_rows, lane_consts
            # the devices in turn (lane j of each device, then lane j + 1): a small run, or
            # the last trajectories, are shared out evenly
            free = free[np.lexsort((free // self.per_device, free % self.per_device))]
            taken = 0
            for t, idx in self.queue.take(free.size):
                lanes = free[taken : taken + idx.size]
                taken += idx.size
                if lane_rows is None:  # shapes from the first tile
                    lane_rows = np.repeat(t.rows[:1], self.B, axis=0)
                    lane_rows[:, status] = UNDECIDED  # empty lanes: finished, never computed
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
