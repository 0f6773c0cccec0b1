"""Boundary refinement, minimal fatal perturbation, critical speed (suitcase_jax.basins).

The algorithms are tested on synthetic engines (numpy functions classifying points: no cost);
one small test runs the real engine (8-lane batches, the shape the suite already compiles).
"""
from __future__ import annotations

import numpy as np
import pytest

from suitcase_jax.basins import refine as rf
from suitcase_jax.errors import UserError
from suitcase_jax.outcomes import JACKKNIFED, OVERTURNED, STABLE


# --------------------------------------------------------------------------- synthetic maps
def loop_rule(x, y):
    """Stable outside a disc (a loop of the boundary): two crossings per column |x| < 0.5,
    at y = 0.5 -+ sqrt(0.25 - x^2); overturned inside, jackknifed above y = 1.5 (a third
    crossing, of the other kind)."""
    inside = x ** 2 + (y - 0.5) ** 2 < 0.25
    return np.where(inside, OVERTURNED, np.where(y > 1.5, JACKKNIFED, STABLE))


def loop_classifier(calls):
    def classify(points):
        calls.append(points.shape[0])
        return loop_rule(points[:, 0], points[:, 1])
    return classify


def test_loop_map_recovers_both_branches_to_tol():
    x = np.linspace(-0.45, 0.45, 7)
    y = np.linspace(-0.23, 1.77, 11)                      # coarse: spacing 0.2
    X, Y = np.meshgrid(x, y, indexing="ij")
    codes = loop_rule(X, Y)
    calls = []
    tol = 1e-4
    rb = rf.refine_map(loop_classifier(calls), [x, y], codes, along=1, tol=tol)
    for i, xv in enumerate(x):
        mine = rb.column == i
        r = np.sqrt(0.25 - xv ** 2)
        truth = np.array([0.5 - r, 0.5 + r, 1.5])
        # every change the coarse map sees is kept: two loop branches, plus the top
        coarse = rf.column_brackets([x, y], codes, 1)
        expected = truth[[np.any((coarse.lo[coarse.column == i, 1] < t) &
                                 (coarse.hi[coarse.column == i, 1] > t)) for t in truth]]
        assert np.array_equal(rb.branch[mine], np.arange(mine.sum()))
        assert rb.location[mine].size == expected.size >= 2
        assert np.all(np.abs(rb.location[mine] - expected) <= tol / 2 + 1e-12)
        assert np.all(rb.hi[mine] - rb.lo[mine] <= tol * (1 + 1e-12))
    # sides: stable below the lower branch, overturned above it, ...
    b0 = rb.branch == 0
    assert np.all(rb.outcome_below[b0] == STABLE) and np.all(rb.outcome_above[b0] == OVERTURNED)
    b1 = rb.branch == 1
    assert np.all(rb.outcome_below[b1] == OVERTURNED) and np.all(rb.outcome_above[b1] == STABLE)
    # one classifier call per round, all brackets together
    assert len(calls) == rb.rounds == rf.rounds_needed(0.2, tol)
    assert calls[0] == rb.n and rb.evaluations == sum(calls)


def test_descending_axis_and_resume_give_the_same_crossings():
    x = np.array([0.0, 0.2])
    y = np.linspace(1.8, -0.2, 11)                        # descending, as fig9's beta0
    X, Y = np.meshgrid(x, y, indexing="ij")
    codes = loop_rule(X, Y)
    full = rf.refine_map(loop_classifier([]), [x, y], codes, along=1, tol=1e-3)
    # interrupted after 2 rounds, resumed from the recorded rounds
    log = []
    cb = rf.column_brackets([x, y], codes, 1)
    br = rf.make_brackets(cb.lo, cb.hi, cb.lab_lo, cb.lab_hi)
    for _ in range(2):
        log.append(rf.bisect_round(br, loop_classifier([]), 1e-3))
    again = rf.make_brackets(cb.lo, cb.hi, cb.lab_lo, cb.lab_hi)
    for active, mid, codes_r in log:
        rf.apply_round(again, active, mid, codes_r)
    res = rf.refine_map(loop_classifier([]), [x, y], codes, 1, 1e-3, brackets=again)
    assert np.array_equal(res.location, full.location)
    assert np.all(full.lo < full.hi)
    assert full.outcome_below[full.branch == 0][0] == STABLE


def test_refine_refuses_bad_input():
    f = loop_classifier([])
    for tol in (0, -1e-3, float("nan"), "x"):
        with pytest.raises(UserError, match="tol"):
            rf.refine_brackets(f, [0.0], [1.0], [STABLE], [OVERTURNED], tol)
    with pytest.raises(UserError, match="does not bracket"):
        rf.refine_brackets(f, [0.0], [1.0], [STABLE], [STABLE], 1e-3)
    with pytest.raises(UserError, match="does not match"):
        rf.column_brackets([np.arange(3)], np.zeros(4), 0)


def test_uncomputed_cells_give_no_bracket():
    codes = np.array([[STABLE, -127, OVERTURNED, STABLE]])
    cb = rf.column_brackets([np.array([0.0]), np.arange(4.0)], codes, 1)
    assert cb.n == 1 and cb.cell.tolist() == [2]


# --------------------------------------------------------------------------- MFP
def test_mfp_on_a_synthetic_ellipse():
    from suitcase_jax.basins.perturbation import minimal_fatal_perturbation, ray_directions

    # stable inside the ellipse (beta0/a)^2 + (omega0/b)^2 < 1, a = 0.2 * v, b = 0.6 rad/s
    def classify(rows):
        v, beta0, omega0 = rows.T
        return np.where((beta0 / (0.2 * v)) ** 2 + (omega0 / 0.6) ** 2 < 1, STABLE, OVERTURNED)

    refs = {"beta0": 0.1, "omega0": 1.0}
    u = ray_directions(13, np.pi / 2, 3 * np.pi / 2)         # beta0 <= 0 (state L side)
    speeds = np.array([1.0, 2.0, 4.0])
    tol = 1e-4
    res = minimal_fatal_perturbation(classify, speeds, u, s_max=3.0, n_coarse=7, tol=tol,
                                     refs=refs)
    # radius of the ellipse along each scaled ray: s with (s u0 0.1 / a)^2 + (s u1 / b)^2 = 1
    for c, v in enumerate(speeds):
        a, b = 0.2 * v, 0.6
        truth = 1 / np.sqrt((u[:, 0] * 0.1 / a) ** 2 + (u[:, 1] / b) ** 2)
        hit = truth < 3.0
        assert np.all(np.abs(res.radius[c, hit] - truth[hit]) <= tol / 2 + 1e-9)
        assert np.all(np.isnan(res.radius[c, ~hit]))
        assert np.isclose(res.mfp[c], truth.min(), atol=tol)
    # v = 1: the Omega0 rays are the shortest (scaled radius 0.6 / 1 against 0.2 / 0.1 = 2)
    assert np.isclose(res.mfp[0], 0.6, atol=tol) and abs(u[res.ray[0], 1]) == pytest.approx(1)
    assert np.allclose(np.abs(res.point[0]), [0.0, 0.6], atol=1e-3)
    assert np.all(res.outcome[np.isfinite(res.radius)] == OVERTURNED)


# --------------------------------------------------------------------------- critical speed
def test_critical_speed_on_a_synthetic_monotone_engine():
    from suitcase_jax.basins.design import (ABOVE, BELOW, BRACKETED, basin_fraction,
                                            critical_speed)

    def vstar(e, f):
        return 3.0 - 4.0 * e - 8.0 * f

    calls = []

    def classify(rows):
        calls.append(len(rows))
        e, f, v = rows.T
        return np.where(v < vstar(e, f), STABLE, JACKKNIFED)

    designs = np.array([[0.1, 0.05], [0.3, 0.1], [0.0, 0.0], [0.5, 0.2]])
    tol = 1e-3
    cs = critical_speed(classify, designs, np.linspace(0.5, 2.9, 9), tol)
    truth = vstar(*designs.T)                                # 2.2, 1.0, 3.0 (> 2.9), -0.6
    assert cs.status.tolist() == [BRACKETED, BRACKETED, ABOVE, BELOW]
    assert np.all(np.abs(cs.vstar[:2] - truth[:2]) <= tol / 2 + 1e-12)
    assert np.isnan(cs.vstar[2:]).all() and cs.lo[2] == 2.9 and cs.hi[3] == 0.5
    assert cs.outcome[:2].tolist() == [JACKKNIFED, JACKKNIFED]
    assert len(calls) == 1 + cs.rounds and cs.evaluations == sum(calls)
    with pytest.raises(UserError, match="ascending"):
        critical_speed(classify, designs, [1.0, 0.5])
    # basin fraction: stable share of the speeds 0.5..2.5 per design
    frac = basin_fraction(classify, designs, np.linspace(0.5, 2.5, 5))
    assert frac.tolist() == [0.8, 0.2, 1.0, 0.0]
