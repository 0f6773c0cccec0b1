"""Rotations, frames and the pose-derived quantities of MODEL.md §1 (heading, roll, heights)."""
from __future__ import annotations

import jax.numpy as jnp

EX = jnp.array([1.0, 0.0, 0.0])
EY = jnp.array([0.0, 1.0, 0.0])
EZ = jnp.array([0.0, 0.0, 1.0])


def skew(w):
    z = jnp.zeros_like(w[0])
    return jnp.array([[z, -w[2], w[1]], [w[2], z, -w[0]], [-w[1], w[0], z]])


def rot(axis, angle):
    """Rotation by `angle` about the unit vector `axis` (Rodrigues)."""
    K = skew(axis)
    return jnp.eye(3) + jnp.sin(angle) * K + (1 - jnp.cos(angle)) * (K @ K)


def rotz(a):
    c, s = jnp.cos(a), jnp.sin(a)
    z, o = jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.array([[c, -s, z], [s, c, z], [z, z, o]])


def roty(a):
    c, s = jnp.cos(a), jnp.sin(a)
    z, o = jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.array([[c, z, s], [z, o, z], [-s, z, c]])


def rotx(a):
    c, s = jnp.cos(a), jnp.sin(a)
    z, o = jnp.zeros_like(a), jnp.ones_like(a)
    return jnp.array([[o, z, z], [z, c, -s], [z, s, c]])


def zyx_to_matrix(ang):
    """Q = Rz(ang[0]) Ry(ang[1]) Rx(ang[2]) (yaw, pitch, roll) — the flight-state coordinates."""
    return rotz(ang[0]) @ roty(ang[1]) @ rotx(ang[2])


def matrix_to_zyx(Q):
    """Inverse of `zyx_to_matrix` (pitch in (-pi/2, pi/2))."""
    yaw = jnp.arctan2(Q[1, 0], Q[0, 0])
    pitch = jnp.arcsin(jnp.clip(-Q[2, 0], -1.0, 1.0))
    roll = jnp.arctan2(Q[2, 1], Q[2, 2])
    return jnp.stack([yaw, pitch, roll])


def zyx_rates(ang, omega):
    """Z-Y-X angle rates from the inertial angular velocity omega."""
    w = rotz(ang[0]).T @ omega
    cp = jnp.cos(ang[1])
    roll_dot = w[0] / cp
    return jnp.stack([w[2] + w[0] * jnp.tan(ang[1]), w[1], roll_dot])


def heading(Q):
    """chi = atan2(-y_x, y_y) of the axle direction y = Q e_y (MODEL.md §1)."""
    y = Q[:, 1]
    return jnp.arctan2(-y[0], y[1])


def roll_angle(z_L, z_R, b):
    """alpha = asin((z_L - z_R)/(2b)), positive when the left wheel is higher."""
    return jnp.arcsin(jnp.clip((z_L - z_R) / (2 * b), -1.0, 1.0))


def solve2(A, r):
    """Solution of the 2x2 system A x = r (explicit: batched LAPACK calls are slow on CPU)."""
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return jnp.stack([r[0] * A[1, 1] - A[0, 1] * r[1], A[0, 0] * r[1] - r[0] * A[1, 0]]) / det


def solve3_columns(c1, c2, c3, r):
    """Solution x of [c1 c2 c3] x = r by Cramer's rule with triple products."""
    det = c1 @ jnp.cross(c2, c3)
    return jnp.stack([r @ jnp.cross(c2, c3), c1 @ jnp.cross(r, c3), c1 @ jnp.cross(c2, r)]) / det
