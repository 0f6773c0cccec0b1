# ---
# jupyter:
#   jupytext:
#     cell_metadata_filter: -all
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 2 · The paper's Fig. 4: basins of attraction for several f (three-state variant)
#
# Driven by the shipped config `sweeps/fig4.toml`: the Fig. 4 geometry (l = 1 m, h = 0.6 m,
# b = 0.3 m, m = 10 kg, e = 0.5 m — e is not given in the paper, see the config's comment), in
# the paper's simplified model without the no-wheel state N (`flight = false`, with the v4
# rule: an instant L ↔ R switch may not add energy, and a run with more than 50 of them ends
# `chatter`), one map of initial tilt |β0| against towing speed v (to 10 m/s: this suitcase's
# speed scale d·√(g/l) is 2.5 m/s) per value of f ∈ {0.1, 0.2, 0.3}, for two families of
# initial conditions: released at rest (Ω0 = 0, the paper's figure) and thrown back towards
# the ground (Ω0 = 0.5 rad/s). The initial conditions are the paper's (docs/model.md §4, v4): ψ0 = 0
# is the L-state coordinate, not the heading.
#
# `SIZE = "full"` runs the config as shipped (3 × 2 × 24 × 24 trajectories, written to
# `results/notebooks/fig4_full.h5`; an existing complete file of the same config is reused, a
# partial one resumed). `SIZE = "tiny"` keeps the config's f and Ω0 values but shrinks v and β0
# to 3 points each and the time limit to 2 s — a smoke test, not physics.
#
# The paper: the attractive region lies below the boundary line and the repelling region
# above it; increasing f makes the repelling region grow; for some f the boundary has a loop
# (a larger β0 can be stable where a smaller one is not). The dashed line on each map is the
# static tipping angle β_tip(e, f) (where the centre of mass is highest in state L), the dotted
# one the overturn limit (|roll| = 45°) in β.

# %%
import os
from pathlib import Path

SIZE = os.environ.get("SUITCASE_NOTEBOOK_SIZE", "full")  # "tiny" (tests) or "full"
assert SIZE in ("tiny", "full"), f"SUITCASE_NOTEBOOK_SIZE={SIZE!r}: use tiny or full"

import matplotlib.pyplot as plt
import numpy as np

import suitcase_jax as sj
import suitcase_jax.plot as sp
from suitcase_jax.model.statics import beta_tip
from suitcase_jax.plot.colors import BOUNDARY_CYCLE
from suitcase_jax.sweep import load_config, notebook_output_dir, run_or_reuse

sj.configure()  # this notebook owns its kernel: float64, one CPU device per core, XLA flags

REPO = Path(sj.__file__).resolve().parents[1]  # the checkout (editable install)
CONFIG = REPO / "sweeps" / "fig4.toml"
OUT = notebook_output_dir(SIZE, "nb02")  # tiny: a temporary folder

# tiny: 8 lanes per batch and one 3 x 3 map per tile, the shapes the other notebooks' tiny
# runs use too, so that they share compiled code (every new shape compiles on CPU)
TINY = {
    "axes.v.num": 3,
    "axes.beta0.num": 3,
    "integration.t_end": 2.0,
    "integration.batch_size": 8,
    "sweep.tile_size": 9,
}
cfg = load_config(CONFIG, TINY if SIZE == "tiny" else None, out=OUT / f"fig4_{SIZE}.h5")
print(
    f"SIZE = {SIZE}: {CONFIG.name}, grid {dict(zip(cfg.axis_names, cfg.shape))}, "
    f"t_end = {cfg.resolved['integration']['t_end']} s -> {cfg.out}"
)

# %%
# tiny: always recompute; otherwise reuse a complete file of the same config and resume a
# partial one (a file from a different config is refused: delete it)
result = run_or_reuse(cfg, fresh=SIZE == "tiny", progress=SIZE == "full")
ds = sp.open_results(result.path)
P = cfg.resolved["params"]
tips = {f: abs(beta_tip(P["l"], P["h"], P["b"], P["e"], f)) for f in ds["f"].values}
print(
    "static tipping angle |beta_tip| per f: "
    + ", ".join(f"f = {f:g}: {t:.3f} rad" for f, t in tips.items())
)

# %% [markdown]
# ## One map per f and Ω0
#
# Colours: one per outcome (light green stable; in the three-state variant a run that would
# need the no-wheel state ends `flight_excluded`, light blue, and one that keeps switching
# L ↔ R ends `chatter`, lavender). The dark blue line is the stable/unstable boundary, the
# dashed line β_tip, the dotted one the overturn limit.

# %%
f_values, w_values = ds["f"].values, ds["omega0"].values
fig, axes = plt.subplots(
    len(w_values),
    len(f_values),
    figsize=(4.2 * len(f_values), 3.8 * len(w_values)),
    layout="constrained",
    sharey=True,
    squeeze=False,
)
entries = {}  # one legend for the figure: every outcome and line drawn in any of the maps
for i, w in enumerate(w_values):
    for ax, f in zip(axes[i], f_values):
        sp.plot_basin(ds, f=f, omega0=w, abs_y=True, ax=ax)
        legend = ax.get_legend()
        for handle in legend.legend_handles:
            entries.setdefault(handle.get_label(), handle)
        legend.remove()
        ax.set_title(f"f = {f:g} m, Ω0 = {w:g} rad/s", fontsize="small", loc="right")
fig.legend(
    handles=list(entries.values()),
    loc="outside upper center",
    ncol=len(entries),
    fontsize="small",
    frameon=False,
)
plt.show()

# %% [markdown]
# ## All boundaries in one figure (the Fig. 4 layout, Ω0 = 0)
#
# Each f's boundary in its colour, its β_tip as a dashed line of the same colour: where the
# boundary follows the dashed line, stability is decided by statics alone.

# %%
ds0 = ds.sel(omega0=0.0)
f_with_boundary = [f for f in f_values if sp.boundary_crossings(ds0, f=f, abs_y=True).counts.any()]
ax = sp.plot_boundaries(ds0, by="f", abs_y=True, legend=bool(f_with_boundary))
for f, color in zip(f_values, BOUNDARY_CYCLE):  # plot_boundaries' colours, in order
    if tips[f] <= float(np.abs(ds["beta0"]).max()):
        ax.axhline(tips[f], color=color, ls="--", lw=1.0)
if len(f_with_boundary) < len(f_values):
    missing = [f"{f:g}" for f in f_values if f not in f_with_boundary]
    ax.text(
        0.02,
        0.02,
        f"no boundary in the computed range for f = {', '.join(missing)} m",
        transform=ax.transAxes,
        fontsize="small",
        va="bottom",
    )
ax.set_title("Fig. 4 geometry, three-state variant, Ω0 = 0: boundaries (dashed: β_tip)")
ax.figure.savefig(OUT / "02_fig4_basins_main.png", dpi=120)
plt.show()

# %% [markdown]
# ## The trend in numbers
#
# Per map: the stable fraction (share of its (v, β0) cells that end with both wheels on the
# ground), the outcome counts, the speeds with more than one boundary crossing (a loop or a
# multi-valued boundary), how far the boundary moves with v, and whether the stable fraction
# falls as f grows, as the paper says.

# %%
for w in w_values:
    dsw = ds.sel(omega0=w)
    frac = sp.stable_fraction(dsw, along="f")
    for f, fr, n in zip(frac["f"].values, frac.values, frac["n_cells"].values):
        b = sp.boundary_crossings(dsw, f=f, abs_y=True)
        multi = b.x[b.counts > 1]
        low = b.edge("lowest")
        spread = np.nanmax(low) - np.nanmin(low) if np.isfinite(low).any() else float("nan")
        codes = dsw["outcome"].sel(f=f).values.ravel()
        counts = {sj.OUTCOMES[c]: int((codes == c).sum()) for c in np.unique(codes) if c >= 0}
        print(
            f"Ω0 = {w:g}, f = {f:g} m: stable fraction {fr:.2f} of {int(n)} cells, "
            f"boundary moves by {spread:.3f} rad over v (β_tip {tips[f]:.3f}); "
            f"more than one crossing at v = {np.round(multi, 2).tolist() or 'none'}; {counts}"
        )
    steps = np.diff(frac.values)
    trend = (
        "falls"
        if np.all(steps <= 0) and steps.sum() < 0
        else "does not change"
        if np.all(steps == 0)
        else "rises"
        if np.all(steps >= 0)
        else "is not monotonic"
    )
    print(
        f"Ω0 = {w:g}: paper: the repelling region grows with f. Here the stable fraction "
        f"{trend} with f" + ("  [tiny grid: not meaningful]" if SIZE == "tiny" else ".")
    )
