"""Boundary extraction and drawing against maps with known analytic boundaries."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_rgba

from suitcase_jax.errors import UserError
from suitcase_jax.plot import (
    boundary_crossings,
    plot_basin,
    plot_boundaries,
    plot_boundary,
    stable_indicator,
)
from suitcase_jax.plot.synthetic import synthetic_results

V = np.linspace(0.2, 3.0, 29)  # dv = 0.1
B = -np.linspace(0.0, 0.4, 81)  # d|beta0| = 0.005, signed as state-L starts
DB = 0.005
HALF = DB / 2 + 1e-12


def edge(v, f=0.0):
    return 0.3 - 0.05 * v - f


def island(v, b):  # a stable loop above the main boundary around v = 1.5
    return ((v - 1.5) / 0.45) ** 2 + ((b - 0.33) / 0.04) ** 2 < 1.0


def _map(rule, **axes):
    return synthetic_results({"v": V, "beta0": B, **axes}, rule)


def test_analytic_boundary_within_half_a_cell():
    ds = _map(lambda v, beta0: np.where(np.abs(beta0) < edge(v), 0, 1))
    b = boundary_crossings(ds, abs_y=True)
    assert b.xname == "v" and b.yname == "beta0" and b.y_abs
    np.testing.assert_allclose(b.x, V)
    assert b.single_valued and np.all(b.counts == 1)
    ys = np.array([c[0] for c in b.crossings])
    assert np.max(np.abs(ys - edge(V))) <= HALF
    assert all(k.tolist() == [1] for k in b.kinds)  # stable below, unstable above
    np.testing.assert_allclose(b.edge("lowest"), ys)
    # signed axis: the same boundary at beta0 = -edge, stable now *above* the crossing
    bs = boundary_crossings(ds)
    ys_signed = np.array([c[0] for c in bs.crossings])
    assert np.max(np.abs(ys_signed + edge(V))) <= HALF
    assert all(k.tolist() == [-1] for k in bs.kinds)


def test_contour_lies_on_the_analytic_boundary():
    ds = _map(lambda v, beta0: np.where(np.abs(beta0) < edge(v), 0, 1))
    cs = plot_boundary(ds, abs_y=True)
    segs = cs.allsegs[0]
    assert len(segs) == 1
    xy = segs[0]
    assert xy[:, 0].min() <= V[0] + 1e-9 and xy[:, 0].max() >= V[-1] - 1e-9
    # between cell centres the contour interpolates: allow half a cell in y plus the slope
    assert np.max(np.abs(xy[:, 1] - edge(xy[:, 0]))) <= HALF + 0.05 * 0.1


def test_loop_gives_extra_crossings_at_its_x():
    ds = _map(lambda v, beta0: np.where((np.abs(beta0) < edge(v)) | island(v, np.abs(beta0)), 0, 1))
    b = boundary_crossings(ds, abs_y=True)
    assert not b.single_valued
    i = int(np.argmin(np.abs(V - 1.5)))
    c, k = b.crossings[i], b.kinds[i]
    assert c.size == 3 and k.tolist() == [1, -1, 1]
    np.testing.assert_allclose(c, [edge(1.5), 0.29, 0.37], atol=HALF)
    assert b.counts[int(np.argmin(np.abs(V - 0.5)))] == 1  # away from the loop
    assert abs(b.edge("lowest")[i] - edge(1.5)) <= HALF
    assert abs(b.edge("highest")[i] - 0.37) <= HALF
    # the points form: every crossing is a label change in the indicator
    px, py, pk = b.points()
    assert px.size == py.size == pk.size == int(b.counts.sum())


def test_pure_loop_has_two_crossings_and_a_closed_contour():
    ds = _map(lambda v, beta0: np.where(island(v, np.abs(beta0)), 0, 1))
    b = boundary_crossings(ds, abs_y=True)
    i = int(np.argmin(np.abs(V - 1.5)))
    assert b.counts[i] == 2 and b.kinds[i].tolist() == [-1, 1]
    np.testing.assert_allclose(b.crossings[i], [0.29, 0.37], atol=HALF)
    assert b.counts[0] == 0 and np.isnan(b.edge()[0])
    cs = plot_boundary(ds, abs_y=True)
    (loop,) = cs.allsegs[0]
    np.testing.assert_allclose(loop[0], loop[-1])  # closed
    assert 1.0 < loop[:, 0].min() < 1.1 and 1.9 < loop[:, 0].max() < 2.0
    assert 0.28 < loop[:, 1].min() < 0.3 and 0.36 < loop[:, 1].max() < 0.38


def test_uncomputed_cells_are_skipped():
    def rule(v, beta0):
        out = np.where(np.abs(beta0) < 0.2, 0, 1)
        out[4, 38:44] = -1  # |beta0| 0.19 .. 0.215 missing at v = 0.6
        return out

    ds = _map(rule)
    ind = stable_indicator(ds["outcome"].values)
    assert np.isnan(ind[4, 40]) and ind[4, 0] == 1 and ind[4, 80] == 0
    b = boundary_crossings(ds, abs_y=True)
    np.testing.assert_allclose(b.crossings[4], [0.5 * (0.185 + 0.22)])
    np.testing.assert_allclose(b.crossings[3], [0.1975])


def test_which_outcomes_count_as_stable():
    ds = _map(
        lambda v, beta0: np.where(np.abs(beta0) < 0.1, 0, np.where(np.abs(beta0) < 0.2, 3, 1))
    )
    assert abs(boundary_crossings(ds, abs_y=True).crossings[0][0] - 0.0975) < 1e-9
    b = boundary_crossings(ds, abs_y=True, stable=("stable", "undecided"))
    assert abs(b.crossings[0][0] - 0.1975) < 1e-9


def test_several_boundaries_one_per_f():
    f = np.array([0.0, 0.05, 0.1])
    ds = _map(lambda v, beta0, f: np.where(np.abs(beta0) < edge(v, f), 0, 1), f=f)
    ax = plot_boundaries(ds, by="f", abs_y=True)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["f = 0 m", "f = 0.05 m", "f = 0.1 m"]
    sets = [c for c in ax.collections if hasattr(c, "allsegs")]
    assert len(sets) == 3
    colours = {to_rgba(cs.get_edgecolor()[0]) for cs in sets}
    assert len(colours) == 3
    for cs, fv in zip(sets, f):
        xy = np.concatenate(cs.allsegs[0])
        assert np.max(np.abs(xy[:, 1] - edge(xy[:, 0], fv))) <= HALF + 0.005
    assert "|β₀|" in ax.get_ylabel() and "[m/s]" in ax.get_xlabel()
    # the same from a mapping label -> dataset
    ax2 = plot_boundaries({"a": ds.sel(f=0.0), "b": ds.sel(f=0.1)}, abs_y=True)
    assert [t.get_text() for t in ax2.get_legend().get_texts()] == ["a", "b"]
    with pytest.raises(UserError, match="'q'"):
        plot_boundaries(ds, by="q")


def test_basin_map_draws_the_boundary_contour():
    ds = _map(lambda v, beta0: np.where(np.abs(beta0) < edge(v), 0, 1))
    ax = plot_basin(ds, abs_y=True)
    (cs,) = [c for c in ax.collections if hasattr(c, "allsegs")]
    xy = cs.allsegs[0][0]
    assert np.max(np.abs(xy[:, 1] - edge(xy[:, 0]))) <= HALF + 0.005
    # an all-stable map has no boundary and draws none (no warning, no artist)
    ds0 = _map(lambda v, beta0: 0 * v)
    ax0 = plot_basin(ds0, abs_y=True)
    assert not [c for c in ax0.collections if hasattr(c, "allsegs")]
    assert plot_boundary(ds0, abs_y=True) is None


def test_points_and_edge_methods():
    ds = _map(lambda v, beta0: np.where((np.abs(beta0) < edge(v)) | island(v, np.abs(beta0)), 0, 1))
    line = plot_boundary(ds, abs_y=True, method="points")
    xd, yd = line.get_data()
    assert xd.size == boundary_crossings(ds, abs_y=True).counts.sum()
    line = plot_boundary(ds, abs_y=True, method="edge")
    np.testing.assert_allclose(line.get_ydata(), edge(V), atol=HALF)
    with pytest.raises(ValueError, match="method"):
        plot_boundary(ds, method="spline")
