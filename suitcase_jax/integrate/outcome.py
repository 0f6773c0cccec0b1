"""The outcome rules of docs/model.md §6 and their priority, written once.

`Rules` holds one condition per outcome, its fields in priority order: where several hold in
the same step, the first decides (`PRIORITY`, the codes in that order; docs/model.md §6 states
the same order and tests/test_hybrid.py checks both against each other).  A decided outcome
never changes.  `rules` evaluates the conditions at a complete step's end (the event's findings
included), `decide` applies them: the complete step (`stepper.after_step_end`) is the one place
that decides.  `time_limits` is the rule for the end of a lane's time, which the no-event step
(`fast.fast_step`) also reads: a step that reaches t_end or the step cap goes to the complete
step, which decides it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..model.states import b_forces
from ..outcomes import OVERTURNED, RUNNING, STATE_B, UNDECIDED, outcome_code
from .carry import Outcome

STEP_CAP = 3  # a lane is unresolved after STEP_CAP * t_end / dt steps short of t_end
STABLE_POINTS = 8  # extra headings between chi and 0 checked by the stability test
MAX_SWITCHES = 50  # three-state variant: the (MAX_SWITCHES + 1)-th instant switch is `chatter`


class Rules(NamedTuple):
    """Whether each outcome's condition holds, in priority order (the first that holds
    decides)."""

    overturned: jnp.ndarray  # |alpha| reached alpha_over (guard 4 applied)
    jackknifed: jnp.ndarray  # |chi| reached psi_max (guard 5 applied)
    flight_excluded: jnp.ndarray  # the three-state variant would have to enter flight
    chatter: jnp.ndarray  # more than MAX_SWITCHES instant switches
    nonfinite: jnp.ndarray  # a NaN or Inf in the coordinates
    stable: jnp.ndarray  # in B and cannot leave it (`stable_in_B`)
    undecided: jnp.ndarray  # t_end reached
    unresolved: jnp.ndarray  # the step cap reached short of t_end


PRIORITY = tuple(outcome_code(name) for name in Rules._fields)


def time_limits(p, t, n_steps):
    """(t_end reached, step cap reached) for a lane at time t after n_steps steps."""
    dt = jnp.asarray(p.dt, dtype=jnp.float64)
    return t >= p.t_end - 1e-9 * dt, n_steps >= STEP_CAP * p.t_end / dt


def stable_in_B(p, der, chi):
    """Both normal forces positive at chi and at STABLE_POINTS headings between chi and 0."""
    s = jnp.linspace(0.0, 1.0, STABLE_POINTS + 1)
    N = jax.vmap(lambda f: b_forces(p, der, f * chi)[0][:2])(s)
    return jnp.all(N > 0)


def rules(
    p,
    der,
    before: Outcome,
    *,
    overturned,
    jackknifed,
    flight_excluded,
    switches,
    mode,
    x,
    chi,
    t,
    n_steps,
) -> Rules:
    """The conditions at a step's end: the event's (overturn, jackknife, the variant's
    exclusion), the switch count, and the state at the end (motion state `mode`, coordinates
    `x`, heading `chi`, time `t`, steps taken).  The stability test runs only where the lane
    is in B and no earlier rule holds (a real branch where the step is not vmapped)."""
    chatter = switches > MAX_SWITCHES
    in_B = (
        (mode == STATE_B)
        & (before.status == RUNNING)
        & ~(overturned | jackknifed | flight_excluded | chatter)
    )
    stable = in_B & (
        jax.lax.cond(in_B, lambda: stable_in_B(p, der, chi), lambda: jnp.asarray(False))
        | (jnp.abs(chi) <= p.psi_stable)
    )
    reached, capped = time_limits(p, t, n_steps)
    return Rules(
        overturned=overturned,
        jackknifed=jackknifed,
        flight_excluded=flight_excluded,
        chatter=chatter,
        nonfinite=~jnp.all(jnp.isfinite(x)),
        stable=stable,
        undecided=reached,
        unresolved=capped,
    )


def decide(before: Outcome, rules: Rules, t, roll) -> Outcome:
    """The outcome after a step: `before` if already decided, else the first rule of `rules`
    that holds (PRIORITY), decided at time t (nan for `undecided`: no outcome by t_end), with
    the overturn side from the roll angle (+1 left wheel up where roll > 0, else -1)."""
    status = jnp.select([before.status != RUNNING, *rules], [before.status, *PRIORITY], RUNNING)
    now = (before.status == RUNNING) & (status != RUNNING)
    side = jnp.where(now & (status == OVERTURNED), jnp.where(roll > 0, 1, -1), before.overturn_side)
    return Outcome(
        status=status.astype(jnp.int32),
        t_out=jnp.where(now, jnp.where(status == UNDECIDED, jnp.nan, t), before.t_out),
        overturn_side=side.astype(jnp.int32),
    )
