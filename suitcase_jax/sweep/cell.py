"""One cell of a results file as a trajectory: the inputs of the grid point nearest to given
coordinates, rebuilt from the file's own resolved config (what `plot.explore` and
``suitcase-jax simulate --from RESULTS.h5 --cell v=1.2,beta0=-0.3`` simulate).

The resolved config (`config.resolve_config`, recorded in every results file) lists every axis
value and every fixed parameter, with the derived damping and inertias made explicit where
they are one number (``None`` where they vary along an axis: derived again here from the
cell's values, as the sweep derived them).  So the cell's `Params` are the sweep's, value for
value.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ..errors import UserError, parse_assignment
from ..model.params import FIELDS, Params
from ..schema import INITIAL_NAMES, units_of
from .config import FORMAT, INTEGRATION_FIELDS


@dataclasses.dataclass(frozen=True)
class Cell:
    """The grid point of a results file nearest to the asked coordinates."""

    index: tuple[int, ...]  # multi-index into the file's axes (file order)
    coords: dict[str, Any]  # the cell's value on every axis
    asked: dict[str, Any]  # the coordinates given
    params: Params  # the cell's parameters (the sweep's, value for value)
    mode: str  # start state L, R or B
    initial: dict[str, float]  # beta0, omega0 and psi0 or chi0 (the file's angle)

    def simulate_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of `suitcase_jax.simulate` for this cell."""
        return {"params": self.params, "mode": self.mode, **self.initial}

    def label(self) -> str:
        """``v = 1.2, beta0 = -0.3`` (the cell's values on the axes with more than one)."""
        return ", ".join(f"{k} = {_fmt(v)}" for k, v in self.coords.items())


def _fmt(v: Any) -> str:
    return str(v).lower() if isinstance(v, (bool, np.bool_)) else f"{float(v):.6g}"


def _range_text(name: str, values: np.ndarray) -> str:
    if values.dtype == bool:
        return f"{name} in {{{', '.join(_fmt(v) for v in dict.fromkeys(values.tolist()))}}}"
    units = units_of(name)
    units = "" if units in ("1", "") else f" {units}"
    return f"{name} = {_fmt(values.min())} .. {_fmt(values.max())}{units} ({values.size} values)"


def parse_cell(text: str) -> dict[str, Any]:
    """``"v=1.2,beta0=-0.3"`` -> {"v": 1.2, "beta0": -0.3} (UserError naming a bad piece)."""
    out: dict[str, Any] = {}
    for piece in str(text).split(","):
        if not piece.strip():
            raise UserError(f"--cell {text!r}: empty item; give NAME=VALUE,NAME=VALUE")
        k, v = parse_assignment(piece)
        if k in out:
            raise UserError(f"--cell {text!r}: {k!r} given twice")
        out[k] = v
    return out


def _nearest(name: str, values: np.ndarray, x: Any) -> int:
    """Index of the axis value nearest to x; UserError if x lies outside the axis (beyond half a
    cell past its first or last value: the edge of the map's cells)."""
    if values.dtype == bool:
        if not isinstance(x, (bool, np.bool_)):
            raise UserError(f"cell {name}={x!r}: the axis {name} holds true/false")
        hits = np.flatnonzero(values == bool(x))
        if not hits.size:
            raise UserError(
                f"cell {name}={_fmt(x)} is not on the file's axis {_range_text(name, values)}"
            )
        return int(hits[0])
    if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise UserError(f"cell {name}={x!r} is not a number")
    x = float(x)
    if not math.isfinite(x):
        raise UserError(f"cell {name}={x!r} is not a finite number")
    vals = values.astype(float)
    srt = np.sort(vals)
    gap = np.diff(srt) if srt.size > 1 else np.array([0.0])
    lo = srt[0] - gap[0] / 2
    hi = srt[-1] + gap[-1] / 2
    tol = 1e-9 * max(1.0, abs(srt[0]), abs(srt[-1]))
    if not lo - tol <= x <= hi + tol:
        raise UserError(
            f"cell {name}={_fmt(x)} is outside the file's axis {_range_text(name, values)}"
        )
    return int(np.argmin(np.abs(vals - x)))


def cell_of(resolved: dict[str, Any], **coords: Any) -> Cell:
    """The cell nearest to ``coords`` (axis name -> value) of the sweep whose resolved config is
    ``resolved``.  Every axis with more than one value must be given; a name that is no axis, or
    a value outside its axis, is a `UserError` naming the axis and its range."""
    if resolved.get("format") != FORMAT:
        raise UserError(
            f"the results file's config has format {resolved.get('format')!r}, not "
            f"{FORMAT} (an older layout, psi0 was then the heading): rerun the sweep"
        )
    axes = {a["name"]: np.asarray(a["values"]) for a in resolved["axes"]}
    unknown = [k for k in coords if k not in axes]
    if unknown:
        known = "; ".join(_range_text(n, v) for n, v in axes.items())
        raise UserError(
            f"cell {unknown[0]}={coords[unknown[0]]!r}: {unknown[0]!r} is not an axis "
            f"of the file (its axes: {known})"
        )
    missing = [n for n, v in axes.items() if n not in coords and v.size > 1]
    if missing:
        raise UserError(
            f"cell: give a value for the axis {missing[0]} "
            f"({_range_text(missing[0], axes[missing[0]])})"
        )
    index, values = [], {}
    for name, vals in axes.items():
        i = _nearest(name, vals, coords[name]) if name in coords else 0
        index.append(i)
        values[name] = vals[i].item()
    fields: dict[str, Any] = {}
    for n, v in resolved["params"].items():
        fields[n] = math.nan if v is None else v  # None: derived per cell (on an axis)
    for n in INTEGRATION_FIELDS:
        if n in resolved["integration"]:
            fields[n] = resolved["integration"][n]
    fields.update({k: v for k, v in values.items() if k in FIELDS})
    initial = {k: float(v) for k, v in resolved["initial"].items()}
    initial.update({k: float(v) for k, v in values.items() if k in INITIAL_NAMES})
    return Cell(
        index=tuple(index),
        coords=values,
        asked=dict(coords),
        params=Params(**fields),
        mode=str(resolved["sweep"]["mode"]),
        initial=initial,
    )
