"""Mechanical energy in the towing-point frame (docs/model.md §7): kinetic about A, gravity,
springs.

The contact springs count with (1/2) k min(z, 0)^2 whenever a wheel is below the ground, engaged
or not.  With that storage function the clipped spring–damper F = max(0, -k z - c zdot) is
passive: while it pushes, d/dt(E) = -c zdot^2; while it is clipped (z < 0, F = 0, so
zdot >= k|z|/c > 0) the stored part falls.  Counting the spring only while engaged would show a
spurious jump of (1/2) k z^2 at every re-engagement below the ground.
"""

from __future__ import annotations

import jax.numpy as jnp


def kinetic(der, Q, omega):
    return 0.5 * omega @ (Q @ der.I_A @ Q.T) @ omega


def potential(p, der, Q):
    return p.m * p.g * (p.h + (Q @ der.rho_C)[2])


def spring(p, z):
    return 0.5 * p.k * jnp.minimum(z, 0.0) ** 2


def mechanical(p, der, Q, omega, z):
    """KE + gravity PE + the contact springs' PE; z = (z_L, z_R)."""
    return kinetic(der, Q, omega) + potential(p, der, Q) + jnp.sum(spring(p, z))
