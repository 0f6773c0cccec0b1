"""Initial conditions (docs/model.md §4, §7): (beta0, Omega0, psi0) in state L or R, or a heading.

The paper's initial condition is given in the L (or R) phase space: psi0 is the coordinate
psi of Q = Rz(psi0) Rot(a, beta0).  Instead of psi0 the heading chi0 of that pose may be given
(psi0 is then solved for); exactly one of the two.  `angle_given` names which one an angle is
("psi0" or "chi0"; a static argument of the compiled start).  In state B both are the same.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..model.params import ParamError
from ..model.states import LEFT, RIGHT, pose
from ..model.transitions import one_wheel_heading, one_wheel_start, one_wheel_start_heading
from ..outcomes import RUNNING, STATE_B, STATE_L
from .carry import Carry, Discrete, Outcome, Tally
from .events import observe

NEVER = 1.0e9  # "time since lift-off" of a wheel that never lifted
ANGLES = ("psi0", "chi0")  # the paper's L/R coordinate psi0, or the heading chi0


def resolve_angle(psi0=None, chi0=None):
    """(name, value) of the one angle given: psi0 (default 0 if neither) or chi0, never both."""
    if psi0 is not None and chi0 is not None:
        raise ParamError(
            f"give either psi0 (the paper's L/R coordinate) or chi0 (the heading), "
            f"not both: got psi0={np.asarray(psi0).ravel()[:1].tolist()} and "
            f"chi0={np.asarray(chi0).ravel()[:1].tolist()}"
        )
    return ("chi0", chi0) if chi0 is not None else ("psi0", 0.0 if psi0 is None else psi0)


def _check_given(angle_given):
    if angle_given not in ANGLES:
        raise ParamError(f"invalid angle_given={angle_given!r}: use 'psi0' or 'chi0'")


def _start(p, der, mode, beta0, omega0, angle0, angle_given="psi0"):
    """Coordinates of a start in `mode` (static int) and its free wheel's index (None in B)."""
    _check_given(angle_given)
    if mode == STATE_B:
        return jnp.zeros(6).at[1].set(angle0), None  # in B, psi = chi
    side = LEFT if mode == STATE_L else RIGHT
    make = one_wheel_start if angle_given == "psi0" else one_wheel_start_heading
    return make(p, der, side, beta0, omega0, angle0), 1 - side


def start_heading(p, der, mode, beta0, angle0, angle_given="psi0"):
    """Heading chi0 of a start (the pose's heading; = angle0 if chi0 was given or in B)."""
    if mode == STATE_B or angle_given == "chi0":
        return jnp.asarray(angle0, dtype=jnp.float64)
    side = LEFT if mode == STATE_L else RIGHT
    return one_wheel_heading(der, side, beta0, angle0)


def _free_wheel_obs(p, der, mode, x, free):
    """(z, zdot, F_raw) of the free wheel at coordinates x (pose only, no dynamics)."""
    ob = observe(p, der, *pose(mode, p, der, x))
    return ob.z[free], ob.zdot[free], ob.F_raw[free]


def free_wheel_state(p, der, mode, beta0, omega0, angle0, angle_given="psi0"):
    """(z, zdot) of the free wheel of a one-wheel start (zeros for B)."""
    x, free = _start(p, der, mode, beta0, omega0, angle0, angle_given)
    if free is None:
        return jnp.zeros(()), jnp.zeros(())
    return _free_wheel_obs(p, der, mode, x, free)[:2]


def initial_carry(p, der, mode, beta0, omega0, angle0, angle_given="psi0") -> Carry:
    """The carry at t = 0; `angle0` is psi0 or chi0 as `angle_given` (static) says."""
    beta0, omega0, angle0 = (jnp.asarray(a, dtype=jnp.float64) for a in (beta0, omega0, angle0))
    x, free = _start(p, der, mode, beta0, omega0, angle0, angle_given)
    flags = jnp.zeros(2, dtype=bool)
    m = jnp.asarray(mode, dtype=jnp.int32)
    if free is not None:
        z, zd, F = _free_wheel_obs(p, der, mode, x, free)
        # a free wheel resting on the ground at the start: a state-B start (docs/model.md §7) with
        # the heading of that pose
        near = (jnp.abs(z) <= p.z_capture) & (jnp.abs(zd) < p.v_capture)
        chi0 = start_heading(p, der, mode, beta0, angle0, angle_given)
        x = jnp.where(near, _start(p, der, STATE_B, beta0, omega0, chi0)[0], x)
        m = jnp.where(near, STATE_B, m).astype(jnp.int32)
        flags = flags.at[free].set(~near & (z < 0) & (F > 0))
    return state_carry(x, m, flags)


def fresh_discrete(mode, flags=None) -> Discrete:
    """The discrete state of a trajectory that starts now in motion state `mode`: every dwell
    clock at 0, no recent lift-off and no wheel resting (an engaged wheel that is slower than
    v_capture is flagged by its rest guard at the first step, an event at t = 0); `flags` (2,)
    bool: the free wheels' contact elements engaged (default none)."""
    flags = jnp.zeros(2, dtype=bool) if flags is None else jnp.asarray(flags, dtype=bool)
    return Discrete(
        mode=jnp.asarray(mode, dtype=jnp.int32),
        flags=flags,
        clock=jnp.zeros(2),
        since_lo=jnp.full(2, NEVER, dtype=jnp.float64),
        resting=jnp.zeros(2, dtype=bool),
    )


def state_carry(x, mode, flags=None) -> Carry:
    """The carry at t = 0 of a trajectory starting in motion state `mode` (B, L, R or N) at the
    padded coordinates `x` (6,) of that state (model/states.py), contact flags `flags`:
    running, no events yet (`fresh_discrete`).

    The supported way to start anywhere, flight or a wheel on its spring included, which no
    (beta0, Omega0, psi0) reaches; `initial_carry` ends here too.  Nothing is checked: the
    coordinates are taken as they are.
    """
    # strong dtypes: the chunk's output matches
    f64 = lambda a: jnp.asarray(a, dtype=jnp.float64)  # noqa: E731
    i32 = lambda a: jnp.asarray(a, dtype=jnp.int32)  # noqa: E731
    outcome = Outcome(status=i32(RUNNING), t_out=f64(jnp.nan), overturn_side=i32(0))
    tally = Tally(
        impacts=jnp.zeros(2, jnp.int32),
        liftoffs=i32(0),
        captures=i32(0),
        energy_jumps=f64(0.0),
        switches=i32(0),
        max_roll=f64(0.0),
        max_heading=f64(0.0),
        time_in_state=jnp.zeros(4),
    )
    return Carry(
        t=f64(0.0),
        x=f64(x),
        d=fresh_discrete(mode, flags),
        outcome=outcome,
        tally=tally,
        n_steps=i32(0),
    )


def start_error(mode, beta0, depth, z_capture, index=None, n=1) -> str:
    """The message refusing a start whose free wheel is `depth` m below the ground."""
    wheel = "right" if mode == STATE_L else "left"
    at = f" (trajectory {index} of {n})" if n > 1 and index is not None else ""
    return (
        f"invalid initial condition beta0={beta0:g}{at}: in state {'LR'[mode - 1]} the "
        f"{wheel} wheel starts {depth * 1e3:.3g} mm below the ground (more than "
        f"z_capture={z_capture:g} m); use the opposite sign of beta0 or the other state"
    )
