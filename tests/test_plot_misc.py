"""Time histories, measurement overlays, stable fractions and the ``plot`` CLI."""

from __future__ import annotations

import argparse

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_rgba

from suitcase_jax.cli import main as cli_main
from suitcase_jax.cli import plot as cli
from suitcase_jax.errors import UserError
from suitcase_jax.outcomes import STATES
from suitcase_jax.plot import (
    add_d0_axis,
    history_axes,
    outcome_color,
    plot_comparison,
    plot_history,
    plot_measurements,
    plot_stable_fraction,
    read_measurements,
    stable_fraction,
    state_color,
    state_segments,
)
from suitcase_jax.plot.synthetic import synthetic_results

# --- history -------------------------------------------------------------------------------


def _history():
    t = np.arange(0.0, 2.0 + 1e-9, 0.01)
    state = np.full(t.size, 1)  # L
    state[(t >= 0.4) & (t < 0.7)] = 2  # R
    state[(t >= 0.7) & (t < 0.8)] = 3  # N
    state[(t >= 0.8) & (t < 1.1)] = 1  # L
    state[t >= 1.1] = 0  # B
    one = np.isin(state, [1, 2])
    beta = np.where(one, -0.2 * np.cos(4 * t), np.nan)
    omega = np.where(one, 0.8 * np.sin(4 * t), np.nan)
    chi = 0.1 * np.exp(-t)
    z_L = np.where(np.isin(state, [0, 1]), -0.0015, 0.004)
    z_R = np.where(np.isin(state, [0, 2]), -0.0012, 0.009)
    return dict(
        t=t,
        state=state,
        beta=beta,
        omega=omega,
        psi=chi,
        chi=chi,
        z_L=z_L,
        z_R=z_R,
        N_L=np.ones_like(t),
        N_R=np.ones_like(t),
        alpha=np.zeros_like(t),
    )


def test_state_segments_match_switch_times():
    h = _history()
    seg = state_segments(h["t"], h["state"])
    assert [s[2] for s in seg] == [1, 2, 3, 1, 0]
    np.testing.assert_allclose([s[0] for s in seg], [0.0, 0.4, 0.7, 0.8, 1.1], atol=1e-9)
    np.testing.assert_allclose([s[1] for s in seg], [0.4, 0.7, 0.8, 1.1, 2.0], atol=1e-9)


def test_history_layout_three_rows_and_state_shading():
    h = _history()
    fig = plot_history(h)
    axes = history_axes(fig)
    assert set(axes) == {"beta", "omega", "chi", "z_L", "z_R", "state"}
    rows = {}
    for name, ax in axes.items():
        rows.setdefault(ax.get_subplotspec().rowspan.start, []).append(name)
    assert sorted(rows) == [0, 1, 2]
    assert rows[0] == ["beta", "omega", "chi"] and rows[1] == ["z_L", "z_R"]
    assert rows[2] == ["state"]
    # z in mm
    np.testing.assert_allclose(axes["z_R"].lines[0].get_ydata(), h["z_R"] * 1e3)
    assert "mm" in axes["z_L"].get_ylabel()
    # beta: the coordinate in L/R, 0 in B (pose Rz(psi)); in N a gap here, because this
    # synthetic history has no beta_flight (simulate's histories draw it dashed there)
    yb = axes["beta"].lines[0].get_ydata()
    assert (yb[h["state"] == 0] == 0).all() and np.isfinite(yb[h["state"] == 1]).all()
    assert np.isnan(yb[h["state"] == 3]).all() and len(axes["beta"].lines) == 1
    # shading: one span per run, starting/ending at the switch times, in the state colour
    spans = [p for p in axes["state"].patches if p.get_gid() in STATES]
    switches = h["t"][np.flatnonzero(np.diff(h["state"])) + 1]
    starts = [p.get_x() for p in spans]
    ends = [p.get_x() + p.get_width() for p in spans]
    np.testing.assert_allclose(starts, np.concatenate([[0.0], switches]), atol=1e-9)
    np.testing.assert_allclose(ends, np.concatenate([switches, [2.0]]), atol=1e-9)
    assert [p.get_gid() for p in spans] == ["L", "R", "N", "L", "B"]
    for p in spans:
        np.testing.assert_allclose(p.get_facecolor(), state_color(p.get_gid()))
    # the panels share the time axis
    assert axes["state"].get_xlim() == axes["beta"].get_xlim() == (0.0, 2.0)


def test_history_accepts_result_objects():
    class Result:
        history = _history()

    fig = plot_history(Result(), title="x")
    assert len(history_axes(fig)) == 6
    with pytest.raises(KeyError, match="state"):
        plot_history({"t": np.zeros(3)})


# --- measurements --------------------------------------------------------------------------

CSV_D0 = "# K = 100\n# d0_units = mm\nv,d0 [mm]\n0.5,26\n1.0,24\n1.5,20\n"


def test_read_measurements_d0_and_beta0(tmp_path):
    m = read_measurements(CSV_D0)
    assert m.K == 100.0 and m.d0_units == "mm"
    np.testing.assert_allclose(m.beta_abs(), [0.26, 0.24, 0.20])
    p = tmp_path / "m.csv"
    p.write_text("v,beta0\n0.5,-0.25\n2.0,-0.1\n")
    m2 = read_measurements(p, K=80.0, d0_units="cm")
    np.testing.assert_allclose(m2.beta_abs(), [0.25, 0.1])
    np.testing.assert_allclose(m2.d0_values(), [20.0, 8.0])
    with pytest.raises(UserError, match="state the proportionality K"):
        read_measurements("v,d0\n0.5,26\n").beta_abs()
    with pytest.raises(UserError, match="'beta0' or 'd0'"):
        read_measurements("v,x\n1,2\n")
    with pytest.raises(UserError, match="does not exist"):
        read_measurements(tmp_path / "nope.csv")
    with pytest.raises(UserError, match="K = -3"):
        read_measurements(CSV_D0, K=-3)


def test_secondary_axis_maps_d0_to_k_times_beta():
    fig, ax = plt.subplots()
    ax.set_ylim(0.0, 0.4)
    K = 125.0
    sec = plot_measurements(ax, CSV_D0, K=K)
    fig.canvas.draw()
    # dots sit at (v, d0/K)
    np.testing.assert_allclose(
        ax.collections[-1].get_offsets(), [[0.5, 26 / K], [1.0, 24 / K], [1.5, 20 / K]]
    )
    lo, hi = sec.get_ylim()
    np.testing.assert_allclose([lo, hi], [0.0, 0.4 * K])
    for d in sec.get_yticks():
        if lo <= d <= hi:
            y_sec = sec.transData.transform((0.0, d))[1]
            y_main = ax.transData.transform((0.0, d / K))[1]
            assert abs(y_sec - y_main) < 1e-6, d
    assert "d₀" in sec.get_ylabel() and "[mm]" in sec.get_ylabel()
    with pytest.raises(UserError):
        add_d0_axis(ax, 0.0)


def test_comparison_figure_has_map_boundary_dots_and_d0_axis():
    v = np.linspace(0.5, 2.0, 16)
    b = -np.linspace(0, 0.4, 41)
    ds = synthetic_results(
        {"v": v, "beta0": b}, lambda v, beta0: np.where(np.abs(beta0) < 0.3 - 0.05 * v, 0, 1)
    )
    ax, sec = plot_comparison(ds, CSV_D0)
    assert ax.images and sec is not None
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels[0].startswith("simulation") and labels[1].startswith("measurement")
    assert to_rgba(ax.collections[-1].get_facecolor()[0])[:3] == pytest.approx(
        to_rgba("#e31a1c")[:3]
    )


# --- stable fraction -----------------------------------------------------------------------


def test_stable_fraction_equals_counted_fraction():
    rng = np.random.default_rng(1)
    v = np.linspace(0.5, 2.0, 4)
    b = -np.linspace(0, 0.3, 7)
    f = np.array([0.05, 0.1, 0.15])
    codes = rng.integers(-1, 6, size=(v.size, b.size, f.size))
    ds = synthetic_results({"v": v, "beta0": b, "f": f}, lambda **g: codes)
    frac = stable_fraction(ds, "v")
    for i in range(v.size):
        c = codes[i]
        assert frac.values[i] == pytest.approx(np.sum(c == 0) / np.sum(c >= 0))
        assert int(frac["n_cells"].values[i]) == np.sum(c >= 0)
    fx = stable_fraction(ds, "v", exclude=("flight_excluded",))
    c = codes[0]
    assert fx.values[0] == pytest.approx(np.sum(c == 0) / np.sum((c >= 0) & (c != 5)))
    fb = stable_fraction(ds, "v", by="f")
    assert fb.dims == ("v", "f")
    assert fb.values[2, 1] == pytest.approx(
        np.sum(codes[2, :, 1] == 0) / np.sum(codes[2, :, 1] >= 0)
    )
    fs = stable_fraction(ds, "f", v=1.0)
    assert fs.values[0] == pytest.approx(np.sum(codes[1, :, 0] == 0) / np.sum(codes[1, :, 0] >= 0))
    ax = plot_stable_fraction(ds, "v", by="f")
    assert len(ax.lines) == 3
    np.testing.assert_allclose(ax.lines[1].get_ydata(), fb.values[:, 1])
    with pytest.raises(UserError, match="'q'"):
        stable_fraction(ds, "q")


# --- CLI -----------------------------------------------------------------------------------


def _parser():
    p = argparse.ArgumentParser(prog="suitcase-jax")
    cli.register(p.add_subparsers(dest="command", required=True))
    return p


@pytest.fixture
def results_file(tmp_path):
    v = np.linspace(0.2, 2.0, 10)
    b = -np.linspace(0, 0.4, 21)
    f = np.array([0.05, 0.1])
    ds = synthetic_results(
        {"f": f, "beta0": b, "v": v},
        lambda f, beta0, v: np.where(np.abs(beta0) < 0.3 - 0.05 * v - f, 0, 1),
    )
    path = tmp_path / "results.h5"
    ds.to_netcdf(path, engine="h5netcdf")
    return path


def test_cli_writes_the_basin_map(tmp_path, results_file, capsys):
    out = tmp_path / "fig.png"
    args = _parser().parse_args(
        ["plot", str(results_file), "--sel", "f=0.05", "--abs-y", "-o", str(out)]
    )
    assert args.func(args) == 0
    assert out.exists() and "wrote" in capsys.readouterr().out
    img = plt.imread(out)
    assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 400
    flat = img.reshape(-1, img.shape[2])[:, :3]
    for name in ("stable", "overturned"):
        hits = np.all(np.abs(flat - np.array(outcome_color(name)[:3])) < 2 / 255, axis=1)
        assert hits.mean() > 0.05, name
    # boundary line (dark blue) is drawn
    assert np.all(np.abs(flat - np.array(to_rgba("#08306b")[:3])) < 3 / 255, axis=1).sum() > 100


@pytest.mark.parametrize(
    "extra, pattern",
    [
        (["--x", "q", "--sel", "f=0.05"], r"axis 'q' is not in the results"),
        ([], r"axis 'f' has 2 values"),
        (["--sel", "f=0.3"], r"value 0.3 is not on axis 'f'"),
        (["--sel", "z=1"], r"axis 'z'"),
        (["--sel", "f"], r"expected NAME=VALUE"),
    ],
)
def test_cli_bad_input_is_a_user_error(tmp_path, results_file, extra, pattern):
    args = _parser().parse_args(["plot", str(results_file), *extra, "-o", str(tmp_path / "x.png")])
    with pytest.raises(UserError, match=pattern):
        args.func(args)
    assert not (tmp_path / "x.png").exists()


def test_cli_missing_file_and_main_exit_status(tmp_path, capsys):
    args = _parser().parse_args(["plot", str(tmp_path / "none.h5"), "-o", str(tmp_path / "x.png")])
    with pytest.raises(UserError, match="none.h5"):
        args.func(args)
    assert cli_main(["plot", str(tmp_path / "none.h5"), "-o", str(tmp_path / "x.png")]) == 2
    assert "none.h5" in capsys.readouterr().err
