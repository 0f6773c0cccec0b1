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
# # 4 · Design chart: where to put the centre of mass (e, f)
#
# Driven by the shipped config `sweeps/design_ef.toml`: the Fig. 9 suitcase (l = 0.58 m,
# h = 0.553 m, b = 0.16 m, m = 7.2 kg) towed at v = 1.5 m/s after an initial tilt
# β0 = −0.15 rad, for a grid of centre-of-mass positions: e along the suitcase from the axle,
# f normal to it, away from the ground. Each cell is one trajectory; the chart says which mass
# distributions recover from this perturbation. The contact damping and the inertias are derived
# per (e, f) and stored in the file.
#
# The paper (Sec. 4 and 5): increasing e or f makes the repelling region grow; the measurements
# showed e and f "play a huge role", and that the domain of attraction is large even at high
# speed when e and f are small. So the stable cells should sit at small e and small f.
#
# `SIZE = "full"`: the config as shipped (32 × 32, `results/notebooks/design_ef_full.h5`,
# reused when complete, resumed when partial). `SIZE = "medium"`: 6 × 6 with the config's time
# limit. `SIZE = "tiny"`: 3 × 3 and a 2 s time limit — a smoke test, not physics.

# %%
import os
from pathlib import Path

SIZE = os.environ.get("SUITCASE_NOTEBOOK_SIZE", "full")  # "tiny" (tests), "medium" or "full"
assert SIZE in ("tiny", "medium", "full"), f"SUITCASE_NOTEBOOK_SIZE={SIZE!r}"

import matplotlib.pyplot as plt
import numpy as np

import suitcase_jax as sj
import suitcase_jax.plot as sp
from suitcase_jax.sweep import load_config, notebook_output_dir, run_or_reuse

sj.configure()  # this notebook owns its kernel: float64, one CPU device per core, XLA flags

REPO = Path(sj.__file__).resolve().parents[1]  # the checkout (editable install)
CONFIG = REPO / "sweeps" / "design_ef.toml"
OUT = notebook_output_dir(SIZE, "nb04")  # tiny: a temporary folder

OVERRIDES = {
    "tiny": {
        "axes.e.num": 3,
        "axes.f.num": 3,
        "integration.t_end": 2.0,
        "integration.batch_size": 8,
    },  # 8 lanes: one compiled batch shape on CPU
    "medium": {"axes.e.num": 6, "axes.f.num": 6, "integration.batch_size": 8},
    "full": None,
}[SIZE]
cfg = load_config(CONFIG, OVERRIDES, out=OUT / f"design_ef_{SIZE}.h5")
print(
    f"SIZE = {SIZE}: {CONFIG.name}, grid {dict(zip(cfg.axis_names, cfg.shape))}, "
    f"t_end = {cfg.resolved['integration']['t_end']} s -> {cfg.out}"
)

# %%
# tiny: always recompute; otherwise reuse a complete file of the same config and resume a
# partial one (a file from a different config is refused: delete it)
result = run_or_reuse(cfg, fresh=SIZE == "tiny", progress=SIZE != "tiny")
ds = sp.open_results(result.path)

# %% [markdown]
# ## The design chart and the stable fraction
#
# Left: the outcome of every (e, f) cell (light green stable, salmon overturned, yellow
# jackknifed, grey undecided at the time limit). Right: the stable fraction along e (over all f)
# and along f (over all e).

# %%
fig, (ax_map, ax_frac) = plt.subplots(1, 2, figsize=(11.5, 4.6), layout="constrained")
sp.plot_basin(ds, x="e", y="f", ax=ax_map, title="")
ax_map.set_xlabel("e [m]: along the suitcase, from the axle")
ax_map.set_ylabel("f [m]: normal to the A-L-R plane")
fig.suptitle(
    f"{cfg.name}: v = {cfg.resolved['params']['v']:g} m/s, beta0 = {cfg.initial['beta0']:g} rad",
    fontsize="medium",
)
frac_e = sp.stable_fraction(ds, along="e")
frac_f = sp.stable_fraction(ds, along="f")
ax_frac.plot(frac_e["e"].values, frac_e.values, "o-", label="along e (over all f)")
ax_frac.plot(frac_f["f"].values, frac_f.values, "s-", label="along f (over all e)")
ax_frac.set_xlabel("e or f [m]")
ax_frac.set_ylabel("stable fraction")
ax_frac.set_ylim(-0.02, 1.02)
ax_frac.grid(True, lw=0.3, alpha=0.5)
ax_frac.legend(fontsize="small")
fig.savefig(OUT / "04_design_ef_main.png", dpi=120)
plt.show()

# %% [markdown]
# ## The trend in numbers
#
# Rank correlation (Spearman) between the position and the stable fraction: negative means
# fewer stable cells at larger e (or f), as the paper says.


# %%
def spearman(x, y):
    """Rank correlation, ties given their average rank (pandas' rank)."""
    import pandas as pd

    ok = np.isfinite(y)
    if ok.sum() < 3 or np.ptp(y[ok]) == 0:
        return np.nan
    rx, ry = (pd.Series(a[ok]).rank().to_numpy() for a in (x, y))
    return float(np.corrcoef(rx, ry)[0, 1])


for name, fr in (("e", frac_e), ("f", frac_f)):
    rho = spearman(fr[name].values, fr.values)
    verdict = (
        "undetermined (no variation)" if np.isnan(rho) else "falls" if rho < 0 else "does not fall"
    )
    print(
        f"stable fraction along {name}: {np.round(fr.values, 2).tolist()}; "
        f"Spearman rho = {rho:+.2f} -> it {verdict} with {name}"
        + ("  [tiny grid: not meaningful]" if SIZE == "tiny" else "")
    )
counts = {k: v for k, v in result.counts.items() if v}
print("outcomes:", counts)
