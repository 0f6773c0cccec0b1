"""A map cell opened as its trajectory: `explore(results_file, v=..., beta0=...)` re-simulates
the grid point nearest to the given coordinates with the file's own resolved config
(`sweep.cell.cell_of`) and shows its Fig. 3 layout, animation, snapshots or marker paths;
`explore_on_click` does it for clicks on a drawn map (backends with events only).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UserError
from ..io import hdf5
from ..io.paths import check_animation_path, check_image_path
from ..simulation import simulate
from ..sweep.cell import cell_of
from .colors import code_names
from .data import open_results
from .history import plot_history
from .motion import animate, output_metadata, plot_paths, plot_snapshots

VIEWS = ("history", "animation", "snapshots", "paths")


@dataclasses.dataclass
class Explored:
    """What `explore` opened: the cell, the file's outcome there, the new run and its view."""

    cell: Any  # sweep.cell.Cell
    file_outcome: str  # the outcome the results file holds for the cell
    result: Any  # the SimResult of the re-simulation
    view: Any  # Figure, or MotionAnimation for show="animation"

    @property
    def agrees(self) -> bool:
        """Whether the re-simulation ends as the file says (the engine is deterministic, so a
        difference means another package version or settings: see the file's provenance)."""
        return self.result.outcome == self.file_outcome

    def _repr_html_(self) -> str | None:
        rep = getattr(self.view, "_repr_html_", None)
        return rep() if rep else None


def open_cell(results_file: str | os.PathLike, **coords: Any):
    """(Cell, the file's outcome name at it) for the grid point of ``results_file`` nearest to
    ``coords``; `UserError` for a missing file, an unknown axis, a value outside an axis (the
    message names the axis's range) or an axis with several values left out."""
    with hdf5.open_results(Path(results_file), "results file") as f:
        cell = cell_of(hdf5.read_config(f), **coords)
        ds = f["outcome"]
        code = int(ds[cell.index])
        names = code_names(ds.attrs.get("flag_values"), ds.attrs.get("flag_meanings"))
    return cell, ("not computed" if code < 0 else names.get(code, f"code {code}"))


def explore(
    results_file: str | os.PathLike, *, show: str = "history", out=None, **coords: Any
) -> Explored:
    """Re-simulate the cell of ``results_file`` nearest to ``coords`` (e.g. ``v=1.2,
    beta0=-0.3``; every axis with more than one value) with the file's own parameters and
    initial conditions, and show it: ``show`` = "history" (the Fig. 3 layout), "animation",
    "snapshots" (Fig. 6) or "paths" (Figs. 7-8).  With ``out`` the view is written there.
    The title names the cell and the outcome the file holds for it."""
    if show not in VIEWS:
        raise UserError(f"show={show!r}: use one of {', '.join(VIEWS)}")
    if out is not None:
        (check_animation_path if show == "animation" else check_image_path)(out, "out")
    cell, file_outcome = open_cell(results_file, **coords)
    res = simulate(**cell.simulate_kwargs())
    title = f"cell {cell.label()} of {os.path.basename(os.fspath(results_file))}: {res.outcome}" + (
        "" if res.outcome == file_outcome else f" (the file says {file_outcome})"
    )
    view = draw(res, show, title=title)
    if out is not None:
        if show == "animation":
            view.save(out)
        else:
            view.savefig(out, dpi=120, metadata=_png_metadata(out, output_metadata(res)))
    return Explored(cell, file_outcome, res, view)


def draw(res, show: str, *, title: str | None = None, **kw):
    """The view ``show`` (see `VIEWS`) of a simulate result."""
    if show == "history":
        return plot_history(res, title=title, **kw)
    if show == "animation":
        return animate(res, title=title, **kw)
    if show == "snapshots":
        return plot_snapshots(res, title=title, **kw)
    if show == "paths":
        return plot_paths(res, title=title, **kw)
    raise UserError(f"show={show!r}: use one of {', '.join(VIEWS)}")


def _png_metadata(path, meta: dict[str, str]) -> dict[str, str] | None:
    """Metadata for `savefig`: PNG keeps any text keys; other formats only their own."""
    return meta if str(path).lower().endswith(".png") else None


def explore_on_click(
    ax,
    results_file: str | os.PathLike,
    *,
    x: str = "v",
    y: str = "beta0",
    show: str = "snapshots",
    abs_y: bool = False,
    sel: dict | None = None,
    on_open=None,
):
    """Open the clicked cell of a basin map drawn in ``ax`` (axes ``x``, ``y``; the rest fixed
    by ``sel``): each click calls `explore` and then ``on_open(explored)`` (default: show its
    figure).  ``abs_y``: the map's y is |y| (``plot_basin(..., abs_y=True)``, the paper's
    |beta0|); the sign is the file's (negative where its y axis is).  Needs a backend with mouse
    events (ipympl's ``%matplotlib widget``, a desktop window); returns the connection id."""
    sel = dict(sel or {})
    sign = 1.0
    if abs_y:
        ds = open_results(results_file)
        try:
            sign = -1.0 if np.all(np.asarray(ds[y].values, float) <= 0) else 1.0
        finally:
            ds.close()

    def clicked(event):
        if event.inaxes is not ax or event.xdata is None:
            return
        try:
            yv = sign * abs(float(event.ydata)) if abs_y else float(event.ydata)
            got = explore(results_file, show=show, **{**sel, x: float(event.xdata), y: yv})
        except UserError as exc:  # a click outside the axes' cells
            ax.set_title(f"{exc}", fontsize="x-small")
            ax.figure.canvas.draw_idle()
            return
        if on_open is not None:
            on_open(got)
        elif hasattr(got.view, "show"):
            got.view.show()

    return ax.figure.canvas.mpl_connect("button_press_event", clicked)


def clicks_supported(fig) -> bool:
    """Whether ``fig``'s canvas delivers mouse clicks: a widget or window backend (ipympl, Qt,
    Tk, ...), not the inline/Agg canvas of a plain notebook or a script (those draw images)."""
    from matplotlib.backend_bases import FigureCanvasBase
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    return type(fig.canvas) not in (FigureCanvasAgg, FigureCanvasBase)
