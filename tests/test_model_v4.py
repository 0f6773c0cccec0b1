"""Model v4 (docs/model.md §3-§6): psi0 vs chi0, the default damping, beta_tip, chatter."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import FIG9

import suitcase_jax as sj
from suitcase_jax.errors import UserError
from suitcase_jax.model.derived import derive
from suitcase_jax.model.geometry import heading, roll_angle
from suitcase_jax.model.params import ParamError
from suitcase_jax.model.states import LEFT, RIGHT, one_wheel_pose
from suitcase_jax.model.statics import beta_lift, beta_overturn, beta_tip
from suitcase_jax.model.transitions import (
    one_wheel_heading,
    one_wheel_psi_from_heading,
    one_wheel_start,
    one_wheel_start_heading,
)

FIG4 = dict(l=1.0, h=0.6, b=0.3, m=10.0, e=0.5)


def test_default_damping_is_v4():
    assert sj.Params().zeta == 0.2


# ----------------------------------------------------------------------------- psi0 / chi0
@pytest.mark.parametrize("geo", [{}, FIG9, {**FIG4, "f": 0.2}], ids=["fig3", "fig9", "fig4"])
def test_psi0_chi0_round_trip(geo):
    P = sj.Params(**geo)
    der = derive(P)
    rng = np.random.default_rng(1)
    for side in (LEFT, RIGHT):
        for beta, psi in rng.uniform([-0.5, -1.0], [0.5, 1.0], (6, 2)):
            chi = one_wheel_heading(der, side, beta, psi)
            # the heading is that of the pose Q = Rz(psi) Rot(a, beta) ...
            Q = one_wheel_pose(der, side, beta, psi)
            assert float(heading(Q)) == pytest.approx(float(chi), abs=1e-12)
            # ... and solving for psi from it gives psi back
            assert float(one_wheel_psi_from_heading(der, side, beta, chi)) == pytest.approx(
                psi, abs=1e-12
            )
            x = one_wheel_start_heading(P, der, side, beta, 0.3, chi)
            np.testing.assert_allclose(
                np.asarray(x), np.asarray(one_wheel_start(P, der, side, beta, 0.3, psi)), atol=1e-12
            )


@pytest.mark.parametrize("geo", [{}, FIG9, {**FIG4, "f": 0.2}], ids=["fig3", "fig9", "fig4"])
def test_psi0_zero_heading_is_first_order_in_beta0(geo):
    """psi0 = 0: chi0 = (h / sqrt(l^2 + b^2)) beta0 + O(beta0^2) (docs/model.md §4, v4).

    The factor from the geometry alone: state L turns about a_L = -rho_L/|rho_L| with
    rho_L = (-d, b, -h), |rho_L| = sqrt(l^2 + b^2); a small turn beta about a moves the axle
    e_y by beta a x e_y, whose -x component (the heading) is beta a_z = beta h / sqrt(l^2+b^2).
    """
    P = sj.Params(**geo)
    l, h, b = float(P.l), float(P.h), float(P.b)
    factor = h / math.sqrt(l**2 + b**2)
    der = derive(P)
    for side in (LEFT, RIGHT):
        for beta in (1e-4, -1e-4, 1e-3):
            chi = float(one_wheel_heading(der, side, beta, 0.0))
            assert chi / beta == pytest.approx(factor, rel=5e-3)
    # the documented values of docs/model.md §4: 0.92 (Fig. 9 suitcase), 0.57 (Fig. 4)
    if geo is FIG9:
        assert factor == pytest.approx(0.92, abs=0.005)


def test_simulate_psi0_and_chi0_agree_and_record_which():
    P = sj.Params(v=1.0, t_end=0.3)
    der = derive(P)
    chi = float(one_wheel_heading(der, LEFT, -0.2, 0.1))
    # (record=True: the compiled chunk the other simulate tests use)
    a = sj.simulate(P, mode="L", beta0=-0.2, psi0=0.1)
    b = sj.simulate(P, mode="L", beta0=-0.2, chi0=chi)
    assert a.initial["angle_given"] == "psi0" and a.initial["psi0"] == 0.1
    assert b.initial["angle_given"] == "chi0" and b.initial["chi0"] == chi
    assert (a.outcome, a.liftoffs, a.impacts) == (b.outcome, b.liftoffs, b.impacts)
    assert a.max_heading == pytest.approx(b.max_heading, abs=1e-9)
    # a different reading of the same number is a different start
    c = sj.simulate(P, mode="L", beta0=-0.2, chi0=0.1)
    assert abs(c.max_heading - a.max_heading) > 1e-3


def test_both_angles_is_an_error_naming_both():
    with pytest.raises(ParamError, match=r"psi0.*chi0"):
        sj.simulate(sj.Params(t_end=0.1), beta0=-0.1, psi0=0.0, chi0=0.0, record=False)
    with pytest.raises(ParamError, match=r"psi0.*chi0"):
        sj.run_batch(sj.Params(t_end=0.1), np.array([-0.1]), 0.0, psi0=0.0, chi0=0.0)


def test_cli_both_angles_is_one_line_error(capsys):
    from suitcase_jax.cli import main

    rc = main(["simulate", "--set", "psi0=0.1", "--set", "chi0=0.1", "--set", "t_end=0.1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "psi0" in err[0] and "chi0" in err[0]


SWEEP = """
[sweep]
name = "t"
[params]
m = 5.0
[initial]
beta0 = -0.1
{angle}
[integration]
t_end = 0.2
[axes.v]
values = [0.5, 1.0]
{axes}
"""


def test_sweep_angle_given_recorded():
    import tomllib

    from suitcase_jax.sweep.config import resolve_config
    from suitcase_jax.sweep.grid import tile_inputs

    cfg = resolve_config(
        tomllib.loads(
            SWEEP.format(angle="", axes="").replace(
                "[axes.v]", "[axes.psi0]\nvalues = [0.0, 0.1]\n[axes.v]"
            )
        )
    )
    assert cfg.angle_given == "psi0" and cfg.resolved["initial_angle"] == "psi0"
    assert tile_inputs(cfg, 0)[1].psi0.tolist() == [0.0, 0.0, 0.1, 0.1]
    cfg = resolve_config(tomllib.loads(SWEEP.format(angle="chi0 = 0.05", axes="")))
    assert cfg.angle_given == "chi0" and cfg.resolved["initial"]["chi0"] == 0.05
    assert "psi0" not in cfg.resolved["initial"]
    # default: psi0 = 0
    cfg = resolve_config(tomllib.loads(SWEEP.format(angle="", axes="")))
    assert cfg.angle_given == "psi0" and cfg.resolved["initial"]["psi0"] == 0.0
    # an override of one angle replaces the file's other one
    cfg = resolve_config(tomllib.loads(SWEEP.format(angle="psi0 = 0.1", axes="")), ["chi0=0.2"])
    assert cfg.angle_given == "chi0" and "psi0" not in cfg.resolved["initial"]


@pytest.mark.parametrize(
    "angle,axes",
    [
        ("psi0 = 0.0\nchi0 = 0.1", ""),
        ("psi0 = 0.0", "[axes.chi0]\nvalues = [0.0, 0.1]"),
    ],
)
def test_sweep_both_angles_refused(angle, axes):
    import tomllib

    from suitcase_jax.sweep.config import resolve_config

    with pytest.raises(UserError, match=r"psi0.*chi0.*both|chi0.*psi0.*both"):
        resolve_config(tomllib.loads(SWEEP.format(angle=angle, axes=axes)))


def test_shipped_paper_configs_use_psi0():
    from pathlib import Path

    from suitcase_jax.sweep.config import load_config

    root = Path(__file__).resolve().parents[1] / "sweeps"
    for name in ("fig4", "fig9", "quick", "design_ef"):
        cfg = load_config(root / f"{name}.toml")
        assert cfg.angle_given == "psi0", name


# ----------------------------------------------------------------------------- statics
def _brute_tip(P, side=LEFT, n=200001):
    """beta maximising C's height over a fine grid, from the engine's own pose."""
    der = derive(P)
    betas = np.linspace(-math.pi, math.pi, n)
    import jax

    z = jax.vmap(lambda bb: (one_wheel_pose(der, side, bb, 0.0) @ der.rho_C)[2])(jnp.asarray(betas))
    return betas[int(np.argmax(np.asarray(z)))], betas[1] - betas[0]


@pytest.mark.parametrize(
    "geo",
    [
        {},
        FIG9,
        {**FIG4, "f": 0.1},
        {**FIG4, "f": 0.3},
        dict(e=0.1, f=0.0),
        dict(e=0.4, f=0.2, h=0.4),
    ],
)
def test_beta_tip_is_where_C_is_highest(geo):
    P = sj.Params(**geo)
    tip = beta_tip(float(P.l), float(P.h), float(P.b), float(P.e), float(P.f))
    brute, step = _brute_tip(P)
    assert tip == pytest.approx(brute, abs=step)
    # state R mirrors it
    brute_R, _ = _brute_tip(P, RIGHT)
    assert -tip == pytest.approx(brute_R, abs=step)


def test_beta_tip_falls_with_f_for_fig4():
    tips = [abs(beta_tip(1.0, 0.6, 0.3, 0.5, f)) for f in (0.1, 0.2, 0.3)]
    assert tips[0] > tips[1] > tips[2]


def test_overturn_limit_and_lift_in_beta():
    P = sj.Params(**FIG4, f=0.2)
    der = derive(P)
    geo = (1.0, 0.6, 0.3, 0.5, 0.2)
    b_over = beta_overturn(*geo)
    Q = one_wheel_pose(der, LEFT, b_over, 0.0)
    zL, zR = float(P.h + (Q @ der.rho_L)[2]), float(P.h + (Q @ der.rho_R)[2])
    assert abs(zL) < 1e-12
    assert float(roll_angle(zL, zR, P.b)) == pytest.approx(-math.pi / 4, abs=1e-9)
    assert b_over < 0
    z = 0.012
    b12 = beta_lift(z, *geo)
    Q = one_wheel_pose(der, LEFT, b12, 0.0)
    assert float(P.h + (Q @ der.rho_R)[2]) == pytest.approx(z, abs=1e-12)
    # the Fig. 9 suitcase never reaches 45 deg of roll by turning about A-L
    assert math.isnan(beta_overturn(0.58, 0.553, 0.16, 0.135, 0.06))


def test_info_reports_beta_tip(tmp_path):
    import tomllib

    from suitcase_jax.io.hdf5 import describe
    from suitcase_jax.sweep.config import resolve_config
    from suitcase_jax.sweep.runner import run_sweep

    raw = tomllib.loads(SWEEP.format(angle="", axes=""))
    raw["params"].update(FIG9)
    raw["integration"]["batch_size"] = 8  # a shape the suite has compiled already
    cfg = resolve_config(raw, out=tmp_path / "t.h5")
    result = run_sweep(cfg, progress=False, log=lambda _m: None)
    text = describe(result.path)
    tip = beta_tip(*(FIG9[k] for k in ("l", "h", "b", "e", "f")))
    assert f"beta_tip = {tip:.4f} rad" in text
    assert "psi0 given" in text


# ----------------------------------------------------------------------------- chatter
def test_chatter_is_the_last_but_one_outcome():
    assert sj.OUTCOMES[:6] == (
        "stable",
        "overturned",
        "jackknifed",
        "undecided",
        "nonfinite",
        "flight_excluded",
    )
    assert sj.OUTCOMES[6:] == ("chatter", "unresolved")


# the three-state variant at low damping (docs/model.md §5): Fig. 4 geometry, f = 0.3, zeta = 0.1,
# at rest (v = 0).  Without the energy rule this run switches L <-> R about 12 times a second
# with a net energy gain (70 switches and +2.9 J in 6 s, undecided: measured once with the
# rule switched off and no bound)
CHATTER_CASE = dict(
    params=dict(**FIG4, f=0.3, zeta=0.1, v=0.0, flight=False, t_end=6.0), beta0=-0.1
)


def _run_three_state(old_rule=False):
    """Final lane of the chatter case: the engine, or (old_rule) a fresh compilation of the
    complete step alone, so that a patched events.SWITCH_GAIN_TOL takes effect."""
    import jax
    import jax.numpy as jnp

    from suitcase_jax.batch import lane_columns, prepare_rows, run_rows
    from suitcase_jax.integrate.lanes import unpack_const, unpack_lane
    from suitcase_jax.integrate.stepper import step

    P = sj.Params(**CHATTER_CASE["params"])
    consts, rows = prepare_rows(P, "L", CHATTER_CASE["beta0"], 0.0, psi0=0.0, batch_size=8)
    if old_rule:

        def run(crow, row):
            p, der = unpack_const(crow)
            c = jax.lax.scan(
                lambda c, _: (step(p, der, c), None), unpack_lane(row).c, None, length=6200
            )[0]
            return c

        c = jax.jit(run)(jnp.asarray(consts[0]), jnp.asarray(rows[0]))
        return {
            "status": float(c.outcome.status),
            "t_out": float(c.outcome.t_out),
            "switches": float(c.tally.switches),
            "energy_jumps": float(c.tally.energy_jumps),
        }
    final = run_rows(consts, rows, batch_size=8, chunk_steps=256)[0]
    col = lane_columns()
    return {k: float(final[col[k]]) for k in ("status", "t_out", "switches", "energy_jumps")}


def test_three_state_rule_ends_the_chatter(monkeypatch):
    from suitcase_jax.integrate import events
    from suitcase_jax.integrate.outcome import MAX_SWITCHES

    # with the v4 rule: the energy-raising switches go to B, the run ends stable early,
    # having lost energy at its switches
    c = _run_three_state()
    assert sj.OUTCOMES[int(c["status"])] == "stable"
    assert c["t_out"] < 2.0
    assert 1 <= int(c["switches"]) < 10
    assert c["energy_jumps"] < 0
    # the old rule (every instant switch allowed, here with the v4 bound): the run keeps
    # switching and is ended at the 51st switch as `chatter`, not left to run to `undecided`
    monkeypatch.setattr(events, "SWITCH_GAIN_TOL", math.inf)
    # `transition_plan` (which applies the rule) is jitted (its trace cached): forget the trace
    # made with the v4 bound, and again afterwards, so that no later test sees the patched
    # constant
    events.transition_plan.clear_cache()
    try:
        c = _run_three_state(old_rule=True)
    finally:
        events.transition_plan.clear_cache()
    assert sj.OUTCOMES[int(c["status"])] == "chatter"
    assert int(c["switches"]) == MAX_SWITCHES + 1
    assert 0 < c["t_out"] < CHATTER_CASE["params"]["t_end"]


# ----------------------------------------------------------------------------- Fig. 3 plot
def test_tilt_through_flight_is_continuous_and_drawn_dashed():
    import matplotlib

    matplotlib.use("Agg")
    from suitcase_jax.plot import plot_history
    from suitcase_jax.plot.history import history_axes, tilt_through_states

    r = sj.simulate(sj.Params(v=1.0, t_end=0.6), mode="L", beta0=-0.2, psi0=0.1)
    h = r.history
    flight = h["state"] == sj.STATES.index("N")
    assert flight.any(), "the Fig. 3 case has a flight phase"
    assert np.all(np.isfinite(h["beta_flight"][flight]))
    assert np.all(np.isnan(h["beta_flight"][~flight]))
    # entering flight from L: the flight tilt continues the L coordinate (same pose)
    i = int(np.flatnonzero(flight & np.roll(h["state"] == sj.STATES.index("L"), 1))[0])
    assert h["beta_flight"][i] == pytest.approx(h["beta"][i - 1], abs=0.02)
    assert h["omega_flight"][i] == pytest.approx(h["omega"][i - 1], abs=0.2)
    solid, dashed = tilt_through_states(h, "beta")
    assert np.all(np.isnan(solid[flight])) and np.all(np.isfinite(dashed[flight]))
    assert np.all(solid[h["state"] == 0] == 0.0)
    fig = plot_history(r)
    ax = history_axes(fig)["beta"]
    assert any(
        line.get_gid() == "beta_flight" and line.get_linestyle() == "--" for line in ax.get_lines()
    )
