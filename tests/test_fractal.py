"""Fractal measures of basin maps (suitcase_jax.basins.fractal): cases with known answers.

* checkerboards: the class proportions of every box are known, so S_b is known exactly;
* a straight boundary: alpha = 1 (a smooth curve), S_bb < ln 2;
* a Cantor-set boundary (random classes on the removed intervals): alpha = 1 - ln 2 / ln 3;
* the graph of a Weierstrass function of Hölder exponent H (box dimension 2 - H): pairs across
  the graph give alpha = H;
* the pair counts against a direct double loop; the CLI on a synthetic results file.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from suitcase_jax.basins import fractal as fr
from suitcase_jax.errors import UserError
from suitcase_jax.outcomes import JACKKNIFED, OUTCOMES, OVERTURNED, STABLE, UNDECIDED

LN2 = math.log(2)


def _grid(n, m=None):
    return np.meshgrid(np.arange(n), np.arange(m or n), indexing="ij")


# --------------------------------------------------------------------------- basin entropy
def test_checkerboard_at_the_box_size_has_basin_entropy_ln2():
    X, Y = _grid(60)
    cb = ((X + Y) % 2).astype(np.int8)
    for box in (2, 4, 6):  # every box: half and half
        be = fr.basin_entropy(cb, box, n_boot=200)
        assert be.S_b == pytest.approx(LN2, abs=1e-15) and be.S_bb == pytest.approx(LN2)
        assert be.n_boundary == be.n_boxes == (60 // box) ** 2
        assert not be.fractal  # S_bb > ln 2 is strict
    for box in (3, 5):  # odd boxes: (n^2 + 1)/2 and (n^2 - 1)/2 cells
        a = (box * box + 1) / 2 / box**2
        s = -(a * math.log(a) + (1 - a) * math.log(1 - a))
        be = fr.basin_entropy(cb, box, n_boot=200)
        assert be.S_b == pytest.approx(s, abs=1e-12)
    # a checkerboard of squares of the box size, aligned: every box is pure
    tiles = ((X // 4 + Y // 4) % 2).astype(np.int8)
    be = fr.basin_entropy(tiles, 4, n_boot=200)
    assert be.S_b == 0 and be.n_boundary == 0 and math.isnan(be.S_bb)
    # three classes in equal thirds of every 3 x 3 box: S = ln 3 > ln 2
    three = (X % 3).astype(np.int8)
    be = fr.basin_entropy(three, 3, n_boot=200)
    assert be.S_b == pytest.approx(math.log(3)) and be.fractal


def test_left_out_cells_do_not_count_and_boxes_beyond_the_map_are_dropped():
    X, Y = _grid(40, 42)  # 42 = 8 boxes of 5 + 2 cells left over
    lab = (Y < 20).astype(np.int8)
    be = fr.basin_entropy(lab, 5, n_boot=200)
    assert be.n_boxes == 8 * 8 and be.n_boundary == 0  # the boundary lies on box edges
    masked = lab.copy()
    masked[:, 20:] = -1  # the other class left out: no boundary
    assert fr.basin_entropy(masked, 5, n_boot=200).S_b == 0
    masked[X < 10] = -1  # whole boxes left out are not counted
    assert fr.basin_entropy(masked, 5, n_boot=200).n_boxes == 6 * 4


def test_straight_boundary_alpha_one_and_S_bb_below_ln2():
    X, Y = _grid(512)
    lab = (Y < 0.37 * X + 90.3).astype(np.int8)
    u = fr.uncertainty_exponent(lab, [1, 2, 3, 4, 6, 8, 12, 16], n_boot=500)
    assert abs(u.alpha - 1) < 0.03, u
    assert u.ci_bootstrap[0] < 1 < u.ci_bootstrap[1] and not u.fractal
    assert u.ci_regression[0] < u.alpha < u.ci_regression[1]
    # f(eps) of a straight line: the pairs across it grow linearly with eps
    assert np.allclose(u.f / u.eps, u.f[0], rtol=0.05)
    be = fr.basin_entropy(lab, 5, n_boot=500)
    assert be.S_bb < LN2 and not be.fractal
    assert be.S_bb_ci[0] <= be.S_bb <= be.S_bb_ci[1]
    assert be.S_b == pytest.approx(be.S_bb * be.n_boundary / be.n_boxes)


def cantor_labels(stages: int, seed: int) -> np.ndarray:
    """3**stages cells: a cell is in the interval removed at the first stage at which its
    ternary digit is 1; each removed interval (and each cell left at the end) gets a random
    class.  The class changes accumulate on the middle-thirds Cantor set (dimension
    ln 2 / ln 3), so f(eps) ~ eps^(1 - ln 2 / ln 3)."""
    n = 3**stages
    x = np.arange(n)
    stage = np.full(n, stages + 1)
    for s in range(1, stages + 1):
        digit = (x // 3 ** (stages - s)) % 3
        stage[(stage == stages + 1) & (digit == 1)] = s
    interval = x // 3 ** (stages - np.minimum(stage, stages))
    _, which = np.unique(stage * 3 * n + interval, return_inverse=True)
    cls = np.random.default_rng(seed).integers(0, 2, which.max() + 1)[which]
    return np.tile(cls[:, None], (1, 2)).astype(np.int8)


def test_cantor_boundary_gives_alpha_one_minus_its_dimension():
    truth = 1 - math.log(2) / math.log(3)  # d - D along the line: 0.369
    lab = cantor_labels(10, seed=0)
    u = fr.uncertainty_exponent(lab, [3**k for k in range(8)], axes=0, n_boot=1000)
    assert abs(u.alpha - truth) < 0.03, (u.alpha, truth)
    assert u.ci_bootstrap[0] < truth < u.ci_bootstrap[1] and u.fractal


@pytest.mark.parametrize("H", [0.3, 0.7])
def test_weierstrass_graph_gives_alpha_its_hoelder_exponent(H):
    """Class 1 below y = W(x), W(x) = sum_k 2^(-k H) cos(2^k 2 pi x + k): its graph has box
    dimension D = 2 - H, and pairs across it along x give alpha = d - D = H."""
    n = 2048
    x = np.arange(n) / n
    w = sum(2.0 ** (-k * H) * np.cos(2 * np.pi * 2**k * x + k) for k in range(12))
    w = 0.1 + 0.8 * (w - w.min()) / (w.max() - w.min())
    lab = (np.arange(n)[None, :] / n < w[:, None]).astype(np.int8)
    u = fr.uncertainty_exponent(lab, fr.default_eps(lab.shape, 10, 64), axes=0, n_boot=500)
    assert abs(u.alpha - H) < 0.04, (u.alpha, H)
    assert u.ci_bootstrap[0] < H < u.ci_bootstrap[1]
    # along y every column crosses the graph once: a smooth direction, alpha = 1
    uy = fr.uncertainty_exponent(lab, [1, 2, 4, 8, 16], axes=1, n_boot=200)
    assert abs(uy.alpha - 1) < 0.03


def test_pair_counts_match_a_direct_count():
    rng = np.random.default_rng(3)
    lab = rng.integers(-1, 3, size=(13, 9)).astype(np.int8)
    eps = [1, 2, 5]
    d, t = fr.pair_counts(lab, eps, block=4)
    assert d.shape == t.shape == (4 * 3, 3)
    for k, e in enumerate(eps):
        dd = tt = 0
        for i in range(13):
            for j in range(9):
                for a, b in ((i + e, j), (i, j + e)):
                    if a < 13 and b < 9 and lab[i, j] >= 0 and lab[a, b] >= 0:
                        tt += 1
                        dd += lab[i, j] != lab[a, b]
        assert (d[:, k].sum(), t[:, k].sum()) == (dd, tt)
    d0, t0 = fr.pair_counts(lab, eps, axes=0)
    assert d0.shape == (1, 3) and t0[0, 0] == int(((lab[1:] >= 0) & (lab[:-1] >= 0)).sum())


def test_classes_and_bad_input():
    c = fr.parse_classes("stable,unstable")
    assert c.names == ("stable", "unstable") and c.codes[0] == (STABLE,)
    assert set(c.codes[1]) == set(range(len(OUTCOMES))) - {STABLE}
    c = fr.parse_classes("jackknifed,overturned+undecided")
    assert c.codes == ((JACKKNIFED,), (OVERTURNED, UNDECIDED))
    lab = fr.labels_from_codes(np.array([STABLE, JACKKNIFED, UNDECIDED, -127]), c)
    assert lab.tolist() == [-1, 0, 1, -1]
    assert fr.parse_classes("all", present=[0, 2, 1]).names == (
        "stable",
        "overturned",
        "jackknifed",
    )
    for bad, msg in (
        ("stable", "two classes"),
        ("stable,flying", "unknown outcome"),
        ("stable,unstable,overturned", "in two classes"),
        ("stable,", "comma"),
    ):
        with pytest.raises(UserError, match=msg):
            fr.parse_classes(bad)
    X, Y = _grid(8)
    with pytest.raises(UserError, match="larger than the map"):
        fr.basin_entropy((X > 3).astype(np.int8), 9)
    with pytest.raises(UserError, match="no boundary"):
        fr.uncertainty_exponent(np.zeros((40, 40), np.int8), [1, 2, 3])
    with pytest.raises(UserError, match="three distances"):
        fr.uncertainty_exponent((X > 3).astype(np.int8), [1, 2])
    with pytest.raises(UserError, match="AXIS=LO:HI"):
        fr.parse_window(["v=1"])


# --------------------------------------------------------------------------- the CLI
@pytest.fixture
def banded_results(tmp_path):
    """A synthetic results file: stable below a straight line in (v, |beta0|), above it
    jackknifed with overturned bands, and one undecided cell."""
    from suitcase_jax.plot.synthetic import synthetic_results

    def rule(v, beta0):
        b = np.abs(beta0)
        out = np.where(b < 0.3 - 0.08 * v, STABLE, JACKKNIFED)
        band = (np.floor((b + 0.1 * v) / 0.02) % 3 == 0) & (out != STABLE)
        out = np.where(band, OVERTURNED, out)
        out[0, -1] = UNDECIDED
        return out

    ds = synthetic_results(
        {"v": np.linspace(0.5, 2.5, 96), "beta0": -np.linspace(0.01, 0.4, 80)}, rule
    )
    ds.attrs["config_sha256"] = "0" * 64
    path = tmp_path / "banded.h5"
    ds.to_netcdf(path, engine="h5netcdf")
    return path, ds


def _cli(*args):
    from suitcase_jax.cli import main

    return main([str(a) for a in args])


def test_cli_entropy_reports_both_measures_and_writes_plot_and_json(
    banded_results, tmp_path, capsys
):
    path, ds = banded_results
    png, js = tmp_path / "f.png", tmp_path / "e.json"
    assert _cli("entropy", path, "--box", "4,8", "--plot", png, "--json", js, "--boot", "300") == 0
    out = capsys.readouterr().out
    assert "boxes of 4 x 4 cells" in out and "boxes of 8 x 8 cells" in out
    assert "alpha =" in out and png.stat().st_size > 10000
    rep = json.loads(js.read_text())
    assert rep["classes"] == ["stable", "unstable"] and rep["shape"] == [96, 80]
    assert rep["source_identity"]["config_sha256"] == "0" * 64
    assert "jax_version" in rep["provenance"]
    # the numbers are those of the module on the same labels
    lab = fr.labels_from_codes(ds["outcome"].values, fr.parse_classes("stable,unstable"))
    be = fr.basin_entropy(lab, 8, n_boot=300)
    assert rep["entropy"][1]["S_b"] == pytest.approx(be.S_b)
    assert rep["entropy"][1]["box_size"]["v"] == pytest.approx(8 * 2.0 / 95)
    # a window and other classes: only jackknifed/overturned cells count
    assert (
        _cli(
            "entropy",
            path,
            "--classes",
            "jackknifed,overturned",
            "--window",
            "v=1.0:2.0",
            "--window",
            "beta0=-0.4:-0.05",
            "--json",
            js,
            "--boot",
            "300",
        )
        == 0
    )
    rep = json.loads(js.read_text())
    v = ds["v"].values
    assert rep["shape"][0] == int(((v >= 1) & (v <= 2)).sum())
    assert rep["cells_left_out"] > 0 and rep["classes"] == ["jackknifed", "overturned"]


def test_cli_entropy_refuses_bad_input(banded_results, tmp_path, capsys):
    path, _ = banded_results
    cases = [
        (["--classes", "stable,flying"], "unknown outcome"),
        (["--window", "q=1:2"], "'q' is not an axis"),
        (["--window", "v=5:6"], "holds 0 value"),
        (["--box", "0"], "--box"),
        (["--box", "500"], "larger than the map"),
        (["--eps", "1,x"], "--eps"),
        (["--along", "psi0"], "--along"),
        (["--confidence", "1.5"], "--confidence"),
        (["--plot", tmp_path / "f.xyz"], "unknown image type"),
    ]
    for extra, msg in cases:
        assert _cli("entropy", path, *extra) == 2, extra
        err = capsys.readouterr().err
        assert err.startswith("error: ") and msg in err, (extra, err)
    assert _cli("entropy", tmp_path / "missing.h5") == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "f.xyz").exists()
