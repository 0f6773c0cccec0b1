"""Mechanical energy in the towing-point frame (MODEL.md §7): kinetic about A, gravity, springs."""
from __future__ import annotations

import jax.numpy as jnp


def kinetic(der, Q, omega):
    return 0.5 * omega @ (Q @ der.I_A @ Q.T) @ omega


def potential(p, der, Q):
    return p.m * p.g * (p.h + (Q @ der.rho_C)[2])


def spring(p, z, active):
    return jnp.where(active, 0.5 * p.k * z**2, 0.0)


def mechanical(p, der, Q, omega, z, flags):
    """KE + gravity PE + the active springs' PE; z = (z_L, z_R), flags = contact on/off."""
    return kinetic(der, Q, omega) + potential(p, der, Q) + jnp.sum(spring(p, z, flags))
