"""Reading results files and cutting 2-D slices out of them (shared by every plot).

Conventions of a results file (the sweep layer writes them): one dimension per sweep axis with a
1-D coordinate variable carrying ``units``/``long_name``; the variable ``outcome`` holds int8
codes with ``flag_values``/``flag_meanings``; a negative code marks cells not computed yet (the
files hold the netCDF int8 fill value -127 there; a NaN, should a reader have decoded a
``_FillValue``, becomes -1 in `outcome_codes`).  The plots treat every code < 0 alike.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import UserError
from ..io import hdf5
from ..io.paths import check_input_file
from ..schema import INITIAL
from .colors import code_names

#: symbols of the usual sweep axes, for axis labels (initial conditions: from the schema)
SYMBOLS: dict[str, str] = {
    "v": "v",
    "f": "f",
    "e": "e",
    "h": "h",
    "l": "l",
    "b": "b",
    "m": "m",
    "k": "k",
    "zeta": "ζ",
    "mu": "μ",
    **{c.name: c.symbol for c in INITIAL},
}

#: short axis names for figures (a file's long_name is a full sentence)
SHORT_NAMES: dict[str, str] = {
    "v": "towing speed",
    **{c.name: c.short_name for c in INITIAL},
    "e": "centre of mass along the length",
    "f": "centre of mass off the wheel plane",
    "h": "towing height",
    "l": "length",
    "b": "half track",
    "m": "mass",
}


def open_results(path: str | os.PathLike):
    """Open a results file as an `xarray.Dataset` (engine h5netcdf); UserError if unreadable.

    A suitcase_jax sweep file is checked first (`io.hdf5.check_results`: layout and
    attributes against their digest, config hash, done mask, the outcome codes of done tiles
    and their checksums), so a damaged one is one error line, not a wrong picture."""
    import xarray as xr

    path = os.fspath(check_input_file(path, "results file"))
    hdf5.screen(path, "results file")  # before anything here parses the file
    if _is_sweep_file(path):
        hdf5.check_results(path, "results file", screened=True)
    try:
        return xr.open_dataset(path, engine="h5netcdf")
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad input file
        raise UserError(
            f"cannot read results file {path!r}: {' '.join(str(exc).split())}"
        ) from None


def _is_sweep_file(path: str) -> bool:
    """Whether `path` says it is a sweep file (HDF5 with a suitcase_jax.sweep format);
    unreadable files are left to the reader's own error."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            fmt = f.attrs.get("file_format")
    except Exception:  # noqa: BLE001 - not HDF5, or damaged: xarray says which
        return False
    return (
        isinstance(fmt, str) and fmt.startswith("suitcase_jax.sweep/") or fmt in hdf5.SWEEP_FORMATS
    )


def as_dataset(data):
    """A Dataset from a Dataset or a path (str / PathLike)."""
    if isinstance(data, (str, os.PathLike)):
        return open_results(data)
    return data


def default_axes(
    ds, x: str | None = None, y: str | None = None, var: str = "outcome"
) -> tuple[str, str]:
    """The (x, y) axes to draw: ``v`` and ``beta0`` when present, else the first two dims.

    Dimensions of length 1 are skipped when choosing defaults.  A given axis is checked.
    """
    dims = list(_var(ds, var).dims)
    for name in (x, y):
        if name is not None and name not in dims:
            raise UserError(
                f"axis {name!r} is not in the results; available axes: "
                f"{', '.join(dims) or '(none)'}"
            )
    if x is not None and x == y:
        raise UserError(f"x and y are the same axis {x!r}")
    sized = [d for d in dims if _var(ds, var).sizes[d] > 1] or dims
    if x is None:
        x = "v" if "v" in dims and y != "v" else next((d for d in sized if d != y), None)
    if y is None:
        y = (
            "beta0"
            if "beta0" in dims and x != "beta0"
            else next((d for d in sized if d != x), None)
        )
    if x is None or y is None:
        raise UserError(
            f"the results have fewer than two axes ({', '.join(dims) or 'none'}); a map needs two"
        )
    return x, y


def _var(ds, var: str):
    if hasattr(ds, "data_vars"):
        if var not in ds.variables:
            raise UserError(
                f"variable {var!r} is not in the results; available: "
                f"{', '.join(map(str, ds.data_vars))}"
            )
        return ds[var]
    return ds  # already a DataArray


def _match_value(coord, value: Any, name: str):
    """Coordinate value equal to ``value`` (close, for floats); UserError naming the value."""
    values = np.asarray(coord.values)
    if values.dtype.kind in "fiu":
        try:
            fval = float(value)
        except (TypeError, ValueError):
            raise UserError(f"value {value!r} for axis {name!r} is not a number") from None
        hit = np.flatnonzero(np.isclose(values, fval, rtol=1e-6, atol=1e-12))
        if hit.size == 0:
            shown = ", ".join(f"{v:g}" for v in values[:12]) + (", ..." if values.size > 12 else "")
            raise UserError(f"value {value!r} is not on axis {name!r}; its values: {shown}")
        return values[hit[0]]
    if value not in list(values):
        raise UserError(f"value {value!r} is not on axis {name!r}; its values: {list(values)[:12]}")
    return value


def select(ds, sel: Mapping[str, Any] | None = None, var: str | None = None):
    """``ds.sel`` with checks: each name must be an axis and each value one of its values."""
    sel = dict(sel or {})
    obj = ds if var is None else _var(ds, var)
    picks = {}
    for name, value in sel.items():
        if name not in obj.dims:
            raise UserError(
                f"axis {name!r} (in a selection) is not in the results; available "
                f"axes: {', '.join(map(str, obj.dims))}"
            )
        if name in obj.coords:
            picks[name] = _match_value(obj[name], value, name)
        else:
            try:
                idx = int(value)
            except (TypeError, ValueError):
                raise UserError(
                    f"axis {name!r} has no coordinate; select it by index, got {value!r}"
                ) from None
            obj = obj.isel({name: idx})
    return obj.sel(picks) if picks else obj


def select_2d(
    ds,
    x: str | None = None,
    y: str | None = None,
    *,
    var: str = "outcome",
    sel: Mapping[str, Any] | None = None,
    **sel_kwargs,
):
    """The 2-D `DataArray` ``var`` with dims ``(y, x)`` after selecting the other axes.

    Other axes of length 1 are dropped; an axis with several values left unselected raises a
    `UserError` naming it.
    """
    sel = {**dict(sel or {}), **sel_kwargs}
    x, y = default_axes(ds, x, y, var)
    for name in (x, y):
        if name in sel:
            raise UserError(f"axis {name!r} is drawn on the map and cannot also be selected")
    da = select(_var(ds, var), sel)
    for d in [d for d in da.dims if d not in (x, y)]:
        if da.sizes[d] == 1:
            da = da.isel({d: 0})
        else:
            vals = da[d].values if d in da.coords else np.arange(da.sizes[d])
            shown = ", ".join(
                f"{v:g}" if np.ndim(v) == 0 and np.asarray(v).dtype.kind in "fiu" else str(v)
                for v in vals[:8]
            ) + (", ..." if len(vals) > 8 else "")
            raise UserError(
                f"axis {d!r} has {da.sizes[d]} values ({shown}); choose one with "
                f"--sel {d}=VALUE (or sel={{'{d}': VALUE}})"
            )
    return da.transpose(y, x)


def coord_values(da, name: str) -> np.ndarray:
    if name in da.coords:
        return np.asarray(da[name].values, float)
    return np.arange(da.sizes[name], dtype=float)


def outcome_codes(da) -> np.ndarray:
    """Integer codes of an outcome DataArray; the fill (-127 in files) stays negative, a NaN
    (decoded fill) becomes -1."""
    a = np.asarray(da.values)
    if a.dtype.kind == "f":
        return np.where(np.isfinite(a), a, -1).astype(np.int64)
    return a.astype(np.int64)


def names_of(da, ds=None) -> dict[int, str]:
    """Code -> outcome name for an outcome variable (its flag attributes, or the defaults)."""
    attrs = dict(getattr(da, "attrs", {}))
    if (
        ("flag_values" not in attrs or "flag_meanings" not in attrs)
        and ds is not None
        and hasattr(ds, "data_vars")
        and "outcome" in ds
    ):
        attrs = {**ds["outcome"].attrs, **attrs}
    return code_names(attrs.get("flag_values"), attrs.get("flag_meanings"))


def stable_codes(names: Mapping[int, str], stable=("stable",)) -> list[int]:
    return [c for c, n in names.items() if n in tuple(stable)]


def fold_abs(
    values: np.ndarray, name: str, mode: bool | str = True
) -> tuple[np.ndarray, np.ndarray]:
    """Indices and |values| for drawing an axis as a magnitude, sorted ascending.

    ``mode``: True (the axis must be one-signed; zero allowed), ``"neg"`` or ``"pos"`` (keep
    only that half, zero included).  Returns ``(index, abs_values)``.
    """
    values = np.asarray(values, float)
    if mode is True:
        if np.any(values < 0) and np.any(values > 0):
            raise UserError(
                f"axis {name!r} has values of both signs; |{name}| would fold two "
                f"halves onto one another: select a half (abs_y='neg' or 'pos', "
                f"or --sel on a one-signed file)"
            )
        keep = np.arange(values.size)
    elif mode in ("neg", "pos"):
        keep = np.flatnonzero(values <= 0) if mode == "neg" else np.flatnonzero(values >= 0)
        if keep.size == 0:
            half = "negative" if mode == "neg" else "positive"
            raise UserError(f"axis {name!r} has no {half} values")
    else:
        raise UserError(f"abs mode {mode!r} is not one of True, 'neg', 'pos'")
    order = keep[np.argsort(np.abs(values[keep]), kind="stable")]
    return order, np.abs(values[order])


def axis_label(da, name: str, absolute: bool = False) -> str:
    """``long_name [units]`` from the coordinate's attributes, ``|symbol| [units]`` for |axis|."""
    attrs = dict(da[name].attrs) if name in da.coords else {}
    units = attrs.get("units")
    sym = SYMBOLS.get(name, name)
    long = SHORT_NAMES.get(name, attrs.get("long_name"))
    if absolute:
        text = f"|{sym}|" if not long else f"{long} |{sym}|"
    else:
        text = f"{long} {sym}" if long and long != name else sym
    return f"{text} [{units}]" if units and units != "1" else text


def prepare_2d(data, x=None, y=None, *, var="outcome", sel=None, abs_y=False, **sel_kwargs):
    """Everything a map needs: ``(da, xv, yv, values_2d)`` with y ascending (folded if abs_y).

    ``values_2d`` is indexed ``[iy, ix]``; x is sorted ascending too.
    """
    ds = as_dataset(data)
    da = select_2d(ds, x, y, var=var, sel=sel, **sel_kwargs)
    yname, xname = da.dims
    xv = coord_values(da, xname)
    yv = coord_values(da, yname)
    xo = np.argsort(xv, kind="stable")
    if abs_y:
        yo, yv = fold_abs(yv, yname, abs_y)
    else:
        yo = np.argsort(yv, kind="stable")
        yv = yv[yo]
    da = da.isel({yname: yo, xname: xo})
    return ds, da, xv[xo], yv
