"""Basin maps: cell colours, orientation, legends, axis selection and errors."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.colors import to_rgba

from suitcase_jax.errors import UserError
from suitcase_jax.outcomes import OUTCOMES
from suitcase_jax.plot import (
    FILL_COLOR,
    default_axes,
    open_results,
    outcome_color,
    plot_basin,
    select_2d,
)
from suitcase_jax.plot.synthetic import synthetic_results

V = np.linspace(0.5, 2.25, 8)
B = -np.linspace(0.0, 0.5, 11)  # signed, as in state L starts (beta0 < 0 lifts the free wheel)


def _rule(v, beta0):
    out = np.where(np.abs(beta0) < 0.3 - 0.05 * v, 0, 1)
    out[7, 10] = 2  # jackknifed
    out[0, 9] = 3  # undecided
    out[3, 8] = 4  # nonfinite
    out[5, 7] = 5  # flight_excluded
    out[4, 5] = 6  # chatter
    out[6, 4] = 7  # unresolved
    out[2, 6] = -1  # not computed
    return out


@pytest.fixture
def ds():
    return synthetic_results({"v": V, "beta0": B}, _rule)


def _pixel(ax, x, y):
    """RGBA (0..1) of the rendered canvas at data point (x, y)."""
    fig = ax.figure
    fig.canvas.draw()
    buf = np.asarray(fig.canvas.buffer_rgba())
    px, py = ax.transData.transform((x, y))
    row = int(round(buf.shape[0] - py))
    return buf[row, int(round(px))] / 255.0


def test_outcome_colours_are_fixed_and_distinct():
    rgba = [outcome_color(n) for n in OUTCOMES]
    assert len(set(rgba)) == len(OUTCOMES)
    assert to_rgba(FILL_COLOR) not in rgba
    assert [outcome_color(i) for i in range(len(OUTCOMES))] == rgba
    assert outcome_color(-1) == to_rgba(FILL_COLOR)
    with pytest.raises(ValueError, match="bogus"):
        outcome_color("bogus")


def test_image_cells_have_their_outcome_colour(ds):
    ax = plot_basin(ds, abs_y=True, boundary=False)
    arr = np.asarray(ax.images[-1].get_array())
    codes = ds["outcome"].values  # [iv, ib], beta0 descending -> |beta0| ascending
    assert arr.shape[:2] == (B.size, V.size)
    for iv in range(V.size):
        for ib in range(B.size):
            row = ib  # B is 0, -0.05, ..., -0.5: row ib of the |beta0| image is |B[ib]|
            np.testing.assert_allclose(
                arr[row, iv],
                outcome_color(int(codes[iv, ib])),
                err_msg=f"cell v={V[iv]}, beta0={B[ib]}",
            )


def test_rendered_pixels_follow_the_axes(ds):
    """Orientation and extent: the pixel at a cell centre shows that cell's colour."""
    ax = plot_basin(ds, abs_y=True, boundary=False, legend=False)
    codes = ds["outcome"].values
    for iv, ib in [(0, 0), (7, 10), (0, 9), (3, 8), (5, 7), (2, 6), (6, 5), (1, 2)]:
        got = _pixel(ax, V[iv], abs(B[ib]))
        np.testing.assert_allclose(
            got,
            outcome_color(int(codes[iv, ib])),
            atol=2 / 255,
            err_msg=f"pixel at v={V[iv]}, |beta0|={abs(B[ib])}",
        )
    assert ax.get_ylim()[0] < 0.0 < 0.05 and ax.get_ylim()[1] > 0.5
    assert "[m/s]" in ax.get_xlabel() and "v" in ax.get_xlabel()
    assert "|β₀|" in ax.get_ylabel() and "[rad]" in ax.get_ylabel()


def test_signed_axis_keeps_its_sign(ds):
    ax = plot_basin(ds, boundary=False, legend=False)
    lo, hi = ax.get_ylim()
    assert lo < -0.5 and hi > 0.0 - 1e-9
    np.testing.assert_allclose(_pixel(ax, V[7], B[10]), outcome_color("jackknifed"), atol=2 / 255)
    assert "|" not in ax.get_ylabel()


def test_non_uniform_grid(ds):
    v = np.array([0.2, 0.3, 0.5, 1.0, 2.0])
    b = np.array([0.0, 0.05, 0.1, 0.2, 0.4])
    d = synthetic_results({"v": v, "beta0": b}, lambda v, beta0: np.where(beta0 < 0.15, 0, 1))
    ax = plot_basin(d, boundary=False, legend=False)
    for iv in range(v.size):
        for ib in range(b.size):
            want = outcome_color("stable" if b[ib] < 0.15 else "overturned")
            np.testing.assert_allclose(_pixel(ax, v[iv], b[ib]), want, atol=2 / 255)


def test_colours_follow_flag_meanings_not_codes():
    d = synthetic_results({"v": V, "beta0": B}, lambda v, beta0: np.where(beta0 > -0.2, 1, 0))
    d["outcome"].attrs["flag_values"] = np.array([0, 1], np.int8)
    d["outcome"].attrs["flag_meanings"] = "overturned stable"  # code 1 means stable here
    ax = plot_basin(d, abs_y=True, boundary=False)
    arr = np.asarray(ax.images[-1].get_array())
    np.testing.assert_allclose(arr[0, 0], outcome_color("stable"))
    np.testing.assert_allclose(arr[-1, 0], outcome_color("overturned"))
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["stable", "overturned"]


def test_legend_names_present_outcomes_and_boundary(ds):
    ax = plot_basin(ds, abs_y=True)
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert texts == [*OUTCOMES, "not computed", "stability boundary"]
    d2 = synthetic_results({"v": V, "beta0": B}, lambda v, beta0: np.where(beta0 > -0.2, 0, 1))
    assert [t.get_text() for t in plot_basin(d2).get_legend().get_texts()] == [
        "stable",
        "overturned",
        "stability boundary",
    ]
    ax2 = plot_basin(d2, abs_y=True, legend="all")
    texts2 = [t.get_text() for t in ax2.get_legend().get_texts()]
    assert texts2[: len(OUTCOMES)] == list(OUTCOMES)
    assert "not computed" not in texts2


def test_decoded_fill_value_from_file(tmp_path, ds):
    path = tmp_path / "r.h5"
    ds.to_netcdf(path, engine="h5netcdf", encoding={"outcome": {"_FillValue": -1}})
    d = open_results(path)
    assert d["outcome"].dtype.kind == "f" and np.isnan(d["outcome"].values[2, 6])
    ax = plot_basin(d, abs_y=True, boundary=False)
    arr = np.asarray(ax.images[-1].get_array())
    np.testing.assert_allclose(arr[6, 2], to_rgba(FILL_COLOR))
    np.testing.assert_allclose(arr[0, 0], outcome_color("stable"))
    np.testing.assert_allclose(arr[10, 7], outcome_color("jackknifed"))
    d.close()


def test_default_axes_prefer_v_and_beta0():
    d = synthetic_results({"beta0": B[:3], "f": [0.1], "v": V[:4]}, lambda **g: 0 * g["v"])
    assert default_axes(d) == ("v", "beta0")
    d2 = synthetic_results({"e": [0.1, 0.2], "f": [0.1, 0.2, 0.3]}, lambda e, f: 0 * e)
    assert default_axes(d2) == ("e", "f")
    assert default_axes(d2, y="e") == ("f", "e")
    da = select_2d(d)
    assert da.dims == ("beta0", "v")


def test_other_axis_must_be_selected():
    f = np.array([0.05, 0.1, 0.15])
    d = synthetic_results(
        {"v": V, "beta0": B, "f": f}, lambda v, beta0, f: np.where(np.abs(beta0) < 0.3 - f, 0, 1)
    )
    with pytest.raises(UserError, match=r"axis 'f' has 3 values"):
        plot_basin(d)
    ax = plot_basin(d, f=0.1, abs_y=True, boundary=False)
    assert "f = 0.1 m" in ax.get_title(loc="right")
    arr = np.asarray(ax.images[-1].get_array())
    # f = 0.1: stable where |beta0| < 0.2, i.e. rows 0..3 of |beta0| = 0, 0.05, ..., 0.15
    np.testing.assert_allclose(arr[3, 0], outcome_color("stable"))
    np.testing.assert_allclose(arr[4, 0], outcome_color("overturned"))
    ax = plot_basin(d, sel={"f": 0.15}, abs_y=True, boundary=False)
    arr = np.asarray(ax.images[-1].get_array())
    np.testing.assert_allclose(arr[3, 0], outcome_color("overturned"))


@pytest.mark.parametrize(
    "kw, pattern",
    [
        ({"x": "q"}, r"axis 'q' is not in the results"),
        ({"y": "omega0"}, r"axis 'omega0'"),
        ({"sel": {"psi0": 0.1}}, r"axis 'psi0'"),
        ({"sel": {"v": 0.5}}, r"axis 'v' is drawn on the map"),
        ({"var": "nothing"}, r"variable 'nothing'"),
    ],
)
def test_bad_axis_errors_name_the_value(ds, kw, pattern):
    with pytest.raises(UserError, match=pattern):
        plot_basin(ds, **kw)


def test_selection_value_must_be_on_the_axis():
    d = synthetic_results({"v": V, "beta0": B, "f": [0.05, 0.1]}, lambda **g: 0 * g["v"])
    with pytest.raises(UserError, match=r"value 0.33 is not on axis 'f'"):
        plot_basin(d, f=0.33)


def test_two_signed_axis_needs_a_half():
    b = np.linspace(-0.3, 0.3, 13)
    d = synthetic_results(
        {"v": V, "beta0": b},
        lambda v, beta0: np.where(beta0 < -0.1, 1, np.where(beta0 > 0.2, 2, 0)),
    )
    with pytest.raises(UserError, match=r"both signs"):
        plot_basin(d, abs_y=True)
    arr_neg = np.asarray(plot_basin(d, abs_y="neg", boundary=False).images[-1].get_array())
    arr_pos = np.asarray(plot_basin(d, abs_y="pos", boundary=False).images[-1].get_array())
    assert arr_neg.shape[0] == arr_pos.shape[0] == 7
    np.testing.assert_allclose(arr_neg[-1, 0], outcome_color("overturned"))
    np.testing.assert_allclose(arr_pos[-1, 0], outcome_color("jackknifed"))
    np.testing.assert_allclose(arr_pos[0, 0], outcome_color("stable"))
