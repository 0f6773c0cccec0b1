"""`LaneState`: the typed handle of lanes' states, and the mapping from lane fields to results.

A lane's state is a packed float64 row (integrate/lanes.py) under a constant row of its
parameters; that layout is the engine package's business (`suitcase_jax/batch/` and
`suitcase_jax/integrate/`, tests/test_structure.py).  Everything else holds a `LaneState`:
`start` it from parameters and initial conditions, `advance` it to the outcomes (in a batch)
or `record` one lane step by step, read its `results()` (keyed by `RESULT_KEYS`) or the
`history()` of recorded states, and look at a lane's time, motion state, contacts, status and
coordinates, its distance to another state and the interpolation between two (edge tracking).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import jax.numpy as jnp
import numpy as np

from .. import schema
from ..integrate.lanes import lane_columns
from ..model.params import FIELD_NAMES, Params
from ..outcomes import RUNNING, STATES
from . import history as _hist
from . import programs
from .inputs import prepare_rows
from .pool import run_rows
from .programs import MIN_BATCH

RESULT_KEYS = schema.RESULT_KEYS  # the result variables are declared in suitcase_jax/schema.py

#: where each result variable (schema.RESULTS) is kept in a lane: (lane field, component)
RESULT_FIELDS: dict[str, tuple[str, int | None]] = {
    "outcome": ("status", None),
    "overturn_side": ("overturn_side", None),
    "t_outcome": ("t_out", None),
    "impacts_L": ("impacts", 0),
    "impacts_R": ("impacts", 1),
    "liftoffs": ("liftoffs", None),
    "captures": ("captures", None),
    "energy_jumps": ("energy_jumps", None),
    "max_roll": ("max_roll", None),
    "max_heading": ("max_heading", None),
    **{f"time_in_{s}": ("time_in_state", i) for i, s in enumerate(STATES)},
    "final_state": ("mode", None),
}
#: the lane fields a state interpolates (`LaneState.interp`); the others are the A side's
CONTINUOUS = (
    "t",
    "x",
    "clock",
    "since_lo",
    "energy_jumps",
    "max_roll",
    "max_heading",
    "time_in_state",
)
#: what two states must share to be joined (`LaneState.same_kind`)
MUST_AGREE = ("mode", "flags", "status")
# A constant row starts with the Params fields, one column each, in FIELD_NAMES order (the
# ravel of (Params, Derived); tests/test_trajectories.py checks it against unpack_const)
_PARAM_COLUMN = {name: i for i, name in enumerate(FIELD_NAMES)}


def results_from_rows(rows: np.ndarray) -> dict[str, np.ndarray]:
    """The per-trajectory results (`RESULT_KEYS`) from final lane rows (n, width).

    Stacked variables (schema: those with ``result``) come back as one (n, k) array in
    declaration order.
    """
    columns = lane_columns()
    out: dict[str, np.ndarray] = {}
    stacked: dict[str, list[np.ndarray]] = {}
    for v in schema.RESULTS:
        field, index = RESULT_FIELDS[v.name]
        a = rows[:, columns[field]]
        if index is not None:
            a = a[:, index]
        a = a.astype(v.dtype)
        if v.result is None:
            out[v.name] = a
        else:
            stacked.setdefault(v.result, []).append(a)
    for key, parts in stacked.items():
        out[key] = np.stack(parts, axis=1)
    return {k: out[k] for k in RESULT_KEYS}


@dataclasses.dataclass(frozen=True, eq=False)
class LaneState:
    """The states of n lanes: each a trajectory's time, coordinates, motion state, contacts,
    outcome so far and counters, with the constants it runs under (its parameters).

    ``consts`` (n, const width) and ``rows`` (n, lane width) are opaque arrays (for storing
    and stacking states); read a state through the methods and properties.
    """

    consts: np.ndarray
    rows: np.ndarray

    # ------------------------------------------------------------------ making and running
    @classmethod
    def start(
        cls,
        params: Params,
        mode: str,
        beta0,
        omega0=0.0,
        psi0=None,
        *,
        chi0=None,
        batch_size=MIN_BATCH,
        check: bool = True,
        first: int = 0,
        total: int | None = None,
    ) -> LaneState:
        """The starts (beta0[i], omega0[i], psi0[i] or chi0[i]) in motion state `mode` under
        params[i], validated (`inputs.prepare_rows`, which raises `ParamError` naming the first
        refused start; `check=False` skips the start-height check of starts checked before)."""
        consts, rows = prepare_rows(
            params,
            mode,
            beta0,
            omega0,
            psi0,
            batch_size,
            chi0=chi0,
            check=check,
            first=first,
            total=total,
        )
        return cls(consts, rows)

    def advance(
        self, *, batch_size=1024, chunk_steps=256, progress=None, stats=None, devices=None
    ) -> LaneState:
        """Every lane integrated to its outcome (or its time limit) in a batch of `batch_size`
        lanes on `devices` (`pool.run_rows`)."""
        return LaneState(
            self.consts,
            run_rows(
                self.consts,
                self.rows,
                batch_size=batch_size,
                chunk_steps=chunk_steps,
                progress=progress,
                stats=stats,
                devices=devices,
            ),
        )

    def record(
        self, chunk_steps: int = 500, keep: bool = True
    ) -> tuple[LaneState, LaneState | None]:
        """One lane integrated alone to its outcome (or its time limit), its state kept after
        every step: (final state, the states after each step with the start first, or None
        unless `keep`).

        Not in a batch (`programs.record_program`): each step computes only its own motion
        state's no-event step, and the complete step only where something happens; the
        numbers equal a batch's.  At most 4 t_end/dt + chunk_steps steps are taken (the
        engine marks a lane unresolved after 3 t_end/dt, integrate/stepper.py STEP_CAP).
        """
        if len(self) != 1:
            raise ValueError(f"record runs one lane, not {len(self)}")
        crow, row = self.consts[0], self.rows[0]
        t_end = float(crow[_PARAM_COLUMN["t_end"]])
        dt = float(crow[_PARAM_COLUMN["dt"]])
        status = lane_columns()["status"]
        dev_c = jnp.asarray(crow)
        dev_r = jnp.asarray(row)
        # always the recording program: one compilation whether or not histories are wanted
        fn = programs.record_program(chunk_steps)
        n_max = 4 * int(math.ceil(t_end / dt)) + chunk_steps
        recs = [row[None]] if keep else []
        steps = 0
        while True:
            dev_r, rec = fn(dev_c, dev_r)
            if keep:
                recs.append(np.asarray(rec))
            steps += chunk_steps
            if int(np.asarray(dev_r[status])) != RUNNING or steps >= n_max:
                break
        final = LaneState(self.consts, np.asarray(dev_r)[None])
        if not keep:
            return final, None
        rows = np.vstack(recs)
        return final, LaneState(np.broadcast_to(crow, (rows.shape[0], crow.size)), rows)

    def until(self, t_end: float) -> LaneState:
        """The same states with the time limit t_end (absolute time): the constant rows of
        the same parameters with t_end replaced (the derived constants do not depend on it)."""
        consts = np.array(self.consts)
        consts[:, _PARAM_COLUMN["t_end"]] = float(t_end)
        return LaneState(consts, self.rows)

    # ------------------------------------------------------------------ reading
    def results(self) -> dict[str, np.ndarray]:
        """The per-trajectory results keyed by `RESULT_KEYS` (schema.RESULTS)."""
        return results_from_rows(self.rows)

    def history(self) -> tuple[dict[str, np.ndarray], list[dict[str, Any]]]:
        """(`simulate`-style histories, event log) of one lane's successive states (these
        states, in time order, as `record` keeps them); the repeats after the lane was
        decided are dropped."""
        crow = self.consts[-1]
        return _hist.history(crow, self.rows, float(crow[_PARAM_COLUMN["v_capture"]]))

    def _field(self, name: str) -> np.ndarray:
        return self.rows[:, lane_columns()[name]]

    @property
    def t(self) -> np.ndarray:
        """Each lane's time (n,)."""
        return self._field("t")

    @property
    def x(self) -> np.ndarray:
        """Each lane's coordinates (n, 6) in its motion state."""
        return self._field("x")

    @property
    def mode(self) -> np.ndarray:
        """Each lane's motion state (n,) (outcomes.STATES codes)."""
        return self._field("mode").astype(np.int8)

    @property
    def contacts(self) -> np.ndarray:
        """Each lane's contact elements engaged (n, 2) (left, right wheel)."""
        return self._field("flags") > 0.5

    @property
    def status(self) -> np.ndarray:
        """Each lane's outcome so far (n,) (outcomes.OUTCOMES codes; RUNNING while running)."""
        return self._field("status").astype(np.int8)

    def __len__(self) -> int:
        return self.rows.shape[0]

    def __getitem__(self, i) -> LaneState:
        """Lane i (as a one-lane state), or the lanes a slice or an index array picks."""
        sel = slice(i, i + 1) if isinstance(i, (int, np.integer)) else i
        if isinstance(i, (int, np.integer)) and not -len(self) <= i < len(self):
            raise IndexError(f"lane {i} of {len(self)}")
        if isinstance(i, (int, np.integer)) and i < 0:
            sel = slice(len(self) + i, len(self) + i + 1)
        return LaneState(self.consts[sel], self.rows[sel])

    def lanes(self) -> list[LaneState]:
        """The one-lane states, in order."""
        return [self[i] for i in range(len(self))]

    @staticmethod
    def stack(states: Sequence[LaneState]) -> LaneState:
        """The lanes of several states, in order, as one state."""
        return LaneState(
            np.concatenate([s.consts for s in states]), np.concatenate([s.rows for s in states])
        )

    # ------------------------------------------------------------------ comparing, joining
    def same_kind(self, other: LaneState, names: Sequence[str] = MUST_AGREE) -> bool:
        """One lane each, both running, in the same motion state (and, by default, with the
        same contact elements engaged)."""
        col = lane_columns()
        a, b = self.rows[0], other.rows[0]
        for name in names:
            if not np.array_equal(a[col[name]], b[col[name]]):
                return False
        return int(a[col["status"]]) == RUNNING

    def distance(self, other: LaneState) -> float:
        """max |x_a - x_b| + |t_a - t_b| (rad, rad/s, s) of two one-lane states in the same
        motion state, both running; inf otherwise (contacts may differ: a pair touching down
        a step apart is close, not separated)."""
        if not self.same_kind(other, ("mode", "status")):
            return math.inf
        return float(np.abs(self.x[0] - other.x[0]).max() + abs(self.t[0] - other.t[0]))

    def interp(self, other: LaneState, s: float) -> LaneState | None:
        """The state (1 - s) self + s other of two one-lane states of the same kind
        (`same_kind`): the continuous fields (CONTINUOUS) interpolated, the rest this
        state's, the cache recomputed (`programs.set_state`); None if they are not of the
        same kind."""
        if not self.same_kind(other):
            return None
        if s == 0.0:
            return self
        if s == 1.0:
            return other
        col = lane_columns()
        a, b = self.rows[0], other.rows[0]
        cont = np.zeros(a.size, dtype=bool)
        for name in CONTINUOUS:
            cont[col[name]] = True
        row = a.copy()
        row[cont] = (1 - s) * a[cont] + s * b[cont]
        out = programs.set_state(self.consts[0], row, row[col["x"]], int(a[col["mode"]]))
        return LaneState(self.consts, out[None])
