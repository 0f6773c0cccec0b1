"""The hybrid automaton on small crafted cases: each guard, each transition, the dwell clocks of
the capture rule and the event locator (docs/model.md §5, §6; integrate/events.py,
integrate/stepper.py).

Every case builds its discrete state with the supported start (`integrate.initial.state_carry`,
`fresh_disc`) rather than editing a carry, and calls the functions eagerly (no engine program is
compiled; the few small functions used are jitted once here).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from suitcase_jax import Params
from suitcase_jax.integrate.events import (EPS_F, EPS_V, EPS_Z, MAX_SWITCHES, N_GUARDS, Observed,
                                           guards, observe)
from suitcase_jax.integrate.events import transition as _transition
from suitcase_jax.integrate.initial import fresh_disc, initial_carry, state_carry
from suitcase_jax.integrate.stepper import LOCATE_ITERATIONS, _locate, dwell, lane_cache
from suitcase_jax.model.derived import derive
from suitcase_jax.model.states import evaluate as _evaluate
from suitcase_jax.model.transitions import to_N
from suitcase_jax.outcomes import (CHATTER, FLIGHT_EXCLUDED, JACKKNIFED, OVERTURNED, RUNNING,
                                   STATE_B, STATE_L, STATE_N, STATE_R)
from helpers import FIG9

P = Params(**FIG9)
DER = derive(P)
NO = np.zeros(2, bool)
transition = jax.jit(_transition)   # one compile serves every case (same shapes)
evaluate = jax.jit(_evaluate)


def _mask(*fired):
    m = np.zeros(N_GUARDS, bool)
    m[list(fired)] = True
    return jnp.asarray(m)


def _at(mode, x, flags=NO, p=P, **disc):
    """(disc, x, ev, ob) of a trajectory started in `mode` at `x` (a state_carry start)."""
    c = state_carry(jnp.asarray(x, float), mode, flags)
    d = c.d._replace(**{k: jnp.asarray(v) for k, v in disc.items()})
    ev = evaluate(d.mode, p, DER, c.x, d.flags)
    return d, c.x, ev, observe(p, DER, ev.Q, ev.omega)


def _obs(z=(0.0, 0.0), zdot=(0.0, 0.0), F=(0.0, 0.0), chi=0.0, alpha=0.0):
    a = lambda v: jnp.asarray(v, float)  # noqa: E731
    return Observed(a(z), a(zdot), a(F), a(chi), a(alpha))


# --------------------------------------------------------------------------- guards
def test_guards_of_state_B_are_the_normal_forces_roll_and_heading():
    g = np.asarray(guards(P, STATE_B, NO, jnp.array([20.0, 30.0]), _obs(chi=0.5, alpha=-0.1),
                          NO))
    assert g[0] == g[1] == 1.0                       # no free wheel: no contact guard
    assert (g[2], g[3]) == (20.0, 30.0)              # lift-off when N <= 0
    assert g[4] == pytest.approx(P.alpha_over - 0.1)
    assert g[5] == pytest.approx(P.psi_max - 0.5)
    assert g[6] == g[7] == 1.0                       # no free wheel: no rest guard


@pytest.mark.parametrize("z,F,fires", [(-1e-3, 5.0, True),    # below ground, pushing: touch-down
                                       (1e-3, 5.0, False),    # above ground
                                       (-1e-3, 0.0, False),   # below, but no force (leaving)
                                       (0.0, 1.0, False)])    # just lifted: z = 0 is not contact
def test_touch_down_guard_of_a_free_wheel(z, F, fires):
    g = guards(P, STATE_L, NO, jnp.array([10.0, 0.0]), _obs(z=(0.0, z), F=(0.0, F)), NO)
    assert float(g[0]) == 1.0 and float(g[3]) == 1.0  # L rolls: no contact guard, R has no N
    assert (float(g[1]) <= 0) == fires
    assert float(g[1]) == pytest.approx(max(P.k * (z + EPS_Z), EPS_F - F))


@pytest.mark.parametrize("z,F,fires", [(-1e-3, 5.0, False), (-1e-3, -0.1, True),
                                       (1e-4, 5.0, True)])
def test_release_guard_of_an_engaged_wheel(z, F, fires):
    flags = np.array([False, True])
    g = guards(P, STATE_L, flags, jnp.array([10.0, 0.0]), _obs(z=(0.0, z), F=(0.0, F)),
               NO)
    assert (float(g[1]) <= 0) == fires


def test_no_guard_of_a_rolling_wheel_in_flight():
    g = np.asarray(guards(P, STATE_N, NO, jnp.array([-5.0, -5.0]), _obs(z=(0.1, 0.1)), NO))
    assert g[2] == g[3] == 1.0  # no rolling wheel in N: lift-off guards are off


# --------------------------------------------------------------------------- transitions
def test_touch_down_engages_the_element_and_counts_a_fast_impact():
    d, x, ev, ob = _at(STATE_L, [-0.05, 0.0, 0, 0, 0, 0])
    for zdot, impacts in ((-0.5, 1), (-0.001, 0)):
        ob2 = ob._replace(zdot=jnp.array([0.0, zdot]))
        d2, x2 = transition(P, DER, d, x, ev, ob2, _mask(1), NO, 0.1)
        assert int(d2.mode) == STATE_L and np.asarray(d2.flags).tolist() == [False, True]
        assert np.asarray(d2.impacts).tolist() == [0, impacts]
        np.testing.assert_array_equal(np.asarray(x2), np.asarray(x))  # no jump


def test_release_switches_the_element_off():
    d, x, ev, ob = _at(STATE_L, [-0.05, 0.0, 0, 0, 0, 0], flags=np.array([False, True]))
    d2, _ = transition(P, DER, d, x, ev, ob, _mask(1), NO, 0.1)
    assert np.asarray(d2.flags).tolist() == [False, False] and int(d2.impacts.sum()) == 0


@pytest.mark.parametrize("guard,target", [(3, STATE_L), (2, STATE_R)])
def test_lift_off_from_B_keeps_the_coordinates(guard, target):
    d, x, ev, ob = _at(STATE_B, [0, 0.2, 0, 0, 0, 0])
    d2, x2 = transition(P, DER, d, x, ev, ob, _mask(guard), NO, 0.3)
    assert int(d2.mode) == target and int(d2.liftoffs) == 1
    np.testing.assert_array_equal(np.asarray(x2), np.asarray(x))  # beta = Omega = 0, same psi
    assert float(d2.since_lo[guard - 2]) == 0.0 and int(d2.status) == RUNNING


def test_lift_off_from_a_one_wheel_state_enters_flight_with_the_same_pose():
    d, x, ev, ob = _at(STATE_L, [-0.1, 0.05, 0, 0.7, 0, 0])
    d2, x2 = transition(P, DER, d, x, ev, ob, _mask(2), NO, 0.3)
    assert int(d2.mode) == STATE_N
    np.testing.assert_allclose(np.asarray(x2), np.asarray(to_N(ev.Q, ev.omega)), atol=1e-15)
    ev2 = evaluate(jnp.int32(STATE_N), P, DER, x2, d2.flags)
    np.testing.assert_allclose(np.asarray(ev2.Q), np.asarray(ev.Q), atol=1e-14)
    np.testing.assert_allclose(np.asarray(ev2.omega), np.asarray(ev.omega), atol=1e-14)


def _resting_L(p=P):
    """State L tilted so that the free wheel R sits 1 mm deep on its engaged spring."""
    beta = 1e-3 / (2 * p.b)  # roughly: R goes down by ~2b beta
    d, x, ev, ob = _at(STATE_L, [beta, 0.0, 0, 0, 0, 0], flags=np.array([False, True]), p=p)
    assert float(ob.z[1]) < 0 and float(ob.F_raw[1]) > 0
    return d, x, ev, ob


def test_capture_of_the_free_wheel_brings_B_and_records_the_energy_change():
    d, x, ev, ob = _resting_L()
    d2, x2 = transition(P, DER, d, x, ev, ob, _mask(), np.array([False, True]), 0.5)
    assert int(d2.mode) == STATE_B and int(d2.captures) == 1
    assert float(x2[1]) == pytest.approx(float(ob.chi), abs=1e-15)  # B keeps the heading
    assert float(d2.energy_jumps) != 0.0 and np.asarray(d2.flags).tolist() == [False, False]


def test_ready_on_the_rolling_wheel_captures_nothing():
    d, x, ev, ob = _resting_L()
    # ready on the rolling wheel only: nothing to capture, nothing changes
    d2, x2 = transition(P, DER, d, x, ev, ob, _mask(), np.array([True, False]), 0.5)
    assert int(d2.mode) == STATE_L and int(d2.captures) == 0
    np.testing.assert_array_equal(np.asarray(x2), np.asarray(x))


def test_three_state_variant_switches_to_the_other_wheel_or_excludes_flight():
    p3 = P.replace(flight=False)
    d, x, ev, ob = _resting_L(p3)
    d2, _ = transition(p3, DER, d, x, ev, ob, _mask(2), NO, 0.4)  # L lifts, R is engaged
    # R at once (or B where R would gain energy), never flight; counted as an instant switch
    assert int(d2.mode) in (STATE_R, STATE_B) and int(d2.switches) == 1
    assert int(d2.status) == RUNNING
    d, x, ev, ob = _at(STATE_L, [-0.1, 0.0, 0, 0, 0, 0], p=p3)  # R in the air
    d2, _ = transition(p3, DER, d, x, ev, ob, _mask(2), NO, 0.4)
    assert int(d2.status) == FLIGHT_EXCLUDED and float(d2.t_out) == 0.4


def test_the_switch_after_the_last_allowed_one_is_chatter():
    p3 = P.replace(flight=False)
    d, x, ev, ob = _resting_L(p3)
    d = d._replace(switches=jnp.int32(MAX_SWITCHES))
    d2, _ = transition(p3, DER, d, x, ev, ob, _mask(2), NO, 0.4)
    assert int(d2.status) == CHATTER


@pytest.mark.parametrize("alpha,side", [(0.9, 1), (-0.9, -1)])
def test_overturn_and_jackknife_decide_the_outcome_once(alpha, side):
    d, x, ev, ob = _at(STATE_N, [0, 0, alpha, 0, 0, 0])
    d2, _ = transition(P, DER, d, x, ev, ob._replace(alpha=jnp.asarray(alpha)), _mask(4), NO, 1.5)
    assert (int(d2.status), int(d2.overturn_side), float(d2.t_out)) == (OVERTURNED, side, 1.5)
    d3, _ = transition(P, DER, d2, x, ev, ob, _mask(5), NO, 2.0)  # decided: stays
    assert (int(d3.status), float(d3.t_out)) == (OVERTURNED, 1.5)
    d4, _ = transition(P, DER, d, x, ev, ob, _mask(5), NO, 2.0)
    assert int(d4.status) == JACKKNIFED and int(d4.overturn_side) == 0


# --------------------------------------------------------------------------- capture clocks
def test_dwell_clock_runs_only_while_resting_and_not_right_after_lift_off():
    free, on, rest = jnp.array([True, True]), jnp.array([True, True]), jnp.array([True, True])
    F, zd = jnp.array([5.0, 5.0]), jnp.array([0.0, 0.0])
    half = P.t_dwell / 2
    clock, _, due, rest2 = dwell(P, free, on, F, zd, rest, jnp.full(2, half),
                                 jnp.array([1.0, 0.0]), half)
    assert np.asarray(clock).tolist() == pytest.approx([P.t_dwell, P.t_dwell])
    assert np.asarray(due).tolist() == [True, False]   # R lifted off only t_dwell / 2 ago
    assert np.asarray(rest2).tolist() == [True, True]
    # a wheel faster than v_capture at the step's end has stopped resting: its clock restarts
    # and its rest flag is cleared; a capture that fell due inside the step is still reported
    # `due` (the complete step then lands on its instant and checks the rest there)
    clock, _, due, rest3 = dwell(P, free, on, F, jnp.array([0.0, 1.0]), rest, clock,
                                 jnp.ones(2), 0.01)
    assert float(clock[1]) == 0.0 and float(clock[0]) == pytest.approx(P.t_dwell + 0.01)
    assert np.asarray(rest3).tolist() == [True, False] and np.asarray(due).tolist() == [True, True]
    # a wheel whose rest has not begun (flag off), with no force, or not engaged: not resting
    clock, _, due, _ = dwell(P, free, on, F, zd, jnp.array([True, False]), jnp.ones(2),
                             jnp.ones(2), 0.01)
    assert float(clock[1]) == 0.0 and np.asarray(due).tolist() == [True, False]
    _, _, due, _ = dwell(P, free, jnp.array([True, False]), jnp.array([0.0, 5.0]), zd, rest,
                         jnp.ones(2), jnp.ones(2), 0.01)
    assert np.asarray(due).tolist() == [False, False]


def test_dwell_clock_starts_at_the_event_that_ends_a_sub_step():
    """A sub-step that ends at an event had its start's rest state: a rest that begins at the
    event (guards 6, 7, or an engagement slower than v_capture) starts the clock at 0 there,
    whatever the sub-step's length: the clock measures the rest from its located start."""
    free, on, F = jnp.array([True, True]), jnp.array([True, True]), jnp.array([5.0, 5.0])
    zd, rest = jnp.zeros(2), jnp.array([True, True])
    clock, _, due, _ = dwell(P, free, on, F, zd, rest, jnp.full(2, P.t_dwell), jnp.ones(2),
                             7e-4, jnp.array([False, True]))
    assert np.asarray(clock).tolist() == [0.0, P.t_dwell + 7e-4]
    assert np.asarray(due).tolist() == [False, True]


@pytest.mark.parametrize("resting,zdot,fires", [(True, 0.005, False), (True, -0.0101, False),
                                                (False, 0.02, False), (False, -0.0099, True),
                                                (False, 0.01, False),
                                                (False, 0.01 - EPS_V / 2, False)])
def test_rest_guard_of_an_engaged_free_wheel(resting, zdot, fires):
    """Guards 6, 7: the engaged free wheel's |zdot| falls to v_capture - EPS_V while its rest
    flag is off (a rest begins); while it is on the guard is 1 (a rest's end is not located:
    `dwell` clears the flag at the first step end faster than v_capture)."""
    flags, rest = np.array([False, True]), np.array([False, resting])
    g = np.asarray(guards(P, STATE_L, flags, jnp.array([10.0, 0.0]),
                          _obs(z=(0.0, -1e-3), zdot=(0.0, zdot), F=(0.0, 5.0)), rest))
    assert g[6] == 1.0                       # L rolls: no rest guard
    assert (g[7] <= 0) == fires
    expected = 1.0 if resting and abs(zdot) < P.v_capture else abs(zdot) - P.v_capture + EPS_V
    assert g[7] == pytest.approx(expected, abs=1e-15)
    # not engaged: no rest guard
    g = np.asarray(guards(P, STATE_L, NO, jnp.array([10.0, 0.0]),
                          _obs(z=(0.0, 1e-3), zdot=(0.0, zdot)), rest))
    assert g[7] == 1.0


def test_rest_flag_is_set_at_engagement_and_by_its_guard():
    d, x, ev, ob = _at(STATE_L, [-0.05, 0.0, 0, 0, 0, 0])
    for zdot, resting in ((-0.5, False), (-0.001, True)):   # touch-down: from |zdot|
        d2, _ = transition(P, DER, d, x, ev, ob._replace(zdot=jnp.array([0.0, zdot])),
                           _mask(1), NO, 0.1)
        assert np.asarray(d2.resting).tolist() == [False, resting]
    d, x, ev, ob = _at(STATE_L, [-0.05, 0.0, 0, 0, 0, 0], flags=np.array([False, True]),
                       clock=np.array([0.0, 0.03]))
    d2, x2 = transition(P, DER, d, x, ev, ob, _mask(7), NO, 0.1)   # a rest of R begins
    assert np.asarray(d2.resting).tolist() == [False, True]
    assert int(d2.mode) == STATE_L and np.asarray(d2.flags).tolist() == [False, True]
    assert np.asarray(d2.clock).tolist() == [0.0, 0.03]   # `dwell` restarts it (sub-step end)
    np.testing.assert_array_equal(np.asarray(x2), np.asarray(x))  # no jump


# --------------------------------------------------------------------------- the locator
def _linear_step(mode, x0, x1, h):
    x0, x1 = jnp.asarray(x0, float), jnp.asarray(x1, float)
    f = (x1 - x0) / h  # consistent slopes: the Hermite interpolant is the straight line
    return x0, f, x1, f


def test_locator_finds_a_pose_guard_crossing_on_the_dense_output():
    h = 1e-3
    chi0 = P.psi_max - 0.01
    x0, f0, x1, f1 = _linear_step(STATE_B, [0, chi0, 0, 0, 0, 0], [0, chi0 + 0.04, 0, 0, 0, 0], h)
    d = fresh_disc(STATE_B)
    g0 = guards(P, STATE_B, NO, jnp.array([10.0, 10.0]), _obs(chi=chi0), NO)
    g1 = guards(P, STATE_B, NO, jnp.array([10.0, 10.0]), _obs(chi=chi0 + 0.04), NO)
    tau = float(_locate(P, DER, d, x0, f0, x1, f1, g0, g1, _mask(5), h))
    assert tau == pytest.approx(h / 4, rel=1e-9)  # the guard crosses a quarter into the step
    assert LOCATE_ITERATIONS >= 8


def test_locator_interpolates_the_normal_forces_and_takes_the_earliest_guard():
    h = 1e-3
    x = [0, 0.1, 0, 0, 0, 0]
    x0, f0, x1, f1 = _linear_step(STATE_B, x, x, h)
    d = fresh_disc(STATE_B)
    g0 = jnp.array([1.0, 1.0, 4.0, 1.0, 1.0, 1.0, 1.0, 1.0])
    g1 = jnp.array([1.0, 1.0, -4.0, -3.0, 1.0, 1.0, 1.0, 1.0])  # N_L crosses at h/2, N_R at h/4
    tau = float(_locate(P, DER, d, x0, f0, x1, f1, g0, g1, _mask(2, 3), h))
    assert tau == pytest.approx(h / 4, rel=1e-9)


# --------------------------------------------------------------------------- starting anywhere
def test_state_carry_starts_anywhere_and_agrees_with_initial_carry():
    c = initial_carry(P, DER, STATE_L, -0.2, 0.3, 0.1)
    s = state_carry(c.x, STATE_L, c.d.flags)
    for a, b in zip(jax.tree_util.tree_leaves(c), jax.tree_util.tree_leaves(s), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert np.asarray(a).dtype == np.asarray(b).dtype
    fl = state_carry([0.1, -0.2, 0.15, 0.5, -1.0, 2.0], STATE_N)
    assert int(fl.d.mode) == STATE_N and int(fl.d.status) == RUNNING and float(fl.t) == 0.0
    f0, g0 = lane_cache(P, DER, fl)
    assert f0.shape == (6,) and g0.shape == (N_GUARDS,)
