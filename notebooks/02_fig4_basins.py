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
# the paper's simplified model without the no-wheel state N (`flight = false`), one map of
# initial tilt |β0| against towing speed v per value of f.
#
# `SIZE = "full"` runs the config as shipped (3 × 32 × 32 trajectories, written to
# `results/notebooks/fig4_full.h5`; an existing complete file of the same config is reused, a
# partial one resumed). `SIZE = "tiny"` keeps the config's f values but shrinks v and β0 to
# 3 points each and the time limit to 2 s — a smoke test, not physics.
#
# The paper: the attractive region lies below the boundary line and the repelling region
# above it; increasing f makes the repelling region grow; for some f the boundary has a loop
# (a larger β0 can be stable where a smaller one is not).

# %%
import os
from pathlib import Path

SIZE = os.environ.get("SUITCASE_NOTEBOOK_SIZE", "full")  # "tiny" (tests) or "full"
assert SIZE in ("tiny", "full"), f"SUITCASE_NOTEBOOK_SIZE={SIZE!r}: use tiny or full"

import matplotlib.pyplot as plt
import numpy as np

import suitcase_jax as sj
import suitcase_jax.plot as sp
from suitcase_jax.sweep import load_config, notebook_output_dir, run_or_reuse

REPO = Path(sj.__file__).resolve().parents[1]  # the checkout (editable install)
CONFIG = REPO / "sweeps" / "fig4.toml"
OUT = notebook_output_dir(SIZE, "nb02")  # tiny: a temporary folder

# tiny: 8 lanes per batch and one 3 x 3 map per tile, the shapes the other notebooks' tiny
# runs use too, so that they share compiled code (every new shape compiles on CPU)
TINY = {"axes.v.num": 3, "axes.beta0.num": 3, "integration.t_end": 2.0,
        "integration.batch_size": 8, "sweep.tile_size": 9}
cfg = load_config(CONFIG, TINY if SIZE == "tiny" else None, out=OUT / f"fig4_{SIZE}.h5")
print(f"SIZE = {SIZE}: {CONFIG.name}, grid {dict(zip(cfg.axis_names, cfg.shape))}, "
      f"t_end = {cfg.resolved['integration']['t_end']} s -> {cfg.out}")

# %%
# tiny: always recompute; otherwise reuse a complete file of the same config and resume a
# partial one (a file from a different config is refused: delete it)
result = run_or_reuse(cfg, fresh=SIZE == "tiny", progress=SIZE == "full")
ds = sp.open_results(result.path)

# %% [markdown]
# ## One map per f
#
# Colours: one per outcome (light green stable; in the three-state variant a run that would
# need the no-wheel state ends `flight_excluded`, light blue). The dark blue line is the
# stable/unstable boundary.

# %%
f_values = ds["f"].values
fig, axes = plt.subplots(1, len(f_values), figsize=(4.2 * len(f_values), 4.0),
                         layout="constrained", sharey=True, squeeze=False)
for ax, f in zip(axes[0], f_values):
    sp.plot_basin(ds, f=f, abs_y=True, ax=ax, legend=(ax is axes[0][0]))
plt.show()

# %% [markdown]
# ## All boundaries in one figure (the Fig. 4 layout)

# %%
f_with_boundary = [f for f in ds["f"].values
                   if sp.boundary_crossings(ds, f=f, abs_y=True).counts.any()]
ax = sp.plot_boundaries(ds, by="f", abs_y=True, legend=bool(f_with_boundary))
if len(f_with_boundary) < ds.sizes["f"]:
    missing = [f"{f:g}" for f in ds["f"].values if f not in f_with_boundary]
    ax.text(0.02, 0.02, f"no boundary in the computed range for f = {', '.join(missing)} m",
            transform=ax.transAxes, fontsize="small", va="bottom")
ax.set_title("Fig. 4 geometry, three-state variant: stability boundaries")
ax.figure.savefig(OUT / "02_fig4_basins_main.png", dpi=120)
plt.show()

# %% [markdown]
# ## The trend in numbers
#
# The stable fraction of each map (share of its (v, β0) cells that end with both wheels on the
# ground), the boundary crossings per speed (more than one crossing at a speed is a loop or a
# multi-valued boundary), and whether the stable fraction falls as f grows, as the paper says.

# %%
frac = sp.stable_fraction(ds, along="f")
for f, fr, n in zip(frac["f"].values, frac.values, frac["n_cells"].values):
    b = sp.boundary_crossings(ds, f=f, abs_y=True)
    multi = b.x[b.counts > 1]
    print(f"f = {f:g} m: stable fraction {fr:.2f} of {int(n)} cells; "
          f"speeds with more than one crossing: {np.round(multi, 2).tolist() or 'none'}")
steps = np.diff(frac.values)
trend = ("falls" if np.all(steps <= 0) and steps.sum() < 0 else
         "does not change" if np.all(steps == 0) else
         "rises" if np.all(steps >= 0) else "is not monotonic")
print(f"paper: the repelling region grows with f. Here the stable fraction {trend} with f"
      + ("  [tiny grid: not meaningful]" if SIZE == "tiny" else "."))
