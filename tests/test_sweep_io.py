"""Sweep files: grid cells, netCDF/xarray view, attributes, info, overwrite protection.

These tests replace `run_batch` by a fake whose outputs are known functions of each point's
inputs, so that every cell of the file can be checked against an independent expectation.  The
real engine is exercised by tests/test_sweep_resume.py::test_sweep_equals_simulate.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import h5py
import jax
import jaxlib
import numpy as np
import pytest
from helpers import as_run_tiles, fake_results
from helpers import write_config as write

import suitcase_jax
from suitcase_jax import OUTCOMES, Params, batch, runtime, schema
from suitcase_jax.cli import main
from suitcase_jax.integrate import xla_cpu
from suitcase_jax.model.params import FIELDS, ParamError
from suitcase_jax.sweep import load_config, run_sweep

xr = pytest.importorskip("xarray")
pytest.importorskip("h5netcdf")

MODE_STATE = {"B": 0, "L": 1, "R": 2}


def fake_outcome(v, e, beta0):
    """stable / overturned / jackknifed as a simple known function of the point."""
    v, e, beta0 = np.broadcast_arrays(v, e, beta0)
    stable = np.abs(beta0) * (1 + v) < 0.3
    return np.where(stable, 0, np.where(e > 0.25, 2, 1)).astype(np.int8)


def fake_run_batch(
    params, beta0, omega0, psi0, mode="L", *, batch_size=1024, chunk_steps=256, progress=None
):
    b0 = np.asarray(beta0, float)
    n = b0.size
    g = {
        k: np.broadcast_to(np.asarray(getattr(params, k), float), (n,))
        for k in ("v", "e", "f", "l", "t_end")
    }
    out = {
        "outcome": fake_outcome(g["v"], g["e"], b0),
        "overturn_side": np.sign(-b0).astype(np.int8),
        "t_outcome": np.where(b0 < -0.25, np.nan, g["t_end"] * 0.5),
        "impacts_L": np.round(g["v"] * 1000).astype(np.int32),
        "impacts_R": np.round(g["e"] * 1000).astype(np.int32),
        "liftoffs": np.round(-b0 * 1000).astype(np.int32),
        "captures": np.full(n, batch_size, np.int32),
        "energy_jumps": np.asarray(omega0, float) + 10 * np.asarray(psi0, float),
        "max_roll": g["v"].copy(),
        "max_heading": g["e"].copy(),
        "time_in_state": np.stack([g["v"], g["e"], b0, g["l"]], axis=1),
        "final_state": np.full(n, MODE_STATE[mode], np.int8),
    }
    if progress is not None:
        progress(n)
    return fake_results(n, **out)


@pytest.fixture
def fake_engine(monkeypatch):
    calls = []

    def rb(*a, **k):
        calls.append(np.asarray(a[1]).size)
        return fake_run_batch(*a, **k)

    monkeypatch.setattr(batch, "run_batch", rb)
    monkeypatch.setattr(batch, "run_tiles", as_run_tiles(rb))
    return calls


VE = """
[sweep]
name = "ve"
mode = "R"
tile_size = 5
[params]
l = 0.6
[initial]
beta0 = 0.2                # > 0 lifts the free wheel in state R
omega0 = 0.25
[integration]
t_end = 1.5
batch_size = 7
[axes.v]
values = [0.5, 1.0, 2.0]
[axes.e]
start = 0.1
stop = 0.3
num = 4
"""


def test_v_e_grid_lands_in_right_cells(tmp_path, fake_engine):
    cfg = load_config(write(tmp_path, VE), out=tmp_path / "ve.h5")
    res = run_sweep(cfg, progress=False)
    assert res.status == "complete" and res.path == tmp_path / "ve.h5"
    assert not (tmp_path / "ve.h5.partial").exists()
    assert fake_engine == [5, 5, 2]  # 12 points in tiles of 5
    v = np.array([0.5, 1.0, 2.0])
    e = np.linspace(0.1, 0.3, 4)
    V, E = np.meshgrid(v, e, indexing="ij")
    with h5py.File(res.path, "r") as f:
        np.testing.assert_array_equal(f["v"][...], v)
        np.testing.assert_array_equal(f["e"][...], e)
        assert f["outcome"].shape == (3, 4) and f["outcome"].dtype == np.int8
        np.testing.assert_array_equal(f["max_roll"][...], V)
        np.testing.assert_array_equal(f["max_heading"][...], E)
        np.testing.assert_array_equal(f["impacts_L"][...], np.round(V * 1000))
        np.testing.assert_array_equal(f["impacts_R"][...], np.round(E * 1000))
        np.testing.assert_array_equal(f["outcome"][...], fake_outcome(V, E, 0.2))
        np.testing.assert_array_equal(f["time_in_B"][...], V)
        np.testing.assert_array_equal(f["time_in_L"][...], E)
        np.testing.assert_array_equal(f["time_in_R"][...], np.full((3, 4), 0.2))
        np.testing.assert_array_equal(f["time_in_N"][...], np.full((3, 4), 0.6))  # fixed l
        np.testing.assert_array_equal(f["t_outcome"][...], np.full((3, 4), 0.75))  # t_end/2
        np.testing.assert_array_equal(f["energy_jumps"][...], np.full((3, 4), 0.25))  # omega0
        np.testing.assert_array_equal(f["final_state"][...], np.full((3, 4), 2))  # mode R
        np.testing.assert_array_equal(f["captures"][...], np.full((3, 4), 7))  # batch_size
        np.testing.assert_array_equal(f["done"][...], [1, 1, 1])
        # c depends on e: stored per e value, equal to Params.resolved at that point
        assert "c" in f and f["c"].shape == (4,)
        for j, ej in enumerate(e):
            ref = Params(l=0.6, t_end=1.5, e=float(ej)).resolved()["c"]
            assert f["c"][j] == pytest.approx(ref, rel=1e-10)
        assert "J_axle" not in f  # the inertias do not depend on v or e
    assert res.counts == {
        name: int(np.sum(fake_outcome(V, E, 0.2) == i)) for i, name in enumerate(OUTCOMES)
    }


def test_each_grid_point_is_validated_once(tmp_path, fake_engine, monkeypatch):
    """`Params` checks every grid point when the config is resolved, tile by tile; the run
    (pre-check, tiles streamed to the engine) builds the same tiles without checking again."""
    from suitcase_jax.model import params as params_mod

    calls = []
    real = params_mod.validate
    monkeypatch.setattr(params_mod, "validate", lambda p: (calls.append(p), real(p))[1])
    grid = lambda: [p for p in calls if np.size(p.v) > 1 or np.size(p.e) > 1]  # noqa: E731
    cfg = load_config(write(tmp_path, VE), out=tmp_path / "ve.h5")
    assert len(grid()) == cfg.n_tiles  # one check per tile at load
    calls.clear()
    run_sweep(cfg, progress=False)
    # during the run (default Params() aside) only the derived table of c is checked: the
    # e axis's 4 values at once
    assert [np.size(p.e) for p in grid()] == [4] and cfg.derived_on_axes() == {"c": ["e"]}


ONCE = """
[sweep]
name = "once"
mode = "L"
tile_size = 8
[initial]
omega0 = 0.0
[integration]
t_end = 0.05
batch_size = 8
[axes.v]
values = [0.5, 1.0, 2.0]
[axes.beta0]
start = -0.3
stop = -0.05
num = 8
"""


def test_each_tile_is_validated_once_and_built_once(tmp_path, monkeypatch):
    """Load and run of a 3-tile sweep on the real engine: every tile's `Params` is checked
    once (at load, with its starts), built once more for the run, its grid points made once
    for each of those two passes, and its initial-state program run once (in the run; the
    starts are checked at load by the smaller start-check program)."""
    from suitcase_jax.batch import programs
    from suitcase_jax.model import params as params_mod
    from suitcase_jax.sweep import grid

    tile = 8
    checked, built, points, inits, starts = [], [], [], [], []
    real_validate = params_mod.validate
    monkeypatch.setattr(
        params_mod, "validate", lambda p: (checked.append(np.size(p.v)), real_validate(p))[1]
    )
    real_unchecked = params_mod.Params.unchecked.__func__
    monkeypatch.setattr(
        params_mod.Params,
        "unchecked",
        classmethod(
            lambda cls, **f: (built.append(np.size(f.get("v", 0.0))), real_unchecked(cls, **f))[1]
        ),
    )
    real_points = grid.point_values
    monkeypatch.setattr(
        grid, "point_values", lambda cfg, a, b: (points.append((a, b)), real_points(cfg, a, b))[1]
    )
    real_init = programs.init_program

    def init_program(*a):
        fn = real_init(*a)
        return lambda *x: (inits.append(1), fn(*x))[1]

    monkeypatch.setattr(programs, "init_program", init_program)
    real_check = programs.start_check_program

    def start_check_program(*a):
        fn = real_check(*a)
        return lambda *x: (starts.append(1), fn(*x))[1]

    monkeypatch.setattr(programs, "start_check_program", start_check_program)
    cfg = load_config(write(tmp_path, ONCE), out=tmp_path / "once.h5")
    res = run_sweep(cfg, progress=False)
    assert res.status == "complete" and cfg.n_tiles == 3
    per_tile = {
        "validated": checked.count(tile),
        "built unchecked": built.count(tile),
        "grid passes": len(points),
        "init programs": len(inits),
        "start checks": len(starts),
    }
    assert per_tile == {
        "validated": 3,
        "built unchecked": 3,
        "grid passes": 6,
        "init programs": 3,
        "start checks": 3,
    }, per_tile


@pytest.mark.parametrize("mode,angle", [("L", "psi0"), ("R", "chi0")])
def test_start_check_program_reads_the_init_programs_heights(mode, angle):
    """`batch.check_starts` (the sweep config's start check) computes the free wheel's height
    with a program of its own: it is the initial-state program's, bit for bit, over starts of
    both signs, and both refuse the same first start with the same message."""
    from suitcase_jax.batch import inputs, programs

    n = 300  # more than one group of CHECK_LANES, and not whole
    rng = np.random.default_rng(7)
    params = Params(v=rng.uniform(0.3, 3.0, n), e=rng.uniform(0.1, 0.3, n))
    b, o, s = rng.uniform(-0.4, 0.4, n), rng.uniform(-1, 1, n), rng.uniform(-0.5, 0.5, n)
    code = {"L": 1, "R": 2}[mode]
    lanes = inputs.lane_params(params, n)
    sel = np.minimum(np.arange(programs.CHECK_LANES), n - 1)
    cut = lambda a: np.asarray(a)[sel]  # noqa: E731
    p = jax.tree_util.tree_map(cut, lanes)
    z_check = np.asarray(programs.start_check_program(code, angle)(p, cut(b), cut(o), cut(s)))
    z_init = np.asarray(
        programs.init_program(code, angle, programs.CHECK_LANES)(p, cut(b), cut(o), cut(s))[2]
    )
    np.testing.assert_array_equal(z_check, z_init)
    assert (z_check < -np.asarray(p.z_capture)).any() and (z_check > 0).any()  # both kinds
    with pytest.raises(ParamError) as by_check:
        batch.check_starts(params, mode, b, o, **{angle: s})
    with pytest.raises(ParamError) as by_init:
        batch.prepare_rows(params, mode, b, o, batch_size=8, **{angle: s})
    assert str(by_check.value) == str(by_init.value) and "trajectory" in str(by_check.value)
    ok = b < 0 if mode == "L" else b > 0  # the free wheel lifted: every start accepted
    batch.check_starts(
        jax.tree_util.tree_map(lambda a: np.asarray(a)[ok], lanes),
        mode,
        b[ok],
        o[ok],
        **{angle: s[ok]},
    )


def test_xarray_view(tmp_path, fake_engine):
    cfg = load_config(write(tmp_path, VE), out=tmp_path / "ve.h5")
    run_sweep(cfg, progress=False)
    with xr.open_dataset(tmp_path / "ve.h5", engine="h5netcdf") as ds:
        assert ds["outcome"].dims == ("v", "e")
        assert dict(ds.sizes) == {"v": 3, "e": 4, "tile": 3}
        assert set(ds.coords) == {"v", "e", "tile"}
        np.testing.assert_array_equal(ds["v"].values, [0.5, 1.0, 2.0])
        assert ds["v"].attrs["units"] == "m/s" and ds["e"].attrs["units"] == "m"
        assert ds["v"].attrs["long_name"] == FIELDS["v"][2]
        out = ds["outcome"]
        assert out.dtype == np.int8
        np.testing.assert_array_equal(out.attrs["flag_values"], np.arange(len(OUTCOMES)))
        assert out.attrs["flag_meanings"].split() == list(OUTCOMES)
        assert ds["overturn_side"].attrs["flag_meanings"] == "right_up none left_up"
        assert ds["final_state"].attrs["flag_meanings"].split() == ["B", "L", "R", "N"]
        expect_vars = set(schema.DATA_VARS) | {"done", "c"}  # every declared variable
        assert {"outcome", "t_outcome", "time_in_B", "time_in_N", "final_state"} <= expect_vars
        assert set(ds.data_vars) == expect_vars
        for name in expect_vars - {"done", "c"}:
            assert ds[name].dims == ("v", "e"), name
        assert ds["c"].dims == ("e",) and ds["done"].dims == ("tile",)
        assert ds["t_outcome"].attrs["units"] == "s" and ds["max_roll"].attrs["units"] == "rad"
        assert ds["energy_jumps"].attrs["units"] == "J"
        assert ds["impacts_L"].dtype == np.int32
        sel = ds["max_roll"].sel(v=1.0, e=ds["e"].values[2])
        assert float(sel) == 1.0
        assert ds.attrs["Conventions"] == "CF-1.8"


def test_file_attributes(tmp_path, fake_engine):
    import jax

    cfg = load_config(write(tmp_path, VE), out=tmp_path / "ve.h5")
    run_sweep(cfg, progress=False)
    with h5py.File(tmp_path / "ve.h5", "r") as f:
        a = dict(f.attrs)
    rc = json.loads(a["config"])
    assert rc["sweep"]["name"] == "ve" and rc["sweep"]["mode"] == "R"
    assert rc["params"]["l"] == 0.6 and rc["integration"]["t_end"] == 1.5
    assert rc["params"]["c"] is None and rc["derived_on_axes"] == {"c": ["e"]}
    assert rc["params"]["J_axle"] == pytest.approx(
        FIELDS["m"][0] * (0.6**2 + 4 * FIELDS["f"][0] ** 2) / 12, rel=1e-12
    )
    hashed = {**rc, "sweep": {k: v for k, v in rc["sweep"].items() if k != "out"}}
    digest = hashlib.sha256(
        json.dumps(hashed, sort_keys=True, separators=(",", ":")).encode()
    ).hexdigest()
    assert a["config_sha256"] == digest == cfg.sha256
    assert a["suitcase_jax_version"] == suitcase_jax.__version__
    assert a["jax_version"] == jax.__version__
    assert int(a["jax_enable_x64"]) == 1
    applied = runtime.settings()  # the settings that applied, not the environment
    assert a["xla_flags"] == applied["xla_flags"] != runtime.UNKNOWN
    assert a["engine_xla_flags"] == applied["engine_xla_flags"]
    if os.environ.get("SUITCASE_JAX_XLA_DEFAULTS", "1") != "0":
        assert a["engine_xla_flags"] == " ".join(
            f.flag for f in xla_cpu.engine_flags(jaxlib.__version__)
        )
    assert float(a["dt"]) == FIELDS["dt"][0]
    assert jax.devices()[0].platform in a["device"]
    assert a["date_created"][:2] == "20"


def test_flight_axis_and_dt_axis(tmp_path, fake_engine):
    text = """
    [initial]
    beta0 = -0.1
    [integration]
    t_end = 1.0
    [axes.flight]
    values = [true, false]
    [axes.dt]
    values = [1e-3, 5e-4]
    """
    cfg = load_config(write(tmp_path, text), out=tmp_path / "fl.h5")
    run_sweep(cfg, progress=False)
    with xr.open_dataset(tmp_path / "fl.h5", engine="h5netcdf") as ds:
        assert ds["outcome"].dims == ("flight", "dt")
        np.testing.assert_array_equal(ds["flight"].values, [1, 0])
        np.testing.assert_array_equal(ds["dt"].values, [1e-3, 5e-4])
        np.testing.assert_array_equal(ds.attrs["dt"], [1e-3, 5e-4])


def test_info_prints_counts(tmp_path, fake_engine, capsys):
    p = write(tmp_path, VE)
    out = tmp_path / "ve.h5"
    assert main(["run", str(p), "--out", str(out), "--quiet"]) == 0
    summary = capsys.readouterr().out
    V, E = np.meshgrid([0.5, 1.0, 2.0], np.linspace(0.1, 0.3, 4), indexing="ij")
    expected = {name: int(np.sum(fake_outcome(V, E, 0.2) == i)) for i, name in enumerate(OUTCOMES)}
    assert sum(expected.values()) == 12 and len([c for c in expected.values() if c]) >= 2
    assert "trajectories/s" in summary
    assert main(["info", str(out)]) == 0
    info = capsys.readouterr().out
    assert "complete, 3 of 3 tiles done" in info
    for text in (summary, info):
        for name, c in expected.items():
            line = next(ln for ln in text.splitlines() if ln.split()[:1] == [name])
            assert int(line.split()[1]) == c, (name, line)
    with h5py.File(out, "r") as f:
        sha = f.attrs["config_sha256"]
    assert sha in info and suitcase_jax.__version__ in info
    assert "v" in info and "0.5 .. 2 m/s" in info and "0.1 .. 0.3 m" in info


def test_refuses_overwrite_without_force(tmp_path, fake_engine, capsys):
    p = write(tmp_path, VE)
    out = tmp_path / "ve.h5"
    assert main(["run", str(p), "--out", str(out), "--quiet"]) == 0
    before = out.read_bytes()
    capsys.readouterr()
    assert (
        main(
            [
                "run",
                str(p),
                "--out",
                str(out),
                "--quiet",
                "--set",
                "axes.v.num=2",
                "--set",
                "axes.v.start=1",
                "--set",
                "axes.v.stop=2",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "exists" in err and "--force" in err and err.count("\n") == 1
    assert out.read_bytes() == before
    assert (
        main(
            [
                "run",
                str(p),
                "--out",
                str(out),
                "--quiet",
                "--force",
                "--set",
                "axes.v.values=[1.0, 2.0]",
            ]
        )
        == 0
    )
    with h5py.File(out, "r") as f:
        np.testing.assert_array_equal(f["v"][...], [1.0, 2.0])
    assert not Path(str(out) + ".partial").exists()


def test_netcdf4_library_reads_it(tmp_path, fake_engine):
    """The netCDF-C library (via netCDF4-python, if installed) sees the same dims."""
    netCDF4 = pytest.importorskip("netCDF4")
    cfg = load_config(write(tmp_path, VE), out=tmp_path / "ve.h5")
    run_sweep(cfg, progress=False)
    with netCDF4.Dataset(tmp_path / "ve.h5") as ds:
        assert {k: len(d) for k, d in ds.dimensions.items()} == {"v": 3, "e": 4, "tile": 3}
        assert ds["outcome"].dimensions == ("v", "e")
        assert ds["c"].dimensions == ("e",)
        assert ds["outcome"].flag_meanings.split() == list(OUTCOMES)
        assert ds.getncattr("config_sha256") == cfg.sha256
