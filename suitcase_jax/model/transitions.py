"""Maps between the coordinate sets of the motion states (docs/model.md §5).

- `to_N`: any pose -> flight coordinates; exact (orientation and angular velocity preserved).
- `to_one_wheel`: capture of one wheel (N -> L/R, and the three-state variant's instant switch):
  the pose of the family Rz(psi) Rot(a, beta) nearest to Q (smallest rotation angle, i.e. the
  largest trace of Q_new^T Q), and the angular velocity projected onto the admissible line
  {psi_dot(beta, psi) e_z + Omega a_w} in the I_A metric (kinetic-energy projection).
- `to_B`: capture into B holds the heading; omega is then the single admissible point.
- `one_wheel_start`: the paper's initial condition (beta0, Omega0, psi0) of state L or R, with
  psi0 the coordinate (docs/model.md §4); `one_wheel_start_heading`: the same with the heading chi0
  given instead (psi0 solved for).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .geometry import EZ, heading, matrix_to_zyx, rot, rotz, skew, solve2, zyx_to_matrix
from .states import LEFT, one_wheel_axis, one_wheel_omega, one_wheel_pose

NEWTON_ITERATIONS = 3


def wrap(a):
    return jnp.arctan2(jnp.sin(a), jnp.cos(a))


def to_N(Q, omega):
    return jnp.concatenate([matrix_to_zyx(Q), omega])


def to_B(p, der, Q, omega):
    return jnp.zeros(6).at[1].set(heading(Q))


def one_wheel_psi_from_heading(der, side, beta, chi):
    """Coordinate psi of state L/R whose heading is chi at tilt beta (exact: Rz adds to chi)."""
    _, a = one_wheel_axis(der, side)
    return wrap(chi - heading(rot(a, beta)))


def one_wheel_heading(der, side, beta, psi):
    """Heading chi of the state-L/R pose Rz(psi) Rot(a, beta) (the inverse of the above)."""
    _, a = one_wheel_axis(der, side)
    return wrap(psi + heading(rot(a, beta)))


def one_wheel_start(p, der, side, beta0, Omega0, psi0):
    """x of the paper's initial condition (beta0, Omega0, psi0): Q = Rz(psi0) Rot(a, beta0)."""
    return jnp.zeros(6).at[0].set(beta0).at[1].set(wrap(psi0)).at[3].set(Omega0)


def one_wheel_start_heading(p, der, side, beta0, Omega0, chi0):
    """x of the start (beta0, Omega0, heading chi0): psi0 solved from the heading."""
    psi = one_wheel_psi_from_heading(der, side, beta0, chi0)
    return one_wheel_start(p, der, side, beta0, Omega0, psi)


def _free_wheel(der, side):
    return jnp.where(side == LEFT, der.rho_R, der.rho_L)


def _beta_from_height(der, side, target):
    """Tilt beta of state L/R at which the free wheel's reference vector has z = target."""
    rho_free = _free_wheel(der, side)
    _, a = one_wheel_axis(der, side)
    # (Rot(a, beta) rho)_z = A cos(beta) + B sin(beta) + C   (Rodrigues)
    adot = a @ rho_free
    A = rho_free[2] - a[2] * adot
    B = jnp.cross(a, rho_free)[2]
    C = a[2] * adot
    r = jnp.hypot(A, B)
    phi = jnp.arctan2(B, A)
    delta = jnp.arccos(jnp.clip((target - C) / r, -1.0, 1.0))
    b1, b2 = wrap(phi + delta), wrap(phi - delta)
    return jnp.where(jnp.abs(b1) <= jnp.abs(b2), b1, b2)


def nearest_one_wheel_pose(der, side, Q):
    """(beta, psi) maximising f = trace(Q_new^T Q) over the one-wheel family Rz(psi) Rot(a, beta).

    Newton's method from the pose that has the free wheel's height and the heading of Q
    (a fixed number of iterations).  With P = Rz Rot(a, beta), K_z = [e_z]x, K = [a]x and
    <X, Y> = trace(X^T Y): f_psi = <K_z P, Q>, f_beta = <P K, Q>, f_psipsi = <K_z^2 P, Q>,
    f_betabeta = <P K^2, Q>, f_psibeta = <K_z P K, Q>.
    """
    beta = _beta_from_height(der, side, (Q @ _free_wheel(der, side))[2])
    _, a = one_wheel_axis(der, side)
    psi = wrap(heading(Q) - heading(rot(a, beta)))
    Kz, K = skew(EZ), skew(a)

    def newton(_, q):
        P = one_wheel_pose(der, side, q[0], q[1])
        inner = lambda X: jnp.sum(X * Q)  # noqa: E731
        KzP, PK = Kz @ P, P @ K
        g = jnp.stack([inner(PK), inner(KzP)])
        H = jnp.array([[inner(PK @ K), inner(KzP @ K)], [inner(KzP @ K), inner(Kz @ KzP)]])
        # the maximum has a negative definite Hessian; guard the step against a bad start
        return q + jnp.clip(-solve2(H, g), -0.2, 0.2)

    q = jax.lax.fori_loop(0, NEWTON_ITERATIONS, newton, jnp.stack([beta, psi]))
    return q[0], q[1]


def to_one_wheel(p, der, side, Q, omega):
    beta, psi = nearest_one_wheel_pose(der, side, Q)
    Q_new = one_wheel_pose(der, side, beta, psi)
    _, a = one_wheel_axis(der, side)
    a_w = rotz(psi) @ a
    _, psid = one_wheel_omega(p, der, side, beta, psi, 0.0)
    I_A = Q_new @ der.I_A @ Q_new.T
    Omega = (a_w @ I_A @ (omega - psid * EZ)) / (a_w @ I_A @ a_w)
    return jnp.zeros(6).at[0].set(beta).at[1].set(psi).at[3].set(Omega)


def flight_tilt(p, der, x_N, side):
    """(beta, Omega) of a flight pose in the coordinates of state L (side 0) or R (side 1), for
    plots: the nearest pose of that one-wheel family and the tilt rate projected as
    `to_one_wheel` does (what a capture of that wheel would give).  Exact, hence continuous,
    at a lift-off from that state.
    """
    x = to_one_wheel(p, der, side, zyx_to_matrix(x_N[:3]), x_N[3:6])
    return x[0], x[3]
