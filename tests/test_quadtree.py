"""Adaptive two-dimensional boundary refinement (suitcase_jax.basins.quadtree, the boundary
command's default method), on synthetic classifiers whose fine map is known exactly.

The checks: the painted fine map equals the truth everywhere (so every crossing and every loop
column is found) on a map with a thin filament and a stable island that the coarse grid
straddles -- which bisection from the coarse brackets misses; the crossings agree with those
of the dense truth; the cost is a small share of the fine lattice and one call per sweep; the
layers of a 3-D map are refined as separate maps; the CLI writes, plots and resumes.
"""

from __future__ import annotations

import numpy as np
import pytest

from suitcase_jax.basins import quadtree as qt
from suitcase_jax.basins import refine as rf
from suitcase_jax.errors import UserError
from suitcase_jax.outcomes import JACKKNIFED, OVERTURNED, STABLE


def filament_rule(x, y):
    """Non-stable above y = 0.6 + 0.1 sin 6x; a thin non-stable filament (0.004 thick) at
    y = 0.52 for 0.3 < x < 0.5, hanging from the main region by a stem at 0.48 < x < 0.5; a
    stable island (radius 0.05) inside the non-stable region, jackknifed above y = 0.95."""
    main = y > 0.6 + 0.1 * np.sin(6 * x)
    fil = (np.abs(y - 0.52) < 0.002) & (x > 0.3) & (x < 0.5)
    stem = (x > 0.48) & (x < 0.5) & (y > 0.52)
    island = (x - 0.8) ** 2 + (y - 0.81) ** 2 < 0.05**2
    out = np.where((main | fil | stem) & ~island, OVERTURNED, STABLE)
    return np.where((out != STABLE) & (y > 0.95), JACKKNIFED, out)


X0, Y0 = np.linspace(0, 1, 17), np.linspace(0, 1, 11)


def run(rule, x=X0, y=Y0, tol=1e-3, **kw):
    calls = []
    ly = qt.levels_for(y, tol)
    lx = ly if kw.get("tol_x") is None else qt.levels_for(x, kw["tol_x"])

    def evaluate(layer, i, j):
        calls.append(i.size)
        return rule(qt.fine_coords(x, lx, i), qt.fine_coords(y, ly, j))

    X, Y = np.meshgrid(x, y, indexing="ij")
    res = qt.refine_quadtree(evaluate, x, y, rule(X, Y), tol, **kw)
    return res, calls


def truth_of(res, rule):
    fx = qt.fine_coords(res.x_coarse, res.levels_x, np.arange(res.nx))
    fy = qt.fine_coords(res.y_coarse, res.levels_y, np.arange(res.ny))
    FX, FY = np.meshgrid(fx, fy, indexing="ij")
    return rule(FX, FY)


@pytest.mark.parametrize("pad", [0, 1])
def test_quadtree_finds_the_filament_and_the_island_exactly(pad):
    res, calls = run(filament_rule, pad=pad)
    truth = truth_of(res, filament_rule)
    st = truth == STABLE
    assert np.array_equal(res.painted(0), st.astype(np.int8))  # every fine point
    # the loop columns: the filament's (stable, filament, stable, main) and the island's
    dense_loops = np.nonzero(qt.loop_columns_dense(st))[0]
    assert dense_loops.size > 500
    assert np.array_equal(np.sort(res.loop_i), dense_loops)
    assert res.columns_with_loops == dense_loops.size
    # every crossing of the dense truth, with its outcomes on both sides
    ci, cj = np.nonzero(st[:, 1:] != st[:, :-1])
    got = sorted(zip(res.c_i.tolist(), res.c_j.tolist()))
    assert got == sorted(zip(ci.tolist(), cj.tolist()))
    assert np.all(res.outcome_below == truth[res.c_i, res.c_j])
    assert np.all(res.hi - res.lo <= 1e-3 + 1e-12) and np.all(res.lo < res.hi)
    # branches: 0, 1, ... in each column by ascending y
    for c in np.unique(res.c_i)[::97]:
        m = res.c_i == c
        assert res.branch[m].tolist() == list(range(m.sum()))
        assert np.all(np.diff(res.location[m]) > 0)
    # the cost: one call per sweep with new points, no point computed twice, a few % of the
    # fine lattice
    assert len(calls) == res.calls <= sum(s.sweeps for s in res.stats)
    assert sum(calls) + X0.size * Y0.size == res.n_samples
    keys = (res.layer * res.nx + res.i) * res.ny + res.j
    assert np.unique(keys).size == keys.size
    assert res.n_samples < 0.03 * res.nx * res.ny


def test_bisection_misses_what_the_quadtree_finds():
    """The filament lies between coarse points and the island holds one coarse point: bisecting
    the coarse columns' changes finds one loop column (x = 0.8125, through the island's coarse
    point), the quadtree every one of the hundreds of fine loop columns."""
    X, Y = np.meshgrid(X0, Y0, indexing="ij")
    codes = filament_rule(X, Y)
    rb = rf.refine_map(lambda p: filament_rule(p[:, 0], p[:, 1]), [X0, Y0], codes, 1, 1e-3)
    loops = qt.loop_columns(rb.column, np.searchsorted(Y0, rb.lo), rb.outcome_below)
    assert X0[loops].tolist() == [0.8125]
    res, _ = run(filament_rule)
    assert res.columns_with_loops > 500


def test_anisotropic_tolerances_and_uneven_coarse_axes():
    x = np.array([0.0, 0.1, 0.35, 0.5, 0.62, 1.0])  # uneven
    res, _ = run(filament_rule, x=x, tol=5e-4, tol_x=0.01)
    assert res.step_y <= 5e-4 and res.step_x <= 0.01
    assert res.levels_y == qt.levels_for(Y0, 5e-4) > res.levels_x == qt.levels_for(x, 0.01)
    truth = truth_of(res, filament_rule) == STABLE
    assert np.array_equal(res.painted(0), truth.astype(np.int8))
    # fine coordinates run through the coarse values
    assert np.allclose(qt.fine_coords(x, res.levels_x, np.arange(x.size) << res.levels_x), x)


def test_layers_are_refined_like_separate_maps_in_shared_calls():
    shifts = np.array([0.0, 0.05, 0.1])

    def rule3(layer, x, y):
        return filament_rule(x, y - shifts[layer])

    X, Y = np.meshgrid(X0, Y0, indexing="ij")
    codes = np.stack([rule3(k, X, Y) for k in range(3)])
    ly = qt.levels_for(Y0, 2e-3)
    calls = []

    def ev(layer, i, j):
        calls.append(len(i))
        return rule3(layer, qt.fine_coords(X0, ly, i), qt.fine_coords(Y0, ly, j))

    res = qt.refine_quadtree(ev, X0, Y0, codes, 2e-3)
    single = []
    for k in range(3):
        one, c1 = run(lambda x, y, k=k: rule3(k, x, y), tol=2e-3)
        single.append(len(c1))
        m = res.c_layer == k
        assert np.array_equal(res.c_i[m], one.c_i) and np.array_equal(res.lo[m], one.lo)
        assert (res.loop_layer == k).sum() == one.columns_with_loops > 0
        assert np.array_equal(res.painted(k), one.painted(0))
    assert len(calls) == res.calls and max(single) <= res.calls <= sum(single)


def test_loop_columns_from_crossings_match_the_dense_rule():
    rng = np.random.default_rng(5)
    st = rng.random((400, 12)) < 0.5
    st[::3] = np.sort(st[::3], axis=1)[:, ::-1]  # some plain columns too
    dense = qt.loop_columns_dense(st)
    col, pos = np.nonzero(st[:, 1:] != st[:, :-1])
    start = np.where(st[col, pos], STABLE, OVERTURNED)
    assert np.array_equal(np.isin(np.arange(400), qt.loop_columns(col, pos, start)), dense)
    assert qt.loop_columns_dense(
        np.array([[1, 1, 0, 0], [0, 1, 1, 0], [1, 0, 1, 0]], bool)
    ).tolist() == [False, True, True]


def test_quadtree_refuses_bad_input():
    X, Y = np.meshgrid(X0, Y0, indexing="ij")
    codes = filament_rule(X, Y)
    ev = lambda layer, i, j: np.zeros(i.size, int)  # noqa: E731
    for kw, msg in (
        ({"tol_y": 0}, "tol"),
        ({"tol_y": 1e-3, "pad": -1}, "pad"),
        ({"tol_y": 1e-3, "pad": 1.5}, "pad"),
        ({"tol_y": 1e-3, "tol_x": -1}, "tol"),
    ):
        with pytest.raises(UserError, match=msg):
            qt.refine_quadtree(ev, X0, Y0, codes, **kw)
    with pytest.raises(UserError, match="does not match"):
        qt.refine_quadtree(ev, X0, Y0[:-1], codes, 1e-3)
    with pytest.raises(UserError, match="at least 2"):
        qt.refine_quadtree(ev, X0[:1], Y0, codes[:1], 1e-3)


# --------------------------------------------------------------------------- the CLI
ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
QUICK = ROOT / "sweeps" / "quick.toml"


def island_rule(v, beta0):
    """Stable above beta0 = -0.12 and on an island around (v, beta0) = (1.5, -0.25); a thin
    non-stable filament (0.003 rad) at beta0 = -0.07 for 1.0 < v < 1.32, joined to the main
    region by a stem at 1.30 < v < 1.32: quick.toml's coarse grid (v 1.036, 1.282, 1.527;
    beta0 -0.0545, -0.0891) misses both."""
    island = ((v - 1.5) / 0.6) ** 2 + ((beta0 + 0.25) / 0.07) ** 2 < 1
    fil = (np.abs(beta0 + 0.07) < 0.0015) & (v > 1.0) & (v < 1.32)
    stem = (v > 1.30) & (v < 1.32) & (beta0 < -0.07)
    stable = ((beta0 > -0.12) | island) & ~fil & ~(stem & (beta0 > -0.12))
    return np.where(stable, STABLE, OVERTURNED)


@pytest.fixture
def fake_engine(monkeypatch):
    from suitcase_jax.basins import boundary as bd
    from suitcase_jax.sweep import config as sweep_config

    state = {"calls": 0, "interrupt_at": None, "rows": 0, "points": []}

    def make(cfg, devices=None):
        def classify(points):
            state["calls"] += 1
            if state["calls"] == state["interrupt_at"]:
                raise KeyboardInterrupt
            state["rows"] += len(points)
            state["points"].append(points.copy())
            return island_rule(points[:, 0], points[:, 1])

        return classify

    monkeypatch.setattr(bd, "make_classifier", make)
    monkeypatch.setattr(sweep_config, "check_starts", lambda *a: None)
    return state


def _cli(*args):
    from suitcase_jax.cli import main

    return main([str(a) for a in args])


def test_cli_quadtree_finds_the_filament_writes_every_crossing_and_resumes(
    fake_engine, tmp_path, capsys
):
    import h5netcdf

    from suitcase_jax.basins.boundary import open_boundary

    full = tmp_path / "full.nc"
    assert _cli("boundary", QUICK, "--tol", "5e-4", "--out", full, "-q") == 0
    out = capsys.readouterr().out
    assert "columns_with_loops" in out
    assert (tmp_path / "full.png").stat().st_size > 5000
    ds = open_boundary(full)
    assert ds.attrs["method"] == "quadtree" and ds.attrs["file_format"].startswith(
        "suitcase_jax.boundary_quadtree/"
    )
    assert "jax_version" in ds.attrs and "config" in ds.attrs
    v, lo, hi = ds["column_v"].values, ds["lower"].values, ds["upper"].values
    # every crossing brackets a change of the rule, one fine step wide
    assert np.all(hi - lo <= 5e-4 * (1 + 1e-9))
    assert np.all(island_rule(v, lo) == ds["outcome_below"].values)
    assert np.all(island_rule(v, hi) == ds["outcome_above"].values)
    # the filament's columns are loop columns: stable, filament, stable, main region
    loop_v = ds["loop_v"].values
    fil = (loop_v > 1.0) & (loop_v < 1.30)
    assert fil.sum() > 0.9 * 0.30 / float(ds.attrs["fine_step_across"])
    assert ds.attrs["columns_with_loops"] == loop_v.size
    # the samples: every trajectory computed, the coarse map first, each once
    assert (
        ds.sizes["sample"]
        == fake_engine["rows"]
        == ds.attrs["n_trajectories_coarse"] + ds.attrs["n_trajectories_refine"]
    )
    assert np.all(ds["sample_call"].values[:144] == 0)
    assert np.all(
        island_rule(ds["sample_v"].values, ds["sample_beta0"].values) == ds["sample_outcome"].values
    )
    n_full, samples_full = fake_engine["rows"], ds["sample_beta0"].values.copy()
    ds.close()

    # interrupted at the 4th call (the 3rd of the refinement): the partial file keeps 2 calls
    fake_engine.update(calls=0, interrupt_at=4, rows=0, points=[])
    out = tmp_path / "b.nc"
    assert _cli("boundary", QUICK, "--tol", "5e-4", "--out", out, "-q", "--no-plot") == 130
    assert "--resume" in capsys.readouterr().err
    part = tmp_path / "b.nc.partial"
    with h5netcdf.File(part, "r") as f:
        assert int(f.attrs["calls_done"]) == 2
        n_kept = int(f.dimensions["sample"].size)
    assert _cli("boundary", QUICK, "--tol", "5e-4", "--out", out, "-q") == 2  # needs --resume
    assert _cli("boundary", QUICK, "--tol", "1e-3", "--out", out, "-q", "--resume") == 2
    assert "tol" in capsys.readouterr().err
    fake_engine.update(calls=0, interrupt_at=None, rows=0)
    assert (
        _cli("boundary", QUICK, "--tol", "5e-4", "--out", out, "--resume", "-q", "--no-plot") == 0
    )
    assert not part.exists()
    a, b = open_boundary(full), open_boundary(out)
    assert np.array_equal(a["location"].values, b["location"].values)
    assert np.array_equal(b["sample_beta0"].values, samples_full)
    assert fake_engine["rows"] == n_full - n_kept  # nothing computed twice
    a.close(), b.close()


def test_cli_bisect_mode_counts_loop_columns_and_quadtree_refuses_bad_input(
    fake_engine, tmp_path, capsys
):
    from suitcase_jax.basins.boundary import open_boundary

    out = tmp_path / "b.nc"
    assert (
        _cli(
            "boundary",
            QUICK,
            "--method",
            "bisect",
            "--tol",
            "1e-3",
            "--out",
            out,
            "-q",
            "--no-plot",
        )
        == 0
    )
    ds = open_boundary(out)
    # bisection sees the island (coarse cells hit it) but not the filament
    assert not np.any(np.abs(ds["location"].values + 0.07) < 0.01)
    n_loops = int(ds.attrs["columns_with_loops"])
    island_cols = {
        round(x, 6) for x, b in zip(ds["column_v"].values, ds["branch"].values) if b == 2
    }
    assert n_loops == len(island_cols) > 0
    ds.close()
    capsys.readouterr()
    cases = [
        (["--pad", "-1"], "--pad"),
        (["--across", "beta0"], "other than --along"),
        (["--across", "zeta"], "'zeta' is not an axis"),
        (["--tol-across", "0"], "--tol-across"),
        (["--method", "bisect", "--across", "v"], "belong to --method quadtree"),
    ]
    for extra, msg in cases:
        assert _cli("boundary", QUICK, "--out", tmp_path / "x.nc", "-q", *extra) == 2, extra
        err = capsys.readouterr().err
        assert err.startswith("error: ") and msg in err, (extra, err)
    assert not (tmp_path / "x.nc").exists()


def test_cli_quadtree_with_no_crossing_writes_an_empty_file(fake_engine, tmp_path, capsys):
    from suitcase_jax.basins.boundary import open_boundary

    out = tmp_path / "none.nc"
    assert (
        _cli(
            "boundary",
            QUICK,
            "--out",
            out,
            "-q",
            "--set",
            "axes.beta0.start=-0.02",
            "--set",
            "axes.beta0.stop=-0.06",
        )
        == 0
    )  # all stable
    assert "0 crossings" in capsys.readouterr().out
    ds = open_boundary(out)
    assert ds.sizes["crossing"] == 0 and ds.attrs["columns_with_loops"] == 0
    assert ds.sizes["sample"] == 144 and ds.attrs["calls_done"] == 0
    ds.close()
