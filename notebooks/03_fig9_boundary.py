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
# # 3 · The paper's Fig. 9: stability boundary against speed, with measurements
#
# Driven by the shipped config `sweeps/fig9.toml`: the experiment's suitcase (l = 0.58 m,
# h = 0.553 m, b = 0.16 m, e = 0.135 m, f = 0.06 m, m = 7.2 kg, full four-state model), a map
# of initial tilt |β0| against towing speed v. The blue line is the simulated boundary
# (attractive region below, repelling above), the red dots are measurements, and the right
# axis is the obstacle diameter d0 = K·|β0| that the paper uses to place them.
#
# **The measurement file `notebooks/data/fig9_measurements_example.csv` is ILLUSTRATIVE:
# invented numbers, not the paper's data** — the paper shows its red dots but gives no
# values. The file states its proportionality constant (`# K = 100`, mm per rad) in a
# comment line; swap in a real file with its own K to compare against an experiment.
#
# `SIZE = "full"` runs the config as shipped (64 × 64 trajectories, written to
# `results/notebooks/fig9_full.h5`, reused when complete, resumed when partial). `SIZE = "tiny"`:
# 3 × 3 cells and a 2 s time limit — a smoke test, not physics.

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

sj.configure()  # this notebook owns its kernel: float64, one CPU device per core, XLA flags

REPO = Path(sj.__file__).resolve().parents[1]  # the checkout (editable install)
CONFIG = REPO / "sweeps" / "fig9.toml"
MEASUREMENTS = REPO / "notebooks" / "data" / "fig9_measurements_example.csv"  # ILLUSTRATIVE
OUT = notebook_output_dir(SIZE, "nb03")  # tiny: a temporary folder

TINY = {
    "axes.v.num": 3,
    "axes.beta0.num": 3,
    "integration.t_end": 2.0,
    "integration.batch_size": 8,
}  # 8 lanes: one compiled batch shape on CPU
cfg = load_config(CONFIG, TINY if SIZE == "tiny" else None, out=OUT / f"fig9_{SIZE}.h5")
print(
    f"SIZE = {SIZE}: {CONFIG.name}, grid {dict(zip(cfg.axis_names, cfg.shape))}, "
    f"t_end = {cfg.resolved['integration']['t_end']} s -> {cfg.out}"
)

# %%
# tiny: always recompute; otherwise reuse a complete file of the same config and resume a
# partial one (a file from a different config is refused: delete it)
result = run_or_reuse(cfg, fresh=SIZE == "tiny", progress=SIZE == "full")
ds = sp.open_results(result.path)

# %% [markdown]
# ## The measurements (illustrative)

# %%
meas = sp.read_measurements(MEASUREMENTS)
print(
    f"{MEASUREMENTS.name}: {meas.v.size} points, K = {meas.K:g} {meas.d0_units}/rad "
    "(ILLUSTRATIVE data, not the paper's)"
)
for v, d0, beta in zip(meas.v, meas.d0_values(), meas.beta_abs()):
    print(f"  v = {v:4.2f} m/s   d0 = {d0:5.1f} {meas.d0_units}   |beta0| = d0/K = {beta:.3f} rad")

# %% [markdown]
# ## Simulation against measurement (the Fig. 9 layout)

# %%
ax, secax = sp.plot_comparison(ds, meas)
ax.set_title("Fig. 9 suitcase; red dots: ILLUSTRATIVE example data", fontsize="small")
ax.figure.savefig(OUT / "03_fig9_boundary_main.png", dpi=120)
plt.show()

# %% [markdown]
# ## The trend in numbers
#
# The simulated boundary β0\*(v) is the top of the lowest stable interval at each speed
# (`Boundary.edge("lowest")`). The paper: "the attractive domain is smaller for larger speeds",
# i.e. β0\* falls with v. The cell also says on which side of the simulated boundary each
# (illustrative) point lies.

# %%
b = sp.boundary_crossings(ds, abs_y=True)
edge = b.edge("lowest")
frac = sp.stable_fraction(ds, along="v")
for v, e, n, fr in zip(b.x, edge, b.counts, frac.values):
    where = (
        f"beta0* = {e:.3f} rad"
        if np.isfinite(e)
        else "stable over the whole computed range"
        if fr == 1
        else "unstable over the whole computed range"
        if fr == 0
        else "no stable-below crossing"
    )
    print(f"v = {v:4.2f} m/s: {where}" + (f" ({n} crossings)" if n > 1 else ""))
ok = np.isfinite(edge)
if ok.sum() >= 2:
    slope = np.polyfit(b.x[ok], edge[ok], 1)[0]
    print(
        f"least-squares slope of beta0*(v): {slope:+.3f} rad per m/s -> the attractive region "
        f"{'shrinks' if slope < 0 else 'does not shrink'} with speed"
    )
    below = meas.beta_abs() < np.interp(meas.v, b.x[ok], edge[ok])
    print(f"illustrative points below the simulated boundary: {int(below.sum())} of {below.size}")
else:
    print(
        "too few speeds with a boundary to tell the trend"
        + (" [tiny grid: expected]" if SIZE == "tiny" else "")
    )
print("stable fraction per speed:", np.round(frac.values, 2).tolist())

# %% [markdown]
# ## A cell of the map, opened as its trajectory
#
# What happens in one cell? `sp.explore(file, v=..., beta0=...)` re-simulates the grid point
# nearest to the given coordinates with the file's own resolved config (parameters, initial
# conditions, time limit) and shows it: `show="history"` (the Fig. 3 layout), `"snapshots"`
# (poses at the run's lift-offs, impacts, captures and outcome, like the paper's Fig. 6),
# `"paths"` (the markers A, C, L, R, like Figs. 7–8) or `"animation"` (3-D, real time). A point
# outside the file's axes is refused with their range. The star marks the cell opened here,
# near v = 2.46 m/s, β0 = −0.177 (overturning on the full map). With an interactive backend
# (`%matplotlib widget`, from ipympl) a click on the map opens the clicked cell instead; the
# plain inline backend draws images, which cannot be clicked, so the call is made directly.
# The command line does the same: `suitcase-jax simulate --from RESULTS.h5 --cell
# v=2.46,beta0=-0.177 --snapshots cell.png --animate cell.gif`.

# %%
V, BETA0 = 2.46, -0.177
ax = sp.plot_basin(ds, abs_y=True)
(star,) = ax.plot(V, abs(BETA0), marker="*", color="k", ms=14, ls="none", label="opened below")
ax.legend(
    handles=[*ax.get_legend().legend_handles, star],
    loc="lower left",
    ncol=3,
    bbox_to_anchor=(0.0, 1.01),
    fontsize="small",
    frameon=False,
    borderaxespad=0.0,
)
if sp.clicks_supported(ax.figure):
    sp.explore_on_click(ax, result.path, abs_y=True, show="snapshots")
    print("click a cell of the map to open it")
plt.show()
opened = sp.explore(result.path, v=V, beta0=BETA0, show="snapshots")
print(
    f"cell {opened.cell.label()}: the file says {opened.file_outcome}, the re-simulation "
    f"gives {opened.result.outcome} ({'agrees' if opened.agrees else 'DIFFERS'})"
)
for e in opened.result.events:
    print(
        f"  t = {e['t']:.3f} s  {e['event']}"
        + "".join(f", {k} {v}" for k, v in e.items() if k in ("wheel", "from", "to"))
    )
plt.show()

# %% [markdown]
# The same cell as an animation (real time; `speed=0.25` would play it four times slower),
# shown inline as a GIF:

# %%
anim = sp.explore(result.path, v=V, beta0=BETA0, show="animation").view
print(f"{anim.n_frames} frames at {anim.fps:g} fps, camera {anim.camera}")
anim
