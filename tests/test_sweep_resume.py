"""Crash safety: interruption, resume (identical to an uninterrupted run), refused resumes,
Ctrl-C after the tile in flight; and the sweep agreeing with `simulate` (real engine)."""

from __future__ import annotations

import math
import os
import shutil
import signal
import textwrap
import threading
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import as_run_tiles, fake_results

from suitcase_jax import batch
from suitcase_jax.cli import main
from suitcase_jax.outcomes import OUTCOMES, STATES
from suitcase_jax.sweep import load_config, run_sweep

CFG = """
[sweep]
name = "res"
tile_size = 4
out = "res.h5"
[params]
l = 0.6
[initial]
omega0 = 0.1
[integration]
t_end = 1.0
[axes.v]
values = [0.5, 1.0, 2.0]
[axes.beta0]
start = -0.05
stop = -0.35
num = 5
"""
N_TILES = 4  # 15 points in tiles of 4


def fake_run_batch(
    params, beta0, omega0, psi0, mode="L", *, batch_size=1024, chunk_steps=256, progress=None
):
    """Outputs are known functions of the inputs (see test_sweep_io.py)."""
    b0 = np.asarray(beta0, float)
    n = b0.size
    v = np.broadcast_to(np.asarray(params.v, float), (n,))
    stable = np.abs(b0) * (1 + v) < 0.3
    out = {
        "outcome": np.where(stable, 0, np.where(b0 < -0.3, 3, 1)).astype(np.int8),
        "overturn_side": np.where(stable, 0, -1).astype(np.int8),
        "t_outcome": np.where(b0 < -0.3, np.nan, v - b0),
        "impacts_L": np.arange(n, dtype=np.int32),
        "impacts_R": np.ones(n, np.int32),
        "liftoffs": np.full(n, 2, np.int32),
        "captures": np.zeros(n, np.int32),
        "energy_jumps": v * b0,
        "max_roll": -b0,
        "max_heading": v / 10,
        "time_in_state": np.stack([v, -b0, np.asarray(omega0, float), v * 0], axis=1),
        "final_state": np.where(stable, 0, 1).astype(np.int8),
    }
    if progress is not None:
        progress(n)
    return fake_results(n, **out)


class Engine:
    """Fake run_batch that can be told to fail (KeyboardInterrupt) or send SIGINT on a call."""

    def __init__(self):
        self.calls = 0
        self.raise_on: int | None = None
        self.sigint_on: int | None = None

    def __call__(self, *a, **k):
        self.calls += 1
        if self.calls == self.raise_on:
            raise KeyboardInterrupt
        if self.calls == self.sigint_on:
            os.kill(os.getpid(), signal.SIGINT)  # handled: finish this tile, then stop
        return fake_run_batch(*a, **k)


@pytest.fixture
def engine(monkeypatch):
    eng = Engine()
    monkeypatch.setattr(batch, "run_batch", eng)
    monkeypatch.setattr(batch, "run_tiles", as_run_tiles(eng))
    return eng


def setup_dir(path: Path) -> Path:
    path.mkdir()
    (path / "cfg.toml").write_text(textwrap.dedent(CFG))
    return path / "cfg.toml"


def file_content(path: Path):
    """Every dataset (values, dtype, attributes) and every file attribute but the creation time
    (and the integrity digest, which covers the creation time)."""
    out = {}
    with h5py.File(path, "r") as f:
        out["/attrs"] = {
            k: _plain(v)
            for k, v in f.attrs.items()
            if k not in ("date_created", "integrity_sha256")
        }

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                attrs = {
                    k: _plain(v)
                    for k, v in obj.attrs.items()
                    if k not in ("DIMENSION_LIST", "REFERENCE_LIST")
                }
                dims = [[d.name for d in dim.values()] if len(dim) else [] for dim in obj.dims]
                out[name] = (obj.dtype.str, obj.shape, obj[...].tobytes(), attrs, dims)

        f.visititems(visit)
    return out


def _plain(v):
    if isinstance(v, (str, bytes)):
        return v
    a = np.asarray(v)
    return (a.dtype.str, a.shape, a.tobytes())  # bytes: NaN attributes compare equal


def reference_run(tmp_path: Path) -> Path:
    cfgp = setup_dir(tmp_path / "ref")
    cwd = os.getcwd()
    os.chdir(cfgp.parent)
    try:
        assert main(["run", "cfg.toml", "--quiet"]) == 0
    finally:
        os.chdir(cwd)
    return cfgp.parent / "res.h5"


def test_interrupt_and_resume_identical(tmp_path, engine, monkeypatch, capsys):
    ref = reference_run(tmp_path)
    assert engine.calls == N_TILES
    cfgp = setup_dir(tmp_path / "run")
    monkeypatch.chdir(cfgp.parent)
    engine.calls, engine.raise_on = 0, 2
    capsys.readouterr()
    assert main(["run", "cfg.toml", "--quiet"]) == 130
    cap = capsys.readouterr()
    assert "suitcase-jax run cfg.toml --resume" in cap.err
    assert not Path("res.h5").exists() and Path("res.h5.partial").exists()
    with h5py.File("res.h5.partial", "r") as f:
        np.testing.assert_array_equal(f["done"][...], [1, 0, 0, 0])
        assert np.all(f["outcome"][0, :4] >= 0)  # tile 0 written
        assert np.all(f["outcome"][...].ravel()[4:] == -127)  # fill value elsewhere
        assert np.all(np.isnan(f["max_roll"][...].ravel()[4:]))
    assert main(["info", "res.h5.partial"]) == 0
    assert "partial, 1 of 4 tiles done" in capsys.readouterr().out
    # a plain run refuses to clobber the partial
    assert main(["run", "cfg.toml", "--quiet"]) == 2
    assert "--resume" in capsys.readouterr().err
    # resume: only the 3 unfinished tiles are computed
    engine.calls, engine.raise_on = 0, None
    assert main(["run", "cfg.toml", "--quiet", "--resume"]) == 0
    assert engine.calls == 3
    assert Path("res.h5").exists() and not Path("res.h5.partial").exists()
    a, b = file_content(ref), file_content(Path("res.h5"))
    assert a.keys() == b.keys()
    for k in a:
        assert a[k] == b[k], k
    # resuming a complete file: nothing to do
    engine.calls = 0
    assert main(["run", "cfg.toml", "--quiet", "--resume"]) == 0
    assert engine.calls == 0 and "already complete" in capsys.readouterr().err


def test_resume_refuses_changed_config(tmp_path, engine, monkeypatch, capsys):
    cfgp = setup_dir(tmp_path / "run")
    monkeypatch.chdir(cfgp.parent)
    engine.raise_on = 3
    assert main(["run", "cfg.toml", "--quiet"]) == 130
    before = Path("res.h5.partial").read_bytes()
    engine.calls, engine.raise_on = 0, None
    capsys.readouterr()
    for change in (
        ["--set", "integration.t_end=2.0"],
        ["--set", "axes.v.values=[0.5, 1.0]"],
        ["--set", "sweep.tile_size=5"],
        ["--set", "omega0=0.2"],
    ):
        assert main(["run", "cfg.toml", "--quiet", "--resume", *change]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: cannot resume") and "hash" in err and err.count("\n") == 1
    assert engine.calls == 0
    assert Path("res.h5.partial").read_bytes() == before
    # --force starts over
    assert main(["run", "cfg.toml", "--quiet", "--force"]) == 0
    assert engine.calls == N_TILES
    # a complete file from another config is refused too
    assert main(["run", "cfg.toml", "--quiet", "--resume", "--set", "t_end=3.0"]) == 2


def test_ctrl_c_stops_after_tile_in_flight(tmp_path, engine, monkeypatch, capsys):
    if threading.current_thread() is not threading.main_thread():
        pytest.skip("signal handlers need the main thread")
    cfgp = setup_dir(tmp_path / "run")
    monkeypatch.chdir(cfgp.parent)
    engine.sigint_on = 2  # Ctrl-C during tile 1: tiles 0 and 1 complete, then stop
    assert main(["run", "cfg.toml", "--quiet"]) == 130
    assert engine.calls == 2
    with h5py.File("res.h5.partial", "r") as f:
        np.testing.assert_array_equal(f["done"][...], [1, 1, 0, 0])
    assert "--resume" in capsys.readouterr().err
    engine.sigint_on = None
    assert main(["run", "cfg.toml", "--quiet", "--resume"]) == 0
    assert engine.calls == 4
    ref = reference_run(tmp_path)
    a, b = file_content(ref), file_content(Path("res.h5"))
    assert a == b


def test_api_interrupt_result(tmp_path, engine):
    cfgp = setup_dir(tmp_path / "run")
    cfg = load_config(cfgp, out=tmp_path / "x.h5")
    engine.raise_on = 1
    res = run_sweep(cfg, progress=False, log=lambda s: None)
    assert res.status == "interrupted" and res.tiles_done == 0
    assert res.path == tmp_path / "x.h5.partial" and sum(res.counts.values()) == 0
    res = run_sweep(cfg, progress=False, resume=True, log=lambda s: None)
    assert res.status == "complete" and res.n_computed == 15 and res.tiles_done == N_TILES


class _Killed(BaseException):
    """Stands for SIGKILL: nothing of the running process survives but what is on disk."""


def test_kill_at_the_done_flag_resume_recomputes_the_tile(tmp_path, engine, monkeypatch, capsys):
    """Fault injection at the done/flush point: the process dies at the moment tile 1's done
    flag is written, and the flag (but nothing not yet flushed) reaches the disk.  Tile 1's data
    must already be on disk then, so the resumed file equals an uninterrupted run."""
    ref = reference_run(tmp_path)
    cfgp = setup_dir(tmp_path / "kill")
    monkeypatch.chdir(cfgp.parent)
    part, snap = Path("res.h5.partial"), Path("snapshot.h5")
    setitem = h5py.Dataset.__setitem__

    def spy(ds, key, value):
        if ds.name == "/done" and engine.calls == 2:  # tile 1's flag, before it is set
            shutil.copyfile(part, snap)  # the file as it is on disk at this moment
            raise _Killed
        return setitem(ds, key, value)

    monkeypatch.setattr(h5py.Dataset, "__setitem__", spy)
    engine.calls = 0
    with pytest.raises(_Killed):
        main(["run", "cfg.toml", "--quiet"])
    monkeypatch.setattr(h5py.Dataset, "__setitem__", setitem)
    with h5py.File(snap, "r+") as f:  # the worst case: the flag made it to the disk
        f["done"][1] = 1
    os.replace(snap, part)
    engine.calls = 0
    assert main(["run", "cfg.toml", "--quiet", "--resume"]) == 0
    a, b = file_content(ref), file_content(Path("res.h5"))
    assert a.keys() == b.keys()
    for k in a:
        assert a[k] == b[k], k


# --------------------------------------------------------------------------- real engine
def _simulate():
    try:
        import suitcase_jax

        return suitcase_jax.simulate
    except (ImportError, AttributeError) as exc:
        pytest.skip(f"suitcase_jax.simulate not available yet: {exc}")


def test_sweep_equals_simulate(tmp_path):
    """Each cell of a tiny real sweep equals `simulate` of that point to the last bit: both run
    batches of 8 lanes (tile_size 3 is padded to 8), and a point's numbers do not depend on its
    lane or on the other lanes of a batch of the same shape."""
    simulate = _simulate()
    from suitcase_jax import Params

    text = """
    [sweep]
    name = "eq"
    mode = "L"
    tile_size = 3
    [params]
    l = 0.58
    h = 0.553
    b = 0.16
    e = 0.135
    f = 0.06
    m = 7.2
    [initial]
    omega0 = 0.0
    psi0 = 0.0
    [integration]
    t_end = 1.5
    batch_size = 8
    [axes.v]
    values = [0.5, 2.5]
    [axes.beta0]
    values = [-0.05, -0.35]
    """
    p = tmp_path / "eq.toml"
    p.write_text(textwrap.dedent(text))
    cfg = load_config(p, out=tmp_path / "eq.h5")
    res = run_sweep(cfg, progress=False)
    assert res.status == "complete"
    with h5py.File(res.path, "r") as f:
        data = {k: f[k][...] for k in f if f[k].shape == cfg.shape}
    for i, v in enumerate(cfg.axes[0].values):
        for j, b0 in enumerate(cfg.axes[1].values):
            params = Params(**{**cfg.fixed, "v": float(v)})
            sim = simulate(params, mode="L", beta0=float(b0), omega0=0.0, psi0=0.0, record=False)
            where = f"v={v}, beta0={b0}"
            assert OUTCOMES[data["outcome"][i, j]] == sim.outcome, where
            assert STATES[data["final_state"][i, j]] == sim.final_state, where
            for k in ("overturn_side", "impacts_L", "impacts_R", "liftoffs", "captures"):
                assert int(data[k][i, j]) == int(getattr(sim, k)), (where, k)
            t = float(sim.t_outcome)
            if math.isnan(t):
                assert math.isnan(data["t_outcome"][i, j]), where
            else:
                assert data["t_outcome"][i, j] == pytest.approx(t, abs=1e-12), where
            for k in ("energy_jumps", "max_roll", "max_heading"):
                assert data[k][i, j] == pytest.approx(
                    float(getattr(sim, k)), rel=1e-12, abs=1e-12
                ), (where, k)
            tis = sim.time_in_state
            for s_i, s in enumerate(STATES):
                ref = tis[s] if isinstance(tis, dict) else np.asarray(tis)[s_i]
                assert data[f"time_in_{s}"][i, j] == pytest.approx(float(ref), abs=1e-12), (
                    where,
                    s,
                )


def test_no_tracing_after_the_first_tile(tmp_path, monkeypatch):
    """Per-tile work is compiled once: after the first tile of a real sweep, no tile traces or
    compiles anything (issue 8: a new un-jitted vmap per tile grew memory by ~2.5 MB a tile
    and cost ~1 s each).  Same batch shape as test_sweep_equals_simulate (8 lanes)."""
    import jax.monitoring

    from suitcase_jax.io import hdf5

    events = []
    tiles = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda name, *a, **k: events.append((len(tiles), name))
    )
    write = hdf5.write_tile

    def spy(*a, **k):
        write(*a, **k)
        tiles.append(1)

    monkeypatch.setattr(hdf5, "write_tile", spy)
    text = """
    [sweep]
    name = "nt"
    tile_size = 3
    [params]
    e = 0.135
    f = 0.06
    m = 7.2
    [initial]
    psi0 = 0.0
    [integration]
    t_end = 0.05
    batch_size = 8
    [axes.v]
    values = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    [axes.beta0]
    values = [-0.05, -0.35]
    """
    p = tmp_path / "nt.toml"
    p.write_text(textwrap.dedent(text))
    res = run_sweep(load_config(p, out=tmp_path / "nt.h5"), progress=False)
    assert res.status == "complete" and len(tiles) == 4
    later = [name for k, name in events if k >= 1 and "compile" in name]
    assert later == [], later
    import jax

    jax.jit(lambda x: x * 3 + 1)(1.0)  # the listener sees a trace when there is one
    assert any("jaxpr_trace" in name for _, name in events[-5:])
