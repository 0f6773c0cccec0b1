"""Seeing the motion (issue 27): the marker paths in the history are the model's pose, the
animation draws exactly them, its frames follow duration x fps, the GIF decodes, the snapshot
strip and the paths figure show the run's events and markers, and a map cell reopens as its
trajectory (`--from RESULTS.h5 --cell ...`), refused outside the file's axes."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from helpers import FIG9, fake_results

import suitcase_jax as sj
from suitcase_jax import schema
from suitcase_jax.cli import main
from suitcase_jax.errors import UserError
from suitcase_jax.plot import motion as M

# the paper's Fig. 9 suitcase at v = 2.46 m/s, beta0 = -0.177: rocks, flies, overturns in 0.52 s
OVERTURN = dict(params=sj.Params(v=2.46, t_end=2.0, **FIG9), mode="L", beta0=-0.177, psi0=0.0)
# the README's Fig. 3 case: stable in 0.76 s, through L, N, L, B
FIG3 = dict(params=sj.Params(e=0.3, f=0.1, m=5, v=1.0, t_end=2.0), mode="L", beta0=-0.2, psi0=0.1)


@pytest.fixture(scope="module")
def overturn():
    return sj.simulate(**OVERTURN)


@pytest.fixture(scope="module")
def fig3():
    return sj.simulate(**FIG3)


# --------------------------------------------------------------------------- the history
def test_history_fields_are_the_declared_ones(fig3):
    h = fig3.history
    assert set(h) == set(schema.HISTORY_NAMES)
    n = h["t"].size
    for f in schema.HISTORY:
        assert np.shape(h[f.name]) == (n, *f.shape), f.name


def test_markers_are_the_models_pose(overturn):
    """r_A, r_C, r_L, r_R against independent routes: the towing law r_A = (v t, 0, h), the
    wheel heights of the observe program (contact.wheel_kinematics), the rigid body's distances,
    the heading and roll definitions of docs/model.md §1, and the pose Q = pose(mode, x) of the
    recorded lane rows applied to the reference vectors."""
    import jax

    from suitcase_jax import batch
    from suitcase_jax.batch import MIN_BATCH, lane_columns, prepare_rows
    from suitcase_jax.integrate.lanes import unpack_const
    from suitcase_jax.model.derived import derive
    from suitcase_jax.model.states import pose

    r = overturn
    h = r.history
    p = OVERTURN["params"]
    t = h["t"]
    np.testing.assert_allclose(
        h["r_A"], np.stack([p.v * t, 0 * t, p.h + 0 * t], axis=1), rtol=0, atol=1e-15
    )
    np.testing.assert_allclose(h["r_L"][:, 2], h["z_L"], rtol=0, atol=1e-15)
    np.testing.assert_allclose(h["r_R"][:, 2], h["z_R"], rtol=0, atol=1e-15)
    der = derive(p)
    for key, rho in (("r_L", der.rho_L), ("r_R", der.rho_R), ("r_C", der.rho_C)):
        np.testing.assert_allclose(
            np.linalg.norm(h[key] - h["r_A"], axis=1), np.linalg.norm(np.asarray(rho)), rtol=1e-12
        )
    axle = h["r_L"] - h["r_R"]
    np.testing.assert_allclose(np.linalg.norm(axle, axis=1), 2 * p.b, rtol=1e-12)
    np.testing.assert_allclose(np.arctan2(-axle[:, 0], axle[:, 1]), h["chi"], atol=1e-12)
    np.testing.assert_allclose(np.arcsin(axle[:, 2] / (2 * p.b)), h["alpha"], atol=1e-12)
    # the recorded lane rows through the model's pose function
    consts, rows = prepare_rows(p, "L", -0.177, 0.0, batch_size=MIN_BATCH, psi0=0.0)
    _, steps = batch.LaneState(consts[:1], rows[:1]).record()
    recs = steps.rows
    recs = recs[: t.size]
    col = lane_columns()
    assert np.array_equal(recs[:, col["t"]], t)
    pc, dc = unpack_const(consts[0])
    Q = jax.jit(jax.vmap(lambda m, x: pose(m, pc, dc, x)[0]))(
        recs[:, col["mode"]].astype(np.int32), recs[:, col["x"]]
    )
    Q = np.asarray(Q)
    for key, rho in (("r_L", dc.rho_L), ("r_R", dc.rho_R), ("r_C", dc.rho_C)):
        want = h["r_A"] + Q @ np.asarray(rho)
        np.testing.assert_allclose(h[key], want, rtol=0, atol=1e-12)


def test_rolling_wheels_are_on_the_ground(fig3):
    h = fig3.history
    st = h["state"]
    for w, states in (("L", (0, 1)), ("R", (0, 2))):
        rolling = np.isin(st, states)
        assert rolling.any()
        np.testing.assert_allclose(h[f"r_{w}"][rolling, 2], 0.0, atol=1e-12)
        assert M.on_ground(fig3)[rolling, "LR".index(w)].all()


# --------------------------------------------------------------------------- the animation
@pytest.mark.parametrize(
    "span,fps,speed",
    [(5.0, 25, 1.0), (0.518, 25, 1.0), (0.518, 25, 0.2), (2.0, 10, 2.0), (0.0, 25, 1.0)],
)
def test_frame_count_is_duration_times_fps(span, fps, speed):
    t = np.linspace(0.0, span, max(2, int(span / 1e-3) + 1)) if span else np.zeros(1)
    times, samples = M.frame_schedule(t, fps, speed)
    duration = span / speed
    assert times.size == (math.ceil(round(duration * fps, 9)) + 1 if span else 1)
    assert times[0] == t[0] and times[-1] == t[-1]
    if times.size > 2:
        np.testing.assert_allclose(np.diff(times[:-1]), speed / fps, rtol=1e-9)
    # each frame shows the last recorded instant at or before its time
    assert np.all(t[samples] <= times)
    later = samples + 1 < t.size
    assert np.all(t[samples[later] + 1] > times[later])
    with pytest.raises(UserError, match="fps"):
        M.frame_schedule(t, 0, speed)
    with pytest.raises(UserError, match="speed"):
        M.frame_schedule(t, fps, -1.0)


def test_drawing_leaves_the_history_alone(fig3, tmp_path):
    before = {k: np.array(v, copy=True) for k, v in fig3.history.items()}
    for camera in ("fixed", "follow"):
        M.animate(fig3, tmp_path / f"{camera}.gif", fps=5, dpi=20, camera=camera)
    M.plot_snapshots(fig3)
    M.plot_paths(fig3)
    for k, v in before.items():
        np.testing.assert_array_equal(fig3.history[k], v, err_msg=k)


def test_drawn_pose_is_the_models_at_the_same_instants(overturn):
    h = overturn.history
    anim = M.animate(overturn, fps=20, speed=0.5, dpi=30)
    assert anim.n_frames == math.ceil(round(h["t"][-1] / 0.5 * 20, 9)) + 1
    for k in range(anim.n_frames):
        anim.draw_frame(k)
        i = anim.frame_samples[k]
        drawn = anim.art.drawn()
        for name in "ACLR":
            np.testing.assert_array_equal(drawn[name], h[f"r_{name}"][i])
        assert drawn["L"][2] == h["z_L"][i] and drawn["R"][2] == h["z_R"][i]
        assert abs(h["t"][i] - anim.frame_times[k]) <= float(OVERTURN["params"].dt) + 1e-12
        assert f"{h['t'][i]:6.3f}" in anim.clock.get_text()
        assert sj.STATES[h["state"][i]] in anim.clock.get_text()
    # filled wheels exactly where the wheel is on the ground
    ground = M.on_ground(overturn)
    for k in (0, anim.n_frames // 2, anim.n_frames - 1):
        anim.draw_frame(k)
        for w, line in enumerate(anim.art.wheels):
            assert (line.get_markerfacecolor() != "white") == bool(ground[anim.frame_samples[k], w])


def test_gif_decodes_with_its_frames_and_provenance(overturn, tmp_path):
    from PIL import Image

    out = tmp_path / "run.gif"
    anim = M.animate(overturn, out, fps=10, dpi=30)
    with Image.open(out) as im:
        assert (
            im.n_frames == anim.n_frames == math.ceil(round(overturn.history["t"][-1] * 10, 9)) + 1
        )
        assert im.info["duration"] == 100
        assert im.size == (round(6.4 * 30), round(4.8 * 30))
        info = json.loads(im.info["comment"].decode())
    assert info["params"]["v"] == 2.46 and info["initial"]["beta0"] == -0.177
    assert info["suitcase_jax_version"] == sj.__version__ and info["jax_version"]
    # the last frame differs from the first (the suitcase moved)
    with Image.open(out) as im:
        first = np.asarray(im.convert("RGB"))
        im.seek(im.n_frames - 1)
        assert np.abs(np.asarray(im.convert("RGB")).astype(int) - first).sum() > 0


def _ffmpeg() -> bool:
    from matplotlib import animation

    return animation.writers.is_available("ffmpeg")


@pytest.mark.skipif(not _ffmpeg(), reason="matplotlib finds no ffmpeg here")
def test_mp4_where_ffmpeg_exists(overturn, tmp_path):
    out = tmp_path / "run.mp4"
    M.animate(overturn, out, fps=10, dpi=30)
    assert out.stat().st_size > 1000 and b"ftyp" in out.read_bytes()[:64]


def test_follow_camera_moves_with_A(fig3):
    """The follow camera draws in the frame translating with A: the axes stay, A stays at
    x = 0, and the drawn points put back into the ground frame are the history's."""
    anim = M.animate(fig3, fps=5, dpi=30, camera="follow")
    assert anim.camera == "follow"
    lim = anim.ax.get_xlim()
    h = fig3.history
    for k in range(anim.n_frames):
        anim.draw_frame(k)
        i = anim.frame_samples[k]
        assert anim.ax.get_xlim() == lim
        np.testing.assert_allclose(
            M._get3d(anim.art.point_A)[0], [0.0, 0.0, h["r_A"][i, 2]], atol=1e-12
        )
        drawn = anim.art.drawn()
        for name in "CLR":
            np.testing.assert_allclose(drawn[name], h[f"r_{name}"][i], rtol=0, atol=1e-12)
    assert M.choose_camera(fig3, "auto") == "fixed"  # 0.76 m of travel: one view holds it
    with pytest.raises(UserError, match="camera"):
        M.choose_camera(fig3, "orbit")


def test_fixed_view_holds_the_whole_motion(overturn):
    ext = M.extents(overturn)
    for name in "ACLR":
        p = overturn.history[f"r_{name}"]
        assert np.all(p >= ext[:, 0]) and np.all(p <= ext[:, 1])
    anim = M.animate(overturn, dpi=30, camera="fixed")
    assert np.allclose(anim.ax.get_xlim(), ext[0]) and np.allclose(anim.ax.get_zlim(), ext[2])


# --------------------------------------------------------------------------- snapshots, paths
def test_snapshots_are_the_runs_events(overturn, fig3):
    mo = M.snapshot_moments(overturn)
    words = [" / ".join(m["labels"]) for m in mo]
    assert words[0].startswith("start") and "overturned" in words[-1]
    n_impacts = sum(1 for e in overturn.events if e["event"] == "touchdown" and e["impact"])
    assert sum(w.count("impact") for w in words) == n_impacts == 2
    assert any("leaves the ground" in w for w in words)
    t = overturn.history["t"]
    for m in mo:
        assert t[m["sample"]] == pytest.approx(m["t"], abs=1e-12)
    fig = M.plot_snapshots(overturn)
    assert len(fig.snapshot_artists) == len(mo) <= 8
    # fig3 has 10 instants: 8 panels, first and last kept, and the title says so
    allm = M.snapshot_moments(fig3)
    fig = M.plot_snapshots(fig3, max_panels=8)
    assert len(allm) > 8 and len(fig.snapshot_moments) == 8
    assert fig.snapshot_moments[0] == allm[0] and fig.snapshot_moments[-1] == allm[-1]
    assert f"8 of {len(allm)}" in fig._suptitle.get_text()
    assert "stable" in allm[-1]["labels"][-1] and "capture" in " ".join(allm[-1]["labels"])
    # each panel draws the pose of its instant
    for art, m in zip(fig.snapshot_artists, fig.snapshot_moments):
        np.testing.assert_array_equal(art.drawn()["R"], fig3.history["r_R"][m["sample"]])
    with pytest.raises(UserError, match="max_panels"):
        M.plot_snapshots(fig3, max_panels=1)


def test_paths_figure_draws_the_recorded_markers(fig3):
    fig = M.plot_paths(fig3)
    axes = {ax.get_label(): ax for ax in fig.axes}
    assert {"plan", "rear", "z_L", "z_R"} <= set(axes)
    plan = [ln for ln in axes["plan"].lines if ln.get_label().startswith("L ")][0]
    np.testing.assert_array_equal(plan.get_xydata(), fig3.history["r_L"][:, :2])
    zl = axes["z_L"].lines[0]
    np.testing.assert_allclose(zl.get_ydata(), fig3.history["z_L"] * 1e3)
    assert axes["rear"].xaxis_inverted()  # seen from behind: the left wheel on the left


# --------------------------------------------------------------------------- CLI and cells
def _tripwire(*a, **k):
    raise AssertionError("reached the engine")


@pytest.fixture
def no_engine(monkeypatch):
    from suitcase_jax import batch

    # where the engine package looks them up (suitcase_jax/batch/)
    monkeypatch.setattr(batch.programs, "record_program", _tripwire)
    monkeypatch.setattr(batch.history, "program", _tripwire)


def _one_error(capsys, rc):
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def test_mp4_without_ffmpeg_is_one_error_naming_gif(no_engine, monkeypatch, tmp_path, capsys):
    from matplotlib import animation

    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    out = tmp_path / "run.mp4"
    line = _one_error(capsys, main(["simulate", "--animate", str(out)]))
    assert "ffmpeg" in line and ".gif" in line and "run.mp4" in line
    assert not out.exists()


@pytest.mark.parametrize(
    "argv,words",
    [
        (["--animate", "run.avi"], ["'avi'", ".gif", ".mp4"]),
        (["--animate", "run"], ["(no extension)"]),
        (["--animate", "run.gif", "--fps", "0"], ["--fps 0"]),
        (["--animate", "run.gif", "--speed", "-1"], ["--speed -1"]),
        (["--snapshots", "strip.xyz"], ["'xyz'"]),
        (["--paths", "nowhere/p.png"], ["'nowhere'"]),
        (["--cell", "v=1"], ["--cell", "--from"]),
    ],
)
def test_bad_animation_options_are_one_error(no_engine, tmp_path, monkeypatch, capsys, argv, words):
    monkeypatch.chdir(tmp_path)
    line = _one_error(capsys, main(["simulate", *argv]))
    for w in words:
        assert w in line, (w, line)
    assert not any(tmp_path.iterdir())


GRID = """
[sweep]
name = "cells"
tile_size = 6
[params]
l = 0.58
h = 0.553
b = 0.16
e = 0.135
f = 0.06
[initial]
omega0 = 0.0
psi0 = 0.0
[integration]
t_end = 1.0
[axes.v]
values = [0.5, 1.0, 2.46]
[axes.beta0]
values = [-0.3, -0.177]
[axes.m]
values = [5.0, 7.2]
"""


def _results(path: Path, text: str = GRID) -> object:
    """A complete results file written without the engine (fake tile results; outcome codes
    0, 1, 2, ... per flat index)."""
    import tomllib

    from suitcase_jax.io import hdf5
    from suitcase_jax.sweep import resolve_config

    cfg = resolve_config(tomllib.loads(text), out=path)
    f = hdf5.create(hdf5.partial_path(path), cfg, {})
    with f:
        for t in range(cfg.n_tiles):
            a, b = t * cfg.tile_size, min((t + 1) * cfg.tile_size, cfg.n_points)
            codes = (np.arange(a, b) % 2).astype(np.int8)  # stable, overturned, ...
            hdf5.write_tile(f, t, a, b, fake_results(b - a, outcome=codes))
    os.replace(hdf5.partial_path(path), path)
    return cfg


def test_cell_is_the_sweeps_grid_point(tmp_path):
    """The cell rebuilt from the file's resolved config has the Params the sweep ran at that
    point (sweep.grid.tile_inputs, another route), the derived damping included (m on an
    axis: c varies per cell)."""
    from suitcase_jax.sweep.cell import cell_of
    from suitcase_jax.sweep.grid import tile_inputs

    cfg = _results(tmp_path / "r.h5")
    assert cfg.resolved["params"]["c"] is None  # derived per cell
    cell = cell_of(cfg.resolved, v=2.3, beta0=-0.2, m=7.0)
    assert cell.coords == {"v": 2.46, "beta0": -0.177, "m": 7.2}
    flat = int(np.ravel_multi_index(cell.index, cfg.shape))
    params, ic = tile_inputs(cfg, flat // cfg.tile_size)
    j = flat % cfg.tile_size
    from suitcase_jax.model.params import FIELD_NAMES

    point = sj.Params(
        **{k: np.broadcast_to(getattr(params, k), (cfg.tile_size,))[j].item() for k in FIELD_NAMES}
    )
    want = {k: float(v) for k, v in point.resolved().items() if k != "flight"}
    got = {k: float(v) for k, v in cell.params.resolved().items() if k != "flight"}
    assert got == pytest.approx(want, rel=1e-15)
    assert cell.mode == "L"
    assert cell.initial == {"beta0": -0.177, "omega0": 0.0, "psi0": 0.0}
    assert float(ic.beta0[j]) == cell.initial["beta0"]


@pytest.mark.parametrize(
    "coords,words",
    [
        ({"v": 3.5, "beta0": -0.2, "m": 5}, ["v=3.5", "0.5 .. 2.46 m/s"]),
        ({"v": 1.0, "beta0": 0.1, "m": 5}, ["beta0=0.1", "-0.3 .. -0.177 rad"]),
        ({"v": 1.0, "beta0": -0.2}, ["axis m", "5 .. 7.2"]),
        ({"v": 1.0, "beta0": -0.2, "m": 5, "e": 0.1}, ["'e'", "not an axis"]),
        ({"v": "fast", "beta0": -0.2, "m": 5}, ["v='fast'"]),
    ],
)
def test_cell_outside_the_axes_is_refused_naming_the_range(tmp_path, coords, words):
    from suitcase_jax.sweep.cell import cell_of

    cfg = _results(tmp_path / "r.h5")
    with pytest.raises(UserError) as info:
        cell_of(cfg.resolved, **coords)
    for w in words:
        assert w in str(info.value), (w, str(info.value))
    # half a cell beyond the last value is still the last cell (the map's cell edge)
    assert cell_of(cfg.resolved, v=2.46 + 0.7, beta0=-0.2, m=5).coords["v"] == 2.46


@pytest.mark.parametrize(
    "cell,words",
    [
        ("v=9,beta0=-0.2,m=5", ["v=9", "0.5 .. 2.46 m/s"]),
        ("v=1,beta0=-0.2", ["axis m"]),
        ("v=1,,m=5", ["empty item"]),
    ],
)
def test_from_with_a_bad_cell_is_one_error(no_engine, tmp_path, capsys, cell, words):
    _results(tmp_path / "r.h5")
    out = tmp_path / "a.gif"
    line = _one_error(
        capsys,
        main(["simulate", "--from", str(tmp_path / "r.h5"), "--cell", cell, "--animate", str(out)]),
    )
    for w in words:
        assert w in line, (w, line)
    assert not out.exists()


def test_from_refuses_set_and_needs_cell(no_engine, tmp_path, capsys):
    _results(tmp_path / "r.h5")
    line = _one_error(
        capsys,
        main(
            [
                "simulate",
                "--from",
                str(tmp_path / "r.h5"),
                "--cell",
                "v=1,beta0=-0.2,m=5",
                "--set",
                "v=2",
            ]
        ),
    )
    assert "--set" in line and "--from" in line
    line = _one_error(capsys, main(["simulate", "--from", str(tmp_path / "r.h5")]))
    assert "--cell" in line
    line = _one_error(
        capsys, main(["simulate", "--from", str(tmp_path / "nope.h5"), "--cell", "v=1"])
    )
    assert "nope.h5" in line


def test_from_cell_simulates_the_files_point(tmp_path, capsys, overturn):
    """End to end: --from/--cell runs the cell with the file's config (here the overturning
    Fig. 9 run), writes the snapshots, and says what the (fake) file holds there."""
    _results(tmp_path / "r.h5")
    js, snap = tmp_path / "c.json", tmp_path / "s.png"
    rc = main(
        [
            "simulate",
            "--from",
            str(tmp_path / "r.h5"),
            "--cell",
            "v=2.4,beta0=-0.18,m=7",
            "--json",
            str(js),
            "--snapshots",
            str(snap),
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0
    assert "v = 2.46, beta0 = -0.177, m = 7.2" in out and "the file's outcome there:" in out
    data = json.loads(js.read_text())
    assert data["from"]["cell"] == {"v": 2.46, "beta0": -0.177, "m": 7.2}
    assert data["from"]["results_file"] == str(tmp_path / "r.h5")
    assert data["provenance"]["suitcase_jax_version"] == sj.__version__
    assert data["params"]["v"] == 2.46 and data["params"]["m"] == 7.2
    assert data["initial"]["beta0"] == -0.177
    assert data["outcome"] == overturn.outcome == "overturned"  # the same trajectory
    assert data["t_outcome"] == overturn.t_outcome
    assert snap.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_explore_reopens_a_cell(tmp_path, overturn):
    from suitcase_jax.plot import explore

    _results(tmp_path / "r.h5")
    got = explore(
        tmp_path / "r.h5", v=2.46, beta0=-0.177, m=7.2, show="snapshots", out=tmp_path / "e.png"
    )
    assert got.result.outcome == overturn.outcome and got.result.t_outcome == overturn.t_outcome
    flat = int(np.ravel_multi_index(got.cell.index, (3, 2, 2)))
    assert got.file_outcome == ("stable", "overturned")[flat % 2]
    assert got.agrees == (got.file_outcome == "overturned")
    assert "cell v = 2.46, beta0 = -0.177, m = 7.2" in got.view._suptitle.get_text()
    assert (tmp_path / "e.png").stat().st_size > 5000
    with pytest.raises(UserError, match="show="):
        explore(tmp_path / "r.h5", v=1, beta0=-0.2, m=5, show="movie")


def test_a_click_on_the_map_opens_the_clicked_cell(tmp_path, overturn):
    """explore_on_click with a synthetic mouse event (no interactive backend is needed to
    deliver one): the map's |beta0| axis is mapped back to the file's negative beta0."""
    import matplotlib.pyplot as plt
    from matplotlib.backend_bases import MouseEvent

    from suitcase_jax.plot import clicks_supported, explore_on_click

    _results(tmp_path / "r.h5")
    fig, ax = plt.subplots()
    ax.set_xlim(0.3, 3.0)
    ax.set_ylim(0.0, 0.4)  # drawn as |beta0|
    assert not clicks_supported(fig)  # Agg (the tests' backend) draws images only
    opened = []
    explore_on_click(
        ax, tmp_path / "r.h5", abs_y=True, sel={"m": 7.2}, show="paths", on_open=opened.append
    )
    x, y = ax.transData.transform((2.4, 0.18))
    fig.canvas.callbacks.process(
        "button_press_event", MouseEvent("button_press_event", fig.canvas, x, y, button=1)
    )
    assert len(opened) == 1
    assert opened[0].cell.coords == {"v": 2.46, "beta0": -0.177, "m": 7.2}
    assert opened[0].result.t_outcome == overturn.t_outcome
    # a click beyond the axes' cells is refused on the map's title, nothing opened
    x, y = ax.transData.transform((2.95, 0.01))
    fig.canvas.callbacks.process(
        "button_press_event", MouseEvent("button_press_event", fig.canvas, x, y, button=1)
    )
    assert len(opened) == 1 and "outside the file's axis beta0" in ax.get_title()
