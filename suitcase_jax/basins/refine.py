"""Boundary refinement by vectorised bisection, engine-agnostic.

A *bracket* is a segment between two points of parameter space, ``lo`` and ``hi`` (rows of
(n, d) arrays), whose outcomes differ in stability: one is stable, the other is not.  Every
round bisects all brackets still wider than ``tol`` at once: their midpoints go to
``classify(points) -> outcome codes`` in **one call** (one engine batch for all brackets of all
columns), and each midpoint replaces the end whose stability it shares.  A bracket therefore
always holds a stable end and a non-stable end, and its width halves every round until it is at
most ``tol`` (Euclidean distance between the ends; the caller scales the coordinates).  The
crossing is reported as the midpoint of the final bracket: within ``tol / 2`` of a point where
the outcome changes (of *a* change: a bracket that hides several crossings converges to one of
them).

`column_brackets` cuts a coarse N-D map into columns along one axis and returns one bracket per
stable/non-stable change of a column (every change, not only the first: a loop of the boundary
gives a column two or more crossings, the boundary's *branches* 0, 1, ... counted along the
axis).  `refine_map` puts the two together.

Nothing here knows the engine: `engine_classifier` (suitcase_jax.basins.engine) wraps
`batch.run_batch`, and the tests use pure numpy functions.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from ..errors import UserError
from ..outcomes import STABLE

Classify = Callable[[np.ndarray], np.ndarray]


def is_stable(codes, stable: Sequence[int] = (STABLE,)) -> np.ndarray:
    """True where the outcome code is one of `stable` (default: STABLE only)."""
    return np.isin(np.asarray(codes), np.atleast_1d(np.asarray(stable)).ravel())


@dataclasses.dataclass
class Brackets:
    """Brackets being refined: ends ``lo``/``hi`` (n, d), their outcome codes, and a count of
    the rounds done and of the classifier evaluations they cost."""

    lo: np.ndarray
    hi: np.ndarray
    lab_lo: np.ndarray
    lab_hi: np.ndarray
    rounds: int = 0
    evaluations: int = 0

    @property
    def n(self) -> int:
        return int(self.lo.shape[0])

    @property
    def width(self) -> np.ndarray:
        return np.linalg.norm(self.hi - self.lo, axis=1)

    @property
    def location(self) -> np.ndarray:
        """The crossing estimate: the midpoint of each bracket (n, d)."""
        return 0.5 * (self.lo + self.hi)

    def copy(self) -> Brackets:
        return Brackets(
            lo=self.lo.copy(),
            hi=self.hi.copy(),
            lab_lo=self.lab_lo.copy(),
            lab_hi=self.lab_hi.copy(),
            rounds=self.rounds,
            evaluations=self.evaluations,
        )


def make_brackets(lo, hi, lab_lo, lab_hi, stable: Sequence[int] = (STABLE,)) -> Brackets:
    """Validated `Brackets` from ends (n,) or (n, d) and their outcome codes (n,)."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    if lo.ndim == 1:
        lo, hi = lo[:, None], hi[:, None]
    if lo.ndim != 2 or lo.shape != hi.shape:
        raise UserError(
            f"bracket ends lo {lo.shape} and hi {hi.shape} must be (n,) or (n, d) "
            "arrays of one shape"
        )
    lab_lo = np.asarray(lab_lo).astype(np.int64).reshape(-1)
    lab_hi = np.asarray(lab_hi).astype(np.int64).reshape(-1)
    if lab_lo.shape != (lo.shape[0],) or lab_hi.shape != (lo.shape[0],):
        raise UserError(
            f"bracket labels {lab_lo.shape}, {lab_hi.shape} must have one code per "
            f"bracket ({lo.shape[0]})"
        )
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise UserError("bracket ends must be finite")
    same = is_stable(lab_lo, stable) == is_stable(lab_hi, stable)
    if same.any():
        i = int(np.nonzero(same)[0][0])
        raise UserError(
            f"bracket {i} does not bracket a boundary: both ends are "
            f"{'stable' if is_stable(lab_lo[i], stable) else 'non-stable'} "
            f"(codes {lab_lo[i]}, {lab_hi[i]})"
        )
    return Brackets(lo=lo.copy(), hi=hi.copy(), lab_lo=lab_lo, lab_hi=lab_hi)


def check_tol(tol) -> float:
    try:
        t = float(tol)
    except (TypeError, ValueError):
        raise UserError(f"invalid tolerance tol={tol!r}: must be a positive number") from None
    if not (np.isfinite(t) and t > 0):
        raise UserError(f"invalid tolerance tol={tol!r}: must be a positive finite number")
    return t


def rounds_needed(width, tol: float) -> int:
    """Bisection rounds that bring brackets of `width` to at most `tol`."""
    w = np.max(np.atleast_1d(width)) if np.size(width) else 0.0
    return 0 if w <= tol else int(np.ceil(np.log2(w / tol)))


def bisect_round(
    br: Brackets, classify: Classify, tol: float, stable: Sequence[int] = (STABLE,)
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One round: classify the midpoints of all brackets wider than `tol`, in one call.

    Returns (indices of the bisected brackets, their midpoints, the midpoints' codes) — what a
    resumable caller records — and updates `br` in place (`apply_round`).
    """
    active = np.nonzero(br.width > tol)[0]
    mid = 0.5 * (br.lo[active] + br.hi[active])
    codes = (
        np.asarray(classify(mid)).astype(np.int64).reshape(-1)
        if active.size
        else np.empty(0, np.int64)
    )
    if codes.shape != (active.size,):
        raise RuntimeError(f"classify returned {codes.shape[0]} codes for {active.size} points")
    apply_round(br, active, mid, codes, stable)
    return active, mid, codes


def apply_round(br: Brackets, active, mid, codes, stable: Sequence[int] = (STABLE,)) -> None:
    """Replace, for each bisected bracket, the end whose stability its midpoint shares."""
    active = np.asarray(active, dtype=np.int64)
    if active.size:
        low = is_stable(codes, stable) == is_stable(br.lab_lo[active], stable)
        i, j = active[low], active[~low]
        br.lo[i], br.lab_lo[i] = mid[low], codes[low]
        br.hi[j], br.lab_hi[j] = mid[~low], codes[~low]
    br.rounds += 1
    br.evaluations += int(active.size)


def refine_brackets(
    classify: Classify,
    lo,
    hi,
    lab_lo,
    lab_hi,
    tol: float = 1e-3,
    *,
    stable: Sequence[int] = (STABLE,),
    max_rounds: int = 64,
    on_round: Callable[[Brackets, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
    brackets: Brackets | None = None,
) -> Brackets:
    """Bisect every bracket to width <= `tol`, all brackets together, round by round.

    ``classify(points (m, d)) -> codes (m,)`` is called once per round with the midpoints of
    all brackets still wider than `tol`.  ``on_round(brackets, active, mid, codes)`` runs after
    each round (to record it).  Pass ``brackets`` (from an earlier, interrupted call) to go on
    from where it stopped; then lo/hi/lab_lo/lab_hi are ignored.  Returns the `Brackets`.
    """
    tol = check_tol(tol)
    br = make_brackets(lo, hi, lab_lo, lab_hi, stable) if brackets is None else brackets
    while (br.width > tol).any():
        if br.rounds >= max_rounds:
            raise RuntimeError(f"bisection did not reach tol={tol:g} in {max_rounds} rounds")
        active, mid, codes = bisect_round(br, classify, tol, stable)
        if on_round is not None:
            on_round(br, active, mid, codes)
    return br


# --------------------------------------------------------------------------- columns of a map
@dataclasses.dataclass
class ColumnBrackets:
    """The brackets of a coarse map along one axis.

    ``column[k]``: flat index of bracket k's column (C order over the other axes);
    ``branch[k]``: its order in that column along the axis (0 = the first change met going up
    the axis); ``cell[k]``: index along the axis of its lower cell (the bracket spans cells
    ``cell`` and ``cell + 1``); ``lo``/``hi`` (n, d): full coordinates of those two cells
    (every axis, in the map's axis order) and ``lab_lo``/``lab_hi`` their outcome codes.
    """

    column: np.ndarray
    branch: np.ndarray
    cell: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    lab_lo: np.ndarray
    lab_hi: np.ndarray

    @property
    def n(self) -> int:
        return int(self.column.size)


def column_brackets(
    axes: Sequence[np.ndarray], codes: np.ndarray, along: int, stable: Sequence[int] = (STABLE,)
) -> ColumnBrackets:
    """Every stable/non-stable change between neighbouring cells along axis `along`.

    ``axes``: the coordinate values of each axis of ``codes`` (an N-D array of outcome codes;
    negative = not computed: a pair with such a cell gives no bracket).  The values along
    `along` may be ascending or descending; brackets are ordered by column, then by position
    along the axis values' ascending order.
    """
    codes = np.asarray(codes)
    axes = [np.asarray(a, dtype=np.float64) for a in axes]
    if codes.ndim != len(axes) or tuple(a.size for a in axes) != codes.shape:
        raise UserError(
            f"coarse map of shape {codes.shape} does not match its axes "
            f"{tuple(a.size for a in axes)}"
        )
    if not 0 <= along < codes.ndim:
        raise UserError(f"axis index {along} out of range for a {codes.ndim}-D map")
    y = axes[along]
    order = np.argsort(y, kind="stable")
    moved = np.moveaxis(codes, along, -1)[..., order]  # (..., ny), y ascending
    other_shape = moved.shape[:-1]
    cols = moved.reshape(-1, y.size)
    st = is_stable(cols, stable)
    ok = cols >= 0
    change = (st[:, 1:] != st[:, :-1]) & ok[:, 1:] & ok[:, :-1]
    col_idx, j = np.nonzero(change)  # row-major: by column, then y
    branch = np.zeros(col_idx.size, dtype=np.int64)
    if col_idx.size:
        first = np.r_[True, col_idx[1:] != col_idx[:-1]]
        start = np.maximum.accumulate(np.where(first, np.arange(col_idx.size), 0))
        branch = np.arange(col_idx.size) - start
    multi = np.unravel_index(col_idx, other_shape) if other_shape else ()
    other_axes = [a for k, a in enumerate(axes) if k != along]
    d = len(axes)
    lo = np.empty((col_idx.size, d))
    hi = np.empty((col_idx.size, d))
    for k, (a, m) in enumerate(zip(other_axes, multi)):
        kk = k if k < along else k + 1
        lo[:, kk] = hi[:, kk] = a[m]
    ys = y[order]
    lo[:, along], hi[:, along] = ys[j], ys[j + 1]
    return ColumnBrackets(
        column=col_idx.astype(np.int64),
        branch=branch,
        cell=order[j].astype(np.int64),
        lo=lo,
        hi=hi,
        lab_lo=cols[col_idx, j].astype(np.int64),
        lab_hi=cols[col_idx, j + 1].astype(np.int64),
    )


@dataclasses.dataclass
class RefinedBoundary:
    """The refined crossings of a map (one per bracket of `column_brackets`).

    ``location``: the crossing coordinate along the refined axis (midpoint of the final
    bracket); ``lo``/``hi``: the final bracket along that axis (lo < hi);
    ``outcome_below``/``outcome_above``: the outcome codes at ``lo`` and ``hi``;
    ``coords``: the full coordinates (n, d) of the crossing; ``column``/``branch`` as in
    `ColumnBrackets`; ``evaluations``/``rounds``: the classifier calls the refinement made.
    """

    along: int
    coords: np.ndarray
    location: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    outcome_below: np.ndarray
    outcome_above: np.ndarray
    column: np.ndarray
    branch: np.ndarray
    evaluations: int
    rounds: int

    @property
    def n(self) -> int:
        return int(self.location.size)


def finish(cb: ColumnBrackets, br: Brackets, along: int) -> RefinedBoundary:
    """The `RefinedBoundary` of refined brackets `br` of the column brackets `cb`."""
    a, b = br.lo[:, along], br.hi[:, along]
    swap = a > b
    lo = np.where(swap, b, a)
    hi = np.where(swap, a, b)
    below = np.where(swap, br.lab_hi, br.lab_lo)
    above = np.where(swap, br.lab_lo, br.lab_hi)
    return RefinedBoundary(
        along=along,
        coords=br.location,
        location=0.5 * (lo + hi),
        lo=lo,
        hi=hi,
        outcome_below=below,
        outcome_above=above,
        column=cb.column,
        branch=cb.branch,
        evaluations=br.evaluations,
        rounds=br.rounds,
    )


def refine_map(
    classify: Classify,
    axes: Sequence[np.ndarray],
    codes: np.ndarray,
    along: int,
    tol: float = 1e-3,
    *,
    stable: Sequence[int] = (STABLE,),
    on_round=None,
    brackets: Brackets | None = None,
) -> RefinedBoundary:
    """Refine every crossing of every column of a coarse map along axis `along` to `tol`.

    ``classify`` gets full coordinate rows (m, len(axes)) in the map's axis order; only the
    `along` coordinate differs between a bracket's ends, so `tol` is in its units.
    """
    tol = check_tol(tol)
    cb = column_brackets(axes, codes, along, stable)
    if brackets is None:
        brackets = make_brackets(cb.lo, cb.hi, cb.lab_lo, cb.lab_hi, stable)
    br = refine_brackets(
        classify, None, None, None, None, tol, stable=stable, on_round=on_round, brackets=brackets
    )
    return finish(cb, br, along)
