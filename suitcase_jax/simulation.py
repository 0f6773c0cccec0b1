"""One trajectory, with its time histories — the engine's step on one lane, not vmapped."""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

import functools

import jax
import jax.numpy as jnp

from .batch import MIN_BATCH, lane_columns, prepare_rows, record_program, results_from_rows
from .integrate.events import ROLLING, ground_force, observe
from .integrate.initial import resolve_angle
from .programs import on_default_device, program
from .integrate.lanes import const_width, lane_width, unpack_const, unpack_lane
from .model.params import FIELD_NAMES, Params, ParamError
from .model.geometry import body_point
from .model.states import evaluate
from .runtime import require_x64
from .outcomes import (JACKKNIFED, OUTCOMES, OVERTURNED, RUNNING, SIDES, STATES, STATE_L,
                       STATE_R)

from .schema import HISTORY_NAMES, MARKERS

HISTORY_KEYS = HISTORY_NAMES    # declared, with units, in schema.HISTORY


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

    psi0 is the paper's L/R coordinate (Q = Rz(psi0) Rot(a, beta0), docs/model.md §4 (v4); 0 if
    neither angle is given); give the heading chi0 instead to fix the axle's direction — one of
    the two, not both.  Extra keyword arguments override fields of `params` (e.g.
    ``simulate(v=1.5)``).
    Runs the engine's step on this one lane alone (`schedule.lane_step`: no vmap, so each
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
            raise ParamError(f"initial condition {name} must be a scalar, got shape {np.shape(val)}")
    for name in FIELD_NAMES:
        if np.ndim(getattr(params, name)) != 0:
            raise ParamError(f"simulate takes scalar parameters; {name} has shape "
                             f"{np.shape(getattr(params, name))} (use run_batch for batches)")
    if isinstance(chunk_steps, bool) or int(chunk_steps) != chunk_steps or int(chunk_steps) < 1:
        raise ParamError(f"invalid chunk_steps={chunk_steps!r}: must be a positive integer")
    consts, rows = prepare_rows(params, mode, beta0, omega0, batch_size=MIN_BATCH,
                                **{given: angle0})
    final, recs = run_lane(consts[0], rows[0], float(params.t_end), float(params.dt),
                           int(chunk_steps), bool(record))
    res = results_from_rows(final)
    history, events = (_history(consts[0], recs, float(params.v_capture))
                       if record else (None, None))
    if record:
        _flight_tilt(history, consts[0])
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


def run_lane(crow, row, t_end: float, dt: float, chunk_steps: int = 500, record: bool = True):
    """Integrate one prepared lane row to its outcome: (final row (1, width), rows after each
    step (steps + 1, width) with the start first, or None).

    The lane runs alone, not in a batch (`batch.record_program`): each step computes only its
    own motion state's no-event step, and the complete step only where something happens.
    """
    status = lane_columns()["status"]
    dev_c = jnp.asarray(crow)
    dev_r = jnp.asarray(row)
    # always the recording program: one compilation whether or not histories are wanted
    fn = record_program(chunk_steps)
    n_max = 4 * int(math.ceil(t_end / dt)) + chunk_steps
    recs = [row[None]] if record else []
    steps = 0
    while True:
        dev_r, rec = fn(dev_c, dev_r)
        if record:
            recs.append(np.asarray(rec))
        steps += chunk_steps
        if int(np.asarray(dev_r[status])) != RUNNING or steps >= n_max:
            break
    return np.asarray(dev_r)[None], (np.vstack(recs) if record else None)


def _observe_row(crow, row):
    """What a history shows of one lane row: heading, roll, heights, vertical speeds, forces,
    and the positions of the markers A, C, L, R (4, 3) (`model.geometry.body_point`)."""
    p, der = unpack_const(crow)
    c = unpack_lane(row).c
    here = evaluate(c.d.mode, p, der, c.x, c.d.flags)
    ob = observe(p, der, here.Q, here.omega)
    markers = jnp.stack([body_point(p, c.t, here.Q, rho) for rho in
                         (jnp.zeros_like(der.rho_C), der.rho_C, der.rho_L, der.rho_R)])
    return ob.chi, ob.alpha, ob.z, ob.zdot, ground_force(c.d.mode, c.d.flags, here, ob), markers


OBSERVE_ROWS = 512     # rows observed per call: one program for every history


@functools.lru_cache(maxsize=None)
def _observe_rows():
    """`_observe_row` over OBSERVE_ROWS rows of one lane, compiled once (or loaded: a warm
    process does not trace it again; `programs`)."""
    specs = (jax.ShapeDtypeStruct((const_width(),), jnp.float64),
             jax.ShapeDtypeStruct((OBSERVE_ROWS, lane_width()), jnp.float64))
    return program(f"observe-n{OBSERVE_ROWS}", jax.vmap(_observe_row, in_axes=(None, 0)),
                   on_default_device(specs))


def _history(crow, rows, v_capture):
    col = lane_columns()
    t = rows[:, col["t"]]
    # rows after the lane was decided repeat its final time: keep up to the first of them
    n = min(int(np.searchsorted(t, t[-1], side="left")) + 1, t.size)
    rows = rows[:n]
    size = OBSERVE_ROWS                      # observe in fixed-size pieces: one program
    pad = -(-n // size) * size
    padded = np.concatenate([rows, np.repeat(rows[-1:], pad - n, axis=0)])
    obs = [np.concatenate([np.asarray(a) for a in parts])[:n] for parts in zip(*(
        _observe_rows()(jnp.asarray(crow), jnp.asarray(padded[i:i + size]))
        for i in range(0, pad, size)))]
    chi, alpha, z, zdot, force, markers = obs
    state = rows[:, col["mode"]].astype(np.int8)
    x = rows[:, col["x"]]
    flags = rows[:, col["flags"]] > 0.5
    one = (state == STATE_L) | (state == STATE_R)
    hist = {
        "t": t[:n], "state": state,
        "beta": np.where(one, x[:, 0], np.nan), "omega": np.where(one, x[:, 3], np.nan),
        "psi": np.where(one | (state == 0), x[:, 1], np.nan),
        "chi": chi, "z_L": z[:, 0], "z_R": z[:, 1],
        "N_L": force[:, 0], "N_R": force[:, 1], "alpha": alpha,
        "contact_L": flags[:, 0], "contact_R": flags[:, 1],
        **{f"r_{name}": markers[:, i] for i, name in enumerate(MARKERS)},
        "x": x,   # removed again by _flight_tilt
    }
    return hist, _events(rows, zdot, v_capture)


def _flight_tilt(hist, crow):
    """History keys beta_flight, omega_flight: the tilt and its rate in state N (NaN elsewhere),
    from the pose (model.transitions.flight_tilt), for the Fig. 3 plot.  Each flight phase is
    shown in the coordinates of the one-wheel state it started from (continuous there); after
    B or at the start, in those of the lower wheel."""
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
        pad = np.resize(idx, 1 << (idx.size - 1).bit_length())  # few shapes: few programs
        b, o = _flight_tilt_fn(pad.size)(jnp.asarray(crow), jnp.asarray(hist["x"][pad]),
                                         jnp.asarray(side[pad], jnp.int32))
        hist["beta_flight"][idx] = np.asarray(b)[:idx.size]
        hist["omega_flight"][idx] = np.asarray(o)[:idx.size]
    del hist["x"]


@functools.lru_cache(maxsize=None)
def _flight_tilt_fn(n: int):
    """`flight_tilt` of n flight poses (constant row, poses (n, 6), sides (n,)), compiled once
    per n (a power of two) or loaded, like `_observe_rows`."""
    from .model.transitions import flight_tilt

    def tilt(crow, x, side):
        return jax.vmap(flight_tilt, in_axes=(None, None, 0, 0))(*unpack_const(crow), x, side)

    specs = (jax.ShapeDtypeStruct((const_width(),), jnp.float64),
             jax.ShapeDtypeStruct((n, 6), jnp.float64), jax.ShapeDtypeStruct((n,), jnp.int32))
    return program(f"flight-tilt-n{n}", tilt, on_default_device(specs))


def _events(rows, zdot, v_capture) -> list[dict[str, Any]]:
    """The event log from successive lane rows: touch-downs (impacts), releases, lift-offs,
    captures, outcomes.  A step that meets an event ends at it, so a row's time is the event's.
    """
    col = lane_columns()
    rolling = np.asarray(ROLLING)
    out: list[dict[str, Any]] = []
    wheels = "LR"
    mode = rows[:, col["mode"]].astype(int)
    flags = rows[:, col["flags"]] > 0.5
    impacts = rows[:, col["impacts"]]
    status = rows[:, col["status"]].astype(int)
    # only rows where the discrete state changed can hold an event
    keys = np.column_stack([mode, flags, rows[:, col["captures"]], status])
    changed = np.nonzero(np.any(keys[1:] != keys[:-1], axis=1))[0] + 1
    for i in changed:
        t = float(rows[i, col["t"]])
        before, after = mode[i - 1], mode[i]
        for w in range(2):
            free_both = not rolling[before, w] and not rolling[after, w]
            if free_both and flags[i, w] != flags[i - 1, w]:
                if flags[i, w]:
                    zd = float(zdot[i, w])
                    out.append({"t": t, "event": "touchdown", "wheel": wheels[w], "zdot": zd,
                                "impact": bool(impacts[i, w] > impacts[i - 1, w])})
                else:
                    out.append({"t": t, "event": "release", "wheel": wheels[w]})
            if rolling[before, w] and not rolling[after, w]:
                out.append({"t": t, "event": "liftoff", "wheel": wheels[w],
                            "from": STATES[before], "to": STATES[after]})
        if rows[i, col["captures"]] > rows[i - 1, col["captures"]]:
            out.append({"t": t, "event": "capture", "to": STATES[after]})
        if status[i] != status[i - 1]:
            if status[i] == OVERTURNED:
                out.append({"t": t, "event": "overturn"})
            elif status[i] == JACKKNIFED:
                out.append({"t": t, "event": "jackknife"})
    return out
