"""One trajectory, with its time histories — the engine's step on one lane, not vmapped."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .batch import MIN_BATCH, LaneState
from .integrate.initial import resolve_angle
from .model.params import FIELD_NAMES, ParamError, Params
from .outcomes import OUTCOMES, SIDES, STATES
from .runtime import require_x64
from .schema import HISTORY_NAMES

HISTORY_KEYS = HISTORY_NAMES  # declared, with units, in schema.HISTORY


@dataclasses.dataclass
class SimResult:
    outcome: str
    overturn_side: int
    t_outcome: float
    impacts_L: int
    impacts_R: int
    liftoffs: int
    max_roll: float
    max_heading: float
    captures: int
    energy_jumps: float
    time_in_state: dict[str, float]
    final_state: str
    params: dict[str, Any]
    initial: dict[str, Any]
    history: dict[str, np.ndarray] | None = None
    events: list[dict[str, Any]] | None = None

    @property
    def impacts(self) -> dict[str, int]:
        return {"L": self.impacts_L, "R": self.impacts_R}

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (everything but the history)."""
        out = {
            f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "history"
        }
        out["overturn_side_name"] = SIDES[self.overturn_side]
        out["t_outcome"] = None if math.isnan(self.t_outcome) else self.t_outcome
        return out

    def __str__(self) -> str:
        t = "-" if math.isnan(self.t_outcome) else f"{self.t_outcome:.4f} s"
        side = f" ({SIDES[self.overturn_side]})" if self.outcome == "overturned" else ""
        tis = ", ".join(f"{k} {v:.3f} s" for k, v in self.time_in_state.items())
        return (
            f"outcome: {self.outcome}{side} at {t}\n"
            f"impacts: L {self.impacts_L}, R {self.impacts_R}; lift-offs: {self.liftoffs}; "
            f"captures: {self.captures} (energy change {self.energy_jumps:+.4f} J)\n"
            f"max |roll| {math.degrees(self.max_roll):.2f} deg, "
            f"max |heading| {math.degrees(self.max_heading):.2f} deg\n"
            f"time in state: {tis}; final state {self.final_state}"
        )


def simulate(
    params: Params | None = None,
    mode: str = "L",
    beta0: float = 0.0,
    omega0: float = 0.0,
    psi0: float | None = None,
    record: bool = True,
    chunk_steps: int = 500,
    *,
    chi0: float | None = None,
    **overrides: Any,
) -> SimResult:
    """Simulate one trajectory from (beta0, omega0, psi0) in state `mode`.

    psi0 is the paper's L/R coordinate (Q = Rz(psi0) Rot(a, beta0), docs/model.md §4 (v4); 0 if
    neither angle is given); give the heading chi0 instead to fix the axle's direction — one of
    the two, not both.  Extra keyword arguments override fields of `params` (e.g.
    ``simulate(v=1.5)``).
    Runs the engine's step on this one lane alone (`LaneState.record`: no vmap, so each
    step computes only its own state's fast step, and the complete step only where something
    happens); its numbers equal a sweep's run with batch_size = MIN_BATCH, bit for bit.  With
    `record`, the lane's state after every step is kept and the histories and the event log
    are derived from it.
    """
    require_x64("simulate")
    params = Params() if params is None else params
    if overrides:
        params = params.replace(**overrides)
    given, angle0 = resolve_angle(psi0, chi0)
    for name, val in (("beta0", beta0), ("omega0", omega0), (given, angle0)):
        if np.ndim(val) != 0:
            raise ParamError(
                f"initial condition {name} must be a scalar, got shape {np.shape(val)}"
            )
    for name in FIELD_NAMES:
        if np.ndim(getattr(params, name)) != 0:
            raise ParamError(
                f"simulate takes scalar parameters; {name} has shape "
                f"{np.shape(getattr(params, name))} (use run_batch for batches)"
            )
    if isinstance(chunk_steps, bool) or int(chunk_steps) != chunk_steps or int(chunk_steps) < 1:
        raise ParamError(f"invalid chunk_steps={chunk_steps!r}: must be a positive integer")
    start = LaneState.start(params, mode, beta0, omega0, batch_size=MIN_BATCH, **{given: angle0})
    final, steps = start.record(int(chunk_steps), keep=bool(record))
    res = final.results()
    history, events = steps.history() if steps is not None else (None, None)
    code = int(res["outcome"][0])
    return SimResult(
        outcome=OUTCOMES[code],
        overturn_side=int(res["overturn_side"][0]),
        t_outcome=float(res["t_outcome"][0]),
        impacts_L=int(res["impacts_L"][0]),
        impacts_R=int(res["impacts_R"][0]),
        liftoffs=int(res["liftoffs"][0]),
        max_roll=float(res["max_roll"][0]),
        max_heading=float(res["max_heading"][0]),
        captures=int(res["captures"][0]),
        energy_jumps=float(res["energy_jumps"][0]),
        time_in_state={s: float(v) for s, v in zip(STATES, res["time_in_state"][0])},
        final_state=STATES[int(res["final_state"][0])],
        params=params.resolved(),
        initial={
            "mode": mode,
            "beta0": float(beta0),
            "omega0": float(omega0),
            given: float(angle0),
            "angle_given": given,
        },
        history=history,
        events=events,
    )
