"""Outcome and motion-state codes shared by the integrator, the sweeps, the files and the plots."""

from __future__ import annotations

# docs/model.md §6: small integer codes stored in results (flag_values / flag_meanings)
# (v4 appended `chatter` and `unresolved`: existing codes never change, files stay readable)
OUTCOMES: tuple[str, ...] = (
    "stable",
    "overturned",
    "jackknifed",
    "undecided",
    "nonfinite",
    "flight_excluded",
    "chatter",
    "unresolved",
)
(STABLE, OVERTURNED, JACKKNIFED, UNDECIDED, NONFINITE, FLIGHT_EXCLUDED, CHATTER, UNRESOLVED) = (
    range(len(OUTCOMES))
)
RUNNING = -1  # internal: trajectory not decided yet

# docs/model.md §4: the four motion states, in lax.switch branch order
STATES: tuple[str, ...] = ("B", "L", "R", "N")
STATE_B, STATE_L, STATE_R, STATE_N = range(4)

# overturn side: +1 left wheel up (positive roll), -1 right wheel up, 0 none
SIDES = {1: "left_up", -1: "right_up", 0: "none"}


def outcome_code(name: str) -> int:
    try:
        return OUTCOMES.index(name)
    except ValueError:
        raise ValueError(f"unknown outcome {name!r}; known: {', '.join(OUTCOMES)}") from None


def state_code(name: str) -> int:
    try:
        return STATES.index(str(name).upper())
    except ValueError:
        raise ValueError(f"unknown motion state {name!r}; use one of B, L, R, N") from None
