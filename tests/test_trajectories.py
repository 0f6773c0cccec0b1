"""Whole trajectories through the jitted step: invariants, symmetry, events (docs/model.md §7)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import FIG9

import suitcase_jax as sj
from suitcase_jax import ParamError, Params
from suitcase_jax.batch import LaneState, lane_columns, prepare_rows, run_batch, set_state
from suitcase_jax.integrate.rk4 import rk4
from suitcase_jax.model.derived import derive
from suitcase_jax.model.energy import mechanical
from suitcase_jax.model.geometry import EX, zyx_to_matrix
from suitcase_jax.model.states import LEFT, RIGHT, one_wheel_pose
from suitcase_jax.outcomes import STATE_L, STATE_N, STATE_R

FIG3 = dict(mode="L", beta0=-0.2, omega0=0.0, psi0=0.1)
P = Params()
NOFLAGS = jnp.zeros(2, dtype=bool)


@pytest.fixture(scope="module")
def fig3():
    return sj.simulate(P, **FIG3)


@pytest.fixture(scope="module")
def rocking():
    # a longer rocking trajectory of the Fig. 9 suitcase with flight phases
    return sj.simulate(P.replace(e=0.135, f=0.06, m=7.2, v=2.5), mode="L", beta0=-0.35)


def test_fig3_case_ends_with_both_wheels_down(fig3):
    assert fig3.outcome == "stable"
    assert fig3.final_state == "B"
    assert fig3.impacts_R >= 1  # the free right wheel comes down
    first = fig3.events[0]
    assert first["event"] == "touchdown" and first["wheel"] == "R" and first["impact"]


@pytest.mark.parametrize("which", ["fig3", "rocking"])
def test_rolling_wheel_residuals_along_trajectory(which, request):
    res = request.getfixturevalue(which)
    h = res.history
    der = derive(P if which == "fig3" else P.replace(e=0.135, f=0.06, m=7.2))
    v = res.params["v"]
    st = h["state"]
    # height of rolling wheels: exactly on the ground
    assert np.all(np.abs(h["z_L"][(st == 0) | (st == 1)]) < 1e-12)
    assert np.all(np.abs(h["z_R"][(st == 0) | (st == 2)]) < 1e-12)
    assert np.any(st == STATE_L)
    # no-slip, checked on the integrated motion: the wheel's velocity from finite differences
    # of its recorded positions has no component along the axle (O(dt^2) in the differences)
    for side, code in ((LEFT, STATE_L), (RIGHT, STATE_R)):
        rho = der.rho_L if side == LEFT else der.rho_R
        idx = [
            i
            for i in range(1, len(st) - 1)
            if st[i - 1] == st[i] == st[i + 1] == code
            and abs((h["t"][i + 1] - h["t"][i]) - (h["t"][i] - h["t"][i - 1])) < 1e-12
        ]
        if not idx:
            continue
        slips = []
        for i in idx[:: max(1, len(idx) // 40)]:
            pos = [
                np.asarray(
                    v * h["t"][j] * EX + one_wheel_pose(der, side, h["beta"][j], h["psi"][j]) @ rho
                )
                for j in (i - 1, i + 1)
            ]
            vel = (pos[1] - pos[0]) / (h["t"][i + 1] - h["t"][i - 1])
            y = np.asarray(one_wheel_pose(der, side, h["beta"][i], h["psi"][i]))[:, 1]
            slips.append(abs(vel @ y))
        assert max(slips) < 2e-4 * max(v, 1.0), max(slips)


def _flight_run(params, x0, t_end):
    """Run the engine from a flight-state x0 (one lane); the rows after every step."""
    consts, rows = prepare_rows(params, "B", 0.0, 0.0, 0.0, 8)
    row = set_state(consts[0], rows[0], x0, STATE_N)
    assert float(params.t_end) == t_end
    done, steps = LaneState(consts[:1], row[None]).record(500)
    final, recs = done.rows, steps.rows
    col = lane_columns()
    assert float(final[0, col["t"]]) == pytest.approx(t_end)
    t = recs[:, col["t"]]
    n = min(int(np.searchsorted(t, t[-1], side="left")) + 1, t.size)
    recs = recs[:n]
    der = derive(params)
    x = recs[:, col["x"]]
    z = np.array(
        [
            [
                float(params.h + (zyx_to_matrix(jnp.asarray(xi[:3])) @ rho)[2])
                for rho in (der.rho_L, der.rho_R)
            ]
            for xi in x
        ]
    )
    cat = type(
        "Rec",
        (),
        dict(
            t=recs[:, col["t"]],
            state=recs[:, col["mode"]].astype(int),
            x=x,
            flags=recs[:, col["flags"]] > 0.5,
            z=z,
        ),
    )
    return der, final, cat


def _energies(params, cat):
    der = derive(params)
    E = []
    for i in range(cat.t.size):
        Q = zyx_to_matrix(jnp.asarray(cat.x[i, :3]))
        E.append(
            float(mechanical(params, der, Q, jnp.asarray(cat.x[i, 3:]), jnp.asarray(cat.z[i])))
        )
    return np.array(E)


def test_energy_conserved_in_flight_without_contact_to_rk4_order():
    params = P.replace(e=0.135, f=0.06, m=7.2)
    der = derive(params)
    x0 = jnp.array([0.1, -0.2, 0.15, 0.5, -1.0, 2.0])

    def E(x):
        return float(mechanical(params, der, zyx_to_matrix(x[:3]), x[3:], jnp.zeros(2)))

    drifts = []
    for dt in (4e-3, 2e-3):
        step = jax.jit(lambda x: rk4(params, der, STATE_N, NOFLAGS, x, dt)[0])  # noqa: B023 - used here
        x = x0
        for _ in range(int(round(0.4 / dt))):
            x = step(x)
        drifts.append(abs(E(x) - E(x0)))
    assert drifts[1] < 1e-7 * abs(E(x0)) + 1e-9
    assert 2**3.5 < drifts[0] / drifts[1] < 2**5.5, drifts


def test_damper_only_dissipates_with_contact_and_no_side_friction():
    params = P.replace(mu=0.0, t_dwell=100.0, t_end=0.6)  # no capture: pure flight + contact
    # tilted, wheels slightly above the ground and falling
    x0 = jnp.array([0.05, 0.01, -0.05, 0.0, 0.8, 0.5])
    der, c, cat = _flight_run(params, x0, 0.6)
    assert np.all(cat.state == STATE_N)
    assert cat.flags.any(), "the run must contain contact phases"
    E = _energies(params, cat)
    rises = np.diff(E)
    assert rises.max() < 1e-6, rises.max()
    assert E[-1] < E[0] - 1e-3


def test_energy_never_rises_at_zero_speed_with_side_friction():
    params = P.replace(v=0.0, t_dwell=100.0, t_end=0.6)
    x0 = jnp.array([0.3, 0.01, -0.05, 0.4, 0.8, -0.5])
    der, c, cat = _flight_run(params, x0, 0.6)
    assert cat.flags.any()
    E = _energies(params, cat)
    assert np.diff(E).max() < 1e-6


def test_mirror_symmetry_of_whole_trajectories(fig3):
    r = sj.simulate(P, mode="R", beta0=0.2, omega0=0.0, psi0=-0.1)
    assert r.outcome == fig3.outcome
    assert r.t_outcome == pytest.approx(fig3.t_outcome, abs=1e-9)
    assert (r.impacts_L, r.impacts_R) == (fig3.impacts_R, fig3.impacts_L)
    assert r.time_in_state["L"] == pytest.approx(fig3.time_in_state["R"], abs=1e-9)
    n = min(len(r.history["t"]), len(fig3.history["t"]))
    np.testing.assert_allclose(r.history["z_L"][:n], fig3.history["z_R"][:n], atol=1e-9)
    np.testing.assert_allclose(r.history["chi"][:n], -fig3.history["chi"][:n], atol=1e-9)


def test_events_located_well_below_the_step(fig3):
    fine = sj.simulate(P.replace(dt=1e-4), **FIG3)
    first = [e for e in fig3.events if e["event"] in ("touchdown", "release")]
    first_f = [e for e in fine.events if e["event"] in ("touchdown", "release")]
    # the first impact and the first release of the left wheel agree to << dt = 1 ms
    for e, ef in zip(first[:3], first_f[:3]):
        assert (e["event"], e["wheel"]) == (ef["event"], ef["wheel"])
        assert abs(e["t"] - ef["t"]) < 5e-5, (e, ef)


def test_three_state_variant_never_flies_and_reports_its_energy_loss():
    r = sj.simulate(P.replace(flight=False), **FIG3)
    assert r.time_in_state["N"] == 0.0
    assert r.outcome in ("stable", "overturned", "jackknifed", "flight_excluded", "undecided")
    assert r.energy_jumps < 0  # the instant switches are dissipative (docs/model.md §5)


def test_start_near_ground_is_state_B():
    r = sj.simulate(P, mode="L", beta0=0.0, psi0=0.05, record=False)
    assert r.time_in_state["L"] == 0.0 and r.outcome == "stable"


def test_start_below_ground_is_refused():
    with pytest.raises(ParamError, match="beta0=0.2"):
        sj.simulate(P, mode="L", beta0=0.2)
    with pytest.raises(ParamError, match="start state"):
        sj.simulate(P, mode="N", beta0=-0.1)


def test_batch_equals_simulate():
    pts = [
        (-0.2, 0.0, 0.1, 1.0),
        (-0.3, 0.5, 0.0, 2.0),
        (-0.1, -1.0, -0.1, 0.6),
        (-0.25, 0.0, 0.2, 1.5),
    ]
    b, o, s, v = (np.array(a) for a in zip(*pts))
    params = P.replace(v=v, t_end=3.0)
    res = run_batch(params, b, o, s, batch_size=4)
    for i, (bi, oi, si, vi) in enumerate(pts):
        r = sj.simulate(
            P.replace(v=vi, t_end=3.0), mode="L", beta0=bi, omega0=oi, psi0=si, record=False
        )
        assert sj.OUTCOMES[res["outcome"][i]] == r.outcome
        if not math.isnan(r.t_outcome):
            assert res["t_outcome"][i] == pytest.approx(r.t_outcome, abs=1e-12)
        assert res["impacts_L"][i] == r.impacts_L and res["impacts_R"][i] == r.impacts_R
        assert res["max_roll"][i] == pytest.approx(r.max_roll, abs=1e-12)


def test_capture_decision_and_time_converge_with_the_step():
    """The capture rule holds in continuous time (docs/model.md §5): the dwell clock starts at
    the located instant a rest begins, and a capture happens where the clock reaches t_dwell.

    The case (issue 26): the Fig. 9 suitcase at v = 1.81151, beta0 = -0.12667, z_capture =
    1e-4.  Wheel L rests on its spring for about 0.0495 s from 0.4574 s, just short of t_dwell
    = 0.05 s; a clock started at the step before the rest began (the rule on the step grid)
    captured it at 0.50653 s at dt = 1 ms, but not at 0.5 ms, and the trajectory ended stable
    at 3.79 s instead of 2.654 s.  Now the decision is the same at three steps, the first
    capture (wheel L, N -> L) comes at 0.8351 s, and the capture and outcome times converge.
    """
    p = Params(**FIG9, v=1.81151, z_capture=1e-4, t_end=3.0)
    firsts, outcomes = [], []
    for dt in (1e-3, 5e-4, 2.5e-4):
        r = sj.simulate(p.replace(dt=dt), mode="L", beta0=-0.12667, psi0=0.0)
        caps = [e for e in r.events if e["event"] == "capture"]
        assert caps and caps[0]["to"] == "L" and 0.83 < caps[0]["t"] < 0.84, (dt, caps[:2])
        assert [e["to"] for e in caps] == ["L", "L", "L", "B"], (dt, caps)
        assert r.outcome == "stable" and r.final_state == "B"
        firsts.append(caps[0]["t"])
        outcomes.append(r.t_outcome)
    # shrinking with the step, and below it: the capture times well below (1e-4 s), the
    # outcome times below the coarsest step (the stability test decides at step ends; on
    # jaxlib 0.12.1 the 1 ms outcome time is 3.6e-4 s from the 0.5 ms one, on 0.10.2 3.5e-5)
    for t, bound in ((firsts, 1e-4), (outcomes, 1e-3)):
        d1, d2 = abs(t[0] - t[1]), abs(t[1] - t[2])
        assert d2 < d1 < bound, t


def test_lane_state_until_is_a_start_with_that_time_limit():
    """`LaneState.until` writes t_end into the constant rows (the Params fields come first, in
    FIELD_NAMES order): the same rows as starting with params.replace(t_end=...)."""
    from suitcase_jax.integrate.lanes import unpack_const
    from suitcase_jax.model.params import FIELD_NAMES

    p = Params(**FIG9, t_end=2.0)
    s = LaneState.start(p, "L", [-0.1, -0.2], 0.0, chi0=0.0)
    want = LaneState.start(p.replace(t_end=7.0), "L", [-0.1, -0.2], 0.0, chi0=0.0)
    np.testing.assert_array_equal(s.until(7.0).consts, want.consts)
    np.testing.assert_array_equal(s.until(7.0).rows, want.rows)
    pc, _ = unpack_const(jnp.asarray(s.consts[0]))
    for i, name in enumerate(FIELD_NAMES):
        np.testing.assert_equal(float(s.consts[0, i]), float(getattr(pc, name)), err_msg=name)
