"""Edge tracking (suitcase_jax.basins.edge): converges to a known saddle of a smooth system,
bisection keeps a bracket, and the suitcase system's row interpolation is sound."""

from __future__ import annotations

import math

import numpy as np
import pytest

from suitcase_jax.basins import edge as E
from suitcase_jax.batch import LaneState, lane_columns


class CountingSystem(E.PolarSaddleSystem):
    def __init__(self, **kw):
        super().__init__(**kw)
        self.calls = 0

    def classify(self, states):
        self.calls += 1
        return super().classify(states)


@pytest.fixture(scope="module")
def track():
    s = CountingSystem(omega=2 * np.pi, k=1.0, dt=0.01)
    tr = E.edge_track(
        s,
        np.array([0.5, 0.0]),
        np.array([1.5, 0.0]),
        eps=1e-8,
        delta=1e-3,
        horizon=15.0,
        t_total=20.0,
    )
    return s, tr


def test_converges_to_the_unstable_cycle(track):
    """r = 1 (the saddle cycle between the origin and r = 2), period 2 pi / omega = 1."""
    _, tr = track
    x, t = np.array(tr.states), tr.t
    assert t[-1] >= 20.0 and len(tr.segments) >= 2  # it restarted and went on
    assert np.all(np.diff(t) > 0)
    r = np.hypot(x[:, 0], x[:, 1])
    late = t > 3.0
    assert np.abs(r[late] - 1.0).max() < 2e-3
    y = x[:, 1]
    up = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    # linear interpolation of the crossings
    tc = t[up] - y[up] * (t[up + 1] - t[up]) / (y[up + 1] - y[up])
    assert np.diff(tc).mean() == pytest.approx(1.0, abs=2e-3)


def test_unstable_multiplier_from_the_pair_separation(track):
    """The pair separates at the cycle's Floquet exponent k = 1: multiplier e^(2 pi k/omega)."""
    _, tr = track
    lam = tr.growth_rate()
    assert lam == pytest.approx(1.0, rel=0.03)
    assert math.exp(lam * 1.0) == pytest.approx(math.e, rel=0.03)


def test_restarts_keep_the_pair_close(track):
    _, tr = track
    for seg in tr.segments:
        assert seg.eps <= 1e-8
        assert seg.separation.max() <= 1e-3
        # the pair separates exponentially: far more at the end of a segment than at its start
        assert seg.separation[-1] > 1e3 * seg.eps


def test_bisection_keeps_a_bracket():
    s = E.PolarSaddleSystem(dt=0.01)
    a, b, rounds, n = E.bisect(s, np.array([0.3, 0.0]), np.array([1.7, 0.0]), 1e-6)
    assert np.linalg.norm(a - b) <= 1e-6
    assert s.classify([a, b]).tolist() == [0, 1]
    assert abs(np.hypot(*a) - 1.0) < 1e-5
    # each round shrinks the bracket by sections + 1 = 9 (the first one, with the ends, by 7)
    assert rounds <= 1 + math.ceil(math.log(1.4 / 7 / 1e-6, 9))


def test_bisection_without_bracket_is_an_error():
    s = E.PolarSaddleSystem(dt=0.01)
    with pytest.raises(E.EdgeError, match="no change from label 0 to 1"):
        E.bisect(s, np.array([0.3, 0.0]), np.array([0.6, 0.0]), 1e-6)


def test_periodicity_of_an_event_log():
    ev = [{"t": 0.5 + 1.25 * i, "event": "liftoff", "wheel": "L"} for i in range(10)]
    ev += [{"t": 1.0 + 1.25 * i, "event": "liftoff", "wheel": "R"} for i in range(10)]
    p = E.periodicity(np.linspace(0, 13, 100), ev, wheel="L", tail=1.0)
    assert p["period"] == pytest.approx(1.25) and p["spread"] < 1e-12 and p["n"] == 9


def test_suitcase_rows_interpolate_only_within_a_motion_state():
    """Real engine, 8-lane shape: two starts of the Fig. 9 suitcase; halfway between their rows
    is the row of the halfway start (the start map is smooth in beta0), and a state-B row does
    not join an L row."""
    from suitcase_jax.model.params import Params

    p = Params(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2, v=1.5, dt=1e-3, t_end=2.0)
    S = E.SuitcaseSystem(p, "L", classify_time=2.0)
    a, b, mid = S.start([-0.1, -0.1 + 2e-6, -0.1 + 1e-6])
    m = S.interp(a, b, 0.5)
    col = lane_columns()
    np.testing.assert_allclose(m.x, mid.x, atol=1e-12)
    np.testing.assert_allclose(m.rows[:, col["f0"]], mid.rows[:, col["f0"]], rtol=1e-6, atol=1e-9)
    assert S.distance(a, b) == pytest.approx(2e-6, rel=1e-6)
    other = a.rows.copy()
    other[:, col["mode"]] = 0
    other = LaneState(a.consts, other)
    assert S.interp(a, other, 0.5) is None
    assert S.distance(a, other) == math.inf
    labels = S.classify([a, b])  # both small tilts at v = 1.5: straight rolling
    assert labels.tolist() == [0, 0]


def test_periodicity_finds_several_crossings_per_period():
    """Two releases per period at unequal spacing (as the Fig. 9 edge state has): period =
    their sum, m = 2."""
    times = np.cumsum(np.tile([0.1993, 0.2132], 12))
    ev = [{"t": float(x), "event": "release", "wheel": "L"} for x in times]
    p = E.periodicity(np.linspace(0, times[-1], 50), ev, event="release", wheel="L", tail=1.0)
    assert p["m"] == 2 and p["period"] == pytest.approx(0.4125) and p["spread"] < 1e-9


def test_pair_growth_beyond_delta():
    s = E.PolarSaddleSystem(dt=0.01)
    a, b, *_ = E.bisect(s, np.array([0.3, 0.0]), np.array([1.7, 0.0]), 1e-9)
    lam, t, d = E.pair_growth(s, a, b, 20.0, window=(1e-6, 1e-2))
    assert lam == pytest.approx(1.0, rel=0.03)


def test_bisection_with_only_undecided_between_is_an_error():
    class Undecided(E.PolarSaddleSystem):
        def classify(self, states):
            lab = super().classify(states)
            r = np.hypot(*np.asarray(states).T)
            return np.where(np.abs(r - 1.0) < 0.5, -1, lab)

    with pytest.raises(E.EdgeError, match="undecided"):
        E.bisect(Undecided(dt=0.01), np.array([0.3, 0.0]), np.array([1.7, 0.0]), 1e-6)


class _BreaksAfter(E.PolarSaddleSystem):
    """A pair that can no longer be compared after `ok` trajectories (as a suitcase pair that
    splits at a transition threshold)."""

    def __init__(self, ok: int, **kw):
        super().__init__(**kw)
        self.ok, self.n = ok, 0

    def trajectory(self, state, horizon):
        self.n += 1
        return super().trajectory(state, horizon)

    def distance(self, a, b):
        return math.inf if self.n > self.ok else super().distance(a, b)


def test_a_failed_restart_keeps_the_track_so_far():
    s = _BreaksAfter(2, dt=0.01)  # the first pair is followed, the first restart fails
    with pytest.raises(E.EdgeError, match="separated") as info:
        E.edge_track(
            s,
            np.array([0.5, 0.0]),
            np.array([1.5, 0.0]),
            eps=1e-8,
            delta=1e-3,
            horizon=15.0,
            t_total=20.0,
        )
    tr = info.value.track
    assert tr is not None and len(tr.segments) == 1
    assert 1.0 < tr.t[-1] < 15.0
    r = np.hypot(*np.array(tr.states).T)
    assert np.abs(r - 1.0).max() < 1e-2  # what was tracked lies on the edge


def test_a_failure_before_any_segment_has_no_track():
    s = _BreaksAfter(0, dt=0.01)
    with pytest.raises(E.EdgeError, match="separated") as info:
        E.edge_track(
            s,
            np.array([0.5, 0.0]),
            np.array([1.5, 0.0]),
            eps=1e-8,
            delta=1e-3,
            horizon=15.0,
            t_total=20.0,
        )
    assert info.value.track is None


def test_the_edge_plot_keys_its_state_strip():
    """The motion-state strip of `plot_edge` says which colour is which state (only those
    shown)."""
    import matplotlib

    matplotlib.use("Agg")
    from suitcase_jax.basins.edge import EdgeTrack, Segment, plot_edge
    from suitcase_jax.plot.colors import STATE_NAMES

    t = np.linspace(0.0, 1.0, 200)
    hist = dict(
        t=t, alpha=0.1 * np.sin(20 * t), chi=0.05 * np.cos(7 * t), state=np.where(t < 0.5, 1, 3)
    )
    track = EdgeTrack(
        segments=[Segment(t=t, states=[None] * t.size, separation=1e-8 * np.exp(10 * t), eps=1e-8)],
        bisections=1,
        classified=1,
    )
    fig = plot_edge(track, hist)
    strip = fig.axes[2]
    labels = [x.get_text() for x in strip.get_legend().get_texts()]
    assert labels == [STATE_NAMES["L"], STATE_NAMES["N"]], labels
