"""Quantities derived once per trajectory from `Params` (docs/model.md §1–§3).

`derive` is a pure JAX function of the parameter pytree: it is evaluated once per lane (inside
`vmap` for batches) and the result is carried, constant, through the integration.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax.numpy as jnp


class Derived(NamedTuple):
    d: jnp.ndarray  # horizontal distance A -> axle, sqrt(l^2 - h^2)
    rho_L: jnp.ndarray  # (3,) reference vector A -> left wheel
    rho_R: jnp.ndarray  # (3,) reference vector A -> right wheel
    rho_C: jnp.ndarray  # (3,) reference vector A -> centre of mass
    a_L: jnp.ndarray  # (3,) unit rotation axis of state L, -rho_L/|rho_L|
    a_R: jnp.ndarray  # (3,) unit rotation axis of state R
    J: jnp.ndarray  # (3,) principal moments about C (axle, length, normal)
    I_A: jnp.ndarray  # (3,3) reference inertia tensor about A
    I_A_inv: jnp.ndarray  # (3,3) its inverse
    m_eff: jnp.ndarray  # effective vertical mass of the free wheel in state L
    c: jnp.ndarray  # contact damping coefficient actually used
    gvec: jnp.ndarray  # (3,) gravity vector (0, 0, -g)


def box_inertia(l, b, f, m):
    """Homogeneous box of length l, width 2b, depth 2f about its centre (docs/model.md §2)."""
    return (m * (l**2 + 4 * f**2) / 12, m * (4 * b**2 + 4 * f**2) / 12, m * (l**2 + 4 * b**2) / 12)


def derive(p: Any) -> Derived:
    """`p`: a `Params` (model/params.py imports this module, not the other way round)."""
    l, h, b, e, f, m = (jnp.asarray(getattr(p, n), dtype=jnp.float64) for n in "lhbefm")
    d = jnp.sqrt(l**2 - h**2)
    zero = jnp.zeros_like(d)
    rho_W = jnp.stack([-d, zero, -h])
    rho_L = jnp.stack([-d, b + zero, -h])
    rho_R = jnp.stack([-d, -b + zero, -h])
    u = jnp.stack([d, zero, h]) / l
    n = jnp.stack([-h, zero, d]) / l
    rho_C = rho_W + e * u + f * n
    a_L = -rho_L / jnp.linalg.norm(rho_L)
    a_R = -rho_R / jnp.linalg.norm(rho_R)
    box = box_inertia(l, b, f, m)
    given = (p.J_axle, p.J_length, p.J_normal)
    J = jnp.stack(
        [
            jnp.where(jnp.isnan(jnp.asarray(gv, dtype=jnp.float64)), bx, gv)
            for gv, bx in zip(given, box)
        ]
    )
    ey = jnp.array([0.0, 1.0, 0.0])
    frame = jnp.stack([ey + 0 * u, u, n], axis=1)  # columns: principal axes in the body
    J_body = frame @ jnp.diag(J) @ frame.T
    I_A = J_body + m * (jnp.dot(rho_C, rho_C) * jnp.eye(3) - jnp.outer(rho_C, rho_C))
    arm = jnp.cross(a_L, rho_R)[2]
    m_eff = (a_L @ I_A @ a_L) / arm**2
    k = jnp.asarray(p.k, dtype=jnp.float64)
    c_given = jnp.asarray(p.c, dtype=jnp.float64)
    c = jnp.where(jnp.isnan(c_given), 2 * p.zeta * jnp.sqrt(k * m_eff), c_given)
    gvec = jnp.stack([zero, zero, -jnp.asarray(p.g, dtype=jnp.float64) + zero])
    return Derived(
        d=d,
        rho_L=rho_L,
        rho_R=rho_R,
        rho_C=rho_C,
        a_L=a_L,
        a_R=a_R,
        J=J,
        I_A=I_A,
        I_A_inv=jnp.linalg.inv(I_A),
        m_eff=m_eff,
        c=c,
        gvec=gvec,
    )


# --------------------------------------------------------------------------- step resolution
# RK4 is stable for |lambda dt| up to 2.78 (negative real axis) / 2.83 (imaginary axis); at
# |lambda dt| = 1 it still takes 2 pi steps per contact period and loses 0.6 % of a free
# oscillation's amplitude per step.  `Params` refuses a step beyond this (docs/numerics.md).
DT_RATE_MAX = 1.0


def contact_rate(l, h, b, e, f, m, J_axle, J_length, J_normal, k, zeta, c):
    """(m_eff, omega, rate) of the contact element, in NumPy, elementwise (broadcasting).

    m_eff is `derive`'s effective vertical mass of the free wheel in state L (the same formula,
    written out in components: a_L . I_A . a_L / (a_L x rho_R)_z^2), omega = sqrt(k / m_eff),
    and rate the fastest decay/oscillation rate |lambda| of m_eff z'' + c z' + k z = 0: omega
    while underdamped, omega (zeta_c + sqrt(zeta_c^2 - 1)) when overdamped (zeta_c = c / (2
    sqrt(k m_eff)), c as `derive` uses it).  The step must resolve it: dt * rate <= DT_RATE_MAX.
    """
    import numpy as np

    l, h, b, e, f, m, k, zeta, c = (
        np.asarray(x, dtype=float) for x in (l, h, b, e, f, m, k, zeta, c)
    )
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        box = box_inertia(l, b, f, m)
        J = [
            np.where(np.isnan(np.asarray(g, dtype=float)), bx, g)
            for g, bx in zip((J_axle, J_length, J_normal), box)
        ]
        d = np.sqrt(l**2 - h**2)
        L = np.sqrt(d**2 + b**2 + h**2)  # |rho_L|; a_L = (d, -b, h) / L
        rcx = -d + (e * d - f * h) / l  # rho_C = rho_W + e u + f n, y = 0
        rcz = -h + (e * h + f * d) / l
        a_rc = (d * rcx + h * rcz) / L
        # a_L in the principal frame (e_y, u, n): (-b / L, (d^2 + h^2) / (L l), 0)
        aIa = (
            J[0] * (b / L) ** 2
            + J[1] * ((d**2 + h**2) / (L * l)) ** 2
            + m * (rcx**2 + rcz**2 - a_rc**2)
        )
        m_eff = aIa / (2 * b * d / L) ** 2
        omega = np.sqrt(k / m_eff)
        c_used = np.where(np.isnan(c), 2 * zeta * np.sqrt(k * m_eff), c)
        zc = c_used / (2 * np.sqrt(k * m_eff))
        rate = np.where(zc > 1, omega * (zc + np.sqrt(np.maximum(zc**2 - 1, 0.0))), omega)
    return m_eff, omega, rate
