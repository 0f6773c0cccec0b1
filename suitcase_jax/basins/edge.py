"""Edge tracking: a long trajectory on the boundary between two basins, and what it converges to.

The algorithm (Skufca, Yorke & Eckhardt 2006; Attractors.jl's `edgetracking`):

1. bisect between a start `a` that ends on attractor A (label 0) and a start `b` that ends on
   B (label 1) until they are closer than `eps`; the segment between them crosses the boundary;
2. integrate the pair together until they separate beyond `delta` (they stay close as long as
   both shadow the edge state, for about ln(delta/eps)/lambda);
3. take their last states that were still close and bisect between *those* again (step 1),
   and go on from there.

The pieces of trajectory from each restart to the next, joined, are the edge trajectory.  The
states are interpolated only between two states of the same kind: `System.interp` may refuse
(returns None), and the restart then goes back to an earlier pair of states that it accepts.
For the suitcase (`SuitcaseSystem`) a state is a lane row, and two rows interpolate only when
they are in the same motion state with the same contacts engaged (a hybrid system has no
segment between an L state and a flight state); the first bisection runs on the initial
condition (beta0, or any segment of starts).  docs/basins_edge.md explains the choices.

Every classification is a batch of `sections` states (one engine batch for the suitcase):
a round shrinks the bracket by a factor sections + 1 instead of 2.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ..batch import LaneState
from ..batch.lane import MUST_AGREE
from ..outcomes import JACKKNIFED, OVERTURNED, STABLE, STATES

UNDECIDED_LABEL = -1


class EdgeError(RuntimeError):
    """Edge tracking could not go on (no bracket, no interpolable pair).

    Raised by `edge_track` after at least one segment, it carries the track up to the failure
    as `track` (else `track` is None): e.g. a hybrid boundary where the pair splits at a
    transition threshold ends the tracking, and what was tracked before is still a result.
    """

    track: EdgeTrack | None = None


# --------------------------------------------------------------------------- generic
@dataclasses.dataclass
class Segment:
    t: np.ndarray  # times of the recorded states (from the restart to the split)
    states: list  # the A-side member's states at those times
    separation: np.ndarray  # distance of the pair at those times
    eps: float  # distance of the pair at the restart
    states_b: list | None = None  # the B-side member's states (same sample indices)


@dataclasses.dataclass
class EdgeTrack:
    segments: list[Segment]
    bisections: int  # classification rounds in all
    classified: int  # states classified in all

    @property
    def t(self) -> np.ndarray:
        return np.concatenate([s.t for s in self.segments])

    @property
    def states(self) -> list:
        return [x for s in self.segments for x in s.states]

    def growth_rate(self, lo: float = 100.0, hi: float = 0.1, jump: float = 0.2) -> float:
        """The pair's exponential separation rate lambda (1/time), from the smooth stretches of
        ln(distance): the sum of its increments over the sample steps where it changes by less
        than `jump`, over the time those steps take, where the distance is between `lo`*eps
        and `hi` * (the segment's largest distance).  Steps where the distance jumps (for the
        suitcase: a touch-down that falls in different integration steps for the two members,
        a discontinuity of the discretised flow, not of the dynamics) are left out."""
        num = den = 0.0
        for s in self.segments:
            d = s.separation
            if d.size < 3:
                continue
            with np.errstate(divide="ignore", invalid="ignore"):
                ld = np.log(d)
            inc, dt = np.diff(ld), np.diff(s.t)
            mid = np.minimum(d[:-1], d[1:])
            ok = (
                np.isfinite(inc)
                & (np.abs(inc) < jump)
                & (mid > lo * max(s.eps, 1e-300))
                & (np.maximum(d[:-1], d[1:]) < hi * np.nanmax(d[np.isfinite(d)]))
            )
            num += float(inc[ok].sum())
            den += float(dt[ok].sum())
        return num / den if den > 0 else math.nan


class System:
    """What edge tracking needs of a dynamical system (states are opaque objects)."""

    def classify(self, states: Sequence) -> np.ndarray:
        """Labels: 0 (attractor A), 1 (attractor B), -1 (undecided)."""
        raise NotImplementedError

    def trajectory(self, state, horizon: float) -> tuple[np.ndarray, list]:
        """(times, states) from `state` (first) over `horizon`, at the system's sample times."""
        raise NotImplementedError

    def distance(self, a, b) -> float:
        raise NotImplementedError

    def interp(self, a, b, s: float):
        """The state (1 - s) a + s b, or None where a and b cannot be joined."""
        raise NotImplementedError


def bisect(
    system: System,
    a,
    b,
    eps: float,
    *,
    sections: int = 8,
    max_rounds: int = 80,
    check_ends: bool = True,
):
    """Shrink the bracket (a -> label 0, b -> label 1) until distance(a, b) <= eps.

    Returns (a, b, rounds, classified).  With `check_ends`, the first round classifies the two
    ends too (a restart's states are on trajectories of known outcome, but a different program
    may decide differently by rounding); it raises EdgeError when there is no 0 -> 1 change.
    """
    rounds = classified = 0
    first = check_ends
    while system.distance(a, b) > eps:
        if rounds >= max_rounds:
            raise EdgeError(
                f"bisection did not reach eps={eps:g} in {max_rounds} rounds "
                f"(distance {system.distance(a, b):.3g})"
            )
        s = np.linspace(0.0, 1.0, sections) if first else np.linspace(0.0, 1.0, sections + 2)[1:-1]
        pts = [system.interp(a, b, float(si)) for si in s]
        if any(p is None for p in pts):
            raise EdgeError("bisection: the bracket's states cannot be interpolated")
        lab = np.asarray(system.classify(pts))
        rounds += 1
        classified += len(pts)
        if first:
            full_s, full_p, full_l = list(s), pts, list(lab)
        else:
            full_s = [0.0, *s, 1.0]
            full_p = [a, *pts, b]
            full_l = [0, *lab, 1]
        cands = [i for i, x in enumerate(full_l) if x == 1 and 0 in full_l[:i]]
        if not cands:
            raise EdgeError(
                f"bisection: no change from label 0 to 1 among {full_l} "
                f"at s = {np.round(full_s, 4).tolist()}"
            )
        hi = cands[0]
        lo = max(i for i in range(hi) if full_l[i] == 0)
        if not first and (lo, hi) == (0, len(full_l) - 1):
            raise EdgeError(
                f"bisection: every state between the bracket's ends is undecided "
                f"({full_l}): classify them for longer (classify_time)"
            )
        a, b = full_p[lo], full_p[hi]
        first = False
    return a, b, rounds, classified


def edge_track(
    system: System,
    a,
    b,
    *,
    eps: float = 1e-10,
    delta: float = 1e-3,
    horizon: float = 20.0,
    t_total: float = 50.0,
    max_restarts: int = 50,
    sections: int = 8,
    back: int = 0,
    progress: Callable[[str], None] | None = None,
) -> EdgeTrack:
    """Edge tracking from the bracket (a ends on A, b on B); see the module docstring.

    Each restart integrates the pair for up to `horizon` (a pair that never separates within
    it restarts from its last states); tracking stops after `t_total` of edge trajectory.
    `back` steps further back from the split before restarting (margin for sampling).  If
    tracking cannot go on after some segments, the `EdgeError` carries them (`exc.track`).
    """
    a, b, r, c = bisect(system, a, b, eps, sections=sections, check_ends=True)
    segments: list[Segment] = []
    counts = [r, c]  # bisection rounds, states classified
    try:
        _follow(
            system,
            a,
            b,
            segments,
            eps,
            delta,
            horizon,
            t_total,
            max_restarts,
            sections,
            back,
            progress,
            counts,
        )
    except EdgeError as exc:
        exc.track = EdgeTrack(segments, *counts) if segments else None
        raise
    return EdgeTrack(segments, *counts)


def _follow(
    system,
    a,
    b,
    segments,
    eps,
    delta,
    horizon,
    t_total,
    max_restarts,
    sections,
    back,
    progress,
    counts,
):
    """edge_track's restarts: appends to `segments`, adds to counts = [rounds, classified]."""
    total = 0.0
    for _ in range(max_restarts):
        ta, xa = system.trajectory(a, horizon)
        tb, xb = system.trajectory(b, horizon)
        n = min(len(xa), len(xb))
        d = np.array([system.distance(xa[i], xb[i]) for i in range(n)])
        far = np.flatnonzero(~(d <= delta))
        k = int(far[0]) if far.size else n
        j = max(k - 1 - back, 0)
        while j > 0 and system.interp(xa[j], xb[j], 0.5) is None:
            j -= 1
        if j == 0:
            raise EdgeError(
                f"the pair separated (distance {d[min(k, n - 1)]:.3g}) before "
                "any interpolable state after the restart"
            )
        d0 = float(d[0])
        ts = np.asarray(ta, dtype=np.float64)
        ts = ts - ts[0] + total  # edge time (a suitcase row's own time is the same)
        segments.append(
            Segment(t=ts[:j], states=list(xa[:j]), separation=d[:j], eps=d0, states_b=list(xb[:j]))
        )
        total = float(ts[j])
        if progress:
            progress(
                f"segment {len(segments)}: t {ta[0]:.3f} -> {ta[j]:.3f} "
                f"(pair {d0:.2g} -> {d[j]:.2g}), edge time {total:.2f}"
            )
        if total >= t_total:
            break
        a, b, r, c = bisect(system, xa[j], xb[j], eps, sections=sections, check_ends=True)
        counts[0] += r
        counts[1] += c


# --------------------------------------------------------------------------- a smooth test
class PolarSaddleSystem(System):
    """r' = r (r - 1)(2 - r) * k, theta' = omega (Cartesian, RK4 at dt).

    r = 1 is an unstable limit cycle (Floquet exponent k, multiplier exp(2 pi k / omega)) on
    the boundary between the stable origin (label 0, r < r_lo) and the stable cycle r = 2
    (label 1, r > r_hi): an analytic edge state for the tests.
    """

    def __init__(
        self,
        omega: float = 2 * np.pi,
        k: float = 1.0,
        dt: float = 1e-2,
        r_lo: float = 0.2,
        r_hi: float = 1.8,
        t_max: float = 200.0,
    ):
        self.omega, self.k, self.dt = omega, k, dt
        self.r_lo, self.r_hi, self.t_max = r_lo, r_hi, t_max

    def rhs(self, x):
        r = np.hypot(x[..., 0], x[..., 1])
        g = self.k * (r - 1.0) * (2.0 - r)  # r'/r
        return np.stack(
            [g * x[..., 0] - self.omega * x[..., 1], g * x[..., 1] + self.omega * x[..., 0]],
            axis=-1,
        )

    def step(self, x):
        h = self.dt
        k1 = self.rhs(x)
        k2 = self.rhs(x + h / 2 * k1)
        k3 = self.rhs(x + h / 2 * k2)
        k4 = self.rhs(x + h * k3)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def classify(self, states):
        x = np.array(states, dtype=np.float64)
        lab = np.full(len(x), UNDECIDED_LABEL)
        t = 0.0
        while (lab < 0).any() and t < self.t_max:
            x = self.step(x)
            t += self.dt
            r = np.hypot(x[:, 0], x[:, 1])
            lab = np.where(lab < 0, np.where(r < self.r_lo, 0, np.where(r > self.r_hi, 1, -1)), lab)
        return lab

    def trajectory(self, state, horizon):
        n = int(round(horizon / self.dt))
        xs = [np.asarray(state, dtype=np.float64)]
        for _ in range(n):
            xs.append(self.step(xs[-1]))
        return self.dt * np.arange(n + 1), xs

    def distance(self, a, b):
        return float(np.linalg.norm(np.asarray(a) - np.asarray(b)))

    def interp(self, a, b, s):
        return (1 - s) * np.asarray(a) + s * np.asarray(b)


# --------------------------------------------------------------------------- the suitcase
class SuitcaseSystem(System):
    """The suitcase as an edge-tracking system: labels 0 = stable (straight rolling), 1 =
    overturned or jackknifed (any fall), -1 = anything else (undecided, chatter, ...).

    States are one-lane `LaneState`s of the engine; a start is `start(beta0, omega0, psi0)`.
    Classification runs up to `classify_time` beyond a state's own time, 8 lanes a batch (the
    shape the test suite compiles); `trajectory` records every step of one lane
    (`LaneState.record`).  The distance of two states is max |x_a - x_b| + |t_a - t_b|
    (rad, rad/s, s) when they are in the same motion state, else inf (`LaneState.distance`);
    two states interpolate only in the same motion state with the same contacts engaged
    (`LaneState.interp`).
    """

    def __init__(
        self,
        params,
        mode: str = "L",
        *,
        classify_time: float = 20.0,
        batch_size: int = 8,
        chunk_steps: int = 500,
    ):
        self.params, self.mode = params, mode
        self.classify_time = float(classify_time)
        self.batch_size, self.chunk_steps = batch_size, chunk_steps

    def start(self, beta0, omega0=0.0, psi0=0.0) -> list[LaneState]:
        b = np.atleast_1d(np.asarray(beta0, dtype=np.float64))
        return LaneState.start(
            self.params, self.mode, b, omega0, psi0, batch_size=self.batch_size
        ).lanes()

    def t_of(self, s: LaneState) -> float:
        return float(s.t[0])

    def _label(self, outcome: np.ndarray) -> np.ndarray:
        out = np.asarray(outcome)
        return np.where(
            out == STABLE,
            0,
            np.where((out == OVERTURNED) | (out == JACKKNIFED), 1, UNDECIDED_LABEL),
        )

    def classify(self, states):
        lanes = LaneState.stack(states)
        t0 = float(lanes.t.max())
        final = lanes.until(_limit(t0 + self.classify_time)).advance(
            batch_size=self.batch_size, chunk_steps=self.chunk_steps, devices=1
        )
        return self._label(final.results()["outcome"])

    def trajectory(self, state, horizon):
        t0 = self.t_of(state)
        _, steps = state.until(_limit(t0 + horizon)).record(self.chunk_steps)
        t = steps.t
        n = min(int(np.searchsorted(t, t[-1], side="left")) + 1, t.size)
        return t[:n], steps[:n].lanes()

    def same_kind(self, a: LaneState, b: LaneState, names=MUST_AGREE) -> bool:
        """Both running, in the same motion state (and, by default, with the same contact
        elements engaged)."""
        return a.same_kind(b, names)

    def distance(self, a, b):
        return a.distance(b)

    def interp(self, a, b, s):
        return a.interp(b, s)


def _limit(t: float) -> float:
    """A lane's time limit for running it to `t`: whole seconds (few distinct constant rows)."""
    return round(float(math.ceil(t)), 6)


def bisect_start(
    system: SuitcaseSystem,
    beta_a: float,
    beta_b: float,
    eps: float = 1e-14,
    *,
    omega0: float = 0.0,
    psi0: float = 0.0,
    sections: int = 8,
):
    """Bisect the initial tilt: (a, b) LaneStates at time 0 closer than eps, a stable, b not."""

    class OnStart(System):
        def classify(self, betas):
            return system.classify(system.start(np.asarray(betas, dtype=np.float64), omega0, psi0))

        def distance(self, a, b):
            return abs(float(a) - float(b))

        def interp(self, a, b, s):
            return (1 - s) * float(a) + s * float(b)

    a, b, r, c = bisect(OnStart(), float(beta_a), float(beta_b), eps, sections=sections)
    sa, sb = system.start([a, b], omega0, psi0)
    return sa, sb, (a, b, r, c)


# --------------------------------------------------------------------------- analysis
def history_of(system: SuitcaseSystem, states: Sequence[LaneState]) -> tuple[dict, list]:
    """`simulate`-style history and event log of a sequence of states (`LaneState.history`)."""
    return LaneState.stack(states).history()


def periodicity(
    t,
    events: list[dict],
    *,
    event: str = "liftoff",
    wheel: str | None = None,
    tail: float = 0.5,
    tol: float = 1e-3,
    max_per_period: int = 4,
) -> dict[str, Any]:
    """The period of the record from successive `event`s (of `wheel`) over its last `tail`
    share: the smallest m (crossings per period, up to `max_per_period`) for which the time
    from crossing i to crossing i + m is constant within relative `tol` (else the m with the
    smallest spread).  Returns period, spread (relative std), m, n (periods counted), the
    crossing times and the periods."""
    times = np.array(
        [
            e["t"]
            for e in events
            if e["event"] == event and (wheel is None or e.get("wheel") == wheel)
        ]
    )
    t = np.asarray(t)
    if t.size:
        times = times[times >= t[0] + (1 - tail) * (t[-1] - t[0])]
    best = None
    for m in range(1, max_per_period + 1):
        if times.size < m + 2:
            break
        p = times[m:] - times[:-m]
        spread = float(p.std() / p.mean())
        if best is None or spread < best["spread"] * 0.5:
            best = {
                "n": int(p.size),
                "period": float(p.mean()),
                "spread": spread,
                "m": m,
                "periods": p,
                "times": times,
            }
        if spread < tol:
            break
    if best is None:
        return {
            "n": int(times.size),
            "period": math.nan,
            "spread": math.nan,
            "m": 0,
            "times": times,
            "periods": np.zeros(0),
        }
    return best


def section_crossings(
    system: SuitcaseSystem, states: Sequence[LaneState], wheel: int = 0
) -> np.ndarray:
    """Indices of the rows just after the contact element of `wheel` (0 = L, 1 = R) let go
    (a release: a step that meets the event ends at it, so the row is on the section)."""
    fl = LaneState.stack(states).contacts[:, wheel]
    return np.flatnonzero(fl[:-1] & ~fl[1:]) + 1


def section_multiplier(
    system: SuitcaseSystem,
    track: EdgeTrack,
    *,
    wheel: int = 0,
    per_period: int = 1,
    lo: float = 1e3,
    hi: float = 0.3,
):
    """The unstable multiplier of the return map, by finite differences on a Poincaré
    section: at each crossing k of the section (a release of `wheel`) the pair's distance
    d_k = max |x_a - x_b| (each member at its own crossing); the pair differs along the
    unstable direction, so d_{k+1}/d_k is the return map's derivative along it.  Fits
    ln d_k against k over the crossings with d between `lo`*eps and `hi`*delta-ish (the
    largest distance of the segment times `hi`), pooled over segments; returns (multiplier
    per period of `per_period` crossings, [(segment, k, d_k)])."""
    xs, ys, pts = [], [], []
    for g, seg in enumerate(track.segments):
        if not seg.states_b:
            continue
        ia = section_crossings(system, seg.states, wheel)
        ib = section_crossings(system, seg.states_b, wheel)
        k = min(ia.size, ib.size)
        if k < 3:
            continue
        d = np.array(
            [
                np.abs(seg.states[i].x[0] - seg.states_b[j].x[0]).max()
                for i, j in zip(ia[:k], ib[:k])
            ]
        )
        for n, dk in enumerate(d):
            pts.append((g, n, float(dk)))
        ok = (d > lo * max(seg.eps, 1e-300)) & (d < hi * seg.separation.max())
        if ok.sum() >= 2:
            kk = np.arange(k)[ok]
            xs.append(kk - kk.mean())
            ys.append(np.log(d[ok]) - np.log(d[ok]).mean())
    if not xs:
        return math.nan, pts
    x, y = np.concatenate(xs), np.concatenate(ys)
    return float(np.exp(per_period * (x * y).sum() / (x * x).sum())), pts


def describe_orbit(hist: dict, events: list[dict], t0: float, period: float) -> dict[str, Any]:
    """The orbit over one period from t0: roll amplitude, heading range, the motion-state
    sequence (with durations) and the impacts, in order."""
    # lazy: importing the plot package costs ~0.12 s (python -X importtime), analysis or not
    from ..plot.history import state_segments

    t = hist["t"]
    sel = (t >= t0) & (t <= t0 + period)
    segs = [(a, b, s) for a, b, s in state_segments(t[sel], hist["state"][sel])]
    ev = [
        e
        for e in events
        if t0 <= e["t"] <= t0 + period and (e["event"] in ("liftoff", "capture") or e.get("impact"))
    ]
    return {
        "roll_amplitude": float(np.nanmax(np.abs(hist["alpha"][sel]))),
        "roll_range": (float(np.nanmin(hist["alpha"][sel])), float(np.nanmax(hist["alpha"][sel]))),
        "heading_range": (float(np.nanmin(hist["chi"][sel])), float(np.nanmax(hist["chi"][sel]))),
        "states": [(STATES[s], round(b - a, 4)) for a, b, s in segs],
        "events": [
            (
                round(e["t"] - t0, 4),
                e["event"] if not e.get("impact") else "impact",
                e.get("wheel", ""),
                e.get("to", ""),
            )
            for e in ev
        ],
    }


# --------------------------------------------------------------------------- plot
def plot_edge(
    track: EdgeTrack, hist: dict, *, title: str = "", period: float | None = None, fig=None
):
    """The edge trajectory: roll and heading over time over the motion-state strip, and the
    pair's separation (log) with the restarts.  Returns the figure."""
    import matplotlib.pyplot as plt  # lazy: matplotlib and the plot package (~0.12 s)

    # lazy: suitcase_jax.plot imports matplotlib (+0.15 s on 1.35 s, python -X importtime)
    from ..plot.history import shade_states

    if fig is None:
        fig = plt.figure(figsize=(9.0, 6.4), layout="constrained")
    axs = fig.subplots(4, 1, sharex=True, height_ratios=[3, 3, 0.6, 2])
    t = hist["t"]
    axs[0].plot(t, np.degrees(hist["alpha"]), lw=0.8, color="C0")
    axs[0].set_ylabel("roll α [deg]")
    axs[1].plot(t, np.degrees(hist["chi"]), lw=0.8, color="C1")
    axs[1].set_ylabel("heading χ [deg]")
    shade_states(axs[2], t, hist["state"])
    # the strip's key: the states it shows, by colour
    axs[2].legend(
        loc="center left",
        bbox_to_anchor=(1.0, 0.5),
        fontsize="small",
        frameon=False,
        handlelength=1.0,
    )
    axs[2].set_yticks([])
    axs[2].set_ylabel("state", rotation=0, ha="right", va="center")
    for seg in track.segments:
        axs[3].semilogy(seg.t, np.maximum(seg.separation, 1e-300), lw=0.8, color="C2")
        for ax in axs[:2]:
            ax.axvline(seg.t[0], color="0.6", lw=0.4, ls=":")
    axs[3].set_ylabel("pair distance")
    axs[3].set_xlabel("t [s]")
    if period:
        axs[0].set_title(
            f"{title}  (period {period:.4f} s)" if title else f"period {period:.4f} s", fontsize=9
        )
    elif title:
        axs[0].set_title(title, fontsize=9)
    for ax in axs[:2]:
        ax.grid(True, lw=0.3, alpha=0.5)
    return fig


def save_track(path, track: EdgeTrack, system: SuitcaseSystem | None = None, **meta):
    """The tracked states, segment bounds and separations in one .npz (for `LaneState`s their
    rows and the first one's constants: the states of a track share their parameters)."""
    seg_start = np.cumsum([0] + [len(s.states) for s in track.segments])[:-1]

    def arrays(xs):
        return np.stack([x.rows[0] if isinstance(x, LaneState) else np.asarray(x) for x in xs])

    extra: dict[str, Any] = {}
    first = track.states[0] if track.segments else None
    if isinstance(first, LaneState):
        extra["consts"] = first.consts[0]
    if all(seg.states_b for seg in track.segments):
        extra["states_b"] = arrays([x for seg in track.segments for x in seg.states_b or []])
    extra.update({k: np.asarray(v) for k, v in meta.items()})
    np.savez_compressed(
        path,
        t=track.t,
        states=arrays(track.states),
        seg_start=seg_start,
        separation=np.concatenate([s.separation for s in track.segments]),
        eps=np.array([s.eps for s in track.segments]),
        bisections=track.bisections,
        classified=track.classified,
        **extra,
    )


def load_track(path, rows: bool = True, system: SuitcaseSystem | None = None) -> EdgeTrack:
    """A track `save_track` wrote; with `rows`, its states as `LaneState`s (under the stored
    constants, or those of `system` for a file without them)."""
    z = np.load(path)
    bounds = list(z["seg_start"]) + [len(z["t"])]
    consts = None
    if rows:
        if "consts" in z.files:
            consts = z["consts"][None]
        elif system is not None:
            consts = system.start(0.0)[0].consts
        else:
            raise ValueError(
                f"{path}: no constant row stored (an older file): pass the "
                "system it was tracked with, or track again"
            )

    def wrap(arr):
        return [LaneState(consts, r[None]) if rows else r for r in arr]

    segs = []
    for i, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
        sb = wrap(z["states_b"][a:b]) if "states_b" in z.files else None
        segs.append(
            Segment(
                t=z["t"][a:b],
                states=wrap(z["states"][a:b]),
                separation=z["separation"][a:b],
                eps=float(z["eps"][i]),
                states_b=sb,
            )
        )
    return EdgeTrack(segs, int(z["bisections"]), int(z["classified"]))


def pair_growth(
    system: System,
    a,
    b,
    horizon: float,
    window: tuple[float, float] = (2e-3, 3e-2),
    jump: float = 0.2,
):
    """The separation rate of a pair started on the edge (e.g. a restart's bracket), measured
    where the distance is *macroscopic* (inside `window`), beyond the tracking's delta.

    For the suitcase the discretised flow is not smooth at the 1e-5..1e-4 level: a touch-down
    is located by a fixed number of root-finding iterations, so two members 1e-12 apart can
    differ by ~1e-4 right after an impact.  Below that level the pair's distance is dominated
    by these jumps; above it, by the edge state's instability.  Returns (lambda, t, d)."""
    ta, xa = system.trajectory(a, horizon)
    tb, xb = system.trajectory(b, horizon)
    n = min(len(xa), len(xb))
    d = np.array([system.distance(xa[i], xb[i]) for i in range(n)])
    t = np.asarray(ta[:n], dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inc = np.diff(np.log(d))
    lo_, hi_ = window
    ok = (
        np.isfinite(inc)
        & (np.abs(inc) < jump)
        & (np.minimum(d[:-1], d[1:]) > lo_)
        & (np.maximum(d[:-1], d[1:]) < hi_)
    )
    # only up to the first time the pair leaves the window for good
    if ok.any():
        last = np.flatnonzero(d > hi_)
        stop = last[0] if last.size else n
        ok &= np.arange(n - 1) < stop
    den = float(np.diff(t)[ok].sum())
    return (float(inc[ok].sum()) / den if den > 0 else math.nan), t, d


def pair_multiplier(t, d, period: float, window: tuple[float, float] = (1e-3, 5e-2)):
    """The unstable multiplier from a pair's distance d(t) (e.g. `pair_growth`'s) and the
    edge state's period: the largest distance in each period, M_k, grows by mu per period for
    a pure Floquet mode whatever the phase (the distance oscillates within a period, so a fit
    in time is not).  Returns (geometric mean of M_{k+1}/M_k where both lie in `window`, M)."""
    t = np.asarray(t, dtype=np.float64)
    d = np.asarray(d, dtype=np.float64)
    k = np.floor((t - t[0]) / period).astype(int)
    n = int(k.max())  # the last, incomplete period is left out
    M = np.array([np.nanmax(np.where(np.isfinite(d[k == i]), d[k == i], np.nan)) for i in range(n)])
    lo, hi = window
    ok = (M[:-1] > lo) & (M[:-1] < hi) & (M[1:] > lo) & (M[1:] < hi)
    if not ok.any():
        return math.nan, M
    return float(np.exp(np.mean(np.log(M[1:][ok] / M[:-1][ok])))), M
