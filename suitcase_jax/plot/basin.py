"""Categorical basin maps: the outcome of every cell of a 2-D slice, one fixed colour each."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..model.statics import beta_overturn, beta_tip
from ..schema import label_of
from .boundary import _contour_indicator, stable_indicator
from .colors import (
    BOUNDARY_COLOR,
    FILL_COLOR,
    FILL_NAME,
    OUTCOME_COLORS,
    UNKNOWN_COLOR,
    codes_to_rgba,
)
from .data import axis_label, names_of, outcome_codes, prepare_2d


def cell_edges(centers: np.ndarray) -> np.ndarray:
    """Cell edges around sorted cell centres: midpoints inside, half a step beyond the ends."""
    c = np.asarray(centers, float)
    if c.size == 1:
        half = 0.5 * (abs(c[0]) if c[0] != 0 else 1.0) * 0.1
        return np.array([c[0] - half, c[0] + half])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def _is_uniform(c: np.ndarray) -> bool:
    if c.size < 3:
        return True
    d = np.diff(c)
    return bool(np.allclose(d, d[0], rtol=1e-6, atol=0))


def draw_cells(ax, xv: np.ndarray, yv: np.ndarray, rgba: np.ndarray, **kw):
    """Draw an RGBA cell image (``rgba[iy, ix]``, x and y ascending) on cell centres.

    Uniform grids give an `AxesImage` (``imshow``), others a `NonUniformImage`; both end up in
    ``ax.images`` with ``get_array()[iy, ix]`` = the colour of cell (ix, iy).
    """
    from matplotlib.image import NonUniformImage

    xe, ye = cell_edges(xv), cell_edges(yv)
    if _is_uniform(xv) and _is_uniform(yv):
        im = ax.imshow(
            rgba,
            origin="lower",
            extent=(xe[0], xe[-1], ye[0], ye[-1]),
            aspect="auto",
            interpolation="nearest",
            **kw,
        )
    else:
        im = NonUniformImage(
            ax, interpolation="nearest", extent=(xe[0], xe[-1], ye[0], ye[-1]), **kw
        )
        im.set_data(xv, yv, rgba)
        ax.add_image(im)
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])
    return im


def basin_legend_handles(codes: np.ndarray, names: Mapping[int, str], show: str = "present"):
    """Legend patches for the outcomes in ``codes`` (``show="all"``: every known outcome)."""
    from matplotlib.patches import Patch

    present = {names.get(int(c), None) for c in np.unique(codes) if c >= 0}
    handles = []
    for name, color in OUTCOME_COLORS.items():
        if show == "all" or name in present:
            handles.append(Patch(facecolor=color, edgecolor="0.3", linewidth=0.5, label=name))
    if None in present:
        handles.append(Patch(facecolor=UNKNOWN_COLOR, label="unknown code"))
    if np.any(codes < 0):
        handles.append(Patch(facecolor=FILL_COLOR, edgecolor="0.3", linewidth=0.5, label=FILL_NAME))
    return handles


def plot_basin(
    data,
    x: str | None = None,
    y: str | None = None,
    *,
    sel: Mapping[str, Any] | None = None,
    abs_y: bool | str = False,
    ax=None,
    var: str = "outcome",
    legend: bool | str = True,
    boundary: bool = True,
    stable: tuple[str, ...] = ("stable",),
    boundary_kw: Mapping[str, Any] | None = None,
    title: str | None = None,
    statics: bool = True,
    **sel_kwargs,
):
    """Draw the categorical basin map of ``var`` (default ``outcome``) over axes ``x`` and ``y``.

    ``data``: an `xarray.Dataset` or a results-file path.  ``x``/``y`` default to ``v``/``beta0``
    (else the first two axes).  Other axes with several values must be picked with ``sel`` (or
    keyword arguments, e.g. ``f=0.1``); otherwise a `UserError` names the axis.  ``abs_y``: draw
    the y axis as a magnitude (True for a one-signed axis, ``"neg"``/``"pos"`` to keep one half
    of a two-signed one) — the paper's maps show |β0| against v.  ``legend``: True (outcomes
    present), ``"all"`` or False.  ``boundary``: also draw the stable/unstable boundary (contour of
    the stable indicator at 0.5, see `suitcase_jax.plot.boundary`).  ``statics``: where one axis
    is ``beta0`` of a state-L/R start, also draw the static tipping angle beta_tip(e, f) and the
    overturn limit in beta (`suitcase_jax.model.statics`) as dashed/dotted lines, if the
    slice's geometry is known (a results file's recorded config and coordinates).

    Returns the Axes; the cell image is ``ax.images[-1]`` (``get_array()[iy, ix]`` is the RGBA of
    cell (ix, iy) with x and y ascending).
    """
    import matplotlib.pyplot as plt

    ds, da, xv, yv = prepare_2d(data, x, y, var=var, sel=sel, abs_y=abs_y, **sel_kwargs)
    yname, xname = da.dims
    names = names_of(da, ds)
    codes = outcome_codes(da)
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.8), layout="constrained")
    draw_cells(ax, xv, yv, codes_to_rgba(codes, names))
    ax.set_xlabel(axis_label(da, xname))
    ax.set_ylabel(axis_label(da, yname, absolute=bool(abs_y)))
    handles = []
    if legend:
        handles = basin_legend_handles(codes, names, "all" if legend == "all" else "present")
    if boundary:
        ind = stable_indicator(codes, names, stable)
        kw = {"colors": BOUNDARY_COLOR, "linewidths": 1.8, **dict(boundary_kw or {})}
        if _contour_indicator(ax, xv, yv, ind, **kw) is not None and legend:
            from matplotlib.lines import Line2D

            handles.append(
                Line2D([], [], color=kw["colors"], lw=kw["linewidths"], label="stability boundary")
            )
    if statics:
        handles += draw_static_limits(ax, ds, da, yname, xname, abs_y, legend=bool(legend))
    if handles:
        ax.legend(
            handles=handles,
            loc="lower left",
            bbox_to_anchor=(0.0, 1.01),
            ncol=min(len(handles), 4),
            fontsize="small",
            frameon=False,
            borderaxespad=0.0,
            handlelength=1.5,
        )
    fixed = {k: v for k, v in da.coords.items() if k not in da.dims and np.ndim(v.values) == 0}
    if title is None and fixed:
        title = ", ".join(_fixed_text(k, v) for k, v in fixed.items())
    if title:
        ax.set_title(title, fontsize="small", loc="right", pad=2 if handles else 6)
    return ax


STATIC_STYLE: dict[str, dict[str, Any]] = {
    "beta_tip": dict(color="0.15", ls="--", lw=1.2, label="static tipping angle β_tip"),
    "beta_overturn": dict(color="0.15", ls=":", lw=1.4, label="overturn limit (|α| = α_over)"),
}


def slice_geometry(ds, da) -> dict[str, Any] | None:
    """l, h, b, e, f, alpha_over of a 2-D slice (its scalar coordinates, else the recorded
    config) and the sweep's mode; None when a value is unknown or varies over the slice's axes."""
    try:
        cfg = json.loads(ds.attrs["config"])
    except (KeyError, TypeError, ValueError):
        return None
    out = {}
    for n in ("l", "h", "b", "e", "f", "alpha_over"):
        if n in da.dims:
            return None
        if n in da.coords and np.ndim(da.coords[n].values) == 0:
            out[n] = float(da.coords[n].values)
        elif cfg.get("params", {}).get(n) is not None:
            out[n] = float(cfg["params"][n])
        else:
            return None
    out["mode"] = cfg.get("sweep", {}).get("mode", "L")
    return out


def draw_static_limits(ax, ds, da, yname, xname, abs_y, legend=True):
    """beta_tip and the overturn limit as lines across a map with a beta0 axis (see plot_basin).

    Returns legend handles (empty if nothing was drawn).
    """
    if "beta0" not in (yname, xname):
        return []
    geo = slice_geometry(ds, da)
    if geo is None:
        return []
    mode = geo.pop("mode")
    if mode not in ("L", "R"):
        return []
    alpha = geo.pop("alpha_over")
    sign = -1.0 if mode == "L" else 1.0  # state R mirrors state L
    vals = {
        "beta_tip": abs(beta_tip(**geo)),
        "beta_overturn": abs(beta_overturn(**geo, alpha_over=alpha)),
    }
    lim = ax.get_ylim() if yname == "beta0" else ax.get_xlim()
    handles = []
    from matplotlib.lines import Line2D

    for key, val in vals.items():
        if not np.isfinite(val):
            continue
        pos = val if (yname == "beta0" and abs_y) else sign * val
        if not (min(lim) <= pos <= max(lim)):
            continue
        line = (ax.axhline if yname == "beta0" else ax.axvline)(
            pos, **{k: v for k, v in STATIC_STYLE[key].items() if k != "label"}
        )
        line.set_gid(key)
        if legend:
            handles.append(Line2D([], [], **STATIC_STYLE[key]))
    return handles


def _fixed_text(name, coord) -> str:
    val = coord.values
    units = coord.attrs.get("units", "")
    units = "" if units in ("", "1") else f" {units}"
    if np.asarray(val).dtype.kind in "fiu":
        return f"{name} = {float(val):g}{units}"
    return f"{name} = {val}{units}"


def plot_map(
    data,
    var: str,
    x: str | None = None,
    y: str | None = None,
    *,
    sel: Mapping[str, Any] | None = None,
    abs_y: bool | str = False,
    ax=None,
    cmap: str = "viridis",
    colorbar: bool = True,
    **sel_kwargs,
):
    """A continuous diagnostic (``t_outcome``, ``max_roll``, ...) as a colour map over x and y."""
    import matplotlib.pyplot as plt

    ds, da, xv, yv = prepare_2d(data, x, y, var=var, sel=sel, abs_y=abs_y, **sel_kwargs)
    yname, xname = da.dims
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.8), layout="constrained")
    mesh = ax.pcolormesh(
        cell_edges(xv), cell_edges(yv), np.asarray(da.values, float), cmap=cmap, shading="flat"
    )
    ax.set_xlabel(axis_label(da, xname))
    ax.set_ylabel(axis_label(da, yname, absolute=bool(abs_y)))
    if colorbar:
        units = da.attrs.get("units")
        label = (
            da.attrs["long_name"] + (f" [{units}]" if units and units != "1" else "")
            if "long_name" in da.attrs
            else label_of(var)
        )
        ax.figure.colorbar(mesh, ax=ax, label=label)
    return ax
