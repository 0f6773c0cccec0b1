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
from ..schema import Initial


def tile_range(cfg, t: int) -> tuple[int, int]:
    if not 0 <= t < cfg.n_tiles:
        raise IndexError(f"tile {t} out of range 0..{cfg.n_tiles - 1}")
    a = t * cfg.tile_size
    return a, min(a + cfg.tile_size, cfg.n_points)


def point_values(cfg, start: int, stop: int) -> dict[str, np.ndarray]:
    """Axis values of the flat points ``start..stop-1``: {axis name: array (stop-start,)}."""
    idx = np.unravel_index(np.arange(start, stop, dtype=np.int64), cfg.shape)
    return {a.name: a.values[i] for a, i in zip(cfg.axes, idx)}


def tile_inputs(cfg, t: int, *, validate: bool = True) -> tuple[Params, Initial]:
    """The inputs of tile ``t``: (params, initial conditions).

    The `Initial` holds beta0, omega0 and the one angle ``cfg.angle_given`` names (psi0 or
    chi0; the other is None), each an array of the tile's length.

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
    ic = {}
    for name in ("beta0", "omega0", cfg.angle_given):
        if name in pts:
            ic[name] = np.asarray(pts[name], dtype=np.float64)
        else:
            ic[name] = np.full(n, float(cfg.initial[name]), dtype=np.float64)
    return params, Initial(**ic)
