"""A lane's state between steps, by role: `Carry` = time, coordinates and three records.

- `Discrete`: the discrete part of the motion state (what the next step's RHS and guards read);
- `Outcome`: the decision (status, its time, the overturn side), written only by
  `outcome.decide`;
- `Tally`: what the trajectory reports but never reads (counters, energy changes, maxima,
  time per state).

`lanes.lane_columns` names a lane row's columns by these records' field names, flattened (so
the names are unique across the records).  Build them by keyword: `initial.state_carry` makes
the fresh ones.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


class Discrete(NamedTuple):
    """The discrete part of the hybrid state (docs/model.md §5)."""

    mode: jnp.ndarray  # int32 motion state (B, L, R, N)
    flags: jnp.ndarray  # (2,) bool: the free wheel's contact element engaged
    clock: jnp.ndarray  # (2,) dwell clock of each wheel (capture rule)
    since_lo: jnp.ndarray  # (2,) time since the wheel's own lift-off
    # (2,) bool: the engaged free wheel's |zdot| is below v_capture (set at engagement and by
    # guards 6, 7, cleared by `dwell`)
    resting: jnp.ndarray


class Outcome(NamedTuple):
    """The outcome (docs/model.md §6): RUNNING until `outcome.decide` decides it, then fixed."""

    status: jnp.ndarray  # int32 outcome code, RUNNING while undecided
    t_out: jnp.ndarray  # time of the outcome (nan: undecided at t_end)
    overturn_side: jnp.ndarray  # int32 side of overturning (+1 left up, -1 right up, 0 none)


class Tally(NamedTuple):
    """The per-trajectory diagnostics (docs/model.md §6): counted, never read by the step."""

    impacts: jnp.ndarray  # (2,) int32 engagements faster than v_capture
    liftoffs: jnp.ndarray  # int32
    captures: jnp.ndarray  # int32
    energy_jumps: jnp.ndarray  # J, signed sum of energy changes at captures / instant switches
    switches: jnp.ndarray  # int32 instant switches of the three-state variant (incl. -> B)
    max_roll: jnp.ndarray  # largest |roll| so far
    max_heading: jnp.ndarray  # largest |heading| so far
    time_in_state: jnp.ndarray  # (4,) time spent in B, L, R, N


class Carry(NamedTuple):
    """One lane between steps."""

    t: jnp.ndarray
    x: jnp.ndarray  # (6,) padded coordinates of state d.mode (model/states.py)
    d: Discrete
    outcome: Outcome
    tally: Tally
    n_steps: jnp.ndarray  # steps taken (a safety cap ends a lane that stalls)
