"""The uncertainty fraction f(eps) of a basin map on log-log axes, with its power-law fit.

`plot_uncertainty` draws one or more `basins.fractal.Uncertainty` results (anything with the
attributes ``eps``, ``f``, ``fit``, ``alpha``, ``intercept``, ``ci_bootstrap``): the measured
fractions as dots, the fitted line f = exp(intercept) eps^alpha over the fitted range, and the
slope-1 line of a smooth boundary through the first fitted point, for comparison.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .colors import BOUNDARY_CYCLE


def plot_uncertainty(
    results,
    ax=None,
    *,
    unit: str = "cells",
    scale: float = 1.0,
    smooth_reference: bool = True,
    title: str | None = None,
):
    """f(eps) of `results` (one result, or a mapping label -> result) with the fits.

    ``scale`` multiplies eps for the x axis (e.g. the grid spacing, with ``unit`` its units).
    Returns the Axes.
    """
    import matplotlib.pyplot as plt

    items = results.items() if isinstance(results, Mapping) else [("", results)]
    if ax is None:
        _, ax = plt.subplots(figsize=(5.6, 4.2), layout="constrained")
    for n, (label, u) in enumerate(items):
        color = BOUNDARY_CYCLE[n % len(BOUNDARY_CYCLE)]
        eps = np.asarray(u.eps, float) * scale
        f = np.asarray(u.f, float)
        fit = np.asarray(u.fit, bool)
        lo, hi = u.ci_bootstrap
        name = f"{label}: " if label else ""
        ax.loglog(
            eps[fit],
            f[fit],
            "o",
            color=color,
            ms=4,
            label=f"{name}α = {u.alpha:.3f} [{lo:.3f}, {hi:.3f}]",
        )
        if (~fit).any():
            ax.loglog(
                eps[~fit],
                np.where(f[~fit] > 0, f[~fit], np.nan),
                "o",
                mfc="none",
                color=color,
                ms=4,
            )
        e = np.geomspace(eps[fit].min(), eps[fit].max(), 50)
        ax.loglog(e, np.exp(u.intercept) * (e / scale) ** u.alpha, "-", color=color, lw=1.2)
        if smooth_reference:
            e0, f0 = eps[fit][0], f[fit][0]
            ax.loglog(
                e,
                f0 * (e / e0),
                ":",
                color=color,
                lw=0.9,
                label="slope 1 (smooth boundary)" if n == 0 else None,
            )
    lo, hi = ax.get_ylim()
    ax.set_ylim(lo, min(hi, 1.0))
    ax.set_xlabel(f"ε [{unit}]")
    ax.set_ylabel("f(ε): fraction of ε-uncertain pairs")
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize="small")
    if title:
        ax.set_title(title, fontsize="small")
    return ax
