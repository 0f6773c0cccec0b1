"""Sweep config: validation (errors name key and value, nothing written), overrides, resolution,
grid order.  No physics runs here."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from helpers import write_config as write

import suitcase_jax
from suitcase_jax import Params
from suitcase_jax.cli import main
from suitcase_jax.errors import UserError
from suitcase_jax.model.params import FIELDS
from suitcase_jax.sweep import config as C
from suitcase_jax.sweep.config import load_config, resolve_config
from suitcase_jax.sweep.grid import point_values, tile_inputs, tile_range

REPO = Path(__file__).resolve().parents[1]

BASE = """
[sweep]
name = "t"
mode = "L"
tile_size = 4
[params]
l = 0.58
[initial]
omega0 = 0.0
psi0 = 0.0
[integration]
dt = 1e-3
t_end = 1.0
[axes.v]
start = 0.5
stop = 2.0
num = 3
[axes.beta0]
values = [-0.1, -0.2]
"""


def test_base_config_resolves(tmp_path):
    cfg = load_config(write(tmp_path, BASE))
    assert cfg.shape == (3, 2) and cfg.axis_names == ("v", "beta0")
    assert cfg.n_points == 6 and cfg.n_tiles == 2
    assert cfg.mode == "L" and cfg.out == Path("results/t.h5")
    np.testing.assert_array_equal(cfg.axes[0].values, [0.5, 1.25, 2.0])
    r = cfg.resolved
    # every Params field is recorded: fixed ones in params/integration, swept ones as axes
    recorded = set(r["params"]) | set(r["integration"]) | {a["name"] for a in r["axes"]}
    assert set(FIELDS) <= recorded
    assert "v" not in r["params"]
    assert r["initial"] == {"omega0": 0.0, "psi0": 0.0}
    assert r["integration"] == {"dt": 1e-3, "t_end": 1.0, "batch_size": 4, "chunk_steps": 256}
    # derived damping and inertia made explicit; independent box formula for J
    l, b, f, m = 0.58, FIELDS["b"][0], FIELDS["f"][0], FIELDS["m"][0]
    assert r["params"]["J_axle"] == pytest.approx(m * (l**2 + 4 * f**2) / 12, rel=1e-12)
    assert r["params"]["J_length"] == pytest.approx(m * (4 * b**2 + 4 * f**2) / 12, rel=1e-12)
    assert r["params"]["J_normal"] == pytest.approx(m * (l**2 + 4 * b**2) / 12, rel=1e-12)
    assert r["params"]["c"] == pytest.approx(Params(l=0.58).resolved()["c"], rel=1e-12)
    assert math.isfinite(r["params"]["c"]) and r["derived_on_axes"] == {}
    assert r["axes"][0] == {
        "name": "v",
        "units": "m/s",
        "start": 0.5,
        "stop": 2.0,
        "num": 3,
        "values": [0.5, 1.25, 2.0],
    }
    assert r["axes"][1]["units"] == "rad"


def test_hash_stable_and_sensitive(tmp_path):
    p = write(tmp_path, BASE)
    a, b = load_config(p), load_config(p)
    assert a.sha256 == b.sha256 and len(a.sha256) == 64
    assert load_config(p, out=tmp_path / "elsewhere.h5").sha256 == a.sha256  # out not hashed
    assert load_config(p, ["params.l=0.6"]).sha256 != a.sha256
    assert load_config(p, ["axes.v.num=4"]).sha256 != a.sha256
    assert load_config(p, ["sweep.tile_size=3"]).sha256 != a.sha256


def test_overrides(tmp_path):
    p = write(tmp_path, BASE)
    cfg = load_config(
        p, ["axes.v.num=5", "sweep.tile_size=64", "params.e=0.2", "m=6", "t_end=2", "omega0=0.5"]
    )
    assert cfg.shape == (5, 2) and cfg.tile_size == 64
    assert cfg.fixed["e"] == 0.2 and cfg.fixed["m"] == 6 and cfg.fixed["t_end"] == 2
    assert cfg.initial["omega0"] == 0.5
    # fixing a swept value drops the axis; sweeping a fixed value drops the fixed value
    cfg = load_config(p, ["v=1.5"])
    assert cfg.axis_names == ("beta0",) and cfg.fixed["v"] == 1.5
    cfg = load_config(p, ["axes.l.values=[0.6, 0.7]"])
    assert cfg.axis_names == ("v", "beta0", "l") and "l" not in cfg.resolved["params"]
    # values replaces start/stop/num of the file (and vice versa)
    cfg = load_config(p, ["axes.v.values=[1.0, 3.0]"])
    np.testing.assert_array_equal(cfg.axes[0].values, [1.0, 3.0])
    cfg = load_config(p, ["axes.beta0.start=-0.1", "axes.beta0.stop=-0.3", "axes.beta0.num=3"])
    np.testing.assert_allclose(cfg.axes[1].values, [-0.1, -0.2, -0.3])
    # conflicts among the overrides themselves are errors
    with pytest.raises(UserError, match=r"params\.v"):
        load_config(p, ["axes.v.num=3", "v=1"])


def test_fig4_config_effective_wheel_mass():
    """fig4.toml: e = 0.5 gives the effective wheel mass 2.8 kg at f = 0.05 (docs/model.md,
    choice 11)."""
    from suitcase_jax.sweep.runner import derived_tables

    cfg = load_config(REPO / "sweeps" / "fig4.toml", ["axes.f.values=[0.05, 0.2]"])
    assert cfg.axis_names[0] == "f" and cfg.fixed["flight"] is False
    assert {k: cfg.fixed[k] for k in "lhbme"} == {"l": 1.0, "h": 0.6, "b": 0.3, "m": 10.0, "e": 0.5}
    assert np.all(cfg.axes[cfg.axis_names.index("beta0")].values < 0)
    dims, c = derived_tables(cfg)["c"]
    assert dims == ("f",)
    k, zeta = FIELDS["k"][0], FIELDS["zeta"][0]
    m_eff = (c[0] / (2 * zeta)) ** 2 / k  # c = 2 zeta sqrt(k m_eff)
    assert m_eff == pytest.approx(2.8, abs=0.05)
    for i, f in enumerate(cfg.axes[0].values):  # per-point values agree with Params.resolved
        ref = Params(**{**cfg.fixed, "f": float(f)}).resolved()["c"]
        assert c[i] == pytest.approx(ref, rel=1e-10)


@pytest.mark.parametrize(
    "name, shape", [("quick", (12, 12)), ("fig9", (64, 64)), ("fig4", None), ("design_ef", None)]
)
def test_shipped_configs_load(name, shape):
    cfg = load_config(REPO / "sweeps" / f"{name}.toml")
    if shape:
        assert cfg.shape == shape and cfg.axis_names == ("v", "beta0")
    assert cfg.initial.get("omega0", 0.0) == 0.0 and cfg.initial.get("psi0", 0.0) == 0.0
    if name in ("quick", "fig9"):
        assert {k: cfg.fixed[k] for k in ("l", "b", "e", "f", "m", "h")} == {
            "l": 0.58,
            "b": 0.16,
            "e": 0.135,
            "f": 0.06,
            "m": 7.2,
            "h": 0.553,
        }
    if name == "design_ef":
        assert cfg.axis_names == ("e", "f") and cfg.fixed["v"] == 1.5
        assert cfg.initial["beta0"] == -0.15


def test_grid_order_and_tiles(tmp_path):
    cfg = load_config(write(tmp_path, BASE), ["sweep.tile_size=4", "axes.e.values=[0.2, 0.3]"])
    assert cfg.shape == (3, 2, 2) and cfg.n_tiles == 3
    V, B, E = np.meshgrid(cfg.axes[0].values, cfg.axes[1].values, cfg.axes[2].values, indexing="ij")
    got_v, got_b, got_e = [], [], []
    for t in range(cfg.n_tiles):
        a, b = tile_range(cfg, t)
        assert b - a == (4 if t < 2 else 4)
        params, ic = tile_inputs(cfg, t)
        beta0, omega0, psi0 = ic.beta0, ic.omega0, ic.psi0
        assert ic.chi0 is None and ic.angle_given == "psi0"
        got_v.append(np.broadcast_to(params.v, (b - a,)))
        got_e.append(np.broadcast_to(params.e, (b - a,)))
        got_b.append(beta0)
        assert np.all(omega0 == 0.0) and np.all(psi0 == 0.0)
        assert float(params.l) == 0.58 and float(params.t_end) == 1.0
    np.testing.assert_array_equal(np.concatenate(got_v), V.ravel())
    np.testing.assert_array_equal(np.concatenate(got_b), B.ravel())
    np.testing.assert_array_equal(np.concatenate(got_e), E.ravel())
    pv = point_values(cfg, 5, 7)
    np.testing.assert_array_equal(pv["v"], V.ravel()[5:7])


# ---------------------------------------------------------------- bad input: error, nothing written
BAD = [
    # (description, edit of BASE or full text, --set options, strings the message must contain)
    ("unknown section", BASE + "[foo]\nx = 1\n", [], ["foo"]),
    ("unknown params key", BASE.replace("l = 0.58", "l = 0.58\nzz = 3"), [], ["params.zz", "3"]),
    (
        "unknown sweep key",
        BASE.replace('mode = "L"', 'mode = "L"\ncolour = "red"'),
        [],
        ["sweep.colour", "red"],
    ),
    (
        "unknown axis key",
        BASE.replace("num = 3", "num = 3\nstep = 0.1"),
        [],
        ["axes.v.step", "0.1"],
    ),
    ("not a number", BASE.replace("l = 0.58", 'l = "long"'), [], ["params.l", "long"]),
    ("bool for number", BASE.replace("l = 0.58", "l = true"), [], ["params.l", "True"]),
    ("flight not bool", BASE.replace("l = 0.58", "flight = 1"), [], ["params.flight", "1"]),
    ("bad mode", BASE.replace('mode = "L"', 'mode = "X"'), [], ["sweep.mode", "X"]),
    (
        "tile_size zero",
        BASE.replace("tile_size = 4", "tile_size = 0"),
        [],
        ["sweep.tile_size", "0"],
    ),
    ("num not int", BASE.replace("num = 3", "num = 2.5"), [], ["axes.v.num", "2.5"]),
    ("num zero", BASE.replace("num = 3", "num = 0"), [], ["axes.v.num", "0"]),
    ("missing stop", BASE.replace("stop = 2.0\n", ""), [], ["axes.v", "stop"]),
    (
        "values and num",
        BASE.replace("values = [-0.1, -0.2]", "values = [-0.1]\nnum = 2"),
        [],
        ["axes.beta0", "num"],
    ),
    (
        "empty values",
        BASE.replace("values = [-0.1, -0.2]", "values = []"),
        [],
        ["axes.beta0.values", "[]"],
    ),
    (
        "text in values",
        BASE.replace("values = [-0.1, -0.2]", 'values = [-0.1, "x"]'),
        [],
        ["axes.beta0.values[1]", "x"],
    ),
    ("unknown axis", BASE + "[axes.speed]\nvalues = [1.0]\n", [], ["axes.speed"]),
    ("fixed and swept", BASE.replace("l = 0.58", "l = 0.58\nv = 1.0"), [], ["params.v", "1.0"]),
    (
        "dt in params",
        BASE.replace("l = 0.58", "l = 0.58\ndt = 0.01"),
        [],
        ["params.dt", "0.01", "integration"],
    ),
    (
        "missing beta0",
        BASE.replace("[axes.beta0]\nvalues = [-0.1, -0.2]\n", ""),
        [],
        ["initial.beta0"],
    ),
    ("no axes", BASE.split("[axes.v]")[0], [], ["[axes"]),
    (
        "unknown initial key",
        BASE.replace("psi0 = 0.0", "psi0 = 0.0\ngamma0 = 0.1"),
        [],
        ["initial.gamma0", "0.1"],
    ),
    (
        "both psi0 and chi0",
        BASE.replace("psi0 = 0.0", "psi0 = 0.0\nchi0 = 0.1"),
        [],
        ["initial.psi0", "initial.chi0"],
    ),
    ("physically invalid", BASE.replace("l = 0.58", "l = 0.58\nh = 0.7"), [], ["h=0.7"]),
    ("negative t_end", BASE.replace("t_end = 1.0", "t_end = -1.0"), [], ["t_end=-1"]),
    ("invalid grid point", BASE + "[axes.h]\nvalues = [0.5, 0.6]\n", [], ["h=0.6", "axes.h"]),
    ("negative speed on axis", BASE.replace("start = 0.5", "start = -0.5"), [], ["v=-0.5"]),
    ("bad TOML", BASE + "this is not toml\n", [], ["not valid TOML"]),
    ("bad --set value", BASE, ["params.v=fast"], ["params.v", "fast"]),
    ("unknown bare --set", BASE, ["speed=2"], ["speed"]),
    ("bad --set section", BASE, ["foo.bar=1"], ["foo"]),
    ("bad --set path", BASE, ["axes.v.num.x=1"], ["axes.v.num.x"]),
]


@pytest.mark.parametrize("desc, text, sets, needles", BAD, ids=[b[0] for b in BAD])
def test_bad_config_errors(tmp_path, capsys, desc, text, sets, needles):
    p = write(tmp_path, text)
    with pytest.raises(UserError) as exc:
        load_config(p, sets)
    for s in needles:
        assert s in str(exc.value), (desc, str(exc.value))
    # the CLI: exit 2, one line naming the key, nothing written
    out = tmp_path / "res" / "out.h5"
    argv = ["run", str(p), "--out", str(out), "--quiet"]
    for s in sets:
        argv += ["--set", s]
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert err.startswith("error: ") and "\n" not in err and "Traceback" not in err
    for s in needles:
        assert s in err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["cfg.toml"]


def test_cli_missing_config_and_usage(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "nope.toml" in err and "\n" not in err
    assert main(["run"]) == 2  # argparse usage error
    assert main(["info", str(tmp_path / "nope.h5")]) == 2
    assert "nope.h5" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_resolve_config_from_dict():
    raw = {"initial": {"beta0": -0.1}, "axes": {"e": {"values": [0.1, 0.2]}}}
    cfg = resolve_config(raw, default_name="d")
    assert cfg.name == "d" and cfg.shape == (2,) and cfg.fixed["v"] == FIELDS["v"][0]
    assert cfg.tile_size == C.DEFAULT_TILE_SIZE and cfg.fixed["t_end"] == FIELDS["t_end"][0]
    assert cfg.resolved["derived_on_axes"] == {"c": ["e"]}
    assert cfg.resolved["params"]["c"] is None
    assert suitcase_jax.__version__


def test_initial_condition_refused_by_engine_writes_nothing(tmp_path, capsys):
    """beta0 > 0 in state L puts the right wheel below the ground (docs/model.md §7): refused when
    the config is resolved (with the grid points' Params, one validation pass), so before
    anything is written, even though Params accepts every grid point."""
    p = write(tmp_path, BASE.replace("values = [-0.1, -0.2]", "values = [-0.1, 0.2]"))
    with pytest.raises(
        UserError,
        match=r"beta0=0\.2 \(trajectory 1 of 6\).*right wheel.* at the "
        r"grid point axes\.v = 0\.5, axes\.beta0 = 0\.2$",
    ):
        load_config(p)
    out = tmp_path / "res" / "out.h5"
    rc = main(["run", str(p), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("error: ") and "\n" not in err
    assert "beta0=0.2" in err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["cfg.toml"]
