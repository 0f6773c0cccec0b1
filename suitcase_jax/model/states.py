"""The four motion states B, L, R, N (docs/model.md §4) as pure JAX right-hand sides.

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

The equation of motion about A (docs/model.md §2) is written once, in `_moment_terms`:
    I_A omega_dot + omega x (I_A omega) = m rho_C x g + M_wheels.

Inside, vectors and matrices are tuples of scalars (`vec.py`: elementwise arithmetic that XLA
fuses across lanes); the returned `StateEval` holds arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import vec as V
from .contact import free_wheel_moment_t
from .geometry import (
    rot_sc,
    rot_t,
    rotz_cs,
    rotz_t,
    solve3_columns,
    zyx_cs,
    zyx_rates_cs,
    zyx_t,
    zyx_trig,
)

LEFT, RIGHT = 0, 1


class StateEval(NamedTuple):
    dx: jnp.ndarray  # (6,)
    N: jnp.ndarray  # (2,) normal forces (N_L, N_R) of rolling wheels, 0 for free wheels
    Lam: jnp.ndarray  # lateral no-slip multiplier (0 in N)
    Q: jnp.ndarray  # (3,3)
    omega: jnp.ndarray  # (3,)


EZ = (0.0, 0.0, 1.0)


def as_arrays(ev: StateEval) -> StateEval:
    """A StateEval of tuples (the `*_t` right-hand sides) as arrays."""
    return StateEval(
        dx=jnp.stack([jnp.asarray(a, dtype=jnp.float64) for a in ev.dx]),
        N=jnp.stack(ev.N),
        Lam=ev.Lam,
        Q=V.marr(ev.Q),
        omega=V.arr(ev.omega),
    )


def _state_eval(dx, N, Lam, Q, omega) -> StateEval:
    return StateEval(dx=dx, N=N, Lam=Lam, Q=Q, omega=omega)


def _moment_terms(p, der, Q, omega, share=None):
    """World inertia about A, gravity moment and gyroscopic term at pose (Q, omega) (tuples)."""
    I_A = V.sandwich(Q, V.m3(der.I_A))
    rho_C = V.mv(Q, V.v3(der.rho_C))
    M_g = V.scale(p.m, V.cross(rho_C, V.v3(der.gvec)))
    gyro = V.cross(omega, V.shared(share, V.mv(I_A, omega)))
    return I_A, M_g, gyro


def _free_moments(p, der, Q, omega, flags, free, share=None):
    """Sum of the contact moments of the wheels marked free (flags: contact on/off)."""
    m_L, _ = free_wheel_moment_t(p, der, Q, omega, V.v3(der.rho_L), flags[LEFT] & free[LEFT], share)
    m_R, _ = free_wheel_moment_t(
        p, der, Q, omega, V.v3(der.rho_R), flags[RIGHT] & free[RIGHT], share
    )
    return V.add(m_L, m_R)


# ---------------------------------------------------------------- state B (both wheels)
def b_heading_rate(p, der, psi):
    """No-slip with both wheels down: psi_dot = -(v/d) sin psi (exact solution in `b_exact`)."""
    return -(p.v / der.d) * jnp.sin(psi)


def b_exact(p, der, psi0, t):
    """tan(psi/2) = tan(psi0/2) exp(-v t / d)."""
    return 2 * jnp.arctan(jnp.tan(psi0 / 2) * jnp.exp(-p.v * t / der.d))


# `jax.jit` on the functions the engine calls at many sites (here and in integrate/events.py)
# caches their traces: the chunk program traces in 6.7 s instead of 20.7 s (CPU time, 2-core box,
# docs/performance.md).  XLA inlines the calls before optimising, so the compiled arithmetic is
# the same (tests compare engine results bit for bit).
@jax.jit
def _b_forces_t(p, der, psi):
    c, s = jnp.cos(psi), jnp.sin(psi)
    psid = -(p.v / der.d) * s
    psidd = -(p.v / der.d) * c * psid
    Q = rotz_cs(c, s)
    omega = V.scale(psid, EZ)
    I_A, M_g, gyro = _moment_terms(p, der, Q, omega)
    Mc = V.sub(V.add(V.mv(I_A, V.scale(psidd, EZ)), gyro), M_g)  # = sum of constraint moments
    rL, rR, y = V.mv(Q, V.v3(der.rho_L)), V.mv(Q, V.v3(der.rho_R)), V.col(Q, 1)
    sol = solve3_columns(
        V.arr(V.cross(rL, EZ)), V.arr(V.cross(rR, EZ)), V.arr(V.cross(rL, y)), V.arr(Mc)
    )
    return sol, Q, omega, psid


def b_forces(p, der, psi):
    """(N_L, N_R, Lambda) in state B at heading psi: functions of psi alone."""
    sol, Q, omega, psid = _b_forces_t(p, der, psi)
    return sol, V.marr(Q), V.arr(omega), psid


def rhs_B(p, der, x, flags):
    sol, Q, omega, psid = _b_forces_t(p, der, x[1])
    z = jnp.zeros_like(psid)
    return as_arrays(_state_eval((z, psid, z, z, z, z), (sol[0], sol[1]), sol[2], Q, omega))


# ---------------------------------------------------------------- states L and R (one wheel)
def one_wheel_axis(der, side):
    """(rolling wheel reference vector, rotation axis a) of state L (side 0) or R (side 1).

    `side` may be a traced value: L and R share one compiled branch.
    """
    rho, a = _axis_t(der, side)
    return V.arr(rho), V.arr(a)


def _axis_t(der, side):
    """`one_wheel_axis` as tuples; `der`'s vectors may be arrays or tuples of scalars."""
    left = side == LEFT
    return (
        V.where(left, V.v3(der.rho_L), V.v3(der.rho_R)),
        V.where(left, V.v3(der.a_L), V.v3(der.a_R)),
    )


def _one_wheel_frame(p, der, side, beta, psi, share=None):
    """Everything the one-wheel state derives from (beta, psi), tuples.

    Returns (Q, a_w, G, G_beta, G_psi): the pose Rz(psi) Rot(a, beta), the rotation axis in the
    world, and psi_dot = G(beta, psi) of the no-slip constraint with its partial derivatives.
    With u(beta) = Rot(a, beta) e_y and n = e_z x rho_roll, the constraint
    (v e_x + omega x r_P) . y = 0 reads G = -v (cos psi u_x - sin psi u_y) / (n . u): the
    denominator does not depend on psi (Rz leaves e_z alone), and du/dbeta = a x u.
    """
    rho_roll, a = _axis_t(der, side)
    sb, c1b, c, s = V.shared(share, (jnp.sin(beta), 1 - jnp.cos(beta), jnp.cos(psi), jnp.sin(psi)))
    R = rot_sc(a, sb, c1b)
    Rz = rotz_cs(c, s)
    Q = V.mm(Rz, R)
    a_w = V.mv(Rz, a)
    u = V.col(R, 1)
    du = V.cross(a, u)
    n = V.cross(EZ, rho_roll)
    D, dD = V.dot(n, u), V.dot(n, du)
    yx = c * u[0] - s * u[1]
    G = -p.v * yx / D
    G_psi = -p.v * (-s * u[0] - c * u[1]) / D
    G_beta = -p.v * ((c * du[0] - s * du[1]) * D - yx * dD) / D**2
    return Q, a_w, G, G_beta, G_psi


def one_wheel_pose(der, side, beta, psi):
    _, a = _axis_t(der, side)
    return V.marr(V.mm(rotz_t(psi), rot_t(a, beta)))


def one_wheel_omega(p, der, side, beta, psi, Omega):
    _, a_w, psid, _, _ = _one_wheel_frame(p, der, side, beta, psi)
    return V.arr(V.add(V.scale(psid, EZ), V.scale(Omega, a_w))), psid


def rhs_one_wheel(p, der, x, flags, side):
    """State L (side 0) or R (side 1)."""
    return as_arrays(rhs_one_wheel_t(p, der, x, flags, side))


@jax.jit  # trace cache (see _b_forces_t)
def rhs_one_wheel_t(p, der, x, flags, side, share=None):
    """State L (side 0) or R (side 1); x indexable, result of tuples (see `as_arrays`).

    `share` (None: nothing) is the caller's for the values several outputs use (`vec.shared`).
    """
    beta, psi, Omega = x[0], x[1], x[3]
    rho_roll, _ = _axis_t(der, side)
    Q, a_w, psid, G_b, G_p = V.shared(share, _one_wheel_frame(p, der, side, beta, psi, share))
    # psi_dot = G(beta, psi) and its time derivative G_beta Omega + G_psi psi_dot
    psidd = G_b * Omega + G_p * psid
    omega = V.add(V.scale(psid, EZ), V.scale(Omega, a_w))
    kappa = V.scale(Omega * psid, V.cross(EZ, a_w))  # d(a_w)/dt * Omega
    I_A, M_g, gyro = _moment_terms(p, der, Q, omega, share)
    free = (side != LEFT, side == LEFT)
    M_w = _free_moments(p, der, Q, omega, flags, free, share)
    rhs = V.sub(V.sub(V.add(M_g, M_w), gyro), V.mv(I_A, V.add(kappa, V.scale(psidd, EZ))))
    # the axis component decouples: the rolling wheel lies on the axis, its forces have no moment
    Omegad = V.dot(a_w, rhs) / V.dot(a_w, V.mv(I_A, a_w))
    omegad = V.add(V.add(V.scale(psidd, EZ), V.scale(Omegad, a_w)), kappa)
    # = N (r_P x e_z) + Lam (r_P x y)
    Mc = V.sub(V.sub(V.add(V.mv(I_A, omegad), gyro), M_g), M_w)
    r_P = V.mv(Q, rho_roll)
    u1, u2 = V.cross(r_P, EZ), V.cross(r_P, V.col(Q, 1))
    g11, g12, g22 = V.dot(u1, u1), V.dot(u1, u2), V.dot(u2, u2)
    r1, r2 = V.dot(u1, Mc), V.dot(u2, Mc)
    det = g11 * g22 - g12 * g12
    N = (r1 * g22 - g12 * r2) / det
    Lam = (g11 * r2 - r1 * g12) / det
    z = jnp.zeros_like(psid)
    left = side == LEFT
    return _state_eval(
        (Omega, psid, z, Omegad, z, z),
        (jnp.where(left, N, 0.0), jnp.where(left, 0.0, N)),
        Lam,
        Q,
        omega,
    )


def rhs_L(p, der, x, flags):
    return rhs_one_wheel(p, der, x, flags, LEFT)


def rhs_R(p, der, x, flags):
    return rhs_one_wheel(p, der, x, flags, RIGHT)


# ---------------------------------------------------------------- state N (flight)
def rhs_N(p, der, x, flags):
    return as_arrays(rhs_N_t(p, der, x, flags))


@jax.jit  # trace cache (see _b_forces_t)
def rhs_N_t(p, der, x, flags, share=None):
    """State N; x indexable, result of tuples (see `as_arrays`); `share` as in
    `rhs_one_wheel_t`."""
    omega = (x[3], x[4], x[5])
    # the pose's trigonometry, the pose and the moment sum feed every output
    trig = V.shared(share, zyx_trig(x[0], x[1], x[2]))
    Q = V.shared(share, zyx_cs(*trig))
    I_A, M_g, gyro = _moment_terms(p, der, Q, omega, share)
    M_w = _free_moments(p, der, Q, omega, flags, (True, True), share)
    M = V.shared(share, V.sub(V.add(M_g, M_w), gyro))
    # I_A^-1 = Q I_A0^-1 Q^T
    omegad = V.mv(Q, V.mv(V.m3(der.I_A_inv), V.mtv(Q, M)))
    rates = zyx_rates_cs(trig[0], trig[1], jnp.tan(x[1]), trig[2], omega)
    z = jnp.zeros_like(x[0])
    return _state_eval(tuple(rates) + tuple(omegad), (z, z), z, Q, omega)


RHS = (rhs_B, rhs_L, rhs_R, rhs_N)  # state order = outcomes.STATES
# lax.switch branches: B, one wheel (L and R share it, the side is data), N
BRANCH = np.array([0, 1, 1, 2])  # (NumPy: importing starts no JAX backend)


@jax.jit  # trace cache (see _b_forces_t)
def evaluate(mode, p, der, x, flags) -> StateEval:
    """The state's RHS selected with lax.switch (a select over the branches under vmap)."""
    side = jnp.clip(mode - 1, 0, 1)
    return jax.lax.switch(
        jnp.asarray(BRANCH)[mode],
        (
            lambda x, side: rhs_B(p, der, x, flags),
            lambda x, side: rhs_one_wheel(p, der, x, flags, side),
            lambda x, side: rhs_N(p, der, x, flags),
        ),
        x,
        side,
    )


def pose(mode, p, der, x):
    """(Q, omega) of padded state x in `mode` — the cheap kinematic part only."""

    def b(x, side):
        return V.marr(rotz_t(x[1])), V.arr(V.scale(b_heading_rate(p, der, x[1]), EZ))

    def one(x, side):
        Q, a_w, psid, _, _ = _one_wheel_frame(p, der, side, x[0], x[1])
        return V.marr(Q), V.arr(V.add(V.scale(psid, EZ), V.scale(x[3], a_w)))

    def n(x, side):
        return V.marr(zyx_t(x[0], x[1], x[2])), x[3:]

    return jax.lax.switch(jnp.asarray(BRANCH)[mode], (b, one, n), x, jnp.clip(mode - 1, 0, 1))
