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
# # 6 · Design charts: critical speed v*(e, f) and basin fraction, with h in small multiples
#
# The Fig. 9 suitcase (l = 0.58 m, b = 0.16 m, m = 7.2 kg; `sweeps/design_ef.toml`) with its
# centre of mass moved: e along the suitcase from the axle, f normal to it, and the towing
# height h as a third parameter (one panel per h).
#
# * **Critical speed v\*(e, f)**: the lowest towing speed at which the perturbation
#   β0 = −0.15 rad (state L, Ω0 = 0) is no longer survived. A coarse scan over a speed grid
#   finds the first non-stable speed of each design; the bracket below it is bisected in v
#   (`suitcase_jax.basins.design.critical_speed`: all designs in one engine batch per round).
#   Designs not survived at the lowest speed of the grid, or survived up to the highest, are
#   marked (v\* below / above the range).
# * **Basin fraction** at v = 1.5 m/s: the share of a set of initial tilts β0 (Ω0 = 0) that end
#   in straight rolling (`design.basin_fraction`).
#
# The paper (Sec. 4–6): larger e or f shrinks the domain of attraction, so v\* should fall and
# the fraction should drop towards large e and f.
#
# `SIZE = "full"`: 6 × 6 designs per h, three h (0.45, 0.50 and the Fig. 9 suitcase's 0.553 m),
# 12 scan speeds from 0.5 to 6 m/s (at the lower towing heights v\* lies well above the
# Fig. 9 range of 3 m/s), v\* to 0.02 m/s, 8 tilts, the config's 10 s (about a minute on 2
# cores; saved to `results/notebooks/design_charts_full.nc` and reused). `SIZE = "tiny"` (the
# tests): 2 × 2 designs, one h, 3 speeds, 2 s — a smoke test, not physics.

# %%
import os
from pathlib import Path

SIZE = os.environ.get("SUITCASE_NOTEBOOK_SIZE", "full")  # "tiny" (tests) or "full"
assert SIZE in ("tiny", "full"), f"SUITCASE_NOTEBOOK_SIZE={SIZE!r}: use tiny or full"

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

import suitcase_jax as sj
from suitcase_jax.basins.design import ABOVE, BELOW, basin_fraction, critical_speed
from suitcase_jax.basins.engine import EngineClassifier
from suitcase_jax.sweep import load_config, notebook_output_dir

sj.configure()  # this notebook owns its kernel: float64, one CPU device per core, XLA flags

REPO = Path(sj.__file__).resolve().parents[1]
CONFIG = REPO / "sweeps" / "design_ef.toml"
OUT = notebook_output_dir(SIZE, "nb06")

S = {
    "tiny": dict(
        e=np.linspace(0.05, 0.35, 2),
        f=np.linspace(0.0, 0.12, 2),
        h=[0.553],
        v_grid=np.linspace(0.5, 2.5, 3),
        tol=0.25,
        tilts=np.linspace(-0.05, -0.3, 3),
        t_end=2.0,
    ),
    "full": dict(
        e=np.linspace(0.05, 0.35, 6),
        f=np.linspace(0.0, 0.12, 6),
        h=[0.45, 0.50, 0.553],
        v_grid=np.linspace(0.5, 6.0, 12),
        tol=0.02,
        tilts=np.linspace(-0.02, -0.4, 8),
        t_end=10.0,
    ),
}[SIZE]
V_FRACTION = 1.5
cfg = load_config(
    CONFIG,
    {
        "integration.t_end": S["t_end"],
        "integration.batch_size": 8,
        "axes.e.num": 2,
        "axes.f.num": 2,
    },
)  # axes unused: designs below
print(
    f"SIZE = {SIZE}: {len(S['e'])} x {len(S['f'])} designs x {len(S['h'])} h, "
    f"beta0 = {cfg.initial['beta0']} rad, t_end = {S['t_end']} s"
)

# %%
E, F, H = np.meshgrid(S["e"], S["f"], S["h"], indexing="ij")
designs = np.stack([E.ravel(), F.ravel(), H.ravel()], axis=1)
store = OUT / f"design_charts_{SIZE}.nc"
if SIZE != "tiny" and store.exists():
    charts = xr.open_dataset(store, engine="h5netcdf").load()
    print(f"reusing {store}")
else:
    vclf = EngineClassifier(cfg, ("e", "f", "h", "v"))  # beta0 from the config
    cs = critical_speed(vclf, designs, S["v_grid"], S["tol"])
    fclf = EngineClassifier(cfg, ("e", "f", "h", "beta0"), fixed={"v": V_FRACTION})
    frac = basin_fraction(fclf, designs, S["tilts"])
    shape = E.shape
    dims = ("e", "f", "h")
    charts = xr.Dataset(
        {
            "vstar": (
                dims,
                cs.vstar.reshape(shape),
                {
                    "units": "m/s",
                    "long_name": f"critical speed for beta0 = {cfg.initial['beta0']} rad",
                },
            ),
            "vstar_status": (
                dims,
                cs.status.reshape(shape),
                {"long_name": "-1: v* below the scan, 0: bracketed, 1: above"},
            ),
            "fraction": (
                dims,
                frac.reshape(shape),
                {
                    "units": "1",
                    "long_name": (
                        f"stable fraction of {len(S['tilts'])} tilts at v = {V_FRACTION} m/s"
                    ),
                },
            ),
        },
        coords={
            "e": ("e", S["e"], {"units": "m"}),
            "f": ("f", S["f"], {"units": "m"}),
            "h": ("h", np.asarray(S["h"], float), {"units": "m"}),
        },
        attrs={
            "v_grid": S["v_grid"],
            "tol": S["tol"],
            "tilts": S["tilts"],
            "trajectories": vclf.n_trajectories + fclf.n_trajectories,
        },
    )
    print(
        f"{vclf.n_trajectories} trajectories for v* ({cs.rounds} bisection rounds), "
        f"{fclf.n_trajectories} for the fraction"
    )
    if SIZE != "tiny":
        charts.to_netcdf(store, engine="h5netcdf")

# %% [markdown]
# ## The charts
#
# Top row: v\*(e, f), one panel per towing height h (▼: not survived even at the lowest scan
# speed, ▲: survived up to the highest). Bottom row: the basin fraction at v = 1.5 m/s.

# %%
nh = charts.sizes["h"]
fig, axs = plt.subplots(
    2,
    nh,
    figsize=(4.2 * nh + 1.2, 7.2),
    layout="constrained",
    squeeze=False,
    sharex=True,
    sharey=True,
)
vmin, vmax = float(S["v_grid"][0]), float(S["v_grid"][-1])
for j, h in enumerate(charts["h"].values):
    c = charts.sel(h=h)
    m1 = axs[0, j].pcolormesh(
        c["e"], c["f"], c["vstar"].T, cmap="viridis", vmin=vmin, vmax=vmax, shading="nearest"
    )
    st = c["vstar_status"].values
    for code, mark in ((BELOW, "v"), (ABOVE, "^")):
        ie, jf = np.nonzero(st == code)
        axs[0, j].plot(c["e"].values[ie], c["f"].values[jf], mark, color="k", ms=7, ls="none")
    m2 = axs[1, j].pcolormesh(
        c["e"], c["f"], c["fraction"].T, cmap="RdYlGn", vmin=0, vmax=1, shading="nearest"
    )
    axs[0, j].set_title(f"h = {h:g} m", fontsize="medium")
    axs[1, j].set_xlabel("e [m]")
axs[0, 0].set_ylabel("f [m]")
axs[1, 0].set_ylabel("f [m]")
fig.colorbar(m1, ax=axs[0, :], label="critical speed v* [m/s]")
fig.colorbar(m2, ax=axs[1, :], label=f"stable fraction at v = {V_FRACTION} m/s")
fig.suptitle(
    f"Fig. 9 suitcase, beta0 = {cfg.initial['beta0']} rad"
    + ("  [tiny: smoke test]" if SIZE == "tiny" else ""),
    fontsize="medium",
)
fig.savefig(OUT / "06_design_charts_main.png", dpi=110)
plt.show()

# %% [markdown]
# ## The trend in numbers
#
# Per towing height h: mean v\* (over the bracketed designs; the number of designs with v\*
# above the scan in brackets) and mean fraction per e and per f: the paper expects both to fall
# with e and with f.

# %%
for h in charts["h"].values:
    c = charts.sel(h=h)
    for name in ("e", "f"):
        other = "f" if name == "e" else "e"
        vs = c["vstar"].mean(other, skipna=True).values  # NaN where not bracketed
        above = (c["vstar_status"] == ABOVE).sum(other).values
        fr = c["fraction"].mean(other).values
        print(
            f"h = {h:g} m, along {name}: mean v* {np.round(vs, 2).tolist()} m/s "
            f"(above the scan: {above.tolist()}), mean fraction {np.round(fr, 2).tolist()}"
            + ("  [tiny: not meaningful]" if SIZE == "tiny" else "")
        )
