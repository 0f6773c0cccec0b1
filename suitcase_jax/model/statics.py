"""Static tilt limits of state L in the paper's coordinate beta (docs/model.md §1, §4, §6).

In state L the suitcase turns about the line A-L: Q = Rz(psi) Rot(a_L, beta), and Rz does not
change heights.  By Rodrigues' formula the height of any body point rho is

    z(beta) = h + A cos(beta) + B sin(beta) + C,
    A = rho_z - a_z (a . rho),  B = (a x rho)_z,  C = a_z (a . rho).

- `beta_tip`: the static tipping angle, where the centre of mass C is highest:
  beta_tip = atan2(B_C, A_C).  Released at rest beyond it (|beta0| > |beta_tip|) gravity turns
  the suitcase further over; inside it gravity pulls it back towards both wheels.
- `beta_overturn`: the tilt at which the roll reaches the overturn limit alpha_over (default
  45 deg, docs/model.md §6): the free wheel R at height 2 b sin(alpha_over) (`beta_lift`).

Both are the values of state L (negative: beta < 0 lifts the right wheel); state R mirrors them
(+|beta|).  Plain NumPy, broadcasting over array parameters: for plots and `info`.
"""

from __future__ import annotations

import math

import numpy as np


def _frame(l, h, b, e, f):
    l, h, b, e, f = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (l, h, b, e, f)))
    d = np.sqrt(l**2 - h**2)
    z = np.zeros_like(d)
    rho_L = np.stack([-d, b, -h], -1)
    rho_R = np.stack([-d, -b, -h], -1)
    rho_C = (
        np.stack([-d, z, -h], -1)
        + e[..., None] * np.stack([d, z, h], -1) / l[..., None]
        + f[..., None] * np.stack([-h, z, d], -1) / l[..., None]
    )
    a = -rho_L / np.linalg.norm(rho_L, axis=-1)[..., None]
    return a, rho_C, rho_R


def _coefficients(a, rho):
    adot = np.sum(a * rho, axis=-1)
    A = rho[..., 2] - a[..., 2] * adot
    B = np.cross(a, rho)[..., 2]
    C = a[..., 2] * adot
    return A, B, C


def beta_tip(l=0.58, h=0.553, b=0.16, e=0.3, f=0.1):
    """Static tipping angle of state L (rad, negative): the tilt where C is highest."""
    a, rho_C, _ = _frame(l, h, b, e, f)
    A, B, _ = _coefficients(a, rho_C)
    out = np.arctan2(B, A)
    return float(out) if np.ndim(out) == 0 else out


def beta_lift(z, l=0.58, h=0.553, b=0.16, e=0.3, f=0.1):
    """Tilt of state L (rad, negative) that lifts the free wheel R to height z; NaN if never."""
    a, _, rho_R = _frame(l, h, b, e, f)
    A, B, C = _coefficients(a, rho_R)
    hh = np.broadcast_to(np.asarray(h, dtype=float), A.shape)
    target = np.asarray(z, dtype=float) - hh - C
    r = np.hypot(A, B)
    phi = np.arctan2(B, A)
    with np.errstate(invalid="ignore"):
        delta = np.arccos(target / r)
    # the two solutions phi +- delta; the lifting one is negative (the smaller |beta| of those)
    cands = np.stack([np.angle(np.exp(1j * (phi + delta))), np.angle(np.exp(1j * (phi - delta)))])
    cands = np.where(cands <= 1e-12, np.minimum(cands, 0.0), -np.inf)
    out = np.max(cands, axis=0)
    out = np.where(np.isfinite(out), out, np.nan)
    return float(out) if np.ndim(out) == 0 else out


def beta_overturn(l=0.58, h=0.553, b=0.16, e=0.3, f=0.1, alpha_over=math.pi / 4):
    """Tilt of state L (rad, negative) at which |roll| = alpha_over; NaN if never reached."""
    return beta_lift(2 * np.asarray(b, dtype=float) * np.sin(alpha_over), l, h, b, e, f)


def static_limits(params) -> dict[str, float]:
    """{beta_tip, beta_overturn} of a (scalar) `Params` or mapping with l, h, b, e, f."""
    get = (lambda n: params[n]) if isinstance(params, dict) else (lambda n: getattr(params, n))
    geo = {n: float(get(n)) for n in ("l", "h", "b", "e", "f")}
    try:
        alpha = float(get("alpha_over"))
    except (KeyError, AttributeError, TypeError):
        alpha = math.pi / 4
    return {"beta_tip": beta_tip(**geo), "beta_overturn": beta_overturn(**geo, alpha_over=alpha)}
