"""Initial conditions (MODEL.md §7): (beta0, Omega0, heading psi0) in state L or R, or psi0 in B."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..model.params import ParamError
from ..model.states import LEFT, RIGHT, pose
from ..model.transitions import one_wheel_start
from ..outcomes import RUNNING, STATE_B, STATE_L
from .events import Disc, observe
from .stepper import Carry

NEVER = 1.0e9  # "time since lift-off" of a wheel that never lifted


def _start(p, der, mode, beta0, omega0, psi0):
    """Coordinates of a start in `mode` (static int) and its free wheel's index (None in B)."""
    if mode == STATE_B:
        return jnp.zeros(6).at[1].set(psi0), None
    side = LEFT if mode == STATE_L else RIGHT
    return one_wheel_start(p, der, side, beta0, omega0, psi0), 1 - side


def _free_wheel_obs(p, der, mode, x, free):
    """(z, zdot, F_raw) of the free wheel at coordinates x (pose only, no dynamics)."""
    ob = observe(p, der, *pose(mode, p, der, x))
    return ob.z[free], ob.zdot[free], ob.F_raw[free]


def free_wheel_state(p, der, mode, beta0, omega0, psi0):
    """(z, zdot) of the free wheel of a one-wheel start (zeros for B)."""
    x, free = _start(p, der, mode, beta0, omega0, psi0)
    if free is None:
        return jnp.zeros(()), jnp.zeros(())
    return _free_wheel_obs(p, der, mode, x, free)[:2]


def initial_carry(p, der, mode, beta0, omega0, psi0) -> Carry:
    beta0, omega0, psi0 = (jnp.asarray(a, dtype=jnp.float64) for a in (beta0, omega0, psi0))
    x, free = _start(p, der, mode, beta0, omega0, psi0)
    flags = jnp.zeros(2, dtype=bool)
    m = jnp.asarray(mode, dtype=jnp.int32)
    if free is not None:
        z, zd, F = _free_wheel_obs(p, der, mode, x, free)
        # a free wheel resting on the ground at the start: a state-B start (MODEL.md §7)
        near = (jnp.abs(z) <= p.z_capture) & (jnp.abs(zd) < p.v_capture)
        x = jnp.where(near, _start(p, der, STATE_B, beta0, omega0, psi0)[0], x)
        m = jnp.where(near, STATE_B, m).astype(jnp.int32)
        flags = flags.at[free].set(~near & (z < 0) & (F > 0))
    f64 = lambda a: jnp.asarray(a, dtype=jnp.float64)  # noqa: E731 (strong dtypes: the
    i32 = lambda a: jnp.asarray(a, dtype=jnp.int32)    # noqa: E731  chunk's output matches)
    d = Disc(m, flags, jnp.zeros(2), jnp.full(2, NEVER, dtype=jnp.float64), i32(RUNNING),
             f64(jnp.nan), i32(0), jnp.zeros(2, jnp.int32), i32(0), i32(0), f64(0.0), i32(0))
    return Carry(f64(0.0), x, d, f64(0.0), f64(0.0), jnp.zeros(4), i32(0))


def check_initial(p, der, mode, beta0, omega0, psi0) -> None:
    """Refuse starts with a wheel below the ground by more than z_capture (names the value).

    `p` and `der` are lane-batched (leading axis = lane, as in the batch engine).
    """
    b, o, s = (np.atleast_1d(np.asarray(a, dtype=float)) for a in (beta0, omega0, psi0))
    for name, a in (("beta0", b), ("omega0", o), ("psi0", s)):
        if not np.all(np.isfinite(a)):
            bad = a[~np.isfinite(a)][0]
            raise ParamError(f"invalid initial condition {name}={bad}: must be finite")
    if mode == STATE_B:
        return
    z, _ = _free_heights(p, der, mode, b, o, s)
    zc = np.broadcast_to(np.asarray(p.z_capture, dtype=float), z.shape)
    bad = z < -zc
    if np.any(bad):
        i = int(np.nonzero(bad)[0][0])
        wheel = "right" if mode == STATE_L else "left"
        raise ParamError(
            f"invalid initial condition beta0={b[i % b.size]:g}: in state {'LR'[mode - 1]} the "
            f"{wheel} wheel starts {(-z[i]) * 1e3:.3g} mm below the ground (more than "
            f"z_capture={zc[i]:g} m); use the opposite sign of beta0 or the other state")


def _free_heights(p, der, mode, b, o, s):
    """Free-wheel heights of lane-batched params/derived (leading axis = lane)."""
    f = jax.vmap(lambda pp, dd, bb, oo, ss: free_wheel_state(pp, dd, mode, bb, oo, ss))
    z, zd = f(p, der, jnp.asarray(b), jnp.asarray(o), jnp.asarray(s))
    return np.asarray(z), np.asarray(zd)
