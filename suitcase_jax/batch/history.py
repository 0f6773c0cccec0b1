"""The time histories and event log of one lane, from its states after each step (the rows a
`LaneState.record` keeps): heading, roll, heights, forces, marker paths, the flight tilt, and
the touch-downs, releases, lift-offs, captures and outcomes between successive rows.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ..integrate.events import ROLLING, ground_force, observe
from ..integrate.lanes import const_width, lane_columns, lane_width, unpack_const, unpack_lane
from ..model.geometry import body_point
from ..model.states import evaluate
from ..model.transitions import flight_tilt
from ..outcomes import JACKKNIFED, OVERTURNED, STATE_L, STATE_N, STATE_R, STATES
from ..programs import on_default_device, program
from ..schema import MARKERS


def history(crow, rows, v_capture: float) -> tuple[dict[str, np.ndarray], list[dict[str, Any]]]:
    """(histories keyed by schema.HISTORY_NAMES, event log) of one lane's successive rows
    (the start first) under its constant row `crow`."""
    hist, events = _history(crow, rows, v_capture)
    _flight_tilt(hist, crow)
    return hist, events


def _observe_row(crow, row):
    """What a history shows of one lane row: heading, roll, heights, vertical speeds, forces,
    and the positions of the markers A, C, L, R (4, 3) (`model.geometry.body_point`)."""
    p, der = unpack_const(crow)
    c = unpack_lane(row).c
    here = evaluate(c.d.mode, p, der, c.x, c.d.flags)
    ob = observe(p, der, here.Q, here.omega)
    markers = jnp.stack(
        [
            body_point(p, c.t, here.Q, rho)
            for rho in (jnp.zeros_like(der.rho_C), der.rho_C, der.rho_L, der.rho_R)
        ]
    )
    return ob.chi, ob.alpha, ob.z, ob.zdot, ground_force(c.d.mode, c.d.flags, here, ob), markers


OBSERVE_ROWS = 512  # rows observed per call: one program for every history


@functools.cache
def _observe_rows():
    """`_observe_row` over OBSERVE_ROWS rows of one lane, compiled once (or loaded: a warm
    process does not trace it again; `programs`)."""
    specs = (
        jax.ShapeDtypeStruct((const_width(),), jnp.float64),
        jax.ShapeDtypeStruct((OBSERVE_ROWS, lane_width()), jnp.float64),
    )
    return program(
        f"observe-n{OBSERVE_ROWS}",
        jax.vmap(_observe_row, in_axes=(None, 0)),
        on_default_device(specs),
    )


def _history(crow, rows, v_capture):
    col = lane_columns()
    t = rows[:, col["t"]]
    # rows after the lane was decided repeat its final time: keep up to the first of them
    n = min(int(np.searchsorted(t, t[-1], side="left")) + 1, t.size)
    rows = rows[:n]
    size = OBSERVE_ROWS  # observe in fixed-size pieces: one program
    pad = -(-n // size) * size
    padded = np.concatenate([rows, np.repeat(rows[-1:], pad - n, axis=0)])
    obs = [
        np.concatenate([np.asarray(a) for a in parts])[:n]
        for parts in zip(
            *(
                _observe_rows()(jnp.asarray(crow), jnp.asarray(padded[i : i + size]))
                for i in range(0, pad, size)
            )
        )
    ]
    chi, alpha, z, zdot, force, markers = obs
    state = rows[:, col["mode"]].astype(np.int8)
    x = rows[:, col["x"]]
    flags = rows[:, col["flags"]] > 0.5
    one = (state == STATE_L) | (state == STATE_R)
    hist = {
        "t": t[:n],
        "state": state,
        "beta": np.where(one, x[:, 0], np.nan),
        "omega": np.where(one, x[:, 3], np.nan),
        "psi": np.where(one | (state == 0), x[:, 1], np.nan),
        "chi": chi,
        "z_L": z[:, 0],
        "z_R": z[:, 1],
        "N_L": force[:, 0],
        "N_R": force[:, 1],
        "alpha": alpha,
        "contact_L": flags[:, 0],
        "contact_R": flags[:, 1],
        **{f"r_{name}": markers[:, i] for i, name in enumerate(MARKERS)},
        "x": x,  # removed again by _flight_tilt
    }
    return hist, _events(rows, zdot, v_capture)


def _flight_tilt(hist, crow):
    """History keys beta_flight, omega_flight: the tilt and its rate in state N (NaN elsewhere),
    from the pose (model.transitions.flight_tilt), for the Fig. 3 plot.  Each flight phase is
    shown in the coordinates of the one-wheel state it started from (continuous there); after
    B or at the start, in those of the lower wheel."""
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
        b, o = _flight_tilt_fn(pad.size)(
            jnp.asarray(crow), jnp.asarray(hist["x"][pad]), jnp.asarray(side[pad], jnp.int32)
        )
        hist["beta_flight"][idx] = np.asarray(b)[: idx.size]
        hist["omega_flight"][idx] = np.asarray(o)[: idx.size]
    del hist["x"]


@functools.cache
def _flight_tilt_fn(n: int):
    """`flight_tilt` of n flight poses (constant row, poses (n, 6), sides (n,)), compiled once
    per n (a power of two) or loaded, like `_observe_rows`."""

    def tilt(crow, x, side):
        return jax.vmap(flight_tilt, in_axes=(None, None, 0, 0))(*unpack_const(crow), x, side)

    specs = (
        jax.ShapeDtypeStruct((const_width(),), jnp.float64),
        jax.ShapeDtypeStruct((n, 6), jnp.float64),
        jax.ShapeDtypeStruct((n,), jnp.int32),
    )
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
                    out.append(
                        {
                            "t": t,
                            "event": "touchdown",
                            "wheel": wheels[w],
                            "zdot": zd,
                            "impact": bool(impacts[i, w] > impacts[i - 1, w]),
                        }
                    )
                else:
                    out.append({"t": t, "event": "release", "wheel": wheels[w]})
            if rolling[before, w] and not rolling[after, w]:
                out.append(
                    {
                        "t": t,
                        "event": "liftoff",
                        "wheel": wheels[w],
                        "from": STATES[before],
                        "to": STATES[after],
                    }
                )
        if rows[i, col["captures"]] > rows[i - 1, col["captures"]]:
            out.append({"t": t, "event": "capture", "to": STATES[after]})
        if status[i] != status[i - 1]:
            if status[i] == OVERTURNED:
                out.append({"t": t, "event": "overturn"})
            elif status[i] == JACKKNIFED:
                out.append({"t": t, "event": "jackknife"})
    return out
