"""The minimal fatal perturbation (MFP): the smallest initial perturbation that is not survived.

The perturbation is measured in a *scaled* Euclidean norm on the perturbed initial conditions,
by default (beta0, Omega0):

    ||p|| = sqrt((beta0 / beta_ref)^2 + (Omega0 / Omega_ref)^2)        (+ (psi0 / psi_ref)^2)

with the reference scales stated explicitly (`DEFAULT_REFS`: beta_ref = 0.1 rad,
Omega_ref = 1 rad/s, psi_ref = 0.1 rad; pass your own).  Along each ray p = s * u (u a unit
vector of the scaled space) a coarse scan s = s_max * (1..n_coarse) / n_coarse finds the first
non-stable point; the bracket between it and the point before it (the unperturbed start s = 0,
*assumed* stable, for the first one) is bisected to `tol` in s, all rays of all cases in one
classifier call per round (`refine.refine_brackets`).  The MFP of a case (e.g. a speed v) is
the smallest such radius over the rays.  A non-stable tongue thinner than the coarse step can
be missed: the result is an upper bound on the true MFP restricted to the rays, exact to tol/2
on the ray where it is found.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from ..errors import UserError
from ..outcomes import STABLE
from .engine import EngineClassifier
from .refine import check_tol, is_stable, refine_brackets

DEFAULT_REFS: dict[str, float] = {"beta0": 0.1, "omega0": 1.0, "psi0": 0.1, "chi0": 0.1}


def ray_directions(n: int, theta_min: float, theta_max: float) -> np.ndarray:
    """`n` unit vectors (cos t, sin t) of the scaled 2-D plane, t from theta_min to theta_max
    (radians, both included)."""
    if int(n) < 1:
        raise UserError(f"invalid number of rays {n!r}: must be >= 1")
    t = np.linspace(theta_min, theta_max, int(n)) if n > 1 else np.array([theta_min])
    return np.stack([np.cos(t), np.sin(t)], axis=1)


def default_directions(mode: str, n: int = 9) -> np.ndarray:
    """Rays in the (beta0/beta_ref, Omega0/Omega_ref) plane on the side the start state allows:
    beta0 <= 0 for state L (beta0 < 0 lifts the free wheel; beta0 > 0 would put it below the
    ground), beta0 >= 0 for R, every direction for B."""
    lo, hi = {
        "L": (np.pi / 2, 3 * np.pi / 2),
        "R": (-np.pi / 2, np.pi / 2),
        "B": (0.0, 2 * np.pi * (1 - 1 / max(int(n), 1))),
    }[str(mode).upper()]
    return ray_directions(n, lo, hi)


@dataclasses.dataclass
class MFPResult:
    """Per case c and ray r: ``radius[c, r]`` the first non-stable radius (midpoint of the final
    bracket, NaN if the ray stays stable up to s_max), ``lo``/``hi`` its bracket,
    ``outcome[c, r]`` the code at ``hi``.  Per case: ``mfp[c]`` = the smallest radius over the
    rays, ``ray[c]`` its ray index (-1 if none), ``point[c]`` the perturbation in physical units
    (the ray's direction at radius mfp).  ``names``/``refs``: the perturbed initial conditions
    and their reference scales (the norm)."""

    names: tuple[str, ...]
    refs: np.ndarray
    directions: np.ndarray
    radius: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    outcome: np.ndarray
    mfp: np.ndarray
    ray: np.ndarray
    point: np.ndarray
    evaluations: int
    rounds: int


def minimal_fatal_perturbation(
    classify: Callable[[np.ndarray], np.ndarray],
    cases,
    directions,
    s_max: float,
    *,
    n_coarse: int = 8,
    tol: float = 1e-3,
    names: Sequence[str] = ("beta0", "omega0"),
    refs: Mapping[str, float] | Sequence[float] | None = None,
    stable: Sequence[int] = (STABLE,),
) -> MFPResult:
    """The MFP of each case (rows of `cases`, (nc, p), e.g. speeds as (nc, 1)).

    ``classify(rows)`` gets rows ``[case..., perturbation...]`` with the perturbation in
    physical units (the columns `names`); `directions` (nr, len(names)) are rays in the scaled
    space (normalised here); `s_max`, `tol`: radii in the scaled norm.
    """
    tol = check_tol(tol)
    names = tuple(names)
    if refs is None:
        scales = np.array([DEFAULT_REFS[n] for n in names], dtype=np.float64)
    elif isinstance(refs, Mapping):
        scales = np.array([refs[n] for n in names], dtype=np.float64)
    else:
        scales = np.asarray(refs, dtype=np.float64)
    if scales.shape != (len(names),) or not np.all(np.isfinite(scales) & (scales > 0)):
        raise UserError(
            f"reference scales {scales.tolist()} must be one positive number per "
            f"perturbed value ({', '.join(names)})"
        )
    cases = np.asarray(cases, dtype=np.float64)
    cases = cases[:, None] if cases.ndim == 1 else cases
    u = np.asarray(directions, dtype=np.float64)
    if u.ndim != 2 or u.shape[1] != len(names):
        raise UserError(f"directions of shape {u.shape}: expected (n_rays, {len(names)})")
    norm = np.linalg.norm(u, axis=1)
    if np.any(norm == 0):
        raise UserError("a ray direction is zero")
    u = u / norm[:, None]
    if not (np.isfinite(s_max) and s_max > 0) or int(n_coarse) < 1:
        raise UserError(f"s_max={s_max!r} must be positive and n_coarse={n_coarse!r} >= 1")
    nc, nr, k = cases.shape[0], u.shape[0], int(n_coarse)
    p = cases.shape[1]

    def physical(rows):  # rows [case..., s * u (scaled)] -> [case..., physical]
        out = rows.copy()
        out[:, p:] *= scales
        return out

    s = s_max * np.arange(1, k + 1) / k
    # coarse scan: every (case, ray, s) in one call
    C = np.repeat(np.arange(nc), nr * k)
    R = np.tile(np.repeat(np.arange(nr), k), nc)
    S = np.tile(s, nc * nr)
    rows = np.concatenate([cases[C], S[:, None] * u[R]], axis=1)
    codes = np.asarray(classify(physical(rows))).astype(np.int64).reshape(nc, nr, k)
    bad = ~is_stable(codes, stable)
    has = bad.any(axis=2)
    first = np.argmax(bad, axis=2)
    ci, ri = np.nonzero(has)
    j = first[ci, ri]
    s_lo = np.where(j > 0, s[np.maximum(j - 1, 0)], 0.0)
    lab_lo = np.where(j > 0, codes[ci, ri, np.maximum(j - 1, 0)], STABLE)  # s = 0: assumed
    if not is_stable(STABLE, stable):
        raise UserError("the stable set must contain STABLE (the unperturbed start)")
    lo = np.concatenate([cases[ci], s_lo[:, None] * u[ri]], axis=1)
    hi = np.concatenate([cases[ci], s[j][:, None] * u[ri]], axis=1)
    evaluations = rows.shape[0]
    radius = np.full((nc, nr), np.nan)
    rlo, rhi = radius.copy(), radius.copy()
    outcome = np.full((nc, nr), -1, dtype=np.int64)
    rounds = 0
    if ci.size:
        br = refine_brackets(
            lambda pts: classify(physical(pts)),
            lo,
            hi,
            lab_lo,
            codes[ci, ri, j],
            tol,
            stable=stable,
        )
        a = np.linalg.norm(br.lo[:, p:], axis=1)
        b = np.linalg.norm(br.hi[:, p:], axis=1)
        rlo[ci, ri], rhi[ci, ri] = a, b
        radius[ci, ri] = 0.5 * (a + b)
        outcome[ci, ri] = br.lab_hi
        evaluations += br.evaluations
        rounds = br.rounds
    any_ray = np.any(np.isfinite(radius), axis=1, keepdims=False)
    ray = np.where(any_ray, np.argmin(np.where(np.isfinite(radius), radius, np.inf), axis=1), -1)
    mfp = np.where(any_ray, radius[np.arange(nc), np.maximum(ray, 0)], np.nan)
    point = np.where(any_ray[:, None], mfp[:, None] * u[np.maximum(ray, 0)] * scales, np.nan)
    return MFPResult(
        names=names,
        refs=scales,
        directions=u,
        radius=radius,
        lo=rlo,
        hi=rhi,
        outcome=outcome,
        mfp=mfp,
        ray=ray,
        point=point,
        evaluations=evaluations,
        rounds=rounds,
    )


def engine_mfp(
    cfg,
    speeds,
    directions=None,
    s_max: float = 4.0,
    *,
    n_coarse: int = 8,
    tol: float = 1e-3,
    names: Sequence[str] = ("beta0", "omega0"),
    refs=None,
    devices=None,
    batch_size=None,
) -> tuple[MFPResult, object]:
    """`minimal_fatal_perturbation` of the real engine as a function of v, for the config
    `cfg` (its fixed parameters; v and `names` replaced).  Returns (result, classifier)."""
    if directions is None:
        if tuple(names) != ("beta0", "omega0"):
            raise UserError("give directions for perturbations other than (beta0, omega0)")
        directions = default_directions(cfg.mode)
    clf = EngineClassifier(cfg, ("v",) + tuple(names), devices=devices, batch_size=batch_size)
    res = minimal_fatal_perturbation(
        clf,
        np.asarray(speeds, float)[:, None],
        directions,
        s_max,
        n_coarse=n_coarse,
        tol=tol,
        names=names,
        refs=refs,
    )
    return res, clf
