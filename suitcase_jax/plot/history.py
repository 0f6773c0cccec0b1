"""Time histories of one trajectory in the layout of the paper's Fig. 3.

Row 1: tilt β, tilt rate Ω and heading χ (three panels); row 2: wheel heights z_L and z_R in mm
(two panels, negative = spring compression); row 3: the motion state over time, shaded by the
fixed state colour.  β and Ω are drawn through every state: the coordinates in L and R, 0 in B,
and dashed in flight (N), where they are the tilt of the nearest one-wheel pose computed from
the pose (see `tilt_through_states`).  ``history`` is the dict of
`suitcase_jax.simulate(...).history` (keys ``t, state, beta, omega, psi, chi, z_L, z_R, N_L, N_R,
alpha``) or the result object itself.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..outcomes import STATES
from .colors import STATE_COLORS, STATE_NAMES

#: panel name -> (history key, y label, scale)
PANELS: dict[str, tuple[str, str, float]] = {
    "beta": ("beta", "tilt β [rad]", 1.0),
    "omega": ("omega", "tilt rate Ω [rad/s]", 1.0),
    "chi": ("chi", "heading χ [rad]", 1.0),
    "z_L": ("z_L", "left wheel z_L [mm]", 1e3),
    "z_R": ("z_R", "right wheel z_R [mm]", 1e3),
}


def _history_dict(history) -> Mapping[str, Any]:
    if hasattr(history, "history"):
        history = history.history
    if not isinstance(history, Mapping):
        raise TypeError(
            f"expected a history dict or an object with .history, got {type(history)!r}"
        )
    missing = [k for k in ("t", "state") if k not in history]
    if missing:
        raise KeyError(f"history lacks {', '.join(missing)}")
    return history


def state_segments(t, state) -> list[tuple[float, float, int]]:
    """Runs of constant motion state: ``[(t_start, t_end, state_code), ...]``.

    A run starts at the time of the first sample in its state and ends where the next run
    starts (the last run at ``t[-1]``).
    """
    t = np.asarray(t, float)
    s = np.asarray(state).astype(int)
    if t.size == 0:
        return []
    starts = np.concatenate([[0], np.flatnonzero(s[1:] != s[:-1]) + 1])
    ends = np.concatenate([starts[1:], [t.size - 1]])
    return [(float(t[a]), float(t[b]), int(s[a])) for a, b in zip(starts, ends)]


def shade_states(ax, t, state, alpha: float = 1.0, label: bool = True):
    """Shade ``ax`` by motion state (``axvspan`` per run, fixed state colours).

    Returns the list of patches, in time order; each patch's ``get_gid()`` is the state name.
    """
    patches, seen = [], set()
    for t0, t1, code in state_segments(t, state):
        name = STATES[code]
        p = ax.axvspan(
            t0,
            t1,
            color=STATE_COLORS[name],
            alpha=alpha,
            lw=0,
            label=STATE_NAMES[name] if label and name not in seen else None,
        )
        p.set_gid(name)
        seen.add(name)
        patches.append(p)
    return patches


def tilt_through_states(h, key: str = "beta") -> tuple[np.ndarray, np.ndarray]:
    """β (or Ω) through every state: (solid, dashed) arrays for drawing, NaN where not drawn.

    Solid: the coordinate of states L and R, and 0 in B (the pose Rz(ψ) has β = 0, Ω = 0).
    Dashed: state N, where the history's ``beta_flight``/``omega_flight`` give the tilt of the
    nearest pose of the one-wheel state the flight started from (the capture map's
    coordinates, `model.transitions.flight_tilt`); the dashed line is joined to the solid
    samples next to it.
    """
    state = np.asarray(h["state"]).astype(int)
    val = np.asarray(h[key], float).copy()
    val[state == STATES.index("B")] = 0.0
    flight = state == STATES.index("N")
    alt = h.get(f"{key}_flight")
    dashed = np.full(val.shape, np.nan)
    if alt is not None:
        alt = np.asarray(alt, float)
        near = flight.copy()
        near[1:] |= flight[:-1]
        near[:-1] |= flight[1:]
        dashed = np.where(near, np.where(flight, alt, val), np.nan)
    return np.where(flight, np.nan, val), dashed


def plot_history(
    history, *, fig=None, title: str | None = None, shade_all: bool = False, figsize=(10.0, 7.0)
):
    """The Fig. 3 layout of one trajectory; returns the Figure.

    Axes carry labels (``ax.get_label()``): ``beta``, ``omega``, ``chi`` (row 1), ``z_L``,
    ``z_R`` (row 2), ``state`` (row 3); `history_axes(fig)` returns them as a dict.  All share
    the time axis.  ``shade_all``: also shade the row 1–2 panels lightly by state.
    """
    import matplotlib.pyplot as plt

    h = _history_dict(history)
    t = np.asarray(h["t"], float)
    state = np.asarray(h["state"]).astype(int)
    if fig is None:
        fig = plt.figure(figsize=figsize, layout="constrained")
    gs = fig.add_gridspec(3, 6, height_ratios=[1.0, 1.0, 0.55])
    slots = {
        "beta": gs[0, 0:2],
        "omega": gs[0, 2:4],
        "chi": gs[0, 4:6],
        "z_L": gs[1, 0:3],
        "z_R": gs[1, 3:6],
    }
    axes: dict[str, Any] = {}
    share = None
    for name, slot in slots.items():
        ax = fig.add_subplot(slot, sharex=share, label=name)
        share = share or ax
        key, ylabel, scale = PANELS[name]
        if key in ("beta", "omega") and key in h:
            solid, dashed = tilt_through_states(h, key)
            ax.plot(t, solid * scale, color="k", lw=1.0)
            if np.isfinite(dashed).any():
                ax.plot(t, dashed * scale, color="k", lw=1.0, ls="--", gid=f"{key}_flight")
        elif key in h:
            ax.plot(t, np.asarray(h[key], float) * scale, color="k", lw=1.0)
        else:
            ax.text(0.5, 0.5, f"no {key!r} in history", transform=ax.transAxes, ha="center")
        if name in ("z_L", "z_R"):
            ax.axhline(0.0, color="0.5", lw=0.6, ls=":")
        ax.set_ylabel(ylabel)
        ax.grid(True, lw=0.3, alpha=0.5)
        if shade_all:
            shade_states(ax, t, state, alpha=0.12, label=False)
        axes[name] = ax
    ax = fig.add_subplot(gs[2, :], sharex=share, label="state")
    shade_states(ax, t, state)
    ax.step(t, state, where="post", color="k", lw=0.8)
    ax.set_yticks(range(len(STATES)), STATES)
    ax.set_ylim(-0.5, len(STATES) - 0.5)
    ax.invert_yaxis()
    ax.set_ylabel("motion state")
    ax.set_xlabel("time t [s]")
    if t.size > 1:
        ax.set_xlim(t[0], t[-1])
    present = [STATES[c] for c in sorted(set(state.tolist()))]
    from matplotlib.patches import Patch

    ax.legend(
        handles=[Patch(color=STATE_COLORS[s], label=STATE_NAMES[s]) for s in present],
        loc="upper left",
        bbox_to_anchor=(1.0, 1.0),
        fontsize="small",
        frameon=False,
    )
    if title:
        fig.suptitle(title)
    return fig


def history_axes(fig) -> dict[str, Any]:
    """The named axes of a `plot_history` figure: beta, omega, chi, z_L, z_R, state."""
    return {ax.get_label(): ax for ax in fig.axes if ax.get_label() in (*PANELS, "state")}
