"""Guards and transitions of the hybrid system (docs/model.md §5, §6).

Guard vector (an event fires when a guard goes from > 0 to <= 0 inside a step):

====  =================================================================================
0, 1  contact of the free wheel L, R: off -> on when max(k(z + eps), eps_F - F) <= 0 (touch-down
      z = 0 with F = -k z - c zdot > 0); on -> off when min(-k z, F) <= 0 (force back to 0)
2, 3  lift-off of the rolling wheel L, R: N <= 0
4     overturn: alpha_over - |alpha| <= 0
5     jackknife: psi_max - |chi| <= 0
6, 7  a rest of the engaged free wheel L, R begins (the capture rule's |zdot| < v_capture):
      |zdot| - v_capture + EPS_V <= 0 while its rest flag `Discrete.resting` is off (1 while it
      is on and |zdot| < v_capture)
====  =================================================================================

Capture (a resting free wheel becoming a rolling one) is applied where a wheel's dwell clock
reaches t_dwell (a step ends there: `stepper.capture_due`).  The clock measures the rest from
its located start (guards 6, 7, or the element's engagement with |zdot| < v_capture); a rest
ends at the first step end or event where |zdot| >= v_capture or the element has released
(`stepper.dwell`): when it ended does not matter, only that it did, and the step that would
capture checks it at the capture's instant.  So the capture decision and its time do not
depend on the step grid (docs/model.md §5).

A transition is planned (`transition_plan`: which events apply, the target state, its
coordinates), the state after it evaluated by the complete step (its one evaluation site), and
applied (`transition_apply`: refusals, energy change, clocks, counters).  Which outcome a step
ends with is decided once, at its end, by `outcome.decide`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..model import vec as V
from ..model.contact import wheel_kinematics_t
from ..model.energy import kinetic, mechanical, potential
from ..model.geometry import heading_t, roll_angle
from ..model.states import BRANCH, LEFT, RIGHT, b_forces, pose
from ..model.transitions import to_B, to_N, to_one_wheel
from ..outcomes import STATE_B, STATE_L, STATE_N, STATE_R
from .carry import Discrete, Tally

N_GUARDS = 8
EPS_Z = 1e-9  # m: a wheel that has just lifted (z = 0) is not touching down again
EPS_F = 1e-9  # N: engagement needs F > EPS_F, release F <= 0: the two guards never both fire
# m/s: a rest begins at |zdot| <= v_capture - EPS_V, ends at |zdot| >= v_capture: the wheel at
# a located rest's start is inside it
EPS_V = 1e-9
# three-state variant (docs/model.md §5, v4): an instant switch may not raise E = kinetic +
# gravity by more than SWITCH_GAIN_TOL (the bound on their number: outcome.MAX_SWITCHES)
SWITCH_GAIN_TOL = 1e-9  # J

# rolling wheels (L, R) of each state, in STATES order B, L, R, N
# which wheels roll in each state (NumPy: importing starts no JAX backend; `rolling` indexes it)
ROLLING = np.array([[True, True], [True, False], [False, True], [False, False]])


def rolling_in(mode):
    """(left rolls, right rolls) in state `mode` (a traced int)."""
    return jnp.asarray(ROLLING)[mode]


class Observed(NamedTuple):
    z: jnp.ndarray  # (2,)
    zdot: jnp.ndarray  # (2,)
    F_raw: jnp.ndarray  # (2,)
    chi: jnp.ndarray
    alpha: jnp.ndarray


@jax.jit  # trace cache (see model/states.py _b_forces_t)
def observe_t(p, der, Q, omega) -> Observed:
    """`observe` of a tuple pose; the wheel fields are (L, R) tuples."""
    wl = wheel_kinematics_t(p, der, Q, omega, V.v3(der.rho_L))
    wr = wheel_kinematics_t(p, der, Q, omega, V.v3(der.rho_R))
    return Observed(
        z=(wl.z, wr.z),
        zdot=(wl.zdot, wr.zdot),
        F_raw=(wl.F_raw, wr.F_raw),
        chi=heading_t(Q),
        alpha=roll_angle(wl.z, wr.z, p.b),
    )


def observe(p, der, Q, omega) -> Observed:
    ob = observe_t(p, der, V.m3(Q), V.v3(omega))
    return ob._replace(z=jnp.stack(ob.z), zdot=jnp.stack(ob.zdot), F_raw=jnp.stack(ob.F_raw))


def ground_force(mode, flags, here, ob):
    """Vertical ground force on each wheel: N if rolling, the spring–damper force if free."""
    rolling = rolling_in(mode)
    return jnp.where(rolling, here.N, jnp.where(flags, jnp.maximum(ob.F_raw, 0.0), 0.0))


@jax.jit  # trace cache (see model/states.py _b_forces_t)
def guards_t(p, rolling, flags, N, ob, resting):
    """`guards` on tuples: rolling, flags, N, resting and the wheel fields of `ob` are (L, R)
    pairs."""

    def wheel(i):
        g_on = jnp.maximum(p.k * (ob.z[i] + EPS_Z), EPS_F - ob.F_raw[i])
        g_off = jnp.minimum(-p.k * ob.z[i], ob.F_raw[i])
        return jnp.where(rolling[i], 1.0, jnp.where(flags[i], g_off, g_on))

    def rest(i):
        speed = jnp.abs(ob.zdot[i])
        g = jnp.where(resting[i] & (speed < p.v_capture), 1.0, speed - p.v_capture + EPS_V)
        return jnp.where(rolling[i] | ~flags[i], 1.0, g)

    return (
        wheel(0),
        wheel(1),
        jnp.where(rolling[0], N[0], 1.0),
        jnp.where(rolling[1], N[1], 1.0),
        p.alpha_over - jnp.abs(ob.alpha),
        p.psi_max - jnp.abs(ob.chi),
        rest(0),
        rest(1),
    )


def guards(p, mode, flags, N, ob, resting):
    """Guard vector (see the module docstring); N = normal forces of the rolling wheels,
    `resting` the rest flags (`Discrete.resting`)."""
    return jnp.stack(guards_t(p, rolling_in(mode), flags, N, ob, resting))


def map_state(p, der, target, Q, omega):
    """Coordinates of pose (Q, omega) in state `target` (projections: docs/model.md §5)."""
    return jax.lax.switch(
        jnp.asarray(BRANCH)[target],
        (
            lambda side: to_B(p, der, Q, omega),
            lambda side: to_one_wheel(p, der, side, Q, omega),
            lambda side: to_N(Q, omega),
        ),
        jnp.clip(target - 1, 0, 1),
    )


def _no_gain_switch(p, der, instant, target, mapped, here):
    """docs/model.md §5 (v4): an instant L <-> R switch must not add energy.

    If the mapped one-wheel state has E = kinetic + gravitational energy larger than now by
    more than SWITCH_GAIN_TOL, the suitcase goes to B instead (B's map keeps the heading),
    provided both of B's normal forces are positive there; otherwise the switch stays as it was.
    Returns the (target, coordinates) to use; unchanged unless `instant`.
    """
    energy = lambda Q, om: kinetic(der, Q, om) + potential(p, der, Q)  # noqa: E731
    e_now = energy(here.Q, here.omega)
    e_one = energy(*pose(target, p, der, mapped))
    x_B = to_B(p, der, here.Q, here.omega)
    N_B = b_forces(p, der, x_B[1])[0][:2]
    to_b = instant & (e_one > e_now + SWITCH_GAIN_TOL) & jnp.all(N_B > 0)
    return jnp.where(to_b, STATE_B, target), jnp.where(to_b, x_B, mapped)


class Plan(NamedTuple):
    """Which events apply and the state they lead to (`transition_plan`), before the state
    after a change is evaluated."""

    moving: jnp.ndarray  # the state changes: the maps ran, `after` is evaluated
    after_mode: jnp.ndarray  # the new state, its coordinates and contact flags
    after_x: jnp.ndarray
    after_flags: jnp.ndarray
    flags: jnp.ndarray  # contact flags after the toggles
    lo: jnp.ndarray  # (2,) rolling wheels lifting off
    rd: jnp.ndarray  # (2,) free wheels captured
    instant: jnp.ndarray  # an instant L <-> R switch (three-state variant)
    excluded: jnp.ndarray  # the three-state variant would have to enter flight


@jax.jit  # trace cache (see model/states.py _b_forces_t)
def transition_plan(p, der, d: Discrete, x, here, ob, mask, ready) -> Plan:
    """Which of the events of `mask` (the guards applied) and the captures of `ready` apply,
    the target state and, where it differs from the current one, the mapped coordinates
    (docs/model.md §5).  At an event `ready` is all False (captures happen at step ends), at
    a step's end `mask` is."""
    mode = d.mode
    rolling = rolling_in(mode)
    flight = jnp.asarray(p.flight, dtype=bool)
    # 1. contact element of free wheels switches on/off
    toggle = mask[0:2] & ~rolling
    flags = d.flags ^ toggle
    # 2. lift-off of rolling wheels
    lo = mask[2:4] & rolling
    lo_any = lo[0] | lo[1]
    # lift-off target; three-state variant: an entry into N captures the other wheel at once
    other_engaged = jnp.where(mode == STATE_L, flags[RIGHT], flags[LEFT])
    from_one = jnp.where(flight, STATE_N, jnp.where(mode == STATE_L, STATE_R, STATE_L))
    lo_target = jnp.select(
        [mode == STATE_B, (mode == STATE_L) | (mode == STATE_R)],
        [jnp.where(lo[0] & lo[1], STATE_N, jnp.where(lo[0], STATE_R, STATE_L)), from_one],
        STATE_N,
    )
    instant = lo_any & ~flight & (mode != STATE_B)
    excluded = lo_any & ~flight & ((mode == STATE_B) & lo[0] & lo[1] | instant & ~other_engaged)
    # 3. capture of resting free wheels (only at step ends; lift-off has priority)
    rd = ready & ~rolling & ~lo_any
    cap_target = jnp.select(
        [mode == STATE_N],
        [jnp.where(rd[0] & rd[1], STATE_B, jnp.where(rd[0], STATE_L, STATE_R))],
        STATE_B,
    )
    cap_any = rd[0] | rd[1]
    target = jnp.where(lo_any, lo_target, jnp.where(cap_any, cap_target, mode))

    # 4. the new coordinates: from B to L/R nothing moves (beta = 0, Omega = 0, same psi);
    #    B -> N (both wheels lifting at once) maps the pose like any entry into N.  Only a
    #    lane whose state changes needs the maps, the state after and the energies: a real
    #    branch where the step is not vmapped (a contact toggle or a step end without capture
    #    keeps its state, and then nothing reads them)
    def moved(_):
        mapped = map_state(p, der, target, here.Q, here.omega)
        tgt, mapped = _no_gain_switch(p, der, instant, target, mapped, here)
        x_new = jnp.where((tgt == mode) | ((mode == STATE_B) & (tgt != STATE_N)), x, mapped)
        return tgt, x_new

    moving = target != mode
    tgt, x_new = jax.lax.cond(moving, moved, lambda _: (target, x), None)
    return Plan(
        moving=moving,
        after_mode=tgt,
        after_x=x_new,
        after_flags=flags & ~rolling_in(tgt),
        flags=flags,
        lo=lo,
        rd=rd,
        instant=instant,
        excluded=excluded,
    )


class Applied(NamedTuple):
    """The consequences of a transition (`transition_apply`)."""

    d: Discrete
    x: jnp.ndarray
    # its counters updated (impacts, lift-offs, captures, energy jumps, instant switches)
    tally: Tally
    excluded: jnp.ndarray  # the outcome rule `flight_excluded` holds (outcome.decide)


@jax.jit  # trace cache (see model/states.py _b_forces_t)
def transition_apply(
    p, der, d: Discrete, tally: Tally, x, here, ob, mask, plan: Plan, after
) -> Applied:
    """The consequences of the transition `plan`, with `after` the evaluation of the state
    after a change (read only where `plan.moving`): a capture or instant switch needs a
    positive normal force at the wheels that become rolling (else it is refused, or the
    variant excluded), the energy it changes, the clocks, rest flags and counters."""
    mode = d.mode
    rolling = rolling_in(mode)
    lo, rd, instant, flags = plan.lo, plan.rd, plan.instant, plan.flags
    lo_any, cap_any = lo[0] | lo[1], rd[0] | rd[1]
    engaged = flags & ~d.flags
    # an engagement faster than v_capture is an impact
    impacts = tally.impacts + (engaged & (jnp.abs(ob.zdot) > p.v_capture)).astype(jnp.int32)

    def gained(_):
        ob_after = observe(p, der, after.Q, after.omega)
        gain = mechanical(p, der, after.Q, after.omega, ob_after.z) - mechanical(
            p, der, here.Q, here.omega, ob.z
        )
        return after.N, gain

    N_after, gain = jax.lax.cond(
        plan.moving, gained, lambda _: (jnp.zeros_like(here.N), jnp.zeros_like(x[0])), None
    )
    target = plan.after_mode
    x_new = plan.after_x
    # wheels that become rolling: captured ones, or the other wheel of an instant switch
    becomes_rolling = jnp.where(instant, ~rolling & rolling_in(target), rd & rolling_in(target))
    flags_new = plan.after_flags
    # a capture (or instant switch) needs a positive normal force at the captured wheel(s)
    ok = jnp.all(jnp.where(becomes_rolling, N_after > 0, True))
    projecting = (cap_any & ~lo_any) | instant
    refused = projecting & ~ok
    excluded = plan.excluded | (instant & ~ok)
    keep = refused & ~instant | excluded  # refused capture: nothing changes but the clocks
    target = jnp.where(keep, mode, target)
    x_new = jnp.where(keep, x, x_new)
    flags_new = jnp.where(keep, flags, flags_new)
    accepted = projecting & ~keep
    clock = jnp.where(rd | lo | becomes_rolling, 0.0, d.clock)
    # rest flags: from |zdot| where an element engages now; a rest begins at guards 6, 7
    resting = jnp.where(engaged, jnp.abs(ob.zdot) < p.v_capture, d.resting | mask[6:8])
    since_lo = jnp.where(lo, 0.0, d.since_lo)
    new = Discrete(
        mode=target.astype(jnp.int32),
        flags=flags_new,
        clock=clock,
        since_lo=since_lo,
        resting=resting,
    )
    tally = tally._replace(
        impacts=impacts,
        liftoffs=tally.liftoffs + jnp.sum(lo).astype(jnp.int32),
        captures=tally.captures + accepted.astype(jnp.int32),
        energy_jumps=tally.energy_jumps + jnp.where(accepted, gain, 0.0),
        switches=tally.switches + (instant & ~excluded).astype(jnp.int32),
    )
    return Applied(d=new, x=x_new, tally=tally, excluded=excluded)
