"""The sweep grid: the Cartesian product of the axes, flattened in C order and cut into tiles.

Point ``i`` of the flattened grid has the multi-index ``np.unravel_index(i, shape)``: the last
axis varies fastest.  Tile ``t`` holds the points ``[t*tile_size, min((t+1)*tile_size, n))``.
Nothing here materialises the whole grid: a tile's inputs are built from its index range.
``cfg`` is a `SweepConfig` (sweep/config.py, which imports this module).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..model.params import FIELDS, Params


def tile_range(cfg, t: int) -> tuple[int, int]:
    if not 0 <= t < cfg.n_tiles:
        raise IndexError(f"tile {t} out of range 0..{cfg.n_tiles - 1}")
    a = t * cfg.tile_size
    return a, min(a + cfg.tile_size, cfg.n_points)


def point_values(cfg, start: int, stop: int) -> dict[str, np.ndarray]:
    """Axis values of the flat points ``start..stop-1``: {axis name: array (stop-start,)}."""
    idx = np.unravel_index(np.arange(start, stop, dtype=np.int64), cfg.shape)
    return {a.name: a.values[i] for a, i in zip(cfg.axes, idx)}


def tile_inputs(cfg, t: int, *, validate: bool = True
                ) -> tuple[Params, np.ndarray, np.ndarray, np.ndarray]:
    """The `run_batch` inputs of tile ``t``: (params, beta0, omega0, angle0).

    angle0 is psi0 or chi0 as ``cfg.angle_given`` says (pass it to `run_batch` by that name).

    Fixed parameters stay scalars (broadcast by the engine); swept ones are arrays of the tile's
    length.  Raises `ParamError` when a grid point is invalid.  ``validate=False`` skips the
    `Params` checks: for a config from `resolve_config`, which validated every point once.
    """
    a, b = tile_range(cfg, t)
    n = b - a
    pts = point_values(cfg, a, b)
    fields: dict[str, Any] = dict(cfg.fixed)
    for name, vals in pts.items():
        if name in FIELDS:
            fields[name] = vals
    params = Params(**fields) if validate else Params.unchecked(**fields)
    ic = []
    for name in ("beta0", "omega0", cfg.angle_given):
        if name in pts:
            ic.append(np.asarray(pts[name], dtype=np.float64))
        else:
            ic.append(np.full(n, float(cfg.initial[name]), dtype=np.float64))
    return params, ic[0], ic[1], ic[2]
