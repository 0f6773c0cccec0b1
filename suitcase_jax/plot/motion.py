"""The motion itself: a 3-D animation of the suitcase, event snapshots (the paper's Fig. 6) and
the paths of the markers A, C, L, R (the paper's Figs. 7-8).

Everything is drawn from a `simulate` history: the marker positions ``r_A, r_C, r_L, r_R`` that
the model computes at every recorded instant (`model.geometry.body_point`: r_A(t) + Q rho, the
same pose as the wheel heights ``z_L, z_R``), the motion state and the contact flags.  Nothing
here recomputes the pose: a drawn frame *is* the model's pose at one recorded instant.

The drawing (`SuitcaseArtists`): the body as its rods — the triangle A-L-R (the towing point
and the two wheels, the axle L-R its base) and the rod from the axle's midpoint W to the lumped
mass at C — coloured by the motion state (B green, L blue, R red, N purple: `STATE_COLORS`);
the mass at C as a black dot; the wheels as circles, filled while on the ground (rolling, or
pressed into the contact spring) and open in the air; A as a black square on its towing line;
the ground with the wheels' tracks (where they touched it up to that instant).

Frames (`frame_schedule`): frame k shows the last recorded instant at or before
t0 + k·speed/fps, the last frame the end of the run; so a run of T seconds gives
ceil(T·fps/speed) + 1 frames (both ends included) and plays in real time at ``speed = 1``.
GIF frame delays are whole hundredths of a second, so real time is exact for fps 10, 20, 25, 50.
"""

from __future__ import annotations

import base64
import io
import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import UserError
from ..io.hdf5 import provenance
from ..io.paths import check_animation_path
from ..outcomes import STATES
from ..schema import MARKERS
from .colors import STATE_COLORS, STATE_NAMES
from .history import shade_states

#: marker colours of the path plots (the wheels in their state's colour)
MARKER_COLORS: dict[str, str] = {
    "A": "#000000",
    "C": "#e08214",
    "L": STATE_COLORS["L"],
    "R": STATE_COLORS["R"],
}
MARKER_NAMES: dict[str, str] = {
    "A": "A (towing point)",
    "C": "C (centre of mass)",
    "L": "L (left wheel)",
    "R": "R (right wheel)",
}
#: view of the 3-D panels: from behind and to the right of the suitcase, a little above
VIEW = {"elev": 14.0, "azim": -150.0}
ZOOM = 1.3  # of the 3-D box in its axes (mplot3d leaves a wide margin)
#: "auto" camera: follow A along x once the run's travel exceeds this many times the size of
#: the suitcase's motion across (y) and up (z); below it the whole motion stays in one view
FOLLOW_RATIO = 4.0


# --------------------------------------------------------------------------- history access
def _history(result) -> Mapping[str, Any]:
    h = getattr(result, "history", result)
    if h is None:
        raise ValueError("the result has no history: simulate with record=True (the default)")
    if not isinstance(h, Mapping):
        raise TypeError(f"expected a simulate result or its history dict, got {type(result)!r}")
    missing = [k for k in ("t", "state", *(f"r_{m}" for m in MARKERS)) if k not in h]
    if missing:
        raise ValueError(
            f"the history lacks {', '.join(missing)}: a history of "
            "suitcase_jax.simulate(..., record=True) has them"
        )
    return h


def markers(result) -> dict[str, np.ndarray]:
    """{"A": (n, 3), "C": ..., "L": ..., "R": ...}: the recorded marker positions (ground frame)."""
    h = _history(result)
    return {m: np.asarray(h[f"r_{m}"], float) for m in MARKERS}


def on_ground(result) -> np.ndarray:
    """(n, 2) bool: wheel L, R on the ground: rolling, or free with its contact spring engaged
    (a free wheel whose spring has just released is off the ground even while z < 0: it is
    moving up, with no force left)."""
    h = _history(result)
    state = np.asarray(h["state"]).astype(int)
    rolling = np.stack(
        [
            (state == STATES.index("B")) | (state == STATES.index("L")),
            (state == STATES.index("B")) | (state == STATES.index("R")),
        ],
        axis=1,
    )
    out = rolling.copy()
    for i, w in enumerate("LR"):
        if f"contact_{w}" in h:
            out[:, i] |= np.asarray(h[f"contact_{w}"], bool)
    return out


def frame_schedule(t, fps: float, speed: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(frame times, history sample of each frame): frame k at t0 + k·speed/fps, clipped to the
    last recorded time, showing the last sample at or before it; ceil(T·fps/speed) + 1 frames
    for a run of T seconds (both ends)."""
    _positive("fps", fps)
    _positive("speed", speed)
    t = np.asarray(t, float)
    span = float(t[-1] - t[0])
    n = math.ceil(span * fps / speed - 1e-9) + 1 if span > 0 else 1
    times = np.minimum(t[0] + np.arange(n) * (speed / fps), t[-1])
    times[-1] = t[-1]
    samples = np.clip(np.searchsorted(t, times, side="right") - 1, 0, t.size - 1)
    return times, samples


def _positive(name: str, x: Any) -> None:
    if (
        isinstance(x, bool)
        or not isinstance(x, (int, float, np.integer, np.floating))
        or not math.isfinite(float(x))
        or float(x) <= 0
    ):
        raise UserError(f"{name}={x!r} must be a positive number")


# --------------------------------------------------------------------------- framing
def extents(result, margin: float = 0.06) -> np.ndarray:
    """(3, 2) [min, max] of x, y, z over every marker and instant, with a margin, the ground
    (z = 0) included."""
    pts = np.concatenate(list(markers(result).values()))
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    lo[2] = min(lo[2], -0.02)
    return np.stack([lo, hi], axis=1)


def choose_camera(result, camera: str = "auto") -> str:
    """ "fixed" (one view holding the whole motion) or "follow" (the view travels with A: the
    drawing is in the frame translating with A, x - v t, so the suitcase stays in view and the
    ground, with its cross lines and the wheels' tracks, scrolls past; y and z hold the whole
    motion).  "auto": fixed unless the run travels more than FOLLOW_RATIO times the size of its
    motion across and up."""
    if camera not in ("auto", "fixed", "follow"):
        raise UserError(f"camera={camera!r}: use auto, fixed or follow")
    if camera != "auto":
        return camera
    ext = extents(result)
    size = ext[:, 1] - ext[:, 0]
    return "follow" if size[0] > FOLLOW_RATIO * max(size[1], size[2]) else "fixed"


def _nice_step(x: float) -> float:
    """1, 2 or 5 times a power of ten, at most x."""
    e = 10.0 ** math.floor(math.log10(x))
    return max(m * e for m in (1.0, 2.0, 5.0) if m * e <= x)


def _follow_width(ext: np.ndarray) -> float:
    size = ext[:, 1] - ext[:, 0]
    return float(1.6 * max(size[1], size[2]))


# --------------------------------------------------------------------------- drawing one pose
class SuitcaseArtists:
    """The artists of the suitcase in a 3-D axes, made once and moved by `show(i)` (history
    sample i): no artist is created per frame."""

    def __init__(self, ax, result, *, tracks: bool = True, trail: bool = True):
        self.ax = ax
        ax.computed_zorder = False  # the order below: ground, tracks, body, wheels on top
        self.h = _history(result)
        self.t = np.asarray(self.h["t"], float)
        self.state = np.asarray(self.h["state"]).astype(int)
        self.m = markers(result)
        self.ground = on_ground(result)
        self.tracks_on, self.trail_on = tracks, trail
        nan = [np.nan]
        self.ground_patch = None
        (self.towline,) = ax.plot(nan, nan, nan, color="0.45", lw=0.8, ls="--", zorder=1)
        # both wheels' tracks in one line (NaN between them): one artist less to draw per frame
        (self.tracks,) = ax.plot(
            nan, nan, nan, color="0.25", lw=1.6, solid_capstyle="butt", zorder=2
        )
        (self.trail,) = ax.plot(
            nan, nan, nan, color=MARKER_COLORS["C"], lw=0.8, alpha=0.6, zorder=2
        )
        (self.rods,) = ax.plot(nan, nan, nan, lw=2.6, solid_capstyle="round", zorder=3)
        (self.mass,) = ax.plot(nan, nan, nan, "o", color="k", ms=9, zorder=5)
        (self.point_A,) = ax.plot(nan, nan, nan, "s", color="k", ms=6, zorder=5)
        self.wheels = [ax.plot(nan, nan, nan, "o", ms=9, mew=2.0, zorder=6)[0] for _ in "LR"]
        (self.stripes,) = ax.plot(nan, nan, nan, color="0.8", lw=0.7, zorder=1)
        self.window: tuple[float, float] | None = None
        self.y_range: tuple[float, float] = (-1.0, 1.0)
        self.stripe_step = 0.0  # > 0: ground lines across x (the follow camera)
        self.shift = 0.0  # x drawn = x - shift (the follow camera: x - x_A(t))

    # ---- the ground
    def set_ground(self, x0: float, x1: float, y0: float, y1: float) -> None:
        """The ground rectangle [x0, x1] x [y0, y1] at z = 0 (one patch, moved in place)."""
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        verts = [[(x0, y0, 0.0), (x1, y0, 0.0), (x1, y1, 0.0), (x0, y1, 0.0)]]
        if self.ground_patch is None:
            self.ground_patch = Poly3DCollection(
                verts, facecolor="0.92", edgecolor="0.75", lw=0.6, zorder=0
            )
            self.ax.add_collection3d(self.ground_patch)
        else:
            self.ground_patch.set_verts(verts)
        self.window = (x0, x1)
        self.y_range = (y0, y1)

    def _clip(self, xyz: np.ndarray) -> np.ndarray:
        """Points outside the x window as NaN (mplot3d draws outside its limits)."""
        if self.window is None:
            return xyz
        out = xyz.copy()
        out[(xyz[:, 0] < self.window[0]) | (xyz[:, 0] > self.window[1])] = np.nan
        return out

    def _shifted(self, xyz: np.ndarray) -> np.ndarray:
        """A copy of xyz at x - shift (always a copy: callers edit it, the history stays)."""
        out = np.array(xyz, dtype=float)
        out[..., 0] -= self.shift
        return out

    # ---- one pose
    def pose(self, i: int) -> dict[str, np.ndarray]:
        """The drawn points at sample i: A, C, L, R and the axle midpoint W, each (3,), in the
        drawing's frame (x - shift)."""
        p = {k: self._shifted(v[i]) for k, v in self.m.items()}
        p["W"] = 0.5 * (p["L"] + p["R"])
        return p

    def show(self, i: int, shift: float = 0.0) -> list:
        """Move every artist to history sample i, drawn at x - shift (0: the ground frame);
        returns the artists."""
        self.shift = float(shift)
        p = self.pose(i)
        colour = STATE_COLORS[STATES[self.state[i]]]
        nan = np.full(3, np.nan)
        path = np.stack([p["A"], p["L"], p["R"], p["A"], nan, p["W"], p["C"]])
        _set3d(self.rods, path)
        self.rods.set_color(colour)
        _set3d(self.mass, p["C"][None])
        _set3d(self.point_A, p["A"][None])
        for w, (line, key) in enumerate(zip(self.wheels, "LR")):
            _set3d(line, p[key][None])
            line.set_markeredgecolor(colour if self.ground[i, w] else "k")
            line.set_markerfacecolor(colour if self.ground[i, w] else "white")
        x_start = self.m["A"][0, 0] - self.shift
        lo = max(self.window[0], x_start) if self.window else x_start
        _set3d(self.towline, np.array([[lo, 0.0, p["A"][2]], [p["A"][0], 0.0, p["A"][2]]]))
        if self.tracks_on:
            parts = []
            for w, key in enumerate("LR"):
                pts = self._shifted(self.m[key][: i + 1])
                pts[:, 2] = 0.0
                pts[~self.ground[: i + 1, w]] = np.nan
                parts += [self._clip(pts), np.full((1, 3), np.nan)]
            _set3d(self.tracks, np.concatenate(parts))
        if self.trail_on:
            _set3d(self.trail, self._clip(self._shifted(self.m["C"][: i + 1])))
        if self.stripe_step > 0 and self.window is not None:
            x0, x1 = self.window
            k = np.arange(
                np.ceil((x0 + self.shift) / self.stripe_step),
                np.floor((x1 + self.shift) / self.stripe_step) + 1,
            )
            xs = k * self.stripe_step - self.shift
            y0, y1 = self.y_range
            seg = np.full((xs.size, 3, 3), np.nan)
            seg[:, 0] = np.stack([xs, np.full_like(xs, y0), 0 * xs], axis=1)
            seg[:, 1] = np.stack([xs, np.full_like(xs, y1), 0 * xs], axis=1)
            _set3d(self.stripes, seg.reshape(-1, 3) if xs.size else np.full((1, 3), np.nan))
        return [
            self.stripes,
            self.rods,
            self.mass,
            self.point_A,
            *self.wheels,
            self.towline,
            self.tracks,
            self.trail,
        ]

    def drawn(self) -> dict[str, np.ndarray]:
        """What the artists hold now, read back from them and put back into the ground frame
        (x + shift): A, C, L, R as (3,) (the test's view of a frame)."""
        out = {
            "A": _get3d(self.point_A)[0],
            "C": _get3d(self.mass)[0],
            "L": _get3d(self.wheels[0])[0],
            "R": _get3d(self.wheels[1])[0],
        }
        for v in out.values():
            v[0] += self.shift
        return out


def _set3d(line, pts: np.ndarray) -> None:
    line.set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])


def _get3d(line) -> np.ndarray:
    return np.stack([np.asarray(a, float) for a in line.get_data_3d()], axis=1)


def _style_3d(ax, ext: np.ndarray, *, ticks: bool = True) -> None:
    from matplotlib.ticker import MaxNLocator

    ax.set_xlim(*ext[0])
    ax.set_ylim(*ext[1])
    ax.set_zlim(*ext[2])
    ax.set_box_aspect(tuple(ext[:, 1] - ext[:, 0]), zoom=ZOOM)  # equal scale on the three axes
    ax.view_init(**VIEW)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):
        axis.set_pane_color((1.0, 1.0, 1.0, 0.0))
        axis._axinfo["grid"]["linewidth"] = 0.3
        axis.set_major_locator(MaxNLocator(4))
        if not ticks:
            axis.set_ticklabels([])
            axis.line.set_alpha(0.0)
    ax.tick_params(labelsize=6, pad=0)
    if ticks:
        ax.set_xlabel("x [m]", fontsize=7, labelpad=-6)
        ax.set_ylabel("y [m]", fontsize=7, labelpad=-6)
        ax.set_zlabel("z [m]", fontsize=7, labelpad=-8)


def _mm(z: float) -> str:
    """A height in mm with one decimal, without a negative zero."""
    text = f"{z * 1e3:.1f}"
    return "0.0" if text == "-0.0" else text


def _state_text(code: int) -> str:
    return STATE_NAMES[STATES[int(code)]]


def _outcome_text(result) -> str:
    outcome = getattr(result, "outcome", None)
    if outcome is None:
        return ""
    t = getattr(result, "t_outcome", math.nan)
    side = ""
    if outcome == "overturned":
        side = {1: " (left wheel up)", -1: " (right wheel up)"}.get(
            int(getattr(result, "overturn_side", 0)), ""
        )
    return f"{outcome}{side}" + ("" if math.isnan(t) else f" at {t:.3f} s")


# --------------------------------------------------------------------------- animation
class MotionAnimation:
    """A 3-D animation of one simulated trajectory (`animate`): ``.animation`` is the
    matplotlib `FuncAnimation`, ``.frame_times`` and ``.frame_samples`` say which recorded
    instant each frame shows, `save` writes it (GIF through Pillow, MP4 through ffmpeg)."""

    def __init__(
        self,
        result,
        *,
        fps: float = 25.0,
        speed: float = 1.0,
        camera: str = "auto",
        figsize=(6.4, 4.8),
        dpi: float = 80.0,
        title: str | None = None,
    ):
        import matplotlib.pyplot as plt

        self.result = result
        h = _history(result)
        self.fps, self.speed, self.dpi = float(fps), float(speed), float(dpi)
        self.frame_times, self.frame_samples = frame_schedule(h["t"], fps, speed)
        self.camera = choose_camera(result, camera)
        self.fig = fig = plt.figure(figsize=figsize, dpi=dpi)
        ax = fig.add_axes((0.0, 0.15, 1.0, 0.78), projection="3d")
        self.ax = ax
        ext = extents(result)
        self.ext = ext.copy()
        self.art = SuitcaseArtists(ax, result)
        if self.camera == "follow":  # axes moving with A: x - x_A(t), the ground scrolls
            width = _follow_width(ext)
            ext[0] = (-0.75 * width, 0.25 * width)
            self.art.stripe_step = _nice_step(width / 6)
        self.art.set_ground(*ext[0], *ext[1])
        _style_3d(ax, ext)
        if self.camera == "follow":
            ax.set_xlabel("x − v t [m]", fontsize=7, labelpad=-6)
        t = np.asarray(h["t"], float)
        strip = fig.add_axes((0.08, 0.05, 0.84, 0.045))
        shade_states(strip, t, h["state"], label=False)
        strip.set_xlim(t[0], t[-1])
        strip.set_yticks([])
        strip.tick_params(labelsize=6, pad=1, length=2)
        strip.set_xlabel("t [s]", fontsize=6, labelpad=0)
        self.cursor = strip.axvline(t[0], color="k", lw=1.5)
        self.strip = strip
        head = title if title is not None else _outcome_text(result)
        rate = "real time" if self.speed == 1 else f"{self.speed:.3g}× real time"
        fig.text(0.02, 0.965, head, fontsize=8, va="top")
        fig.text(
            0.98,
            0.965,
            f"{rate}, {self.fps:g} fps, camera {self.camera}",
            fontsize=6,
            va="top",
            ha="right",
            color="0.4",
        )
        self.clock = _PathText(fig, 0.02, 0.915, size=9.0)
        self._animation: Any = None  # a FuncAnimation once made
        self.draw_frame(0)

    @property
    def animation(self):
        """The matplotlib `FuncAnimation` (made on first use: for a window, ``to_jshtml``)."""
        if self._animation is None:
            from matplotlib.animation import FuncAnimation

            self._animation = FuncAnimation(
                self.fig,
                self.draw_frame,
                frames=self.n_frames,
                interval=1000.0 / self.fps,
                blit=False,
                repeat=True,
            )
        return self._animation

    @property
    def n_frames(self) -> int:
        return int(self.frame_times.size)

    def draw_frame(self, k: int) -> list:
        """Put frame k on the figure (the suitcase at its recorded instant, the clock, the
        state, the cursor of the state strip); returns the changed artists."""
        i = int(self.frame_samples[k])
        shift = float(self.art.m["A"][i, 0]) if self.camera == "follow" else 0.0
        artists = self.art.show(i, shift)
        t = float(self.art.t[i])
        code = int(self.art.state[i])
        self.clock.set_text(f"t = {t:6.3f} s   {_state_text(code)}")
        self.clock.set_color(STATE_COLORS[STATES[code]])
        self.cursor.set_xdata([t, t])
        return [*artists, self.clock, self.cursor]

    def animated_artists(self) -> list:
        """The artists that change from frame to frame (everything else is background)."""
        a = self.art
        return [
            a.stripes,
            a.towline,
            a.tracks,
            a.trail,
            a.rods,
            a.mass,
            a.point_A,
            *a.wheels,
            self.clock,
            self.cursor,
        ]

    def frames_rgba(self, dpi: float | None = None):
        """Render every frame: yields (k, RGBA bytes of the figure).

        The axes never move (the follow camera moves the drawing instead: x - x_A(t)), so the
        background (axes, ground, labels, state strip) is drawn once and each frame draws only
        the moving artists over a copy of it (blitting).
        """
        from matplotlib.backends.backend_agg import FigureCanvasAgg

        fig = self.fig
        if dpi is not None:
            fig.set_dpi(dpi)
        canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
        moving = self.animated_artists()
        for a in moving:
            a.set_animated(True)
        try:
            self.draw_frame(0)
            canvas.draw()
            background = canvas.copy_from_bbox(fig.bbox)
            for k in range(self.n_frames):
                self.draw_frame(k)
                canvas.restore_region(background)
                for a in moving:
                    if hasattr(a, "patch"):
                        fig.draw_artist(a.patch)
                    else:
                        (a.axes or fig).draw_artist(a)
                yield k, bytes(canvas.buffer_rgba())
        finally:
            for a in moving:
                a.set_animated(False)

    def save(self, path, *, dpi: float | None = None, metadata: dict[str, str] | None = None):
        """Write the animation: ``.gif`` through Pillow (matplotlib's PillowWriter), ``.mp4``
        through ffmpeg (FFMpegWriter; refused with a `UserError` naming .gif when matplotlib
        finds no ffmpeg).  The file records the run's parameters, initial conditions and the
        versions (`output_metadata`: the GIF's comment, the MP4's comment tag)."""
        p = check_animation_path(path, "animation")
        meta = output_metadata(self.result) if metadata is None else metadata
        dpi = float(dpi or self.dpi)
        if p.suffix.lower() == ".gif":
            writer = _GifWriter(fps=self.fps, comment=meta.get("Description", ""))
        else:
            from matplotlib.animation import FFMpegWriter

            # (matplotlib's annotations say int; ffmpeg takes a fractional rate as given)
            writer = FFMpegWriter(
                fps=self.fps,  # type: ignore[arg-type]
                metadata={"title": meta.get("Title", ""), "comment": meta.get("Description", "")},
            )
        self.fig.set_dpi(dpi)
        with writer.saving(self.fig, str(p), dpi):
            for _, rgba in self.frames_rgba(dpi):
                _grab_rgba(writer, rgba)
        return p

    def to_gif(self, *, dpi: float | None = None) -> bytes:
        """The animation as GIF bytes (what `save` writes to a .gif), for a notebook or a web
        page."""
        buf = io.BytesIO()
        dpi = float(dpi or self.dpi)
        writer = _GifWriter(fps=self.fps, comment=output_metadata(self.result)["Description"])
        writer.fig, writer.dpi, writer.outfile, writer._frames = self.fig, dpi, buf, []
        self.fig.set_dpi(dpi)
        for _, rgba in self.frames_rgba(dpi):
            _grab_rgba(writer, rgba)
        writer.finish()
        return buf.getvalue()

    def to_jshtml(self) -> str:
        """The animation as HTML with play controls (matplotlib's, which draws every frame
        whole: slower than `to_gif`)."""
        return self.animation.to_jshtml(fps=self.fps)

    def _repr_html_(self) -> str:
        """In a notebook: the animation as an inline GIF."""
        return (
            f'<img src="data:image/gif;base64,{base64.b64encode(self.to_gif()).decode()}" '
            'alt="suitcase animation"/>'
        )


def _grab_rgba(writer, rgba: bytes) -> None:
    """Hand one rendered frame (the figure's RGBA buffer) to a matplotlib movie writer, without
    its savefig (which would draw the whole figure again)."""
    from matplotlib.animation import PillowWriter

    if isinstance(writer, PillowWriter):
        from PIL import Image

        im = Image.frombuffer("RGBA", writer.frame_size, rgba, "raw", "RGBA", 0, 1)
        # a palette per frame by the fast octree (Pillow's default median cut takes 6x as long
        # and was most of the rendering time); flat colours need no dithering
        frames = writer._frames  # type: ignore[attr-defined]  # PillowWriter's own frame list
        frames.append(
            im.convert("RGB").quantize(method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
        )
    else:  # FFMpegWriter: frame_format rgba on its stdin
        writer._proc.stdin.write(rgba)


class _PathText:
    """A line of text drawn as a filled path (matplotlib's TextPath, whose glyph outlines are
    cached), for the clock that changes every frame: a third of the cost of a Text artist, whose
    layout and rasterisation were the most expensive part of a blitted frame."""

    def __init__(self, fig, x: float, y_top: float, *, size: float = 9.0):
        from matplotlib.font_manager import FontProperties
        from matplotlib.patches import PathPatch
        from matplotlib.path import Path as MPath
        from matplotlib.transforms import Affine2D

        self.fig, self.size = fig, size
        self.prop = FontProperties(family="monospace", size=size)
        w, h = fig.get_size_inches()
        # TextPath units are points; place the baseline one font size below the top
        self.patch = PathPatch(
            MPath(np.zeros((1, 2))),
            lw=0,
            transform=Affine2D().scale(1 / 72).translate(x * w, y_top * h - size / 72)
            + fig.dpi_scale_trans,
        )
        fig.add_artist(self.patch)
        self.text = ""
        self.axes = None

    def set_text(self, text: str) -> None:
        from matplotlib.textpath import TextPath

        self.text = text
        self.patch.set_path(TextPath((0, 0), text, size=self.size, prop=self.prop))

    def get_text(self) -> str:
        return self.text

    def set_color(self, colour) -> None:
        self.patch.set_facecolor(colour)

    def set_animated(self, b: bool) -> None:
        self.patch.set_animated(b)

    def draw(self, renderer) -> None:
        self.patch.draw(renderer)


def _gif_writer_class():
    from matplotlib.animation import PillowWriter

    class GifWriter(PillowWriter):
        """matplotlib's PillowWriter that also stores a comment (the run's config and versions)
        in the GIF."""

        def __init__(self, *a, comment: str = "", **k):
            super().__init__(*a, **k)
            self.comment = comment

        def finish(self):
            frames = self._frames  # type: ignore[attr-defined]  # PillowWriter's frame list
            frames[0].save(
                self.outfile,
                save_all=True,
                append_images=frames[1:],
                format="GIF",
                duration=round(1000 / self.fps),
                loop=0,
                comment=self.comment.encode("utf-8"),
            )

    return GifWriter


def _GifWriter(**k):
    return _gif_writer_class()(**k)


def animate(
    result,
    out=None,
    *,
    fps: float = 25.0,
    speed: float = 1.0,
    camera: str = "auto",
    figsize=(6.4, 4.8),
    dpi: float = 80.0,
    title: str | None = None,
) -> MotionAnimation:
    """A 3-D animation of one `simulate` result (record=True).

    Frame k shows the recorded instant at or before t0 + k·speed/fps (`frame_schedule`): real
    time at ``speed = 1``, slow motion below.  ``camera``: "fixed" keeps the whole motion in one
    view, "follow" moves a window with A along x, "auto" (default) is fixed unless the run
    travels far (`choose_camera`).  With ``out`` (``.gif``, or ``.mp4`` where ffmpeg is
    installed) the animation is written there.  Returns the `MotionAnimation` (in a notebook it
    shows itself with play controls).
    """
    if out is not None:
        check_animation_path(out, "animation")
    anim = MotionAnimation(
        result, fps=fps, speed=speed, camera=camera, figsize=figsize, dpi=dpi, title=title
    )
    if out is not None:
        anim.save(out)
    return anim


# --------------------------------------------------------------------------- provenance
def output_metadata(result, **extra: Any) -> dict[str, str]:
    """What an image or animation of one trajectory records: the resolved parameters, the
    initial conditions, the outcome, the versions (`io.hdf5.provenance`) and ``extra`` (e.g.
    the results file and cell it was opened from)."""
    info: dict[str, Any] = {
        "params": getattr(result, "params", None),
        "initial": getattr(result, "initial", None),
        "outcome": getattr(result, "outcome", None),
        **extra,
    }
    info.update({k: (v.item() if hasattr(v, "item") else v) for k, v in provenance().items()})
    return {
        "Title": f"suitcase_jax trajectory: {_outcome_text(result)}",
        "Software": f"suitcase_jax {info['suitcase_jax_version']}",
        "Description": json.dumps(info, sort_keys=True, default=str),
    }


# --------------------------------------------------------------------------- snapshots
_EVENT_WORDS = {
    "liftoff": "lift-off",
    "capture": "capture",
    "overturn": "overturn",
    "jackknife": "jackknife",
}


def snapshot_moments(result) -> list[dict[str, Any]]:
    """The instants of a Fig. 6 strip: the start, every lift-off (a rolling wheel's normal
    force reaching zero), release (a free wheel leaving its contact spring: it leaves the
    ground), impact (a touch-down faster than v_capture), capture, and the outcome (or the
    end); events at the same instant merged; each {"t", "sample", "labels"}."""
    h = _history(result)
    t = np.asarray(h["t"], float)
    moments: list[dict[str, Any]] = [{"t": float(t[0]), "labels": ["start"]}]
    for ev in getattr(result, "events", None) or []:
        kind = ev["event"]
        if kind == "touchdown" and ev.get("impact"):
            label = f"impact {ev['wheel']} ({abs(ev['zdot']):.2f} m/s)"
        elif kind == "release":  # a free wheel leaves its contact spring: off the ground
            label = f"{ev['wheel']} leaves the ground"
        elif kind == "liftoff":
            label = f"lift-off {ev['wheel']} ({ev['from']}→{ev['to']})"
        elif kind == "capture":
            label = f"capture →{ev['to']}"
        elif kind in ("overturn", "jackknife"):
            label = _EVENT_WORDS[kind]
        else:
            continue
        if abs(moments[-1]["t"] - ev["t"]) <= 1e-9:
            moments[-1]["labels"].append(label)
        else:
            moments.append({"t": float(ev["t"]), "labels": [label]})
    end = getattr(result, "outcome", None) or "end"
    if end == "overturned":
        end += {1: " (left up)", -1: " (right up)"}.get(
            int(getattr(result, "overturn_side", 0)), ""
        )
    if abs(moments[-1]["t"] - t[-1]) <= 1e-9 and len(moments) > 1:
        if not any(x in ("overturn", "jackknife") for x in moments[-1]["labels"]):
            moments[-1]["labels"].append(end)
        else:
            moments[-1]["labels"] = [
                end if x in ("overturn", "jackknife") else x for x in moments[-1]["labels"]
            ]
    else:
        moments.append({"t": float(t[-1]), "labels": [end]})
    for mo in moments:
        mo["sample"] = int(
            np.clip(np.searchsorted(t, mo["t"] + 1e-12, side="right") - 1, 0, t.size - 1)
        )
    return moments


def pick_moments(moments: Sequence[dict], max_panels: int) -> list[dict]:
    """At most ``max_panels`` of ``moments``, spread evenly over the list, first and last kept."""
    if max_panels < 2:
        raise UserError(f"max_panels={max_panels!r} must be at least 2 (the start and the end)")
    n = len(moments)
    if n <= max_panels:
        return list(moments)
    keep = np.unique(np.round(np.linspace(0, n - 1, max_panels)).astype(int))
    return [moments[i] for i in keep]


def plot_snapshots(
    result, *, max_panels: int = 8, panel_size: float = 2.3, fig=None, title: str | None = None
):
    """A strip of poses at the run's events, like the paper's Fig. 6: the start, lift-offs,
    impacts, captures and the outcome, each labelled with its time, its events and the motion
    state just after; at most ``max_panels`` (evenly spread over the run, start and end kept;
    the title says how many were left out).  Every panel has the same scale and view, centred
    on the suitcase at that instant.  Returns the Figure (panel axes labelled ``snap0``, ...;
    `SuitcaseArtists` of each in ``fig.snapshot_artists``)."""
    import matplotlib.pyplot as plt

    allm = snapshot_moments(result)
    moments = pick_moments(allm, max_panels)
    n = len(moments)
    if fig is None:
        fig = plt.figure(figsize=(panel_size * n, panel_size * 1.35))
    ext = extents(result)
    width = _follow_width(ext)
    artists = []
    for k, mo in enumerate(moments):
        ax = fig.add_subplot(1, n, k + 1, projection="3d", label=f"snap{k}")
        art = SuitcaseArtists(ax, result)
        xa = float(art.m["A"][mo["sample"], 0])
        e = ext.copy()
        e[0] = (xa - 0.75 * width, xa + 0.25 * width)
        art.set_ground(*e[0], *e[1])
        art.show(mo["sample"])
        _style_3d(ax, e, ticks=False)
        i = mo["sample"]
        code = int(art.state[i])
        heights = f"z_L {_mm(art.m['L'][i, 2])}, z_R {_mm(art.m['R'][i, 2])} mm"
        ax.set_title(
            f"({k + 1}) t = {art.t[i]:.3f} s\n"
            + "\n".join(mo["labels"])
            + f"\nstate {STATES[code]}; {heights}",
            fontsize=7,
            color=STATE_COLORS[STATES[code]],
            pad=0,
        )
        artists.append(art)
    shown = (
        f"{n} instants"
        if n == len(allm)
        else f"{n} of {len(allm)} instants (evenly spread; start and end kept)"
    )
    head = title if title is not None else f"{_outcome_text(result)} — {shown}"
    fig.suptitle(head, fontsize=9)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.0, top=0.78, wspace=0.0)
    fig.snapshot_artists = artists
    fig.snapshot_moments = moments
    return fig


# --------------------------------------------------------------------------- marker paths
def plot_paths(result, *, fig=None, title: str | None = None, figsize=(10.0, 7.0)):
    """The paths of the markers A, C, L, R, like the paper's Figs. 7-8: plan view (y against
    x, ground frame), the view from behind (z against y: the rocking), and the wheel heights
    z_L(t), z_R(t) in mm (negative: spring compression), shaded by motion state.  Returns the
    Figure (axes labelled ``plan``, ``rear``, ``z_L``, ``z_R``)."""
    import matplotlib.pyplot as plt

    h = _history(result)
    m = markers(result)
    t = np.asarray(h["t"], float)
    if fig is None:
        fig = plt.figure(figsize=figsize, layout="constrained")
    gs = fig.add_gridspec(2, 2, height_ratios=[1.2, 1.0])
    plan = fig.add_subplot(gs[0, 0], label="plan")
    rear = fig.add_subplot(gs[0, 1], label="rear")
    for name in MARKERS:
        p = m[name]
        plan.plot(p[:, 0], p[:, 1], color=MARKER_COLORS[name], lw=1.1, label=MARKER_NAMES[name])
        plan.plot(*p[0, :2], "o", color=MARKER_COLORS[name], ms=4)
        if name != "A":
            rear.plot(p[:, 1], p[:, 2], color=MARKER_COLORS[name], lw=1.1)
            rear.plot(*p[0, 1:], "o", color=MARKER_COLORS[name], ms=4)
    rear.plot(m["A"][:, 1], m["A"][:, 2], "s", color=MARKER_COLORS["A"], ms=4)
    plan.set_xlabel("x [m] (towing direction)")
    plan.set_ylabel("y [m] (left)")
    plan.set_title("plan view (ground frame); dots: start", fontsize="small")
    plan.legend(fontsize="x-small", loc="best")
    rear.axhline(0.0, color="0.5", lw=0.6)
    rear.set_aspect("equal", adjustable="datalim")
    rear.invert_xaxis()  # seen from behind: the left (+y) on the left
    rear.set_xlabel("y [m] (seen from behind: left on the left)")
    rear.set_ylabel("z [m]")
    rear.set_title("view from behind (z against y)", fontsize="small")
    for i, w in enumerate("LR"):
        ax = fig.add_subplot(gs[1, i], label=f"z_{w}", sharex=None)
        shade_states(ax, t, h["state"], alpha=0.15, label=False)
        ax.plot(t, m[w][:, 2] * 1e3, color=MARKER_COLORS[w], lw=1.0)
        ax.axhline(0.0, color="0.5", lw=0.6, ls=":")
        ax.set_xlabel("time t [s]")
        ax.set_ylabel(f"z_{w} [mm]")
        ax.set_xlim(t[0], t[-1])
        ax.grid(True, lw=0.3, alpha=0.5)
    for ax in (plan, rear):
        ax.grid(True, lw=0.3, alpha=0.5)
    head = title if title is not None else f"marker paths — {_outcome_text(result)}"
    fig.suptitle(head, fontsize="medium")
    return fig
