"""Rotations, frames and the pose-derived quantities of docs/model.md §1 (heading, roll, heights).

Small linear algebra is written out element by element (`mv`, `mm`, `vdot`, ...): under `vmap`
a 3 x 3 `@` becomes a batched `dot` that XLA:CPU runs as one tiny matrix product per lane and
that no fusion can cross, while sums of products fuse with the rest of the arithmetic into a
few loops over the lanes.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from . import vec as V

# module constants in NumPy: importing the module starts no JAX backend
EX = np.array([1.0, 0.0, 0.0])
EY = np.array([0.0, 1.0, 0.0])
EZ = np.array([0.0, 0.0, 1.0])


def vdot(a, b):
    """a . b of 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def mv(A, x):
    """A @ x for a 3 x 3 matrix and a 3-vector."""
    return A[:, 0] * x[0] + A[:, 1] * x[1] + A[:, 2] * x[2]


def mtv(A, x):
    """A.T @ x."""
    return A[0] * x[0] + A[1] * x[1] + A[2] * x[2]


def mm(A, B):
    """A @ B of 3 x 3 matrices."""
    return jnp.stack([mv(A, B[:, j]) for j in range(3)], axis=1)


def cross(a, b):
    return jnp.stack(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def skew(w):
    z = jnp.zeros_like(w[0])
    return jnp.array([[z, -w[2], w[1]], [w[2], z, -w[0]], [-w[1], w[0], z]])


def rot_t(axis, angle):
    """Rotation by `angle` about the unit vector `axis` (Rodrigues), as a tuple matrix.

    R = I + sin K + (1 - cos) K^2 with K^2 = a a^T - I.
    """
    return rot_sc(axis, jnp.sin(angle), 1 - jnp.cos(angle))


def rot_sc(axis, s, c1):
    """`rot_t` from s = sin(angle) and c1 = 1 - cos(angle)."""
    x, y, z = axis
    return (
        (1 + c1 * (x * x - 1), c1 * x * y - s * z, c1 * x * z + s * y),
        (c1 * y * x + s * z, 1 + c1 * (y * y - 1), c1 * y * z - s * x),
        (c1 * z * x - s * y, c1 * z * y + s * x, 1 + c1 * (z * z - 1)),
    )


def rot(axis, angle):
    """Rotation by `angle` about the unit vector `axis` (Rodrigues)."""
    return V.marr(rot_t(V.v3(axis), angle))


def rotz_cs(c, s):
    """Rz from its cosine and sine, as a tuple matrix."""
    z, o = jnp.zeros_like(c), jnp.ones_like(c)
    return ((c, -s, z), (s, c, z), (z, z, o))


def rotz_t(a):
    return rotz_cs(jnp.cos(a), jnp.sin(a))


def rotz(a):
    return V.marr(rotz_t(a))


def zyx_t(yaw, pitch, roll):
    """Q = Rz(yaw) Ry(pitch) Rx(roll) as a tuple matrix (written out)."""
    return zyx_cs(*zyx_trig(yaw, pitch, roll))


def zyx_trig(yaw, pitch, roll):
    """(cos, sin) of yaw, pitch and roll, in that order: what `zyx_cs` takes."""
    return (
        jnp.cos(yaw),
        jnp.sin(yaw),
        jnp.cos(pitch),
        jnp.sin(pitch),
        jnp.cos(roll),
        jnp.sin(roll),
    )


def zyx_cs(cz, sz, cy, sy, cx, sx):
    """`zyx_t` from the cosines and sines of its angles."""
    return (
        (cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx),
        (sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx),
        (-sy, cy * sx, cy * cx),
    )


def zyx_to_matrix(ang):
    """Q = Rz(ang[0]) Ry(ang[1]) Rx(ang[2]) (yaw, pitch, roll) — the flight-state coordinates."""
    return V.marr(zyx_t(ang[0], ang[1], ang[2]))


def matrix_to_zyx(Q):
    """Inverse of `zyx_to_matrix` (pitch in (-pi/2, pi/2))."""
    yaw = jnp.arctan2(Q[1, 0], Q[0, 0])
    pitch = jnp.arcsin(jnp.clip(-Q[2, 0], -1.0, 1.0))
    roll = jnp.arctan2(Q[2, 1], Q[2, 2])
    return jnp.stack([yaw, pitch, roll])


def zyx_rates_t(yaw, pitch, omega):
    """Z-Y-X angle rates (tuple) from the inertial angular velocity omega (tuple)."""
    return zyx_rates_cs(jnp.cos(yaw), jnp.sin(yaw), jnp.tan(pitch), jnp.cos(pitch), omega)


def zyx_rates_cs(c, s, tan_pitch, cos_pitch, omega):
    """`zyx_rates_t` from cos(yaw), sin(yaw), tan(pitch) and cos(pitch)."""
    w0 = c * omega[0] + s * omega[1]  # Rz(yaw)^T omega
    w1 = -s * omega[0] + c * omega[1]
    return (omega[2] + w0 * tan_pitch, w1, w0 / cos_pitch)


def heading_t(Q):
    """chi = atan2(-y_x, y_y) of the axle direction y = Q e_y (docs/model.md §1), tuple Q."""
    return jnp.arctan2(-Q[0][1], Q[1][1])


def heading(Q):
    """chi = atan2(-y_x, y_y) of the axle direction y = Q e_y (docs/model.md §1)."""
    y = Q[:, 1]
    return jnp.arctan2(-y[0], y[1])


def towing_point(p, t):
    """r_A(t) = (v t, 0, h): the ball joint A, towed at a constant speed along X (model.md §1)."""
    t = jnp.asarray(t, dtype=jnp.float64)
    return jnp.stack([p.v * t, jnp.zeros_like(t), p.h + jnp.zeros_like(t)])


def body_point(p, t, Q, rho):
    """World position r_A(t) + Q rho of the body point with reference vector rho (docs/model.md
    §1): the markers A (rho = 0), C, L and R of the paper's Figs. 7-8 at pose Q."""
    return towing_point(p, t) + mv(Q, rho)


def roll_angle(z_L, z_R, b):
    """alpha = asin((z_L - z_R)/(2b)), positive when the left wheel is higher."""
    return jnp.arcsin(jnp.clip((z_L - z_R) / (2 * b), -1.0, 1.0))


def solve2(A, r):
    """Solution of the 2x2 system A x = r (explicit: batched LAPACK calls are slow on CPU)."""
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return jnp.stack([r[0] * A[1, 1] - A[0, 1] * r[1], A[0, 0] * r[1] - r[0] * A[1, 0]]) / det


def solve3_columns(c1, c2, c3, r):
    """Solution x of [c1 c2 c3] x = r by Cramer's rule with triple products."""
    c23 = cross(c2, c3)
    det = vdot(c1, c23)
    return jnp.stack([vdot(r, c23), vdot(c1, cross(r, c3)), vdot(c1, cross(c2, r))]) / det
