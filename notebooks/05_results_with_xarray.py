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
# # 5 · Working with a results file in xarray
#
# Every sweep writes one HDF5 file that is also a valid netCDF-4 file, so `xarray` opens it
# directly (`engine="h5netcdf"`): the swept axes are coordinates, every per-trajectory result
# (`outcome`, `t_outcome`, `max_roll`, ...) is a data variable on those axes, and the resolved
# config is a JSON attribute (docs/sweeps.md has the full layout).
#
# The file comes from the shipped quick-start config `sweeps/quick.toml` (the Fig. 9 suitcase,
# speed v × initial tilt β0): `SIZE = "full"` runs it as shipped (12 × 12, well under a
# minute, `results/notebooks/quick_full.h5`, reused when complete); `SIZE = "tiny"` runs 3 × 3
# cells with a 2 s time limit. To explore a file you already have instead, set the environment
# variable `SUITCASE_RESULTS=path/to/file.h5` (the cells below expect axes v and β0).

# %%
import json
import os
from pathlib import Path

SIZE = os.environ.get("SUITCASE_NOTEBOOK_SIZE", "full")  # "tiny" (tests) or "full"
assert SIZE in ("tiny", "full"), f"SUITCASE_NOTEBOOK_SIZE={SIZE!r}: use tiny or full"

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr

import suitcase_jax as sj
from suitcase_jax.sweep import load_config, notebook_output_dir, run_or_reuse

sj.configure()  # this notebook owns its kernel: float64, one CPU device per core, XLA flags

REPO = Path(sj.__file__).resolve().parents[1]  # the checkout (editable install)
CONFIG = REPO / "sweeps" / "quick.toml"
OUT = notebook_output_dir(SIZE, "nb05")  # tiny: a temporary folder

PATH = os.environ.get("SUITCASE_RESULTS")
if PATH is None:
    TINY = {
        "axes.v.num": 3,
        "axes.beta0.num": 3,
        "integration.t_end": 2.0,
        "integration.batch_size": 8,
    }
    cfg = load_config(CONFIG, TINY if SIZE == "tiny" else None, out=OUT / f"quick_{SIZE}.h5")
    # tiny: recompute; full: reuse / resume a file of the same config
    PATH = run_or_reuse(cfg, fresh=SIZE == "tiny", progress=SIZE == "full").path
print(f"SIZE = {SIZE}: results file {PATH}")

# %% [markdown]
# ## Open it

# %%
ds = xr.open_dataset(PATH, engine="h5netcdf")
ds

# %%
config = json.loads(ds.attrs["config"])  # the resolved config as run
print(
    "axes:",
    {a["name"]: (a["values"][0], a["values"][-1], len(a["values"])) for a in config["axes"]},
)
print(
    "fixed:",
    {k: config["params"][k] for k in ("l", "h", "b", "e", "f", "m")},
    "| t_end",
    config["integration"]["t_end"],
    "s | dt",
    ds.attrs["dt"],
    "s",
)
print(
    "provenance:",
    ds.attrs["suitcase_jax_version"],
    "| jax",
    ds.attrs["jax_version"],
    "|",
    ds.attrs["device"],
    "|",
    ds.attrs["date_created"],
)

# %% [markdown]
# ## Outcome codes and counts
#
# `outcome` is a small integer; its `flag_values` / `flag_meanings` attributes name the codes
# (CF conventions), so decode by name, never by a hard-coded number.

# %%
names = dict(
    zip(ds.outcome.attrs["flag_values"].tolist(), ds.outcome.attrs["flag_meanings"].split())
)
code = {name: c for c, name in names.items()}
counts = {name: int((ds.outcome == c).sum()) for c, name in names.items()}
print(counts, "total", int(ds.outcome.size))
by_name = ds.outcome.to_series().map(names)  # the same with pandas, one row per trajectory
print(by_name.value_counts().to_dict())

# %% [markdown]
# ## Slicing: `.sel` and `.where`
#
# `.sel` picks by coordinate value (`method="nearest"` for a value between grid points, a
# `slice` for a range in the axis' own order — β0 runs from −0.02 down to −0.4 here);
# `.where` masks the cells that fail a condition (they become NaN).

# %%
v_mid = float(ds.v[ds.sizes["v"] // 2])
column = ds.sel(v=v_mid, method="nearest")  # one speed: every beta0
print(
    f"v = {float(column.v):.2f} m/s:",
    [f"{b:+.3f}: {names[int(o)]}" for b, o in zip(column.beta0.values, column.outcome.values)],
)

small = ds.sel(beta0=slice(-0.0, -0.2))  # the smaller tilts only (descending axis)
print(
    "small tilts |beta0| <= 0.2:",
    dict(small.sizes),
    "stable share",
    float((small.outcome == code["stable"]).mean()),
)

stable = ds.outcome == code["stable"]
t_recover = ds.t_outcome.where(stable)  # time to settle in state B, stable runs only
print("mean time to settle per speed [s]:", np.round(t_recover.mean("beta0").values, 3).tolist())
share = stable.mean("beta0")
print("stable share per speed:", np.round(share.values, 2).tolist())

# %% [markdown]
# ## One diagnostic: the largest roll angle of every run
#
# `max_roll` is the largest |roll| of the axle along the trajectory (the suitcase overturns at
# π/4). xarray's `.plot()` draws it over (v, β0); cells that overturned are left blank with
# `.where`, and the bar chart counts the outcomes.

# %%
fig, (ax_map, ax_bar) = plt.subplots(
    1, 2, figsize=(11.5, 4.4), layout="constrained", gridspec_kw={"width_ratios": [1.6, 1.0]}
)
roll_deg = np.degrees(ds.max_roll).assign_attrs(long_name="largest |roll|", units="deg")
roll_deg.where(ds.outcome != code["overturned"]).plot(ax=ax_map, x="v", y="beta0", cmap="viridis")
ax_map.set_title("largest |roll| (overturned runs blank)", fontsize="small")
present = {k: v for k, v in counts.items() if v}
import suitcase_jax.plot as sp

ax_bar.bar(list(present), list(present.values()), color=[sp.outcome_color(k) for k in present])
ax_bar.set_ylabel("trajectories")
ax_bar.set_title("outcomes", fontsize="small")
fig.savefig(OUT / "05_results_with_xarray_main.png", dpi=120)
plt.show()

# %%
ds.close()
