"""Synthetic results Datasets with the results-file conventions, for tests, docs and demos.

They are not physics: the outcome follows a rule given by the caller.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from ..outcomes import OUTCOMES

AXIS_ATTRS: dict[str, dict[str, str]] = {
    "v": {"units": "m/s", "long_name": "towing speed"},
    "beta0": {"units": "rad", "long_name": "initial tilt"},
    "omega0": {"units": "rad/s", "long_name": "initial tilt rate"},
    "psi0": {"units": "rad", "long_name": "initial L/R coordinate psi0"},
    "chi0": {"units": "rad", "long_name": "initial heading chi0"},
    "f": {"units": "m", "long_name": "centre of mass offset normal to the A-L-R plane"},
    "e": {"units": "m", "long_name": "centre of mass distance from the axle"},
}


def synthetic_results(axes: Mapping[str, np.ndarray], rule: Callable[..., np.ndarray]):
    """A Dataset over ``axes`` (name -> 1-D values, in order) whose ``outcome`` is
    ``rule(**grids)`` (integer codes of `OUTCOMES`, -1 = not computed), with the usual
    diagnostics (``t_outcome``, ``max_roll``, ``max_heading``, ``impacts_L``, ``impacts_R``)."""
    import xarray as xr

    names = list(axes)
    vals = [np.asarray(axes[n], float) for n in names]
    grids = dict(zip(names, np.meshgrid(*vals, indexing="ij")))
    outcome = np.asarray(rule(**grids)).astype(np.int8)
    if outcome.shape != tuple(v.size for v in vals):
        outcome = np.broadcast_to(outcome, tuple(v.size for v in vals)).astype(np.int8)
    coords = {
        n: (n, v, AXIS_ATTRS.get(n, {"units": "1", "long_name": n})) for n, v in zip(names, vals)
    }
    beta = np.abs(grids.get("beta0", np.zeros(outcome.shape)))
    ds = xr.Dataset(
        {
            "outcome": (
                names,
                outcome,
                {
                    "long_name": "outcome of the trajectory",
                    "flag_values": np.arange(len(OUTCOMES), dtype=np.int8),
                    "flag_meanings": " ".join(OUTCOMES),
                },
            ),
            "t_outcome": (
                names,
                np.where(outcome >= 0, 1.0 + beta, np.nan),
                {"units": "s", "long_name": "time of the outcome"},
            ),
            "max_roll": (names, 1.5 * beta, {"units": "rad", "long_name": "maximum |roll|"}),
            "max_heading": (names, 0.5 * beta, {"units": "rad", "long_name": "maximum |heading|"}),
            "impacts_L": (names, np.zeros(outcome.shape, np.int32), {"long_name": "impacts L"}),
            "impacts_R": (names, (outcome != 0).astype(np.int32), {"long_name": "impacts R"}),
        },
        coords=coords,
        attrs={"title": "synthetic results (not physics)"},
    )
    return ds


def demo_results():
    """A small paper-like demo map: stable where |β0| < 0.3 − 0.05 v plus a stable loop, three
    f values with boundaries shifted down as f grows, some jackknifed and undecided cells."""
    v = np.linspace(0.2, 3.0, 57)
    beta0 = -np.linspace(0.0, 0.4, 81)
    f = np.array([0.05, 0.1, 0.15])

    def rule(v, beta0, f):
        b = np.abs(beta0)
        edge = 0.3 - 0.05 * v - 0.8 * (f - 0.05)
        loop = ((v - 1.6) / 0.35) ** 2 + ((b - (edge + 0.07)) / 0.03) ** 2 < 1.0
        out = np.where((b < edge) | (loop & (f < 0.07)), 0, 1)
        out = np.where((out == 1) & (v > 2.5) & (b < edge + 0.06), 2, out)
        out = np.where((out == 1) & (np.abs(b - edge) < 0.004), 3, out)
        return out

    return synthetic_results({"v": v, "beta0": beta0, "f": f}, rule)
