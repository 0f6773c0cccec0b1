"""The four motion states B, L, R, N (MODEL.md §4) as pure JAX right-hand sides.

Every state works on the same padded state vector x of length 6:

=====  ==========================================  ==================================
state  x                                           coordinates
=====  ==========================================  ==================================
B      (0, psi, 0, 0, 0, 0)                        Q = Rz(psi), psi = heading
L, R   (beta, psi, 0, Omega, 0, 0)                 Q = Rz(psi) Rot(a, beta)
N      (yaw, pitch, roll, omega_x, omega_y, omega_z)  Q = Rz Ry Rx, omega inertial
=====  ==========================================  ==================================

Each RHS returns a `StateEval`: the time derivative, the normal forces of the rolling wheels
and the no-slip multiplier (the constraint forces), and the pose (Q, omega) it used, so that
guards and diagnostics need no second evaluation.

The equation of motion about A (MODEL.md §2) is written once, in `_moment_terms`:
    I_A omega_dot + omega x (I_A omega) = m rho_C x g + M_wheels.
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .contact import free_wheel_moment
from .geometry import EZ, rot, rotz, solve2, solve3_columns, zyx_rates, zyx_to_matrix

LEFT, RIGHT = 0, 1


class StateEval(NamedTuple):
    dx: jnp.ndarray       # (6,)
    N: jnp.ndarray        # (2,) normal forces (N_L, N_R) of rolling wheels, 0 for free wheels
    Lam: jnp.ndarray      # lateral no-slip multiplier (0 in N)
    Q: jnp.ndarray        # (3,3)
    omega: jnp.ndarray    # (3,)


def _moment_terms(p, der, Q, omega):
    """World inertia about A, gravity moment and gyroscopic term at pose (Q, omega)."""
    I_A = Q @ der.I_A @ Q.T
    rho_C = Q @ der.rho_C
    M_g = p.m * jnp.cross(rho_C, der.gvec)
    gyro = jnp.cross(omega, I_A @ omega)
    return I_A, M_g, gyro


def _free_moments(p, der, Q, omega, flags, free):
    """Sum of the contact moments of the wheels marked free (flags: contact on/off)."""
    m_L, _ = free_wheel_moment(p, der, Q, omega, der.rho_L, flags[LEFT] & free[LEFT])
    m_R, _ = free_wheel_moment(p, der, Q, omega, der.rho_R, flags[RIGHT] & free[RIGHT])
    return m_L + m_R


# ---------------------------------------------------------------- state B (both wheels)
def b_heading_rate(p, der, psi):
    """No-slip with both wheels down: psi_dot = -(v/d) sin psi (exact solution in `b_exact`)."""
    return -(p.v / der.d) * jnp.sin(psi)


def b_exact(p, der, psi0, t):
    """tan(psi/2) = tan(psi0/2) exp(-v t / d)."""
    return 2 * jnp.arctan(jnp.tan(psi0 / 2) * jnp.exp(-p.v * t / der.d))


def b_forces(p, der, psi):
    """(N_L, N_R, Lambda) in state B at heading psi: functions of psi alone."""
    psid = b_heading_rate(p, der, psi)
    psidd = -(p.v / der.d) * jnp.cos(psi) * psid
    Q = rotz(psi)
    omega = psid * EZ
    I_A, M_g, gyro = _moment_terms(p, der, Q, omega)
    Mc = I_A @ (psidd * EZ) + gyro - M_g          # = sum of constraint moments
    rL, rR, y = Q @ der.rho_L, Q @ der.rho_R, Q[:, 1]
    sol = solve3_columns(jnp.cross(rL, EZ), jnp.cross(rR, EZ), jnp.cross(rL, y), Mc)
    return sol, Q, omega, psid


def rhs_B(p, der, x, flags):
    sol, Q, omega, psid = b_forces(p, der, x[1])
    dx = jnp.zeros(6).at[1].set(psid)
    return StateEval(dx, sol[:2], sol[2], Q, omega)


# ---------------------------------------------------------------- states L and R (one wheel)
def one_wheel_axis(der, side):
    """(rolling wheel reference vector, rotation axis a) of state L (side 0) or R (side 1).

    `side` may be a traced value: L and R share one compiled branch.
    """
    left = side == LEFT
    return jnp.where(left, der.rho_L, der.rho_R), jnp.where(left, der.a_L, der.a_R)


def one_wheel_pose(der, side, beta, psi):
    _, a = one_wheel_axis(der, side)
    return rotz(psi) @ rot(a, beta)


def _psi_rate_terms(p, der, side, beta, psi):
    """psi_dot = G(beta, psi) of the no-slip constraint and its partial derivatives.

    With u(beta) = Rot(a, beta) e_y and n = e_z x rho_roll, the constraint
    (v e_x + omega x r_P) . y = 0 reads G = -v (cos psi u_x - sin psi u_y) / (n . u): the
    denominator does not depend on psi (Rz leaves e_z alone), and du/dbeta = a x u.
    """
    rho_roll, a = one_wheel_axis(der, side)
    u = rot(a, beta)[:, 1]
    du = jnp.cross(a, u)
    n = jnp.cross(EZ, rho_roll)
    D, dD = n @ u, n @ du
    c, s = jnp.cos(psi), jnp.sin(psi)
    yx = c * u[0] - s * u[1]
    G = -p.v * yx / D
    G_psi = -p.v * (-s * u[0] - c * u[1]) / D
    G_beta = -p.v * ((c * du[0] - s * du[1]) * D - yx * dD) / D**2
    return G, G_beta, G_psi


def one_wheel_psi_rate(p, der, side, beta, psi):
    """No-slip of the rolling wheel: psi_dot(beta, psi) (the beta_dot term vanishes)."""
    return _psi_rate_terms(p, der, side, beta, psi)[0]


def one_wheel_omega(p, der, side, beta, psi, Omega):
    _, a = one_wheel_axis(der, side)
    psid = one_wheel_psi_rate(p, der, side, beta, psi)
    return psid * EZ + Omega * (rotz(psi) @ a), psid


def rhs_one_wheel(p, der, x, flags, side):
    """State L (side 0) or R (side 1)."""
    beta, psi, Omega = x[0], x[1], x[3]
    rho_roll, a = one_wheel_axis(der, side)
    # psi_dot = G(beta, psi) and its time derivative G_beta Omega + G_psi psi_dot
    psid, G_b, G_p = _psi_rate_terms(p, der, side, beta, psi)
    psidd = G_b * Omega + G_p * psid
    Q = one_wheel_pose(der, side, beta, psi)
    a_w = rotz(psi) @ a                              # the rotation axis in the world
    omega = psid * EZ + Omega * a_w
    kappa = Omega * psid * jnp.cross(EZ, a_w)     # d(a_w)/dt * Omega
    I_A, M_g, gyro = _moment_terms(p, der, Q, omega)
    free = jnp.stack([side != LEFT, side == LEFT])
    M_w = _free_moments(p, der, Q, omega, flags, free)
    rhs = M_g + M_w - gyro - I_A @ (kappa + psidd * EZ)
    # the axis component decouples: the rolling wheel lies on the axis, its forces have no moment
    Omegad = (a_w @ rhs) / (a_w @ I_A @ a_w)
    omegad = psidd * EZ + Omegad * a_w + kappa
    Mc = I_A @ omegad + gyro - M_g - M_w           # = N (r_P x e_z) + Lam (r_P x y)
    r_P = Q @ rho_roll
    u1, u2 = jnp.cross(r_P, EZ), jnp.cross(r_P, Q[:, 1])
    G2 = jnp.array([[u1 @ u1, u1 @ u2], [u1 @ u2, u2 @ u2]])
    N, Lam = solve2(G2, jnp.stack([u1 @ Mc, u2 @ Mc]))
    dx = jnp.zeros(6).at[0].set(Omega).at[1].set(psid).at[3].set(Omegad)
    Nv = jnp.where(jnp.arange(2) == side, N, 0.0)
    return StateEval(dx, Nv, Lam, Q, omega)


def rhs_L(p, der, x, flags):
    return rhs_one_wheel(p, der, x, flags, LEFT)


def rhs_R(p, der, x, flags):
    return rhs_one_wheel(p, der, x, flags, RIGHT)


# ---------------------------------------------------------------- state N (flight)
def rhs_N(p, der, x, flags):
    ang, omega = x[:3], x[3:]
    Q = zyx_to_matrix(ang)
    I_A, M_g, gyro = _moment_terms(p, der, Q, omega)
    M_w = _free_moments(p, der, Q, omega, flags, jnp.ones(2, dtype=bool))
    omegad = Q @ (der.I_A_inv @ (Q.T @ (M_g + M_w - gyro)))   # I_A^-1 = Q I_A0^-1 Q^T
    dx = jnp.concatenate([zyx_rates(ang, omega), omegad])
    return StateEval(dx, jnp.zeros(2), jnp.zeros(()), Q, omega)


RHS = (rhs_B, rhs_L, rhs_R, rhs_N)   # state order = outcomes.STATES
# lax.switch branches: B, one wheel (L and R share it, the side is data), N
BRANCH = jnp.array([0, 1, 1, 2])


def evaluate(mode, p, der, x, flags) -> StateEval:
    """The state's RHS selected with lax.switch (a select over the branches under vmap)."""
    side = jnp.clip(mode - 1, 0, 1)
    return jax.lax.switch(BRANCH[mode], (
        lambda x, side: rhs_B(p, der, x, flags),
        lambda x, side: rhs_one_wheel(p, der, x, flags, side),
        lambda x, side: rhs_N(p, der, x, flags)), x, side)


def pose(mode, p, der, x):
    """(Q, omega) of padded state x in `mode` — the cheap kinematic part only."""
    def b(x, side):
        return rotz(x[1]), b_heading_rate(p, der, x[1]) * EZ

    def one(x, side):
        om, _ = one_wheel_omega(p, der, side, x[0], x[1], x[3])
        return one_wheel_pose(der, side, x[0], x[1]), om

    def n(x, side):
        return zyx_to_matrix(x[:3]), x[3:]

    return jax.lax.switch(BRANCH[mode], (b, one, n), x, jnp.clip(mode - 1, 0, 1))
