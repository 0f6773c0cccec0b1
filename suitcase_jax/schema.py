"""What the project computes and stores, declared once: result variables, derived fields, initial
conditions.

Everything that lists, labels or writes these derives from the declarations here:

* `RESULTS`: every per-trajectory result variable of a sweep file, in file order: name, dtype,
  units, fill value, long name, flag values/meanings, and the component ``index`` of a result
  the engine returns stacked (time_in_state).  The engine's results (`batch.LaneState.results`,
  keyed by `RESULT_KEYS`; which lane field each comes from is the engine's:
  batch/lane.py `RESULT_FIELDS`), the HDF5 writer (io/hdf5.py), the
  plots' colour-bar labels (via the file's attributes) and the table of docs/sweeps.md
  (`results_table`, checked by tests/test_schema.py) all read it.
* `DERIVED`: the parameters `Params` derives when left NaN (damping, inertia), with the fields
  they depend on (a sweep stores one per grid point only when an axis changes them).
* `INITIAL`: the initial conditions of a trajectory, and `Initial`, the pytree that carries them
  (instead of positional arrays).
* `HISTORY`: the time histories of one simulated trajectory (`simulate(...).history`), the
  marker paths r_A, r_C, r_L, r_R among them.

Adding a result variable is one `Variable(...)` line in `RESULTS` and its source in
batch/lane.py `RESULT_FIELDS` (and rerunning ``python -m suitcase_jax.schema`` to refresh the
docs table).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np

from .model.params import FIELDS
from .outcomes import OUTCOMES, STATES

INT8_FILL = np.int8(-127)  # the netCDF default fills: xarray keeps integers integer
INT32_FILL = np.int32(-2147483647)


def fill_value(dtype) -> Any:
    """The fill value of cells not computed yet: NaN for floats, the netCDF default for ints."""
    dt = np.dtype(dtype)
    if dt == np.int8:
        return INT8_FILL
    if dt == np.int32:
        return INT32_FILL
    if dt.kind == "f":
        return np.float64(np.nan)
    raise TypeError(f"no fill value declared for dtype {dt}")


@dataclasses.dataclass(frozen=True)
class Variable:
    """One result variable of a trajectory (one number per grid point in a sweep file)."""

    name: str
    dtype: Any
    units: str | None  # None: a flag variable (no units attribute)
    long_name: str
    index: int | None = None  # component of the stacked result `result`
    result: str | None = None  # key in the engine's results if not `name` (stacked there)
    flags: tuple[tuple[int, ...], str] | None = None  # (flag_values, flag_meanings)
    notes: str = ""  # extra words for the docs table

    @property
    def fill(self) -> Any:
        return fill_value(self.dtype)

    @property
    def result_key(self) -> str:
        return self.result or self.name

    def attrs(self) -> dict[str, Any]:
        """The variable's CF attributes (without _FillValue, which the writer adds for floats)."""
        a: dict[str, Any] = {"long_name": self.long_name}
        if self.units is not None:
            a["units"] = self.units
        if self.flags is not None:
            a["flag_values"] = np.asarray(self.flags[0], dtype=self.dtype)
            a["flag_meanings"] = self.flags[1]
        return a


RESULTS: tuple[Variable, ...] = (
    Variable(
        name="outcome",
        dtype=np.int8,
        units=None,
        long_name="outcome of the trajectory",
        flags=(tuple(range(len(OUTCOMES))), " ".join(OUTCOMES)),
        notes="`undecided`: reached t_end; `unresolved`: stopped by the step cap before t_end",
    ),
    Variable(
        name="overturn_side",
        dtype=np.int8,
        units=None,
        long_name="side of overturning (+1 left wheel up, -1 right wheel up)",
        flags=((-1, 0, 1), "right_up none left_up"),
    ),
    Variable(
        name="t_outcome",
        dtype=np.float64,
        units="s",
        long_name="time of the outcome (NaN if undecided)",
        notes="for `unresolved` the time the lane had reached",
    ),
    Variable(
        name="impacts_L", dtype=np.int32, units="1", long_name="number of impacts of the left wheel"
    ),
    Variable(
        name="impacts_R",
        dtype=np.int32,
        units="1",
        long_name="number of impacts of the right wheel",
    ),
    Variable(name="liftoffs", dtype=np.int32, units="1", long_name="number of wheel lift-offs"),
    Variable(name="captures", dtype=np.int32, units="1", long_name="number of wheel captures"),
    Variable(
        name="energy_jumps",
        dtype=np.float64,
        units="J",
        long_name="energy changed by captures and instant switches",
    ),
    Variable(
        name="max_roll", dtype=np.float64, units="rad", long_name="maximum absolute roll angle"
    ),
    Variable(
        name="max_heading",
        dtype=np.float64,
        units="rad",
        long_name="maximum absolute heading angle",
    ),
    *(
        Variable(
            name=f"time_in_{s}",
            dtype=np.float64,
            units="s",
            long_name=f"time spent in motion state {s}",
            index=i,
            result="time_in_state",
            notes="the engine's `time_in_state` (n, 4), split by state",
        )
        for i, s in enumerate(STATES)
    ),
    Variable(
        name="final_state",
        dtype=np.int8,
        units=None,
        long_name="motion state at the end of the trajectory",
        flags=(tuple(range(len(STATES))), " ".join(STATES)),
    ),
)
VARIABLES: dict[str, Variable] = {v.name: v for v in RESULTS}
DATA_VARS: tuple[str, ...] = tuple(VARIABLES)
# the engine's result keys: one per variable, except the stacked ones (time_in_state)
RESULT_KEYS: tuple[str, ...] = tuple(dict.fromkeys(v.result_key for v in RESULTS))


def file_columns(result: dict[str, Any], n: int) -> dict[str, np.ndarray]:
    """Engine results (`RESULT_KEYS`) of ``n`` trajectories -> {variable name: array (n,)}.

    Raises RuntimeError naming the key whose shape is wrong.
    """
    out: dict[str, np.ndarray] = {}
    for v in RESULTS:
        a = np.asarray(result[v.result_key])
        if v.result is not None:
            want = (n, sum(1 for w in RESULTS if w.result == v.result))
            if a.shape != want:
                raise RuntimeError(
                    f"run_batch returned {v.result} of shape {a.shape}, expected {want}"
                )
            a = a[:, v.index]
        elif a.shape != (n,):
            raise RuntimeError(f"run_batch returned {v.name} of shape {a.shape}, expected {(n,)}")
        out[v.name] = a
    return out


# --------------------------------------------------------------------------- derived fields
@dataclasses.dataclass(frozen=True)
class DerivedField:
    """A `Params` field derived when left NaN (model/derived.py), and what it depends on."""

    name: str
    units: str
    long_name: str
    depends_on: tuple[str, ...]


DERIVED: tuple[DerivedField, ...] = (
    # damping from zeta and the effective wheel mass (docs/model.md §3), inertia by the box
    # formula (docs/model.md §2)
    DerivedField(
        "c",
        "N s/m",
        "contact damping coefficient (derived from zeta)",
        ("k", "zeta", "l", "h", "b", "e", "f", "m", "J_axle", "J_length", "J_normal"),
    ),
    DerivedField(
        "J_axle", "kg m2", "moment of inertia about C, axle axis (box formula)", ("l", "f", "m")
    ),
    DerivedField(
        "J_length", "kg m2", "moment of inertia about C, length axis (box formula)", ("b", "f", "m")
    ),
    DerivedField(
        "J_normal", "kg m2", "moment of inertia about C, normal axis (box formula)", ("l", "b", "m")
    ),
)
DERIVED_FIELDS: dict[str, DerivedField] = {d.name: d for d in DERIVED}
DERIVED_NAMES: tuple[str, ...] = tuple(DERIVED_FIELDS)


# --------------------------------------------------------------------------- initial conditions
@dataclasses.dataclass(frozen=True)
class InitialCondition:
    name: str
    units: str
    long_name: str
    default: float | None  # None: must be given (beta0) or is an alternative (chi0)
    symbol: str  # for figure labels
    short_name: str  # for figure labels (long_name is a full sentence)


INITIAL: tuple[InitialCondition, ...] = (
    InitialCondition(
        name="beta0",
        units="rad",
        long_name="initial tilt angle beta0",
        default=None,
        symbol="β₀",
        short_name="initial tilt",
    ),
    InitialCondition(
        name="omega0",
        units="rad/s",
        long_name="initial tilt rate Omega0",
        default=0.0,
        symbol="Ω₀",
        short_name="initial tilt rate",
    ),
    InitialCondition(
        name="psi0",
        units="rad",
        long_name="initial L/R coordinate psi0 (Q = Rz(psi0) Rot(a, beta0))",
        default=0.0,
        symbol="ψ₀",
        short_name="initial L/R coordinate",
    ),
    InitialCondition(
        name="chi0",
        units="rad",
        long_name="initial heading chi0",
        default=None,
        symbol="χ₀",
        short_name="initial heading",
    ),
)
INITIAL_CONDITIONS: dict[str, InitialCondition] = {c.name: c for c in INITIAL}
INITIAL_NAMES: tuple[str, ...] = tuple(INITIAL_CONDITIONS)
ANGLE_NAMES = ("psi0", "chi0")  # alternatives: exactly one is given (psi0 = 0 if neither)


class Initial(NamedTuple):
    """The initial conditions of one trajectory or a batch of them (a pytree; arrays batch).

    ``psi0`` (the paper's L/R coordinate) and ``chi0`` (the heading) are alternatives: give at
    most one (None leaves are no leaves); neither means psi0 = 0 (docs/model.md §4).
    """

    beta0: Any
    omega0: Any = 0.0
    psi0: Any = None
    chi0: Any = None

    @property
    def angle_given(self) -> str:
        return "chi0" if self.chi0 is not None else "psi0"

    @property
    def angle(self) -> Any:
        """The given angle (psi0 or chi0, as `angle_given` says)."""
        if self.chi0 is not None:
            return self.chi0
        return 0.0 if self.psi0 is None else self.psi0


# --------------------------------------------------------------------------- time histories
@dataclasses.dataclass(frozen=True)
class HistoryField:
    """One time history of `suitcase_jax.simulate(...).history`: an array with one row per
    recorded instant (``shape`` is what each row holds: () a number, (3,) a vector)."""

    name: str
    units: str | None  # None: a flag or a state code (no units)
    long_name: str
    shape: tuple[int, ...] = ()


HISTORY: tuple[HistoryField, ...] = (
    HistoryField("t", "s", "time"),
    HistoryField(
        "state", None, f"motion state ({', '.join(f'{i} {s}' for i, s in enumerate(STATES))})"
    ),
    HistoryField("beta", "rad", "tilt beta, the L/R coordinate (NaN outside L and R)"),
    HistoryField("omega", "rad/s", "tilt rate Omega (NaN outside L and R)"),
    HistoryField("psi", "rad", "the coordinate psi of states B, L and R (NaN in N)"),
    HistoryField("chi", "rad", "heading chi of the axle (docs/model.md §1)"),
    HistoryField("z_L", "m", "height of the left wheel (negative: spring compression)"),
    HistoryField("z_R", "m", "height of the right wheel (negative: spring compression)"),
    HistoryField("N_L", "N", "vertical ground force on the left wheel"),
    HistoryField("N_R", "N", "vertical ground force on the right wheel"),
    HistoryField("alpha", "rad", "roll angle alpha (positive: left wheel higher)"),
    HistoryField("contact_L", None, "contact element of the free left wheel engaged"),
    HistoryField("contact_R", None, "contact element of the free right wheel engaged"),
    HistoryField(
        "beta_flight",
        "rad",
        "tilt in flight, in the coordinates of the one-wheel "
        "state the flight started from (NaN outside N)",
    ),
    HistoryField("omega_flight", "rad/s", "tilt rate in flight (as beta_flight)"),
    # the markers of the paper's Figs. 7-8, ground frame (X towing direction, Y left, Z up)
    HistoryField("r_A", "m", "position (x, y, z) of the towing point A", (3,)),
    HistoryField("r_C", "m", "position (x, y, z) of the centre of mass C", (3,)),
    HistoryField("r_L", "m", "position (x, y, z) of the left wheel L", (3,)),
    HistoryField("r_R", "m", "position (x, y, z) of the right wheel R", (3,)),
)
HISTORY_FIELDS: dict[str, HistoryField] = {h.name: h for h in HISTORY}
HISTORY_NAMES: tuple[str, ...] = tuple(HISTORY_FIELDS)
MARKERS = ("A", "C", "L", "R")  # the body points whose paths the history records (r_<name>)


# --------------------------------------------------------------------------- any axis
def units_of(name: str) -> str:
    """Units of a sweep axis: an initial condition or a `Params` field."""
    if name in INITIAL_CONDITIONS:
        return INITIAL_CONDITIONS[name].units
    return FIELDS[name][1]


def long_name_of(name: str) -> str:
    if name in INITIAL_CONDITIONS:
        return INITIAL_CONDITIONS[name].long_name
    return FIELDS[name][2]


def label_of(name: str) -> str:
    """``long_name [units]`` of a result variable or derived field (colour-bar labels)."""
    meta = VARIABLES.get(name) or DERIVED_FIELDS.get(name)
    if meta is None:
        return name
    return meta.long_name + (f" [{meta.units}]" if meta.units not in (None, "1") else "")


# --------------------------------------------------------------------------- docs
DOCS_TABLE = ("docs/sweeps.md", "<!-- schema:results -->", "<!-- /schema:results -->")


def _flags_note(v: Variable) -> str:
    assert v.flags is not None, f"{v.name} has no flag values"
    vals, meanings = v.flags
    return f'`flag_values` {", ".join(map(str, vals))}, `flag_meanings` "{meanings}"'


def results_table() -> str:
    """The table of result variables and derived fields in docs/sweeps.md (between the
    DOCS_TABLE markers), generated from the declarations."""
    rows = ["| variable | dims | type | units | long_name; notes |", "|---|---|---|---|---|"]
    for v in RESULTS:
        notes = "; ".join(x for x in (v.long_name, _flags_note(v) if v.flags else "", v.notes) if x)
        rows.append(
            f"| `{v.name}` | axes | {np.dtype(v.dtype).name} | {v.units or '–'} | {notes} |"
        )
    for d in DERIVED:
        rows.append(
            f"| `{d.name}` | the axes it depends on | float64 | {d.units} | "
            f"{d.long_name}; only when it varies along an axis (depends on "
            f"{', '.join(d.depends_on)}) |"
        )
    return "\n".join(rows)


def with_results_table(text: str) -> str:
    """``text`` (docs/sweeps.md) with the table between the DOCS_TABLE markers regenerated."""
    import re

    start, end = map(re.escape, DOCS_TABLE[1:])
    new, n = re.subn(
        f"{start}\n(?:.*?\n)?{end}",
        lambda _: f"{DOCS_TABLE[1]}\n{results_table()}\n{DOCS_TABLE[2]}",
        text,
        flags=re.S,
    )
    if n != 1:
        raise ValueError(f"markers {DOCS_TABLE[1]} ... {DOCS_TABLE[2]} not found (or repeated)")
    return new


if __name__ == "__main__":  # python -m suitcase_jax.schema: refresh the docs table in place
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / DOCS_TABLE[0]
    path.write_text(with_results_table(path.read_text(encoding="utf-8")), encoding="utf-8")
    print(f"{path}: table of {len(RESULTS)} variables and {len(DERIVED)} derived fields")
