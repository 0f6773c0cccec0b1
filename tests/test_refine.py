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
    inside = x**2 + (y - 0.5) ** 2 < 0.25
    return np.where(inside, OVERTURNED, np.where(y > 1.5, JACKKNIFED, STABLE))


def loop_classifier(calls):
    def classify(points):
        calls.append(points.shape[0])
        return loop_rule(points[:, 0], points[:, 1])

    return classify


def test_loop_map_recovers_both_branches_to_tol():
    x = np.linspace(-0.45, 0.45, 7)
    y = np.linspace(-0.23, 1.77, 11)  # coarse: spacing 0.2
    X, Y = np.meshgrid(x, y, indexing="ij")
    codes = loop_rule(X, Y)
    calls = []
    tol = 1e-4
    rb = rf.refine_map(loop_classifier(calls), [x, y], codes, along=1, tol=tol)
    for i, xv in enumerate(x):
        mine = rb.column == i
        r = np.sqrt(0.25 - xv**2)
        truth = np.array([0.5 - r, 0.5 + r, 1.5])
        # every change the coarse map sees is kept: two loop branches, plus the top
        coarse = rf.column_brackets([x, y], codes, 1)
        expected = truth[
            [
                np.any(
                    (coarse.lo[coarse.column == i, 1] < t) & (coarse.hi[coarse.column == i, 1] > t)
                )
                for t in truth
            ]
        ]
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
    y = np.linspace(1.8, -0.2, 11)  # descending, as fig9's beta0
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
    u = ray_directions(13, np.pi / 2, 3 * np.pi / 2)  # beta0 <= 0 (state L side)
    speeds = np.array([1.0, 2.0, 4.0])
    tol = 1e-4
    res = minimal_fatal_perturbation(classify, speeds, u, s_max=3.0, n_coarse=7, tol=tol, refs=refs)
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
    from suitcase_jax.basins.design import ABOVE, BELOW, BRACKETED, basin_fraction, critical_speed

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
    truth = vstar(*designs.T)  # 2.2, 1.0, 3.0 (> 2.9), -0.6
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


# --------------------------------------------------------------------------- the CLI (fake engine)
ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
QUICK = ROOT / "sweeps" / "quick.toml"


def island_rule(v, beta0):
    """Stable above beta0 = -0.12 and on an island around (v, beta0) = (1.5, -0.25)."""
    island = ((v - 1.5) / 0.6) ** 2 + ((beta0 + 0.25) / 0.07) ** 2 < 1
    return np.where((beta0 > -0.12) | island, STABLE, OVERTURNED)


def island_truth(v):
    """The crossings of column v, ascending in beta0."""
    out = [-0.12]
    q = 1 - ((v - 1.5) / 0.6) ** 2
    if q > 0:
        out = [-0.25 - 0.07 * np.sqrt(q), -0.25 + 0.07 * np.sqrt(q)] + out
    return np.array(out)


@pytest.fixture
def fake_engine(monkeypatch):
    """The boundary command on a synthetic engine over (v, beta0); counts calls, and raises
    KeyboardInterrupt at call number `state["interrupt_at"]` (if set)."""
    from suitcase_jax.basins import boundary as bd
    from suitcase_jax.sweep import config as sweep_config

    state = {"calls": 0, "interrupt_at": None, "rows": 0}

    def make(cfg, devices=None):
        assert cfg.axis_names == ("v", "beta0")

        def classify(points):
            state["calls"] += 1
            if state["calls"] == state["interrupt_at"]:
                raise KeyboardInterrupt
            state["rows"] += len(points)
            return island_rule(points[:, 0], points[:, 1])

        return classify

    monkeypatch.setattr(bd, "make_classifier", make)
    monkeypatch.setattr(sweep_config, "check_starts", lambda *a: None)
    return state


def _cli(*args):
    from suitcase_jax.cli import main

    return main([str(a) for a in args])


def test_cli_boundary_refines_every_branch_and_resumes(fake_engine, tmp_path, capsys):
    import h5netcdf

    from suitcase_jax.basins.boundary import open_boundary

    tol = 1e-4
    full = tmp_path / "full.nc"
    assert _cli("boundary", QUICK, "--method", "bisect", "--tol", tol, "--out", full, "-q") == 0
    assert (tmp_path / "full.png").stat().st_size > 5000  # the plot over the coarse map
    ds = open_boundary(full)
    v, loc = ds["column_v"].values, ds["location"].values
    n_island = 0
    for vv in np.unique(v):
        mine = v == vv
        truth = island_truth(vv)
        assert mine.sum() <= truth.size
        if mine.sum() == 3:
            n_island += 1
        seen = truth[-mine.sum() :] if mine.sum() < truth.size else truth
        assert np.all(np.abs(loc[mine] - seen) <= tol / 2 + 1e-12)
        assert ds["branch"].values[mine].tolist() == list(range(mine.sum()))
    assert n_island >= 2  # the island's two branches
    assert np.all(ds["upper"].values - ds["lower"].values <= tol * (1 + 1e-9))
    top = ds["branch"].values == (ds["branch"].values.max())
    assert np.all(ds["outcome_above"].values[top] == STABLE)
    assert np.all(ds["kind"].values[top] == -1)
    assert ds.attrs["along"] == "beta0" and float(ds.attrs["tol"]) == tol
    assert "jax_version" in ds.attrs and "suitcase_jax_version" in ds.attrs
    assert ds.attrs["rounds_done"] == ds.attrs["n_rounds"] == ds.sizes["round"]
    assert ds.attrs["n_trajectories_coarse"] == 144
    # loop columns: those whose coarse column holds the island (three crossings)
    n3 = sum(int((v == vv).sum()) == 3 for vv in np.unique(v))
    assert ds.attrs["columns_with_loops"] == n3 == n_island
    ds.close()
    n_full = fake_engine["rows"]

    # interrupted in round 2 (call 1 is the coarse map): the partial file keeps round 1
    fake_engine.update(calls=0, interrupt_at=3, rows=0)
    out = tmp_path / "b.nc"
    assert (
        _cli("boundary", QUICK, "--method", "bisect", "--tol", tol, "--out", out, "-q", "--no-plot")
        == 130
    )
    assert "--resume" in capsys.readouterr().err
    part = tmp_path / "b.nc.partial"
    assert part.exists() and not out.exists()
    with h5netcdf.File(part, "r") as f:
        assert int(f.attrs["rounds_done"]) == 1
    assert (
        _cli("boundary", QUICK, "--method", "bisect", "--tol", tol, "--out", out, "-q") == 2
    )  # needs --resume
    fake_engine.update(interrupt_at=None, rows=0)
    assert (
        _cli(
            "boundary",
            QUICK,
            "--method",
            "bisect",
            "--tol",
            tol,
            "--out",
            out,
            "--resume",
            "-q",
            "--no-plot",
        )
        == 0
    )
    assert not part.exists()
    a, b = open_boundary(full), open_boundary(out)
    assert np.array_equal(a["location"].values, b["location"].values)
    # the resumed run computed neither the coarse map nor round 1 again
    assert fake_engine["rows"] == n_full - 144 - int(a["round_point"][0].notnull().sum())
    a.close(), b.close()


def test_cli_boundary_refuses_bad_input_and_writes_nothing(fake_engine, tmp_path, capsys):
    out = tmp_path / "x.nc"
    cases = [
        (["--tol", "0"], "--tol 0 must be a positive"),
        (["--tol", "nan"], "--tol nan"),
        (["--along", "psi9"], "'psi9' is not an axis"),
        (["--set", "axes.beta0.num=1"], "has 1 value"),
        (["--plot", tmp_path / "p.xyz"], "unknown image type"),
        (["--coarse", tmp_path / "missing.h5"], "does not exist"),
        (["--resume", "--force"], "exclude each other"),
    ]
    for extra, msg in cases:
        assert _cli("boundary", QUICK, "--out", out, "-q", *extra) == 2, extra
        err = capsys.readouterr().err
        assert err.startswith("error: ") and msg in err, (extra, err)
    assert list(tmp_path.iterdir()) == []
    assert fake_engine["calls"] == 0


# --------------------------------------------------------------------------- the real engine
def test_refinement_on_the_engine_agrees_with_a_fine_grid():
    """Small: 2 speeds x 5 coarse tilts, t_end 4 s, 8-lane batches (the suite's shape); each
    refined crossing lies between neighbouring cells of the fine grid (step 0.01 rad) whose
    stability differs."""
    from suitcase_jax.basins.engine import EngineClassifier
    from suitcase_jax.sweep.config import load_config

    cfg = load_config(
        QUICK,
        {
            "axes.v.values": [1.2, 1.6],
            "axes.beta0.start": -0.05,
            "axes.beta0.stop": -0.35,
            "axes.beta0.num": 5,
            "integration.t_end": 4.0,
            "integration.batch_size": 8,
        },
    )
    clf = EngineClassifier(cfg, cfg.axis_names)
    axes = [a.values for a in cfg.axes]
    X, Y = np.meshgrid(*axes, indexing="ij")
    codes = clf(np.stack([X.ravel(), Y.ravel()], 1)).reshape(cfg.shape)
    tol = 0.01
    rb = rf.refine_map(clf, axes, codes, along=1, tol=tol)
    assert rb.n >= 1, codes  # the map has a boundary
    fine = np.linspace(-0.35, -0.05, 31)
    for v in np.unique(rb.coords[:, 0]):
        fc = rf.is_stable(clf(np.stack([np.full(fine.size, v), fine], 1)))
        for lo, hi in zip(rb.lo[rb.coords[:, 0] == v], rb.hi[rb.coords[:, 0] == v]):
            a = np.searchsorted(fine, lo + 1e-12) - 1  # last fine cell <= lo
            b = np.searchsorted(fine, hi - 1e-12)  # first fine cell >= hi
            assert 0 <= a < b < fine.size and b - a <= 2
            assert fc[a] != fc[b], (v, lo, hi, fine[a], fine[b], fc.astype(int).tolist())
    assert clf.n_trajectories == 10 + rb.evaluations + 31 * np.unique(rb.coords[:, 0]).size


def test_cli_boundary_with_no_crossing_writes_an_empty_file(fake_engine, tmp_path, capsys):
    from suitcase_jax.basins.boundary import open_boundary

    out = tmp_path / "none.nc"
    assert (
        _cli(
            "boundary",
            QUICK,
            "--method",
            "bisect",
            "--out",
            out,
            "-q",
            "--set",
            "axes.beta0.start=-0.02",
            "--set",
            "axes.beta0.stop=-0.1",
        )
        == 0
    )  # all stable
    assert "0 crossings" in capsys.readouterr().out
    ds = open_boundary(out)
    assert ds.sizes["crossing"] == 0 and ds.attrs["rounds_done"] == 0
    assert (ds["coarse_outcome"].values == STABLE).all()
    ds.close()


def test_mfp_in_three_dimensions_with_psi0():
    from suitcase_jax.basins.perturbation import minimal_fatal_perturbation

    # stable inside |(beta0, omega0, psi0)| < 0.3 in physical units: with refs (0.1, 1, 0.1)
    # the scaled radius along u is 0.3 / |u * refs|
    def classify(rows):
        return np.where(np.linalg.norm(rows[:, 1:], axis=1) < 0.3, STABLE, OVERTURNED)

    u = np.array([[-1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [-1.0, -1.0, 1.0]])
    res = minimal_fatal_perturbation(
        classify, [1.0], u, s_max=5.0, n_coarse=5, tol=1e-3, names=("beta0", "omega0", "psi0")
    )
    un = u / np.linalg.norm(u, axis=1)[:, None]
    truth = 0.3 / np.linalg.norm(un * [0.1, 1.0, 0.1], axis=1)
    hit = truth < 5.0
    assert np.all(np.abs(res.radius[0, hit] - truth[hit]) <= 5e-4 + 1e-12)
    assert np.isnan(res.radius[0, ~hit]).all() and res.ray[0] == 1
    assert np.isclose(np.linalg.norm(res.point[0]), 0.3, atol=1e-3)
    with pytest.raises(UserError, match="reference scales"):
        minimal_fatal_perturbation(
            classify, [1.0], u, 5.0, names=("beta0", "omega0", "psi0"), refs=[0.1, 0.0, 0.1]
        )


def test_brackets_of_a_3d_map_along_the_middle_axis():
    a, y, c = np.array([1.0, 2.0]), np.linspace(0.0, 1.0, 6), np.array([10.0, 20.0, 30.0])
    A, Y, C = np.meshgrid(a, y, c, indexing="ij")
    edge = 0.1 * A + 0.01 * C  # one crossing per column

    def rule(pts):
        return np.where(pts[:, 1] < 0.1 * pts[:, 0] + 0.01 * pts[:, 2], STABLE, OVERTURNED)

    codes = rule(np.stack([A.ravel(), Y.ravel(), C.ravel()], 1)).reshape(A.shape)
    rb = rf.refine_map(rule, [a, y, c], codes, along=1, tol=1e-6)
    assert rb.n == 6 and np.all(rb.branch == 0)
    assert np.allclose(rb.location, 0.1 * rb.coords[:, 0] + 0.01 * rb.coords[:, 2], atol=1e-6)
    assert np.allclose(np.sort(rb.location), np.sort(edge[:, 0, :].ravel()), atol=1e-6)
