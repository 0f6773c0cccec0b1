"""The sweep grid: the Cartesian product of the axes, flattened in C order and cut into tiles.

Point ``i`` of the flattened grid has the multi-index ``np.unravel_index(i, shape)``: the last
axis varies fastest.  Tile ``t`` holds the points ``[t*tile_size, min((t+1)*tile_size, n))``.
Nothing here materialises the whole grid: a tile's inputs are built from its index range.
"""
from __future__ import annotations

from typing import Any, Iterator

import numpy as np

from ..model.params import FIELDS, Params
from .config import INITIAL_NAMES, SweepConfig


def tile_range(cfg: SweepConfig, t: int) -> tuple[int, int]:
    if not 0 <= t < cfg.n_tiles:
        raise IndexError(f"tile {t} out of range 0..{cfg.n_tiles - 1}")
    a = t * cfg.tile_size
    return a, min(a + cfg.tile_size, cfg.n_points)


def point_values(cfg: SweepConfig, start: int, stop: int) -> dict[str, np.ndarray]:
    """Axis values of the flat points ``start..stop-1``: {axis name: array (stop-start,)}."""
    idx = np.unravel_index(np.arange(start, stop, dtype=np.int64), cfg.shape)
    return {a.name: a.values[i] for a, i in zip(cfg.axes, idx)}


def tile_inputs(cfg: SweepConfig, t: int) -> tuple[Params, np.ndarray, np.ndarray, np.ndarray]:
    """The `run_batch` inputs of tile ``t``: (params, beta0, omega0, angle0).

    angle0 is psi0 or chi0 as ``cfg.angle_given`` says (pass it to `run_batch` by that name).

    Fixed parameters stay scalars (broadcast by the engine); swept ones are arrays of the tile's
    length.  Raises `ParamError` when a grid point is invalid.
    """
    a, b = tile_range(cfg, t)
    n = b - a
    pts = point_values(cfg, a, b)
    fields: dict[str, Any] = dict(cfg.fixed)
    for name, vals in pts.items():
        if name in FIELDS:
            fields[name] = vals
    params = Params(**fields)
    ic = []
    for name in ("beta0", "omega0", cfg.angle_given):
        if name in pts:
            ic.append(np.asarray(pts[name], dtype=np.float64))
        else:
            ic.append(np.full(n, float(cfg.initial[name]), dtype=np.float64))
    return params, ic[0], ic[1], ic[2]


def flat_range_selections(start: int, stop: int, shape: tuple[int, ...]
                          ) -> Iterator[tuple[tuple[slice, ...], int, int]]:
    """Cut the C-order flat range ``[start, stop)`` of an array of ``shape`` into hyperslabs.

    Yields ``(selection, a, b)``: ``arr[selection]`` (a box) holds the flat points ``a..b-1``
    in C order.  At most ``2*len(shape) - 1`` boxes.
    """
    if start >= stop:
        return
    if len(shape) == 1:
        yield (slice(start, stop),), start, stop
        return
    inner = int(np.prod(shape[1:], dtype=np.int64))
    i0, r0 = divmod(start, inner)
    i1, r1 = divmod(stop, inner)  # rows i0..i1-1 full-or-partial, row i1 partial (r1 points)
    if i0 == i1:  # within one row
        for sel, a, b in flat_range_selections(r0, r1, shape[1:]):
            yield (slice(i0, i0 + 1),) + sel, a + i0 * inner, b + i0 * inner
        return
    full0 = i0
    if r0:  # partial head row
        for sel, a, b in flat_range_selections(r0, inner, shape[1:]):
            yield (slice(i0, i0 + 1),) + sel, a + i0 * inner, b + i0 * inner
        full0 = i0 + 1
    if i1 > full0:  # full rows
        yield ((slice(full0, i1),) + tuple(slice(0, s) for s in shape[1:]),
               full0 * inner, i1 * inner)
    if r1:  # partial tail row
        for sel, a, b in flat_range_selections(0, r1, shape[1:]):
            yield (slice(i1, i1 + 1),) + sel, a + i1 * inner, b + i1 * inner


def selection_shape(sel: tuple[slice, ...]) -> tuple[int, ...]:
    return tuple(s.stop - s.start for s in sel)
