"""The stable fraction against one parameter: the share of cells that are stable over the other
axes (e.g. the share of initial tilts that end in straight rolling, per speed v)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import UserError
from .colors import BOUNDARY_CYCLE
from .data import as_dataset, axis_label, names_of, outcome_codes, select, stable_codes


def stable_fraction(
    data,
    along: str,
    *,
    by: str | None = None,
    sel: Mapping[str, Any] | None = None,
    var: str = "outcome",
    stable: Sequence[str] = ("stable",),
    exclude: Sequence[str] = (),
    **sel_kwargs,
):
    """Fraction of stable cells per value of ``along`` (and of ``by``, if given) over all other
    axes, as an `xarray.DataArray` with attributes ``n_cells`` (cells counted per value, in a
    coordinate ``n_cells``).

    Cells not computed (code -1 / NaN) and cells whose outcome is in ``exclude`` (e.g.
    ``("flight_excluded",)``) are left out of the denominator; a value with no counted cell gives
    NaN.
    """
    import xarray as xr

    ds = as_dataset(data)
    da = select(ds, {**dict(sel or {}), **sel_kwargs}, var)
    for name, role in ((along, "along"), (by, "by")):
        if name is not None and name not in da.dims:
            raise UserError(
                f"axis {name!r} ({role}=) is not in the results; available axes: "
                f"{', '.join(map(str, da.dims))}"
            )
    if by is not None and by == along:
        raise UserError(f"along and by are the same axis {along!r}")
    names = names_of(da, ds)
    codes = xr.DataArray(outcome_codes(da), dims=da.dims, coords=da.coords)
    excluded = [c for c, n in names.items() if n in tuple(exclude)]
    counted = (codes >= 0) & ~codes.isin(excluded)
    is_stable = codes.isin(stable_codes(names, stable)) & counted
    keep = [d for d in (along, by) if d is not None]
    over = [d for d in da.dims if d not in keep]
    n = counted.sum(over)
    frac = (is_stable.sum(over) / n.where(n > 0)).rename("stable_fraction")
    frac = frac.assign_coords(n_cells=n)
    frac.attrs.update(
        long_name="stable fraction", units="1", stable=" ".join(stable), excluded=" ".join(exclude)
    )
    return frac.transpose(*keep)


def plot_stable_fraction(
    data,
    along: str,
    *,
    by: str | None = None,
    ax=None,
    sel: Mapping[str, Any] | None = None,
    var: str = "outcome",
    stable: Sequence[str] = ("stable",),
    exclude: Sequence[str] = (),
    colors: Sequence[str] | None = None,
    **sel_kwargs,
):
    """Plot `stable_fraction` against ``along`` (one line per value of ``by``); returns the Axes."""
    import matplotlib.pyplot as plt

    frac = stable_fraction(
        data, along, by=by, sel=sel, var=var, stable=stable, exclude=exclude, **sel_kwargs
    )
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
    colors = list(colors or BOUNDARY_CYCLE)
    xv = frac[along].values if along in frac.coords else np.arange(frac.sizes[along])
    if by is None:
        ax.plot(xv, frac.values, "o-", color=colors[0], ms=4)
    else:
        units = frac[by].attrs.get("units", "") if by in frac.coords else ""
        for i, val in enumerate(frac[by].values):
            ax.plot(
                xv,
                frac.sel({by: val}).values,
                "o-",
                ms=4,
                color=colors[i % len(colors)],
                label=f"{by} = {val:g} {units}".strip(),
            )
        ax.legend(fontsize="small")
    ax.set_xlabel(axis_label(frac, along))
    ax.set_ylabel("stable fraction")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, lw=0.3, alpha=0.5)
    return ax
