"""Design charts: the critical speed v*(design) and the basin fraction of designs.

A *design* is a row of parameter values (e.g. (e, f, h)).  `critical_speed` gives, per design,
the lowest towing speed at which a given perturbation (e.g. beta0 = -0.15 rad) is no longer
survived: a coarse scan over a speed grid finds the first non-stable speed, and the bracket
between it and the speed before it is bisected in v to `tol` (all designs in one classifier call
per round).  It assumes stability is lost once as v rises; a design that is stable again above a
non-stable speed keeps the lowest crossing (the *first* loss of stability), and a non-stable
band thinner than the grid step can be missed.  `basin_fraction` gives, per design, the share
of a set of perturbations that end stable.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from ..errors import UserError
from ..outcomes import STABLE
from .refine import check_tol, is_stable, refine_brackets

BELOW, BRACKETED, ABOVE = -1, 0, 1


@dataclasses.dataclass
class CriticalSpeed:
    """Per design: ``vstar`` (midpoint of the final bracket; NaN unless bracketed), ``lo``/
    ``hi`` the bracket, ``status`` BRACKETED (0), BELOW (-1: not survived at the lowest speed of
    the grid, v* <= v_grid[0]) or ABOVE (+1: survived up to the highest, v* > v_grid[-1]),
    ``outcome`` the code at ``hi`` (-1 when ABOVE)."""

    vstar: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    status: np.ndarray
    outcome: np.ndarray
    evaluations: int
    rounds: int


def critical_speed(
    classify: Callable[[np.ndarray], np.ndarray],
    designs,
    v_grid,
    tol: float = 1e-2,
    *,
    stable: Sequence[int] = (STABLE,),
) -> CriticalSpeed:
    """v* of each design (rows of `designs`, (nd, p)); ``classify`` gets rows
    ``[design..., v]``; `v_grid`: ascending speeds of the coarse scan; `tol` in m/s."""
    tol = check_tol(tol)
    designs = np.asarray(designs, dtype=np.float64)
    designs = designs[:, None] if designs.ndim == 1 else designs
    v = np.asarray(v_grid, dtype=np.float64).reshape(-1)
    if v.size < 1 or np.any(np.diff(v) <= 0) or not np.all(np.isfinite(v)):
        raise UserError(f"v_grid must be finite and strictly ascending, got {v.tolist()}")
    nd, nv = designs.shape[0], v.size
    rows = np.concatenate([np.repeat(designs, nv, axis=0), np.tile(v, nd)[:, None]], axis=1)
    codes = np.asarray(classify(rows)).astype(np.int64).reshape(nd, nv)
    bad = ~is_stable(codes, stable)
    first = np.argmax(bad, axis=1)
    status = np.where(~bad.any(axis=1), ABOVE, np.where(first == 0, BELOW, BRACKETED))
    vstar = np.full(nd, np.nan)
    lo, hi = vstar.copy(), vstar.copy()
    outcome = np.where(status == BELOW, codes[:, 0], -1)
    lo[status == ABOVE] = v[-1]
    hi[status == BELOW] = v[0]
    idx = np.nonzero(status == BRACKETED)[0]
    evaluations, rounds = rows.shape[0], 0
    if idx.size:
        j = first[idx]
        a = np.concatenate([designs[idx], v[j - 1][:, None]], axis=1)
        b = np.concatenate([designs[idx], v[j][:, None]], axis=1)
        br = refine_brackets(classify, a, b, codes[idx, j - 1], codes[idx, j], tol, stable=stable)
        lo[idx], hi[idx] = br.lo[:, -1], br.hi[:, -1]
        vstar[idx] = 0.5 * (lo[idx] + hi[idx])
        outcome[idx] = br.lab_hi
        evaluations += br.evaluations
        rounds = br.rounds
    return CriticalSpeed(
        vstar=vstar,
        lo=lo,
        hi=hi,
        status=status,
        outcome=outcome,
        evaluations=evaluations,
        rounds=rounds,
    )


def basin_fraction(
    classify: Callable[[np.ndarray], np.ndarray],
    designs,
    perturbations,
    *,
    stable: Sequence[int] = (STABLE,),
    exclude: Sequence[int] = (),
) -> np.ndarray:
    """Share of the `perturbations` (rows (npert, q)) that end stable, per design (nd, p):
    one classifier call over all rows ``[design..., perturbation...]``.  Outcomes in `exclude`
    (codes) are left out of the denominator (NaN if nothing is left)."""
    designs = np.asarray(designs, dtype=np.float64)
    designs = designs[:, None] if designs.ndim == 1 else designs
    pert = np.asarray(perturbations, dtype=np.float64)
    pert = pert[:, None] if pert.ndim == 1 else pert
    nd, npert = designs.shape[0], pert.shape[0]
    rows = np.concatenate([np.repeat(designs, npert, axis=0), np.tile(pert, (nd, 1))], axis=1)
    codes = np.asarray(classify(rows)).astype(np.int64).reshape(nd, npert)
    counted = ~np.isin(codes, np.asarray(tuple(exclude), dtype=np.int64)) & (codes >= 0)
    n = counted.sum(axis=1)
    st = (is_stable(codes, stable) & counted).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, st / np.maximum(n, 1), np.nan)
