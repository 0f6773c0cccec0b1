"""Plotting layer: basin maps, boundaries, time histories, measurements, stable fractions, and
the motion itself (animation, event snapshots, marker paths, a map cell opened as its run).

Every figure uses the same fixed colour per outcome (`colors.OUTCOME_COLORS`) and per motion
state (`colors.STATE_COLORS`).  Functions take an `xarray.Dataset` of a results file (or its
path) and return matplotlib Axes/Figures; nothing here selects a backend (the CLI uses Agg).
See docs/plotting.md.
"""

from __future__ import annotations

from .basin import plot_basin, plot_map
from .boundary import Boundary, boundary_crossings, plot_boundaries, plot_boundary, stable_indicator
from .colors import FILL_COLOR, OUTCOME_COLORS, STATE_COLORS, outcome_color, state_color
from .data import default_axes, open_results, select_2d
from .explore import Explored, clicks_supported, explore, explore_on_click
from .fractal import plot_uncertainty
from .fraction import plot_stable_fraction, stable_fraction
from .history import history_axes, plot_history, state_segments
from .measurements import (
    Measurements,
    add_d0_axis,
    plot_comparison,
    plot_measurements,
    read_measurements,
)
from .motion import MotionAnimation, animate, plot_paths, plot_snapshots

__all__ = [
    "plot_basin",
    "plot_map",
    "Boundary",
    "boundary_crossings",
    "plot_boundaries",
    "plot_boundary",
    "stable_indicator",
    "FILL_COLOR",
    "OUTCOME_COLORS",
    "STATE_COLORS",
    "outcome_color",
    "state_color",
    "default_axes",
    "open_results",
    "select_2d",
    "plot_stable_fraction",
    "stable_fraction",
    "plot_uncertainty",
    "history_axes",
    "plot_history",
    "state_segments",
    "Measurements",
    "add_d0_axis",
    "plot_comparison",
    "plot_measurements",
    "read_measurements",
    "MotionAnimation",
    "animate",
    "plot_paths",
    "plot_snapshots",
    "Explored",
    "explore",
    "explore_on_click",
    "clicks_supported",
]
