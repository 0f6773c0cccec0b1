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
# # 7 · The edge state of the Fig. 9 suitcase
#
# Between the starts that end in straight rolling and those that fall lies the basin boundary.
# Edge tracking (`suitcase_jax.basins.edge`, docs/basins_edge.md) bisects between a stable and
# a falling start until they are 1e-11 apart, follows the pair until it separates, bisects
# again between the current states of the pair, and so on: the result is a long trajectory on
# the boundary, which converges to the boundary's own attractor, the **edge state**.
#
# `SIZE = "full"`: the quick-start map (`sweeps/quick.toml`, 12 × 12) and 20 s of edge
# trajectory at v = 1.5 m/s (1–1.5 min on 2 busy cores; the track is kept in
# `results/notebooks/edge_v1.5_full.npz` and reused). `SIZE = "tiny"` (the tests): a 3 × 3 map and
# a short, coarse track (eps = 1e-6, 0.5 s): it shows the machinery, not the edge state.

# %%
import os
from pathlib import Path

SIZE = os.environ.get("SUITCASE_NOTEBOOK_SIZE", "full")  # "tiny" (tests) or "full"
assert SIZE in ("tiny", "full"), f"SUITCASE_NOTEBOOK_SIZE={SIZE!r}: use tiny or full"

import matplotlib.pyplot as plt
import numpy as np

import suitcase_jax as sj
from suitcase_jax.basins import edge as E
from suitcase_jax.plot import plot_basin
from suitcase_jax.sweep import load_config, notebook_output_dir, run_or_reuse

sj.configure()  # this notebook owns its kernel: float64, one CPU device per core, XLA flags

REPO = Path(sj.__file__).resolve().parents[1]
OUT = notebook_output_dir(SIZE, "nb07")
TINY = SIZE == "tiny"
V = 1.5  # m/s: a speed where the Fig. 9 boundary is sharp
BRACKET = (-0.166, -0.192)  # beta0: stable, jackknifes (a 16-point line at v = 1.5)

# %% [markdown]
# ## The map

# %%
over = (
    {"axes.v.num": 3, "axes.beta0.num": 3, "integration.t_end": 2.0, "integration.batch_size": 8}
    if TINY
    else None
)
cfg = load_config(REPO / "sweeps" / "quick.toml", over, out=OUT / f"quick_{SIZE}.h5")
res = run_or_reuse(cfg, fresh=TINY, progress=not TINY)

# %% [markdown]
# ## Edge tracking at v = 1.5 m/s

# %%
params = sj.Params(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2, v=V, dt=1e-3, t_end=10.0)
system = E.SuitcaseSystem(params, "L", classify_time=15.0)
opts = (
    dict(eps=1e-6, delta=1e-3, horizon=1.5, t_total=0.5)
    if TINY
    else dict(eps=1e-11, delta=1e-3, horizon=10.0, t_total=20.0)
)
cache = OUT / f"edge_v{V}_{SIZE}.npz"
if cache.exists() and not TINY:
    track = E.load_track(cache)
    beta_star = float(np.load(cache)["beta_star"])
else:
    a, b, (ba, bb, rounds, n) = E.bisect_start(system, *BRACKET, 1e-15 if not TINY else 1e-7)
    beta_star = 0.5 * (ba + bb)
    track = E.edge_track(system, a, b, **opts, progress=print)
    E.save_track(cache, track, beta_star=beta_star)
hist, events = E.history_of(system, track.states)
print(
    f"beta0* = {beta_star:.15f}; {len(track.segments)} segments, {track.t[-1]:.2f} s on "
    f"the edge, {track.bisections} bisection rounds ({track.classified} trajectories)"
)

# %% [markdown]
# ## What it converges to
#
# Releases of the left wheel (its contact element leaving the ground) are the Poincaré
# section; a periodic edge state has a constant time between every m-th of them (m crossings
# per period).  The unstable multiplier of the return map is measured from the exponential
# separation of a pair started 1e-11 apart on the edge, followed beyond delta (`pair_growth`):
# the largest distance in each period grows by μ per period (`pair_multiplier`, where it is
# between 1e-3 and 5e-2), and, for comparison, by finite differences on the
# section during tracking (`section_multiplier`).  Below ~1e-4 the pair's distance is
# dominated by jumps at impacts (event location with a fixed number of iterations), see
# docs/basins_edge.md.

# %%
per = E.periodicity(hist["t"], events, event="release", wheel="L", tail=0.6)
seg = track.segments[-1]  # the last restart's pair, followed beyond delta
lam, t_pair, d_pair = E.pair_growth(system, seg.states[0], seg.states_b[0], 1.0 if TINY else 4.0)
periodic = per["n"] >= 2 and per["spread"] < 1e-2
if periodic:
    mu, M = E.pair_multiplier(t_pair, d_pair, per["period"])
    mu_s, _ = E.section_multiplier(system, track, wheel=0, per_period=per["m"])
    print(
        f"period {per['period']:.4f} s ({per['m']} section crossing(s) per period, relative "
        f"spread {per['spread']:.1e} over {per['n']} periods)"
    )
    print(
        f"unstable multiplier: {mu:.2f} (largest pair distance per period, growth in "
        f"1e-3 .. 5e-2; maxima {np.round(M, 5).tolist()}), {mu_s:.2f} (section, during "
        "tracking)"
    )
    orbit = E.describe_orbit(hist, events, float(per["times"][-per["m"] - 1]), per["period"])
    print(
        f"roll {np.degrees(orbit['roll_range'][0]):.2f} .. "
        f"{np.degrees(orbit['roll_range'][1]):.2f} deg, heading "
        f"{np.degrees(orbit['heading_range'][0]):.2f} .. "
        f"{np.degrees(orbit['heading_range'][1]):.2f} deg"
    )
    print("states over one period:", orbit["states"])
    print("events over one period:", orbit["events"])
else:
    print(
        f"no periodic orbit found on the section ({per['n']} periods, spread "
        f"{per['spread']}); lambda = {lam}"
    )

# %%
fig = plt.figure(figsize=(12, 6.4), layout="constrained")
left, right = fig.subfigures(1, 2, width_ratios=[1, 1.6])
ax = left.subplots()
plot_basin(res.path, ax=ax, abs_y=True)
(star,) = ax.plot(
    [V], [abs(beta_star)], marker="*", ms=14, color="k", ls="none", label="edge start"
)
ax.legend(
    handles=[*ax.get_legend().legend_handles, star],
    loc="lower left",
    ncol=2,
    bbox_to_anchor=(0.0, 1.01),
    fontsize="small",
    frameon=False,
    borderaxespad=0.0,
)
E.plot_edge(
    track,
    hist,
    fig=right,
    title=f"edge trajectory, v = {V} m/s",
    period=per["period"] if periodic else None,
)
fig.savefig(OUT / "07_edge_state_main.png", dpi=110)
plt.show()
