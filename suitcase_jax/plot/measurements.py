"""Measured points over a simulated boundary (the paper's Fig. 9: red dots, blue line).

The experiments perturbed the suitcase with a cylindrical obstacle of diameter d0, taken as
proportional to the initial tilt: d0 = K·|β0|.  A measurement CSV has a column ``v`` and a column
``beta0`` (rad) or ``d0`` (obstacle diameter), optionally with units in brackets in the header
(``d0 [mm]``).  Comment lines may state the proportionality: ``# K = 100`` and
``# d0_units = mm`` (K in d0-units per rad).  Arguments given to the functions win over them.

Example::

    # K = 100
    # d0_units = mm
    v,d0 [mm]
    0.5,30
    1.0,22
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import UserError
from .basin import plot_basin
from .boundary import plot_boundary
from .colors import BOUNDARY_COLOR, MEASUREMENT_COLOR
from .data import axis_label, prepare_2d


@dataclasses.dataclass
class Measurements:
    """Measured points: speeds ``v`` [m/s], tilt magnitude ``beta0`` [rad] (None if only d0 was
    given and no K), obstacle diameters ``d0`` (None if not given), ``K`` (d0 units per rad) and
    ``d0_units``; ``columns`` holds every column of the file by name."""

    v: np.ndarray
    beta0: np.ndarray | None
    d0: np.ndarray | None
    K: float | None = None
    d0_units: str = "mm"
    columns: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    def beta_abs(self) -> np.ndarray:
        """|β0| of each point (from d0/K if the file gave d0 only)."""
        if self.beta0 is not None:
            return np.abs(self.beta0)
        if self.K is None:
            raise UserError(
                "measurements give d0 only: state the proportionality K "
                "(d0 = K·|beta0|) to place them on a beta0 axis"
            )
        assert self.d0 is not None  # read_measurements gives beta0, d0 or both
        return np.abs(self.d0) / self.K

    def d0_values(self) -> np.ndarray:
        """d0 of each point (from K·|β0| if the file gave β0 only)."""
        if self.d0 is not None:
            return np.asarray(self.d0, float)
        if self.K is None:
            raise UserError("measurements give beta0 only: state K to convert them to d0")
        assert self.beta0 is not None  # read_measurements gives beta0, d0 or both
        return self.K * np.abs(self.beta0)


_HEADER = re.compile(r"^\s*([^\[\]]+?)\s*(?:\[([^\]]*)\])?\s*$")
_META = re.compile(r"^#\s*(\w+)\s*[=:]\s*(.+?)\s*$")


def read_measurements(
    path_or_text, *, K: float | None = None, d0_units: str | None = None
) -> Measurements:
    """Read a measurement CSV (path, or the CSV text itself if it contains a newline)."""
    if isinstance(path_or_text, (str, os.PathLike)) and "\n" not in str(path_or_text):
        path = os.fspath(path_or_text)
        if not os.path.exists(path):
            raise UserError(f"measurement file {path!r} does not exist")
        with open(path, newline="", encoding="utf-8") as fh:
            text = fh.read()
        where = path
    else:
        text, where = str(path_or_text), "<text>"
    meta: dict[str, str] = {}
    rows = []
    for line in text.splitlines():
        if line.lstrip().startswith("#"):
            m = _META.match(line.strip())
            if m:
                meta[m.group(1)] = m.group(2)
        elif line.strip():
            rows.append(line)
    if not rows:
        raise UserError(f"measurement file {where!r} has no header line")
    table = list(csv.reader(io.StringIO("\n".join(rows))))
    header, body = table[0], table[1:]
    names, units = [], {}
    for col in header:
        m = _HEADER.match(col)
        name = (m.group(1) if m else col).strip()
        names.append(name)
        if m and m.group(2):
            units[name] = m.group(2).strip()
    columns: dict[str, np.ndarray] = {}
    for j, name in enumerate(names):
        try:
            columns[name] = np.array([float(r[j]) for r in body if len(r) > j], float)
        except ValueError as exc:
            raise UserError(f"measurement file {where!r}, column {name!r}: {exc}") from None
    if "v" not in columns:
        raise UserError(
            f"measurement file {where!r} has no column 'v' (columns: {', '.join(names)})"
        )
    beta = next((columns[k] for k in ("beta0", "|beta0|", "beta0_abs") if k in columns), None)
    d0 = columns.get("d0")
    if beta is None and d0 is None:
        raise UserError(
            f"measurement file {where!r} needs a column 'beta0' or 'd0' "
            f"(columns: {', '.join(names)})"
        )
    if K is None and "K" in meta:
        try:
            K = float(meta["K"].split()[0])
        except ValueError:
            raise UserError(
                f"measurement file {where!r}: K = {meta['K']!r} is not a number"
            ) from None
    if K is not None and not (np.isfinite(K) and K > 0):
        raise UserError(f"proportionality K = {K!r} must be a positive number")
    units_d0 = d0_units or units.get("d0") or meta.get("d0_units") or "mm"
    return Measurements(
        v=columns["v"],
        beta0=beta,
        d0=d0,
        K=None if K is None else float(K),
        d0_units=units_d0,
        columns=columns,
    )


def add_d0_axis(ax, K: float, d0_units: str = "mm", label: str | None = None):
    """A secondary right-hand y axis in obstacle-diameter units: d0 = K·y (y = |β0| in rad)."""
    if not (K and np.isfinite(K) and K > 0):
        raise UserError(f"proportionality K = {K!r} must be a positive number")
    K = float(K)
    sec = ax.secondary_yaxis("right", functions=(lambda b: K * b, lambda d: d / K))
    sec.set_ylabel(label or f"obstacle diameter d₀ = K·|β₀| [{d0_units}]")
    return sec


def plot_measurements(
    ax,
    measurements,
    *,
    K: float | None = None,
    d0_units: str | None = None,
    secondary: bool = True,
    color=MEASUREMENT_COLOR,
    label: str | None = None,
    marker: str = "o",
    size: float = 36.0,
):
    """Draw measured points (red dots) on ``ax`` at (v, |β0|); add the d0 axis if K is known.

    ``measurements``: a `Measurements`, or a path/CSV text for `read_measurements`.
    Returns the secondary axis (or None).
    """
    m = (
        measurements
        if isinstance(measurements, Measurements)
        else read_measurements(measurements, K=K, d0_units=d0_units)
    )
    if K is not None:
        m = dataclasses.replace(m, K=float(K))
    if d0_units is not None:
        m = dataclasses.replace(m, d0_units=d0_units)
    if label is None:
        label = "measurement" + (f" (d₀ = {m.K:g} {m.d0_units}/rad · |β₀|)" if m.K else "")
    ax.scatter(
        m.v,
        m.beta_abs(),
        s=size,
        c=color,
        marker=marker,
        edgecolors="k",
        linewidths=0.5,
        zorder=5,
        label=label,
    )
    if secondary and m.K is not None:
        return add_d0_axis(ax, m.K, m.d0_units)
    return None


def plot_comparison(
    data,
    measurements,
    *,
    K: float | None = None,
    d0_units: str | None = None,
    x: str | None = None,
    y: str | None = None,
    sel: Mapping[str, Any] | None = None,
    abs_y: bool | str = True,
    ax=None,
    show_map: bool = True,
    legend: bool = True,
    **sel_kwargs,
):
    """The paper's Fig. 9: simulated map and boundary (blue) with measured points (red dots) and
    a right-hand axis in d0 units.  Returns ``(ax, secondary_axis_or_None)``."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.8), layout="constrained")
    if show_map:
        plot_basin(
            data, x, y, sel=sel, abs_y=abs_y, ax=ax, legend=False, boundary=False, **sel_kwargs
        )
    plot_boundary(
        data,
        x,
        y,
        sel=sel,
        abs_y=abs_y,
        ax=ax,
        color=BOUNDARY_COLOR,
        label="simulation: stability boundary",
        **sel_kwargs,
    )
    if not show_map:
        _, da, xv, yv = prepare_2d(data, x, y, sel=sel, abs_y=abs_y, **sel_kwargs)
        ax.set_xlabel(axis_label(da, da.dims[1]))
        ax.set_ylabel(axis_label(da, da.dims[0], absolute=bool(abs_y)))
        ax.set_xlim(xv[0], xv[-1])
        ax.set_ylim(yv[0], yv[-1])
    sec = plot_measurements(ax, measurements, K=K, d0_units=d0_units)
    if legend:
        ax.legend(loc="upper right", fontsize="small", framealpha=0.9)
    return ax, sec
