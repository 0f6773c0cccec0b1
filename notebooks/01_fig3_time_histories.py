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
# # 1 · The paper's Fig. 3: time histories of one trajectory
#
# One trajectory of the paper's Fig. 3 suitcase (l = 0.58 m, h = 0.553 m, b = 0.16 m,
# e = 0.3 m, f = 0.1 m, m = 5 kg, towed at v = 1 m/s), started in state L (left wheel
# rolling, right wheel lifted) with tilt β0 = −0.2 rad, tilt rate Ω0 = 0 and ψ0 = 0.1 rad —
# the paper's initial condition in its L-state coordinates (docs/model.md §4 (v4): the pose is
# Rz(ψ0)·Rot(a_L, β0), so the heading starts at about 0.1 − 0.92·0.2 ≈ −0.08 rad). The
# geometry is that of `suitcase_jax.Params`' defaults, written out below so that the notebook
# does not depend on them; the contact damping is the model's default
# (docs/model.md §3, v4: ζ = 0.2).
# No sweep config is involved: this is a single `simulate` call.
#
# `SIZE` (environment variable `SUITCASE_NOTEBOOK_SIZE`) only changes the simulated time
# limit: `"tiny"` stops at 2 s (for the tests), `"full"` uses the model's default 20 s. The
# trajectory usually ends well before either limit, as soon as its outcome is decided.

# %%
import os
import tempfile
from pathlib import Path

SIZE = os.environ.get("SUITCASE_NOTEBOOK_SIZE", "full")  # "tiny" (tests) or "full"
assert SIZE in ("tiny", "full"), f"SUITCASE_NOTEBOOK_SIZE={SIZE!r}: use tiny or full"

import matplotlib.pyplot as plt
import numpy as np

import suitcase_jax as sj
import suitcase_jax.plot as sp

sj.configure()  # this notebook owns its kernel: float64, one CPU device per core, XLA flags

# outputs (figures) go to $SUITCASE_NOTEBOOK_OUT, else a temp dir (tiny) or results/notebooks
REPO = Path(sj.__file__).resolve().parents[1]  # the checkout (editable install)
OUT = Path(
    os.environ.get("SUITCASE_NOTEBOOK_OUT")
    or (
        tempfile.mkdtemp(prefix="suitcase_nb01_")
        if SIZE == "tiny"
        else REPO / "results" / "notebooks"
    )
)
OUT.mkdir(parents=True, exist_ok=True)
print(f"SIZE = {SIZE}, outputs in {OUT}")

# %%
FIG3 = dict(l=0.58, h=0.553, b=0.16, e=0.3, f=0.1, m=5.0, v=1.0)  # paper, Fig. 3 caption
INITIAL = dict(mode="L", beta0=-0.2, omega0=0.0, psi0=0.1)
params = sj.Params(**FIG3, t_end=2.0 if SIZE == "tiny" else sj.Params().t_end)

res = sj.simulate(params, **INITIAL, record=True)
print(res)
print(f"contact damping zeta = {float(params.zeta):g} (c = {res.params['c']:.1f} N s/m)")

# %% [markdown]
# ## Time histories (the Fig. 3 layout)
#
# Row 1: tilt β, tilt rate Ω and heading χ. β and Ω are the coordinates of the one-wheel
# states L and R (solid), 0 in B, and drawn dashed in flight (N), where they are computed from
# the pose: the tilt, in the coordinates of the state the flight started from (here L), of
# the one-wheel pose that a capture into that state would give;
# row 2: the wheel heights z_L, z_R in mm (negative: the contact spring is compressed);
# row 3: the motion state (B both wheels, L / R one wheel rolling, N no wheel rolling — a wheel
# may still be pressed into its contact spring in N).

# %%
fig = sp.plot_history(
    res,
    shade_all=True,
    title=f"Fig. 3 case: outcome {res.outcome} "
    + ("" if np.isnan(res.t_outcome) else f"at t = {res.t_outcome:.3f} s"),
)
fig.savefig(OUT / "01_fig3_time_histories_main.png", dpi=120)
plt.show()

# %% [markdown]
# ## Event log
#
# Touch-downs (an *impact* when the wheel arrives faster than `v_capture`), releases (a free
# wheel leaving its contact spring), lift-offs (a rolling wheel whose normal force reaches
# zero), captures (a resting free wheel becomes rolling) and the outcome.

# %%
WHEEL = {"L": "left", "R": "right"}


def describe_event(ev):
    t = f"t = {ev['t']:7.4f} s"
    kind = ev["event"]
    if kind == "touchdown":
        what = "impact" if ev["impact"] else "touch-down (slow, no impact)"
        return f"{t}  {WHEEL[ev['wheel']]} wheel {what}, ż = {ev['zdot']:+.3f} m/s"
    if kind == "release":
        return f"{t}  {WHEEL[ev['wheel']]} wheel leaves its contact spring"
    if kind == "liftoff":
        return f"{t}  {WHEEL[ev['wheel']]} wheel lifts off (state {ev['from']} -> {ev['to']})"
    if kind == "capture":
        return f"{t}  capture: state -> {ev['to']}"
    return f"{t}  {kind}"


for ev in res.events:
    print(describe_event(ev))

# %% [markdown]
# ## What happens
#
# The paper describes its Fig. 3 as: the suitcase rolls on its left wheel, then the right wheel
# has an impact while the left wheel is already on the ground, and at last both wheels are on
# the ground. The cell below derives the corresponding statements from this run's history and
# event log (nothing is typed in by hand), so the reading stays true if the model changes.

# %%
h = res.history
t = h["t"]


def on_ground(wheel, when):
    """Whether the wheel is on the ground (rolling, z = 0, or pressed into its spring, z < 0)."""
    return bool(np.interp(when, t, h[f"z_{wheel}"]) <= 1e-9)


impacts = [ev for ev in res.events if ev["event"] == "touchdown" and ev["impact"]]
liftoffs = [ev for ev in res.events if ev["event"] == "liftoff"]
segments = [(a, b, sj.STATES[c]) for a, b, c in sp.state_segments(t, h["state"])]
airborne = (h["z_L"] > 1e-9) & (h["z_R"] > 1e-9)

reading = []
reading.append(
    f"The run starts in state {segments[0][2]} and stays there until "
    f"t = {segments[0][1]:.3f} s (right wheel lifted by {h['z_R'][0] * 1e3:.1f} mm)."
)
reading.append(
    "Sequence of motion states: "
    + " -> ".join(f"{s} ({b - a:.3f} s)" for a, b, s in segments)
    + (f" -> {res.final_state} (final)" if res.final_state != segments[-1][2] else "")
    + "."
)
for ev in sorted(impacts + liftoffs, key=lambda ev: ev["t"]):
    if ev["event"] == "liftoff":
        reading.append(
            f"At t = {ev['t']:.3f} s the {WHEEL[ev['wheel']]} wheel lifts off "
            f"({ev['from']} -> {ev['to']})."
        )
        continue
    other = "R" if ev["wheel"] == "L" else "L"
    reading.append(
        f"At t = {ev['t']:.3f} s the {WHEEL[ev['wheel']]} wheel hits the ground "
        f"(|ż| = {abs(ev['zdot']):.3f} m/s); the {WHEEL[other]} wheel is "
        f"{'on' if on_ground(other, ev['t']) else 'off'} the ground at that moment."
    )
reading.append(
    f"Impacts: left {res.impacts['L']}, right {res.impacts['R']}; "
    f"both wheels in the air for {airborne.sum() * float(params.dt):.3f} s in total; "
    f"largest roll {np.degrees(res.max_roll):.1f} deg, "
    f"largest heading {np.degrees(res.max_heading):.1f} deg."
)
both_down = res.outcome == "stable" and res.final_state == "B"
reading.append(
    f"Outcome: {res.outcome}"
    + ("" if np.isnan(res.t_outcome) else f" at t = {res.t_outcome:.3f} s")
    + f", final state {res.final_state}: it "
    + (
        "ends with both wheels on the ground."
        if both_down
        else "does NOT end with both wheels on the ground."
    )
)

first_R = next((ev for ev in impacts if ev["wheel"] == "R"), None)
checks = {"it rolls on the left wheel first": segments[0][2] == "L"}
if first_R is not None:
    after = t >= first_R["t"]
    rise = max(0.0, float(h["z_L"][after].max()) * 1e3)
    checks["the left wheel is on the ground at the right wheel's first impact"] = on_ground(
        "L", first_R["t"]
    )
    checks[f"the left wheel then stays on the ground (it rises by up to {rise:.1f} mm)"] = (
        rise < 1e-6
    )
else:
    checks["the right wheel has an impact"] = False
checks["it ends with both wheels on the ground"] = both_down
reading.append(
    "The paper's reading, point by point: "
    + "; ".join(f"{what}: {'yes' if ok else 'no'}" for what, ok in checks.items())
    + "."
)
print("\n".join(f"- {line}" for line in reading))
