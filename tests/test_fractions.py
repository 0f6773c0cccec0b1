"""Basin fractions with confidence (suitcase_jax.basins.fractions): intervals, sampling rounds,
the results file and the CLI.  Synthetic engines (numpy, no JAX) except one small real run."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from helpers import FIG9_PARAMS

from suitcase_jax.basins import fractions as F
from suitcase_jax.errors import UserError
from suitcase_jax.outcomes import OVERTURNED, STABLE
from suitcase_jax.sweep.config import resolve_config

ROOT = Path(__file__).resolve().parents[1]


def _cfg(axes=None, **extra):
    raw = {
        "sweep": {"name": "t", "mode": "L"},
        "params": {"l": 0.58, "h": 0.553, "b": 0.16, "e": 0.135, "f": 0.06, "m": 7.2},
        "initial": {"omega0": 0.0, "psi0": 0.0},
        "integration": {"t_end": 2.0, "batch_size": 8},
        "axes": axes
        or {"v": {"values": [0.5, 1.0]}, "beta0": {"start": -0.4, "stop": -0.01, "num": 4}},
    }
    if "beta0" not in raw["axes"]:
        raw["initial"]["beta0"] = -0.2  # a placeholder: [sampling] draws it
    raw.update(extra)
    return resolve_config(raw)


def threshold_engine(threshold_of_v=lambda v: -0.2):
    """Stable iff beta0 > threshold(v): with beta0 uniform on [-0.4, 0] the true stable
    fraction is known exactly."""
    calls = []

    def engine(
        params,
        beta0,
        omega0,
        mode="L",
        batch_size=8,
        chunk_steps=256,
        devices=None,
        psi0=None,
        chi0=None,
    ):
        v = np.broadcast_to(np.asarray(params.v), np.shape(beta0))
        thr = np.vectorize(threshold_of_v)(v)
        calls.append(np.size(beta0))
        out = np.where(np.asarray(beta0) > thr, STABLE, OVERTURNED)
        return {
            "outcome": out.astype(np.int8),
            "t_outcome": np.ones(out.size),
            "max_roll": np.abs(beta0),
        }

    engine.calls = calls
    return engine


def _sampling(cfg, **kw):
    base = {"beta0": {"low": -0.4, "high": 0.0}, "seed": 1}
    base.update(kw)
    return F.parse_sampling(base, cfg)


# ----------------------------------------------------------------------- intervals
def test_wilson_matches_known_values():
    lo, hi = F.wilson(5, 10, 0.95)  # textbook: 0.2366 .. 0.7634
    assert lo == pytest.approx(0.23659, abs=1e-4) and hi == pytest.approx(0.76341, abs=1e-4)
    lo, hi = F.wilson(0, 20)
    assert lo == 0 and hi == pytest.approx(0.16113, abs=1e-4)
    lo, hi = F.clopper_pearson(0, 20)  # (1 - 0.025**(1/20))
    assert lo == 0 and hi == pytest.approx(1 - 0.025 ** (1 / 20), rel=1e-9)


@pytest.mark.parametrize("method,at_least", [("wilson", False), ("clopper-pearson", True)])
def test_interval_covers_true_fraction_at_nominal_rate(method, at_least):
    """Through run_fractions with a synthetic Bernoulli engine: over many seeds the interval
    covers the true fraction in ~95% of runs (Wilson: within binomial tolerance of 95%,
    averaged over several true fractions because its coverage oscillates with n p;
    Clopper-Pearson: at least 95%)."""
    cfg = _cfg({"v": {"values": [0.5, 1.0, 1.5, 2.0]}})
    thresholds = {0.5: -0.04, 1.0: -0.12, 1.5: -0.2, 2.0: -0.33}  # p = 0.1, 0.3, 0.5, 0.825
    truth = np.array([-thresholds[v] / 0.4 for v in (0.5, 1.0, 1.5, 2.0)])
    engine = threshold_engine(lambda v: thresholds[float(v)])
    seeds, n = 300, 150
    hits = np.zeros(4)
    for seed in range(seeds):
        s = _sampling(cfg, seed=seed, max_samples=n, round_size=n, halfwidth=1e-4, interval=method)
        res = F.run_fractions(cfg, s, engine=engine)
        assert (res.n == n).all() and not res.converged.any()
        _, lo, hi = res.bounds()
        hits += (lo[:, STABLE] <= truth) & (truth <= hi[:, STABLE])
    cover = hits.sum() / (4 * seeds)
    tol = 3 * math.sqrt(0.95 * 0.05 / (4 * seeds))
    if at_least:
        assert cover >= 0.95 - tol, cover
    else:
        assert abs(cover - 0.95) <= tol + 0.01, cover


def test_sampling_stops_at_requested_halfwidth():
    cfg = _cfg({"v": {"values": [1.0, 2.0]}})
    thresholds = {1.0: -0.2, 2.0: -0.02}  # p = 0.5 and 0.05
    engine = threshold_engine(lambda v: thresholds[float(v)])
    s = _sampling(cfg, halfwidth=0.02, round_size=256, max_samples=50_000)
    res = F.run_fractions(cfg, s, engine=engine)
    assert res.converged.all()
    hw = F.max_halfwidth(res.counts, res.n, s)
    assert (hw <= 0.02).all()
    # one round fewer would not have been enough: the loop stopped at the first round that was
    for i in range(2):
        k = res.n[i] - s.round_size
        sel = res.samples["point"] == i
        out = res.samples["outcome"][sel][:k]
        c = np.bincount(out, minlength=res.counts.shape[1])[None]
        assert F.max_halfwidth(c, np.array([k]), s)[0] > 0.02
    # p = 0.5 needs about z^2/4/h^2 = 2401 samples, p = 0.95 far fewer
    assert 2401 <= res.n[0] < 2401 + 2 * s.round_size
    assert res.n[1] < res.n[0] / 2


def test_samples_do_not_depend_on_round_size():
    cfg = _cfg({"v": {"values": [1.0, 2.0]}})
    engine = threshold_engine()
    a = F.run_fractions(
        cfg, _sampling(cfg, round_size=100, max_samples=300, halfwidth=1e-3), engine=engine
    )
    b = F.run_fractions(
        cfg, _sampling(cfg, round_size=300, max_samples=300, halfwidth=1e-3), engine=engine
    )
    for i in range(2):
        sa = np.sort(a.samples["beta0"][a.samples["point"] == i])
        sb = np.sort(b.samples["beta0"][b.samples["point"] == i])
        np.testing.assert_array_equal(sa, sb)
    assert (a.counts == b.counts).all()
    assert not np.array_equal(
        a.samples["beta0"][a.samples["point"] == 0], a.samples["beta0"][a.samples["point"] == 1]
    )


def test_normal_and_defaults_from_config():
    cfg = _cfg()
    s = F.parse_sampling(
        {"seed": 3, "omega0": {"mean": 0.0, "std": 0.1, "low": -0.2, "high": 0.25}}, cfg
    )
    b, o, p = s.variables
    # beta0 not in [sampling]: uniform over the config's axis; psi0 fixed from [initial]
    assert (b.dist, b.low, b.high) == ("uniform", -0.4, -0.01)
    assert o.dist == "normal" and p.dist == "fixed" and p.value == 0.0
    d = s.draw(np.random.default_rng(0), 20000)
    assert d["omega0"].min() >= -0.2 and d["omega0"].max() <= 0.25
    assert abs(d["omega0"].std() - 0.1) < 0.01 and (d["psi0"] == 0).all()
    assert -0.4 <= d["beta0"].min() and d["beta0"].max() <= -0.01
    assert F.fraction_points(cfg)[1] == [{"v": 0.5}, {"v": 1.0}]


@pytest.mark.parametrize(
    "table,match",
    [
        ({"beta0": {"low": 0.1, "high": -0.1}}, r"sampling.beta0.low = 0.1 must be less"),
        ({"beta0": {"mean": 0.1, "std": 0}}, r"sampling.beta0.std = 0 must be positive"),
        ({"beta0": {"mean": 0.1}}, r"sampling.beta0.std is missing"),
        ({"beta0": {"low": 0.1, "high": 0.2, "width": 1}}, r"unknown key sampling.beta0.width"),
        ({"beta0": {"dist": "cauchy"}}, r"sampling.beta0.dist = 'cauchy'"),
        ({"beta0": "wide"}, r"sampling.beta0 = 'wide' must be a finite number"),
        ({"halfwidth": 0.7}, r"halfwidth = 0.7 must be in \(0, 0.5\)"),
        ({"seed": -1}, r"seed = -1 must be a non-negative integer"),
        ({"interval": "exact"}, r"interval = 'exact' must be one of"),
        ({"round_size": 0}, r"round_size = 0 must be a positive integer"),
        ({"psi0": 0.0, "chi0": 0.0}, r"psi0 and sampling.chi0 are both given"),
        ({"bogus": 1}, r"unknown key sampling.bogus = 1"),
    ],
)
def test_bad_sampling_names_the_value(table, match):
    with pytest.raises(UserError, match=match):
        F.parse_sampling(table, _cfg())


def _write_config(tmp_path, sampling: str = "") -> Path:
    p = tmp_path / "frac.toml"
    p.write_text(f"""
[sweep]
name = "frac"
out = "{tmp_path / "frac.h5"}"
{FIG9_PARAMS}[integration]
t_end = 2.0
batch_size = 8
[axes.v]
values = [1.0, 2.0]
[sampling]
seed = 7
round_size = 64
beta0 = {{ low = -0.4, high = 0.0 }}
{sampling}
""")
    return p


def test_cli_writes_file_with_provenance_and_plot(tmp_path, monkeypatch):
    import suitcase_jax.batch as batch
    from suitcase_jax.cli import main

    monkeypatch.setattr(batch, "run_batch", threshold_engine({1.0: -0.1, 2.0: -0.3}.get))
    cfgp = _write_config(tmp_path)
    out = tmp_path / "f.nc"
    rc = main(
        [
            "fractions",
            str(cfgp),
            "--halfwidth",
            "0.05",
            "--out",
            str(out),
            "-q",
            "--set",
            "sampling.max_samples=2000",
        ]
    )
    assert rc == 0
    assert out.is_file() and out.with_suffix(".png").stat().st_size > 5000
    assert not list(tmp_path.glob("*.partial*"))
    ds = F.open_fractions(out)
    assert ds.attrs["seed"] == "7" and ds.attrs["file_format"] == F.FILE_FORMAT
    assert "jax_version" in ds.attrs and "suitcase_jax_version" in ds.attrs
    cfg = json.loads(ds.attrs["config_json"])
    assert cfg["axes"][0]["name"] == "v" and cfg["params"]["m"] == 7.2
    samp = json.loads(ds.attrs["sampling_json"])
    assert samp["distribution"]["beta0"] == {"dist": "uniform", "low": -0.4, "high": 0.0}
    assert samp["halfwidth"] == 0.05 and samp["max_samples"] == 2000
    st = ds.sel(outcome="stable")
    np.testing.assert_allclose(st["fraction"].values, [0.25, 0.75], atol=0.06)
    assert ((st["upper"] - st["lower"]) / 2 <= 0.05).all()
    assert int(ds["n_samples"].sum()) == ds.sizes["sample"]
    # the same seed gives the same file contents
    rc = main(
        [
            "fractions",
            str(cfgp),
            "--halfwidth",
            "0.05",
            "--out",
            str(out),
            "-q",
            "--force",
            "--set",
            "sampling.max_samples=2000",
        ]
    )
    assert rc == 0
    ds2 = F.open_fractions(out)
    np.testing.assert_array_equal(ds2["count"].values, ds["count"].values)


def test_cli_bad_sampling_exit_2_and_no_file(tmp_path, capsys, monkeypatch):
    import suitcase_jax.batch as batch
    from suitcase_jax.cli import main

    monkeypatch.setattr(batch, "run_batch", threshold_engine())
    cfgp = _write_config(tmp_path, "omega0 = { mean = 0.0, std = -1.0 }")
    out = tmp_path / "f.nc"
    assert main(["fractions", str(cfgp), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "sampling.omega0.std = -1" in err
    assert (
        main(["fractions", str(_write_config(tmp_path)), "--out", str(out), "--halfwidth", "2"])
        == 2
    )
    assert "halfwidth = 2 must be in" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob("*.partial*"))


def test_engine_failure_leaves_no_file(tmp_path, monkeypatch):
    import suitcase_jax.batch as batch
    from suitcase_jax.cli import main
    from suitcase_jax.errors import ParamError

    def broken(*a, **k):
        raise ParamError("invalid start beta0=0.3 (index 0): the free wheel is below ground")

    monkeypatch.setattr(batch, "run_batch", broken)
    out = tmp_path / "f.nc"
    assert main(["fractions", str(_write_config(tmp_path)), "--out", str(out), "-q"]) == 2
    assert not out.exists() and not list(tmp_path.glob("*.partial*"))


def test_real_engine_small(tmp_path):
    """Two speeds, 16 samples each, on the engine's 8-lane shape (compiled by the suite)."""
    from suitcase_jax.batch import run_batch

    cfg = _cfg({"v": {"values": [0.8, 2.5]}})
    s = F.parse_sampling(
        {"seed": 5, "beta0": {"low": -0.3, "high": -0.05}, "round_size": 8, "max_samples": 16}, cfg
    )
    res = F.run_fractions(cfg, s)
    assert (res.n == 16).all() and res.rounds.tolist() == [2, 2]
    # the same samples one by one give the same outcomes (a lane depends on its row only)
    sel = res.samples["point"] == 1
    again = run_batch(cfg_params(cfg, 2.5), res.samples["beta0"][sel], 0.0, 0.0, batch_size=8)
    np.testing.assert_array_equal(again["outcome"], res.samples["outcome"][sel])
    ds = F.to_dataset(res, cfg)
    path = F.write_fractions(tmp_path / "r.nc", ds)
    assert F.open_fractions(path)["n_samples"].values.tolist() == [16, 16]


def cfg_params(cfg, v):
    from suitcase_jax.model.params import Params

    return Params(**{**cfg.fixed, "v": v})
