"""One trajectory, with its time histories — the batch engine's compiled chunk on one lane."""
from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import numpy as np

from .batch import chunk_fn, prepare, record_fn, results_from_carry
from .integrate.initial import resolve_angle
from .model.params import FIELD_NAMES, Params, ParamError
from .outcomes import OUTCOMES, RUNNING, SIDES, STATES, STATE_L, STATE_R

HISTORY_KEYS = ("t", "state", "beta", "omega", "psi", "chi", "z_L", "z_R", "N_L", "N_R", "alpha")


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
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
               if f.name != "history"}
        out["overturn_side_name"] = SIDES[self.overturn_side]
        out["t_outcome"] = None if math.isnan(self.t_outcome) else self.t_outcome
        return out

    def __str__(self) -> str:
        t = "-" if math.isnan(self.t_outcome) else f"{self.t_outcome:.4f} s"
        side = f" ({SIDES[self.overturn_side]})" if self.outcome == "overturned" else ""
        tis = ", ".join(f"{k} {v:.3f} s" for k, v in self.time_in_state.items())
        return (f"outcome: {self.outcome}{side} at {t}\n"
                f"impacts: L {self.impacts_L}, R {self.impacts_R}; lift-offs: {self.liftoffs}; "
                f"captures: {self.captures} (energy change {self.energy_jumps:+.4f} J)\n"
                f"max |roll| {math.degrees(self.max_roll):.2f} deg, "
                f"max |heading| {math.degrees(self.max_heading):.2f} deg\n"
                f"time in state: {tis}; final state {self.final_state}")


def simulate(params: Params | None = None, mode: str = "L", beta0: float = 0.0,
             omega0: float = 0.0, psi0: float | None = None, record: bool = True,
             chunk_steps: int = 500, *, chi0: float | None = None,
             **overrides: Any) -> SimResult:
    """Simulate one trajectory from (beta0, omega0, psi0) in state `mode`.

    psi0 is the paper's L/R coordinate (Q = Rz(psi0) Rot(a, beta0), MODEL.md §4 v4; 0 if
    neither angle is given); give the heading chi0 instead to fix the axle's direction — one of
    the two, not both.  Extra keyword arguments override fields of `params` (e.g.
    ``simulate(v=1.5)``).
    Uses exactly the compiled chunk of the batch engine (one lane).
    """
    params = Params() if params is None else params
    if overrides:
        params = params.replace(**overrides)
    given, angle0 = resolve_angle(psi0, chi0)
    for name, val in (("beta0", beta0), ("omega0", omega0), (given, angle0)):
        if np.ndim(val) != 0:
            raise ParamError(f"initial condition {name} must be a scalar, got shape {np.shape(val)}")
    for name in FIELD_NAMES:
        if np.ndim(getattr(params, name)) != 0:
            raise ParamError(f"simulate takes scalar parameters; {name} has shape "
                             f"{np.shape(getattr(params, name))} (use run_batch for batches)")
    # prepare pads the one lane to MIN_BATCH copies: the same SIMD path as in the sweeps
    p, der, carry, _ = prepare(params, mode, beta0, omega0, **{given: angle0})
    fn = chunk_fn(int(chunk_steps), bool(record))
    n_max = 4 * int(math.ceil(float(params.t_end) / float(params.dt))) + chunk_steps
    recs = [record_fn()(p, der, carry)] if record else []
    steps = 0
    while True:
        out = fn(p, der, carry)
        carry, rec = out if record else (out, None)
        if record:
            recs.append(rec)
        steps += chunk_steps
        if int(np.asarray(carry.d.status)[0]) != RUNNING or steps >= n_max:
            break
    res = results_from_carry(carry)
    history, events = (_history(recs, carry, float(params.v_capture)) if record
                       else (None, None))
    if record:
        _flight_tilt(history, p, der)
    code = int(res["outcome"][0])
    return SimResult(
        outcome=OUTCOMES[code], overturn_side=int(res["overturn_side"][0]),
        t_outcome=float(res["t_outcome"][0]), impacts_L=int(res["impacts_L"][0]),
        impacts_R=int(res["impacts_R"][0]), liftoffs=int(res["liftoffs"][0]),
        max_roll=float(res["max_roll"][0]), max_heading=float(res["max_heading"][0]),
        captures=int(res["captures"][0]), energy_jumps=float(res["energy_jumps"][0]),
        time_in_state={s: float(v) for s, v in zip(STATES, res["time_in_state"][0])},
        final_state=STATES[int(res["final_state"][0])], params=params.resolved(),
        initial={"mode": mode, "beta0": float(beta0), "omega0": float(omega0),
                 given: float(angle0), "angle_given": given},
        history=history, events=events)


def _history(recs, carry, v_capture):
    first, rest = recs[0], recs[1:]
    cat = {f: np.concatenate([np.asarray(getattr(first, f))[:1]]
                             + [np.asarray(getattr(r, f))[0] for r in rest])
           for f in first._fields}
    t = cat["t"]
    # records after the lane was decided repeat its final time: keep up to the first of them
    n = min(int(np.searchsorted(t, float(np.asarray(carry.t)[0]), side="left")) + 1, t.size)
    state = cat["state"][:n].astype(np.int8)
    x = cat["x"][:n]
    one = (state == STATE_L) | (state == STATE_R)
    hist = {
        "t": t[:n], "state": state,
        "beta": np.where(one, x[:, 0], np.nan), "omega": np.where(one, x[:, 3], np.nan),
        "psi": np.where(one | (state == 0), x[:, 1], np.nan),
        "chi": cat["chi"][:n], "z_L": cat["z"][:n, 0], "z_R": cat["z"][:n, 1],
        "N_L": cat["force"][:n, 0], "N_R": cat["force"][:n, 1], "alpha": cat["alpha"][:n],
        "contact_L": cat["flags"][:n, 0], "contact_R": cat["flags"][:n, 1],
        "x": x,   # removed again by _flight_tilt
    }
    return hist, _events(cat, n, v_capture)


def _flight_tilt(hist, p, der):
    """History keys beta_flight, omega_flight: the tilt and its rate in state N (NaN elsewhere),
    from the pose (model.transitions.flight_tilt), for the Fig. 3 plot.  Each flight phase is
    shown in the coordinates of the one-wheel state it started from (continuous there); after
    B or at the start, in those of the lower wheel."""
    import jax

    from .outcomes import STATE_N

    hist["beta_flight"] = np.full(hist["t"].size, np.nan)
    hist["omega_flight"] = np.full(hist["t"].size, np.nan)
    state = hist["state"]
    idx = np.flatnonzero(state == STATE_N)
    if idx.size:
        # the last state before each flight sample that is not N (-1 at the start)
        last = np.where(state != STATE_N, state, -1).astype(int)
        pos = np.maximum.accumulate(np.where(state != STATE_N, np.arange(state.size), -1))
        before = np.where(pos >= 0, last[np.maximum(pos, 0)], -1)
        lower = np.where(hist["z_L"] <= hist["z_R"], 0, 1)
        side = np.where(before == STATE_L, 0, np.where(before == STATE_R, 1, lower))
        p0, d0 = (jax.tree_util.tree_map(lambda a: a[0], tree) for tree in (p, der))
        pad = np.resize(idx, 1 << (idx.size - 1).bit_length())  # few shapes: few compiles
        b, o = _flight_tilt_fn()(p0, d0, hist["x"][pad], side[pad])
        hist["beta_flight"][idx] = np.asarray(b)[:idx.size]
        hist["omega_flight"][idx] = np.asarray(o)[:idx.size]
    del hist["x"]


@functools.lru_cache(maxsize=None)
def _flight_tilt_fn():
    import jax

    from .model.transitions import flight_tilt

    return jax.jit(jax.vmap(flight_tilt, in_axes=(None, None, 0, 0)))


def _events(cat, n, v_capture) -> list[dict[str, Any]]:
    """The event log: touch-downs (impacts), releases, lift-offs, captures, outcomes."""
    out: list[dict[str, Any]] = []
    wheels = "LR"
    for i in range(n):
        for j in range(cat["ev_t"].shape[1]):
            mask = cat["ev_mask"][i, j]
            if not mask.any():
                continue
            t = float(cat["ev_t"][i, j])
            before, after = (STATES[int(m)] for m in cat["ev_mode"][i, j])
            for w in range(2):
                if mask[w]:
                    if cat["ev_flags"][i, j, w]:
                        out.append({"t": t, "event": "release", "wheel": wheels[w]})
                    else:
                        zd = float(cat["ev_zdot"][i, j, w])
                        out.append({"t": t, "event": "touchdown", "wheel": wheels[w],
                                    "zdot": zd, "impact": bool(abs(zd) > v_capture)})
                if mask[2 + w]:
                    out.append({"t": t, "event": "liftoff", "wheel": wheels[w],
                                "from": before, "to": after})
            if mask[4]:
                out.append({"t": t, "event": "overturn"})
            if mask[5]:
                out.append({"t": t, "event": "jackknife"})
        cap = int(cat["capture"][i])
        if cap >= 0:
            out.append({"t": float(cat["t"][i]), "event": "capture", "to": STATES[cap]})
    return out
