"""Fixed colours: one per outcome and one per motion state, the same in every figure.

The map colours are light so that boundary lines (dark blue, as the paper's Fig. 9) and
measurement dots (red) read on top of them.  Colours are keyed by *name*, never by code, so a
file whose ``flag_values``/``flag_meanings`` number the outcomes differently is still drawn with
the same colours.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
from matplotlib.colors import to_rgba

from ..outcomes import OUTCOMES, STATES

#: outcome name -> colour (hex).  Keys are exactly `suitcase_jax.outcomes.OUTCOMES`.
OUTCOME_COLORS: dict[str, str] = {
    "stable": "#a6d96a",  # light green: the domain of attraction of straight rolling
    "overturned": "#f4a582",  # salmon
    "jackknifed": "#fdd835",  # yellow
    "undecided": "#bdbdbd",  # grey
    "nonfinite": "#c51b7d",  # magenta: must never pass unnoticed
    "flight_excluded": "#92c5de",  # light blue: three-state variant left the ground
    "chatter": "#b2abd2",  # lavender: three-state variant switched L <-> R too often
    "unresolved": "#4d4d4d",  # dark grey: the integrator could not resolve the lane
}
#: colour of cells not computed yet (any code < 0: the files' fill value -127, or NaN decoded)
FILL_COLOR: str = "#ffffff"
FILL_NAME: str = "not computed"
#: colour of any code that the file's flag table does not name
UNKNOWN_COLOR: str = "#000000"

#: motion state name -> colour (hex).  Keys are exactly `suitcase_jax.outcomes.STATES`.
STATE_COLORS: dict[str, str] = {
    "B": "#1a9850",  # both wheels: green, like "stable"
    "L": "#2166ac",  # left wheel rolling: blue
    "R": "#d6604d",  # right wheel rolling: red
    "N": "#762a83",  # no wheel (flight): purple
}
#: long names of the states, for legends
STATE_NAMES: dict[str, str] = {
    "B": "B: both wheels",
    "L": "L: left wheel",
    "R": "R: right wheel",
    "N": "N: flight",
}

#: boundary line and measurement dots (the paper's Fig. 9: blue line, red dots)
BOUNDARY_COLOR: str = "#08306b"
MEASUREMENT_COLOR: str = "#e31a1c"
#: colours of several boundaries in one figure (the paper's Fig. 4), in order
BOUNDARY_CYCLE: tuple[str, ...] = (
    "#08519c",
    "#e6550d",
    "#31a354",
    "#756bb1",
    "#636363",
    "#a50f15",
    "#3182bd",
    "#8c6d31",
)

assert tuple(OUTCOME_COLORS) == OUTCOMES, "OUTCOME_COLORS must follow outcomes.OUTCOMES"
assert tuple(STATE_COLORS) == STATES, "STATE_COLORS must follow outcomes.STATES"


def outcome_color(outcome: int | str) -> tuple[float, float, float, float]:
    """RGBA of an outcome given by name or by its default code (`OUTCOMES` index; -1 = fill)."""
    if isinstance(outcome, str):
        if outcome == FILL_NAME:
            return to_rgba(FILL_COLOR)
        try:
            return to_rgba(OUTCOME_COLORS[outcome])
        except KeyError:
            raise ValueError(f"unknown outcome {outcome!r}; known: {', '.join(OUTCOMES)}") from None
    code = int(outcome)
    if code < 0:
        return to_rgba(FILL_COLOR)
    if code >= len(OUTCOMES):
        raise ValueError(f"unknown outcome code {code}; codes are 0..{len(OUTCOMES) - 1}")
    return to_rgba(OUTCOME_COLORS[OUTCOMES[code]])


def state_color(state: int | str) -> tuple[float, float, float, float]:
    """RGBA of a motion state given by name (B, L, R, N) or code 0..3."""
    if isinstance(state, str):
        key = state.upper()
        if key not in STATE_COLORS:
            raise ValueError(f"unknown motion state {state!r}; use one of B, L, R, N")
        return to_rgba(STATE_COLORS[key])
    code = int(state)
    if not 0 <= code < len(STATES):
        raise ValueError(f"unknown motion state code {code}; codes are 0..{len(STATES) - 1}")
    return to_rgba(STATE_COLORS[STATES[code]])


def code_names(
    flag_values: Iterable[int] | None = None, flag_meanings: str | Iterable[str] | None = None
) -> dict[int, str]:
    """Code -> outcome name from a variable's ``flag_values``/``flag_meanings`` (CF style).

    Without them the default numbering of `OUTCOMES` is used.
    """
    if flag_values is None or flag_meanings is None:
        return dict(enumerate(OUTCOMES))
    meanings = (
        flag_meanings.split() if isinstance(flag_meanings, str) else [str(m) for m in flag_meanings]
    )
    values = [int(v) for v in np.atleast_1d(np.asarray(flag_values))]
    if len(values) != len(meanings):
        raise ValueError(f"flag_values {values} and flag_meanings {meanings} differ in length")
    return dict(zip(values, meanings))


def codes_to_rgba(codes: np.ndarray, names: Mapping[int, str] | None = None) -> np.ndarray:
    """RGBA image (shape ``codes.shape + (4,)``, float in 0..1) of an integer outcome array.

    ``names`` maps code -> outcome name (default: `OUTCOMES` numbering).  Negative codes get
    `FILL_COLOR`; codes without a known name get `UNKNOWN_COLOR`.
    """
    names = dict(enumerate(OUTCOMES)) if names is None else dict(names)
    codes = np.asarray(codes)
    out = np.empty(codes.shape + (4,), float)
    out[...] = to_rgba(UNKNOWN_COLOR)
    out[codes < 0] = to_rgba(FILL_COLOR)
    for code, name in names.items():
        if name in OUTCOME_COLORS:
            out[codes == code] = to_rgba(OUTCOME_COLORS[name])
    return out
