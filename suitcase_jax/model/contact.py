"""Contact element of a free wheel (docs/model.md §3): vertical spring–damper and side friction.

The spring–damper acts while the wheel's contact flag is on; the integrator switches the flag
at the located instants where the wheel touches down (z = 0) or where the force returns to zero
(docs/model.md §3: F = max(0, -k z - c ż) while z < 0).  Inside a step the flag is frozen and
the force is the smooth (unclipped) law, so RK4 sees a smooth right-hand side between events.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from . import vec as V


class WheelKinematics(NamedTuple):
    rho: jnp.ndarray  # (3,) world vector A -> wheel
    z: jnp.ndarray  # height above the ground
    zdot: jnp.ndarray  # vertical velocity
    slip: jnp.ndarray  # velocity along the axle direction y (ground frame)
    F_raw: jnp.ndarray  # -k z - c zdot, the spring-damper law before clipping


def wheel_kinematics_t(p, der, Q, omega, rho_ref) -> WheelKinematics:
    """As `wheel_kinematics`, with tuple Q, omega, rho_ref (and a tuple `rho`)."""
    rho = V.mv(Q, rho_ref)
    vel = V.cross(omega, rho)  # ground-frame velocity of the wheel point:
    vel = (vel[0] + p.v, vel[1], vel[2])  # v e_x + omega x rho
    z = p.h + rho[2]
    zdot = vel[2]
    slip = V.dot(vel, V.col(Q, 1))
    return WheelKinematics(rho=rho, z=z, zdot=zdot, slip=slip, F_raw=-p.k * z - der.c * zdot)


def wheel_kinematics(p, der, Q, omega, rho_ref) -> WheelKinematics:
    w = wheel_kinematics_t(p, der, V.m3(Q), V.v3(omega), V.v3(rho_ref))
    return w._replace(rho=V.arr(w.rho))


def free_wheel_moment_t(p, der, Q, omega, rho_ref, active, share=None):
    """Moment about A of a free wheel's contact force, and the wheel's kinematics (tuples).

    Force = F e_z - mu F sat(slip / v_slip) y with F = -k z - c zdot while `active`, else 0.
    """
    w = wheel_kinematics_t(p, der, Q, omega, rho_ref)
    F = jnp.where(active, w.F_raw, 0.0)
    F, lateral = V.shared(share, (F, -p.mu * F * jnp.clip(w.slip / p.v_slip, -1.0, 1.0)))
    y = V.col(Q, 1)
    force = (lateral * y[0], lateral * y[1], F + lateral * y[2])
    return V.cross(w.rho, force), w


def free_wheel_moment(p, der, Q, omega, rho_ref, active):
    m, w = free_wheel_moment_t(p, der, V.m3(Q), V.v3(omega), V.v3(rho_ref), active)
    return V.arr(m), w._replace(rho=V.arr(w.rho))
