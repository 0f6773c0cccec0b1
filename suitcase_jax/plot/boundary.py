"""The stable/unstable boundary of a 2-D map: crossing points per x, and contour drawing.

A boundary need not be single-valued in β0: for some speeds a larger β0 may be stable while a
smaller one is not (the paper's "blue loop" in Fig. 4).  `boundary_crossings` therefore returns,
for every x, *all* y positions where the stable/unstable label changes (midpoints between
adjacent computed cells); `plot_boundary` draws the contour of the stable indicator at level 0.5,
which closes loops by itself.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import UserError
from .colors import BOUNDARY_COLOR, BOUNDARY_CYCLE, code_names
from .data import as_dataset, axis_label, names_of, outcome_codes, prepare_2d, select, stable_codes


def stable_indicator(
    codes: np.ndarray, names: Mapping[int, str] | None = None, stable: Sequence[str] = ("stable",)
) -> np.ndarray:
    """1.0 where the outcome is stable, 0.0 where it is any other computed outcome, NaN where the
    cell is not computed (negative code)."""
    names = code_names() if names is None else names
    codes = np.asarray(codes)
    ind = np.isin(codes, stable_codes(names, stable)).astype(float)
    ind[codes < 0] = np.nan
    return ind


@dataclasses.dataclass
class Boundary:
    """Boundary crossings of a 2-D map.

    ``x``: the x values (ascending).  ``crossings[i]``: ascending y positions at ``x[i]`` where
    the label changes; ``kinds[i]``: +1 where stable lies below the crossing and unstable above
    it, -1 for the reverse.  ``xname``/``yname`` are the axes (``yname`` is the magnitude if the
    map was folded with ``abs_y``; then ``y_abs`` is True).
    """

    x: np.ndarray
    crossings: list[np.ndarray]
    kinds: list[np.ndarray]
    xname: str = "x"
    yname: str = "y"
    y_abs: bool = False

    @property
    def counts(self) -> np.ndarray:
        """Number of crossings at each x."""
        return np.array([c.size for c in self.crossings], int)

    @property
    def single_valued(self) -> bool:
        """True if every x has at most one crossing."""
        return bool(np.all(self.counts <= 1))

    def edge(self, which: str = "lowest") -> np.ndarray:
        """β0*(x): per x, the y of a stable-below/unstable-above crossing (NaN where none).

        ``which="lowest"``: the top of the lowest stable interval (the edge of the domain of
        attraction around small perturbations); ``"highest"``: the largest y with stable cells
        just below it.
        """
        if which not in ("lowest", "highest"):
            raise ValueError(f"which={which!r}; use 'lowest' or 'highest'")
        out = np.full(self.x.size, np.nan)
        for i, (c, k) in enumerate(zip(self.crossings, self.kinds)):
            up = c[k > 0]
            if up.size:
                out[i] = up[0] if which == "lowest" else up[-1]
        return out

    def points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All crossings flattened: ``(x, y, kind)`` arrays."""
        xs = np.concatenate(
            [np.full(c.size, xv) for xv, c in zip(self.x, self.crossings)] or [np.empty(0)]
        )
        ys = np.concatenate(self.crossings or [np.empty(0)])
        ks = np.concatenate(self.kinds or [np.empty(0, int)]).astype(int)
        return xs, ys, ks


def crossings_from_indicator(xv: np.ndarray, yv: np.ndarray, ind: np.ndarray, **meta) -> Boundary:
    """`Boundary` of an indicator array ``ind[iy, ix]`` (1 stable, 0 not, NaN unknown).

    y must be ascending.  Uncomputed cells are skipped: a change across a gap is placed midway
    between the two computed cells around it.
    """
    yv = np.asarray(yv, float)
    crossings, kinds = [], []
    for ix in range(ind.shape[1]):
        col = ind[:, ix]
        ok = np.flatnonzero(np.isfinite(col))
        vals, ys = col[ok], yv[ok]
        ch = np.flatnonzero(vals[1:] != vals[:-1])
        crossings.append(0.5 * (ys[ch] + ys[ch + 1]))
        kinds.append(np.where(vals[ch] > vals[ch + 1], 1, -1).astype(int))
    return Boundary(x=np.asarray(xv, float), crossings=crossings, kinds=kinds, **meta)


def boundary_crossings(
    data,
    x: str | None = None,
    y: str | None = None,
    *,
    sel: Mapping[str, Any] | None = None,
    abs_y: bool | str = False,
    var: str = "outcome",
    stable: Sequence[str] = ("stable",),
    **sel_kwargs,
) -> Boundary:
    """All stable/unstable crossings of the map of ``var`` over ``x``/``y`` (see `Boundary`).

    Arguments as `plot_basin`; ``stable`` names the outcomes counted as stable.
    """
    ds, da, xv, yv = prepare_2d(data, x, y, var=var, sel=sel, abs_y=abs_y, **sel_kwargs)
    yname, xname = da.dims
    ind = stable_indicator(outcome_codes(da), names_of(da, ds), stable)
    return crossings_from_indicator(xv, yv, ind, xname=xname, yname=yname, y_abs=bool(abs_y))


def _contour_indicator(ax, xv, yv, ind, **kw):
    """Contour of the indicator at 0.5, or None if there is no boundary to draw."""
    finite = ind[np.isfinite(ind)]
    if ind.shape[0] < 2 or ind.shape[1] < 2 or finite.size == 0 or finite.min() == finite.max():
        return None
    return ax.contour(xv, yv, np.ma.masked_invalid(ind), levels=[0.5], **kw)


def plot_boundary(
    data,
    x: str | None = None,
    y: str | None = None,
    *,
    sel: Mapping[str, Any] | None = None,
    abs_y: bool | str = False,
    ax=None,
    method: str = "contour",
    color=BOUNDARY_COLOR,
    linewidth: float = 1.8,
    label: str | None = None,
    var: str = "outcome",
    stable: Sequence[str] = ("stable",),
    **sel_kwargs,
):
    """Draw the stable/unstable boundary of one map.

    ``method="contour"`` (default): contour of the stable indicator at 0.5 (handles loops and
    multi-valued boundaries); ``"points"``: a marker at every crossing of `boundary_crossings`;
    ``"edge"``: the single-valued line `Boundary.edge("lowest")`.  Returns the artist (a
    `ContourSet`, or a `Line2D`), or None when the map has no boundary.  ``label`` is attached to
    a proxy line so that ``ax.legend()`` shows it.
    """
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    ds, da, xv, yv = prepare_2d(data, x, y, var=var, sel=sel, abs_y=abs_y, **sel_kwargs)
    yname, xname = da.dims
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.8), layout="constrained")
        ax.set_xlabel(axis_label(da, xname))
        ax.set_ylabel(axis_label(da, yname, absolute=bool(abs_y)))
        ax.set_xlim(xv[0], xv[-1])
        ax.set_ylim(yv[0], yv[-1])
    ind = stable_indicator(outcome_codes(da), names_of(da, ds), stable)
    if method == "contour":
        art = _contour_indicator(ax, xv, yv, ind, colors=[color], linewidths=linewidth)
        if art is not None and label is not None:
            ax.add_line(Line2D([], [], color=color, lw=linewidth, label=label))
        return art
    b = crossings_from_indicator(xv, yv, ind, xname=xname, yname=yname, y_abs=bool(abs_y))
    if method == "points":
        px, py, _ = b.points()
        (art,) = ax.plot(px, py, "o", ms=3, color=color, label=label, linestyle="none")
        return art
    if method == "edge":
        (art,) = ax.plot(b.x, b.edge("lowest"), "-", color=color, lw=linewidth, label=label)
        return art
    raise ValueError(f"method={method!r}; use 'contour', 'points' or 'edge'")


def plot_boundaries(
    data,
    by: str | None = None,
    x: str | None = None,
    y: str | None = None,
    *,
    sel: Mapping[str, Any] | None = None,
    abs_y: bool | str = False,
    ax=None,
    colors: Sequence[str] | None = None,
    method: str = "contour",
    legend: bool = True,
    var: str = "outcome",
    stable: Sequence[str] = ("stable",),
    **sel_kwargs,
):
    """Several boundaries in one figure (the paper's Fig. 4: one per f value).

    ``data``: a Dataset (or path) with an axis ``by`` — one boundary per value of ``by`` — or a
    mapping ``label -> Dataset/path`` (one boundary per entry; ``by`` unused).  Returns the Axes.
    """
    import matplotlib.pyplot as plt

    colors = list(colors or BOUNDARY_CYCLE)
    if isinstance(data, Mapping) and not hasattr(data, "data_vars"):
        items: list[tuple[str, Any, dict[str, Any]]] = [
            (str(k), as_dataset(v), {}) for k, v in data.items()
        ]
    else:
        ds = as_dataset(data)
        if by is None:
            raise UserError(
                "plot_boundaries needs by=AXIS (e.g. by='f') or a mapping of label -> dataset"
            )
        ds_by = select(ds, {}, var)
        if by not in ds_by.dims:
            raise UserError(
                f"axis {by!r} (by=) is not in the results; available axes: "
                f"{', '.join(map(str, ds_by.dims))}"
            )
        units = ds[by].attrs.get("units", "") if by in ds.coords else ""
        vals = ds[by].values if by in ds.coords else np.arange(ds.sizes[by])
        items = [(f"{by} = {val:g} {units}".strip(), ds, {by: val}) for val in vals]
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.8), layout="constrained")
    first = None
    for i, (label, ds_i, pick) in enumerate(items):
        _, da, xv, yv = prepare_2d(
            ds_i, x, y, var=var, sel={**dict(sel or {}), **pick}, abs_y=abs_y, **sel_kwargs
        )
        first = first or (da, xv, yv)
        plot_boundary(
            ds_i,
            x,
            y,
            sel={**dict(sel or {}), **pick},
            abs_y=abs_y,
            ax=ax,
            method=method,
            color=colors[i % len(colors)],
            label=label,
            var=var,
            stable=stable,
            **sel_kwargs,
        )
    if first is not None:
        da, xv, yv = first
        yname, xname = da.dims
        ax.set_xlabel(axis_label(da, xname))
        ax.set_ylabel(axis_label(da, yname, absolute=bool(abs_y)))
        ax.set_xlim(xv[0], xv[-1])
        ax.set_ylim(min(0.0, yv[0]) if abs_y else yv[0], yv[-1])
    if legend and items:
        ax.legend(fontsize="small")
    return ax
