"""The hybrid automaton on small crafted cases: each guard, each transition, the outcome rules,
the dwell clocks of the capture rule and the event locator (docs/model.md §5, §6;
integrate/events.py, integrate/outcome.py, integrate/stepper.py).

Every case builds its lane with the supported start (`integrate.initial.state_carry`) and
changes only the record fields it is about.  Transitions run through the engine's own complete
step (`stepper.run_stages`, the loop `complete_step` runs) from its ``event`` stage: a lane whose
guards `mask` are violated at its step's start, which `trial_end` hands on as an event at t
(tau = 0), then the step's end at the same instant (dwell clocks, captures due, the outcome
rules) and the result.  One compiled program serves every case (same shapes).
"""

from __future__ import annotations

import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import FIG9

from suitcase_jax import Params
from suitcase_jax.integrate.carry import Outcome
from suitcase_jax.integrate.events import EPS_F, EPS_V, EPS_Z, N_GUARDS, Observed, guards, observe
from suitcase_jax.integrate.initial import NEVER, fresh_discrete, initial_carry, state_carry
from suitcase_jax.integrate.outcome import MAX_SWITCHES, PRIORITY, Rules, decide
from suitcase_jax.integrate.stepper import (
    LOCATE_ITERATIONS,
    STAGES,
    _locate,
    dwell,
    lane_cache,
    run_stages,
    start_work,
)
from suitcase_jax.model.derived import derive
from suitcase_jax.model.states import evaluate as _evaluate
from suitcase_jax.model.transitions import to_N
from suitcase_jax.outcomes import (
    CHATTER,
    FLIGHT_EXCLUDED,
    JACKKNIFED,
    OUTCOMES,
    OVERTURNED,
    RUNNING,
    STABLE,
    STATE_B,
    STATE_L,
    STATE_N,
    STATE_R,
)

P = Params(**FIG9)
DER = derive(P)
NO = np.zeros(2, bool)
evaluate = jax.jit(_evaluate)
EVENT = [name for name, _ in STAGES].index("event")


@jax.jit
def _from_event(p, der, c, mask):
    w = start_work(p, der, c)._replace(late=mask)
    return run_stages(p, der, w, EVENT).out


def _mask(*fired):
    m = np.zeros(N_GUARDS, bool)
    m[list(fired)] = True
    return jnp.asarray(m)


def _lane(mode, x, flags=NO, t=0.0, tally=None, **discrete):
    """A state_carry start in `mode` at `x` at time t, with these Discrete (and Tally)
    fields."""
    c = state_carry(jnp.asarray(x, float), mode, flags)
    c = c._replace(
        t=jnp.asarray(t, float), d=c.d._replace(**{k: jnp.asarray(v) for k, v in discrete.items()})
    )
    if tally:
        c = c._replace(tally=c.tally._replace(**{k: jnp.asarray(v) for k, v in tally.items()}))
    return c


def _events(c, *guards_applied, p=P):
    """The lane after the events of `guards_applied` at its time (see the module docstring),
    and the evaluation and observation there."""
    ev = evaluate(c.d.mode, p, DER, c.x, c.d.flags)
    return _from_event(p, DER, c, _mask(*guards_applied)), ev, observe(p, DER, ev.Q, ev.omega)


def _obs(z=(0.0, 0.0), zdot=(0.0, 0.0), F=(0.0, 0.0), chi=0.0, alpha=0.0):
    a = lambda v: jnp.asarray(v, float)  # noqa: E731
    return Observed(z=a(z), zdot=a(zdot), F_raw=a(F), chi=a(chi), alpha=a(alpha))


# --------------------------------------------------------------------------- guards
def test_guards_of_state_B_are_the_normal_forces_roll_and_heading():
    g = np.asarray(guards(P, STATE_B, NO, jnp.array([20.0, 30.0]), _obs(chi=0.5, alpha=-0.1), NO))
    assert g[0] == g[1] == 1.0  # no free wheel: no contact guard
    assert (g[2], g[3]) == (20.0, 30.0)  # lift-off when N <= 0
    assert g[4] == pytest.approx(P.alpha_over - 0.1)
    assert g[5] == pytest.approx(P.psi_max - 0.5)
    assert g[6] == g[7] == 1.0  # no free wheel: no rest guard


@pytest.mark.parametrize(
    "z,F,fires",
    [
        (-1e-3, 5.0, True),  # below ground, pushing: touch-down
        (1e-3, 5.0, False),  # above ground
        (-1e-3, 0.0, False),  # below, but no force (leaving)
        (0.0, 1.0, False),
    ],
)  # just lifted: z = 0 is not contact
def test_touch_down_guard_of_a_free_wheel(z, F, fires):
    g = guards(P, STATE_L, NO, jnp.array([10.0, 0.0]), _obs(z=(0.0, z), F=(0.0, F)), NO)
    assert float(g[0]) == 1.0 and float(g[3]) == 1.0  # L rolls: no contact guard, R has no N
    assert (float(g[1]) <= 0) == fires
    assert float(g[1]) == pytest.approx(max(P.k * (z + EPS_Z), EPS_F - F))


@pytest.mark.parametrize("z,F,fires", [(-1e-3, 5.0, False), (-1e-3, -0.1, True), (1e-4, 5.0, True)])
def test_release_guard_of_an_engaged_wheel(z, F, fires):
    flags = np.array([False, True])
    g = guards(P, STATE_L, flags, jnp.array([10.0, 0.0]), _obs(z=(0.0, z), F=(0.0, F)), NO)
    assert (float(g[1]) <= 0) == fires


def test_no_guard_of_a_rolling_wheel_in_flight():
    g = np.asarray(guards(P, STATE_N, NO, jnp.array([-5.0, -5.0]), _obs(z=(0.1, 0.1)), NO))
    assert g[2] == g[3] == 1.0  # no rolling wheel in N: lift-off guards are off


# --------------------------------------------------------------------------- transitions
# state L with beta > 0 puts the free wheel R below the ground, pushing (F > 0); Omega > 0 moves
# it down
DOWN = [0.05, 0.0, 0, 0.5, 0, 0]  # |zdot| ~ 0.05 m/s > v_capture: an impact
SLOW = [0.05, 0.0, 0, 0.002, 0, 0]  # |zdot| below v_capture


@pytest.mark.parametrize("x", [DOWN, SLOW])
def test_touch_down_engages_the_element_counts_a_fast_impact_and_sets_the_rest_flag(x):
    out, _, ob = _events(_lane(STATE_L, x), 1)
    zdot = abs(float(ob.zdot[1]))
    assert float(ob.z[1]) < 0 and float(ob.F_raw[1]) > 0 and (zdot > P.v_capture) == (x is DOWN)
    assert int(out.d.mode) == STATE_L and np.asarray(out.d.flags).tolist() == [False, True]
    assert np.asarray(out.tally.impacts).tolist() == [0, int(x is DOWN)]
    assert np.asarray(out.d.resting).tolist() == [False, x is SLOW]  # from |zdot|
    np.testing.assert_array_equal(np.asarray(out.x), np.asarray(x, float))  # no jump
    assert int(out.outcome.status) == RUNNING


def test_release_switches_the_element_off():
    out, _, ob = _events(_lane(STATE_L, [-0.05, 0.0, 0, 0, 0, 0], flags=np.array([False, True])), 1)
    assert float(ob.z[1]) > 0  # the wheel is above the ground: its guard is crossed
    assert np.asarray(out.d.flags).tolist() == [False, False]
    assert int(out.tally.impacts.sum()) == 0


@pytest.mark.parametrize("guard,target", [(3, STATE_L), (2, STATE_R)])
def test_lift_off_from_B_keeps_the_coordinates(guard, target):
    x = [0, 0.2, 0, 0, 0, 0]
    out, _, _ = _events(_lane(STATE_B, x, t=0.3), guard)
    assert int(out.d.mode) == target and int(out.tally.liftoffs) == 1
    np.testing.assert_array_equal(np.asarray(out.x), np.asarray(x, float))  # beta = Omega = 0
    assert float(out.d.since_lo[guard - 2]) == 0.0 and int(out.outcome.status) == RUNNING
    assert float(out.t) == 0.3


def test_both_wheels_lifting_from_B_map_the_pose_into_flight():
    """B -> N keeps the orientation: yaw = heading psi, pitch = roll = 0 (before the fix the
    B coordinates (0, psi, 0, ...) were read as yaw 0 and pitch psi)."""
    psi = 0.3
    out, ev, _ = _events(_lane(STATE_B, [0, psi, 0, 0, 0, 0]), 2, 3)
    assert int(out.d.mode) == STATE_N and int(out.tally.liftoffs) == 2
    np.testing.assert_allclose(np.asarray(out.x), np.asarray(to_N(ev.Q, ev.omega)), atol=1e-15)
    assert float(out.x[0]) == pytest.approx(psi) and abs(float(out.x[1])) < 1e-15


def test_lift_off_from_a_one_wheel_state_enters_flight_with_the_same_pose():
    out, ev, _ = _events(_lane(STATE_L, [-0.1, 0.05, 0, 0.7, 0, 0]), 2)
    assert int(out.d.mode) == STATE_N
    np.testing.assert_allclose(np.asarray(out.x), np.asarray(to_N(ev.Q, ev.omega)), atol=1e-15)
    ev2 = evaluate(jnp.int32(STATE_N), P, DER, out.x, out.d.flags)
    np.testing.assert_allclose(np.asarray(ev2.Q), np.asarray(ev.Q), atol=1e-14)
    np.testing.assert_allclose(np.asarray(ev2.omega), np.asarray(ev.omega), atol=1e-14)


def _resting_L(p=P, **discrete):
    """State L tilted so that the free wheel R sits 1 mm deep on its engaged spring, at
    rest."""
    beta = 1e-3 / (2 * p.b)  # roughly: R goes down by ~2b beta
    c = _lane(STATE_L, [beta, 0.0, 0, 0, 0, 0], flags=np.array([False, True]), **discrete)
    ev = evaluate(c.d.mode, p, DER, c.x, c.d.flags)
    ob = observe(p, DER, ev.Q, ev.omega)
    assert float(ob.z[1]) < 0 and float(ob.F_raw[1]) > 0 and abs(float(ob.zdot[1])) < p.v_capture
    return c, ob


def test_capture_of_the_free_wheel_brings_B_and_records_the_energy_change():
    """R has rested t_dwell (its clock) and lifted off long ago: the step's end captures it."""
    c, ob = _resting_L(clock=np.array([0.0, P.t_dwell]), resting=np.array([False, True]))
    out, _, _ = _events(c)
    assert int(out.d.mode) == STATE_B and int(out.tally.captures) == 1
    assert float(out.x[1]) == pytest.approx(float(ob.chi), abs=1e-15)  # B keeps the heading
    assert float(out.tally.energy_jumps) != 0.0
    assert np.asarray(out.d.flags).tolist() == [False, False]


@pytest.mark.parametrize("since_lo", [P.t_dwell / 2, NEVER])
def test_no_capture_without_a_rest_of_t_dwell_after_the_wheel_s_lift_off(since_lo):
    """The clocks of the rolling wheel L do not count, nor a rest of R that began less than
    t_dwell after R's lift-off: nothing is captured, nothing moves."""
    c, _ = _resting_L(
        clock=np.array([P.t_dwell, P.t_dwell if since_lo < NEVER else 0.0]),
        resting=np.array([True, since_lo < NEVER]),
        since_lo=np.array([NEVER, since_lo]),
    )
    out, _, _ = _events(c)
    assert int(out.d.mode) == STATE_L and int(out.tally.captures) == 0
    np.testing.assert_array_equal(np.asarray(out.x), np.asarray(c.x))


def test_three_state_variant_switches_to_the_other_wheel_or_excludes_flight():
    p3 = P.replace(flight=False)
    c, _ = _resting_L(p3)
    out, _, _ = _events(c, 2, p=p3)  # L lifts, R is engaged
    # R at once (or B where R would gain energy), never flight; counted as an instant switch
    assert int(out.d.mode) in (STATE_R, STATE_B) and int(out.tally.switches) == 1
    # in R the lane runs on; in B at this small heading the step's end finds it stable
    assert int(out.outcome.status) == (RUNNING if int(out.d.mode) == STATE_R else STABLE)
    out, _, _ = _events(_lane(STATE_L, [-0.1, 0.0, 0, 0, 0, 0], t=0.4), 2, p=p3)  # R in the air
    assert int(out.outcome.status) == FLIGHT_EXCLUDED and float(out.outcome.t_out) == 0.4
    assert int(out.d.mode) == STATE_L  # an excluded lane keeps its state


def test_the_switch_after_the_last_allowed_one_is_chatter():
    p3 = P.replace(flight=False)
    c, _ = _resting_L(p3, t=0.4, tally={"switches": np.int32(MAX_SWITCHES)})
    out, _, _ = _events(c, 2, p=p3)
    assert int(out.tally.switches) == MAX_SWITCHES + 1
    assert int(out.outcome.status) == CHATTER and float(out.outcome.t_out) == 0.4


@pytest.mark.parametrize("alpha,side", [(0.9, 1), (-0.9, -1)])
def test_overturn_and_jackknife_decide_the_outcome_once(alpha, side):
    c = _lane(STATE_N, [0, 0, alpha, 0, 0, 0], t=1.5)
    out, _, ob = _events(c, 4)
    assert float(ob.alpha) * alpha > 0 and abs(float(ob.alpha)) > P.alpha_over
    assert (int(out.outcome.status), int(out.outcome.overturn_side), float(out.outcome.t_out)) == (
        OVERTURNED,
        side,
        1.5,
    )
    later, _, _ = _events(out._replace(t=jnp.asarray(2.0)), 5)  # decided: the lane is frozen
    assert (int(later.outcome.status), float(later.outcome.t_out), float(later.t)) == (
        OVERTURNED,
        1.5,
        2.0,
    )
    jack, _, _ = _events(c, 5)
    assert int(jack.outcome.status) == JACKKNIFED and int(jack.outcome.overturn_side) == 0


# --------------------------------------------------------------------------- outcome priority
def _documented_priority():
    """The order docs/model.md §6 states: "the first of `a`, `b`, ... decides"."""
    text = (Path(__file__).resolve().parents[1] / "docs" / "model.md").read_text()
    sentence = re.search(
        r"Where\s+several\s+hold\s+in\s+one\s+step,\s+the\s+first\s+of\s+(.*?)"
        r"\s+decides",
        text,
        re.DOTALL,
    )
    assert sentence, "docs/model.md §6 must state the outcome priority"
    return re.findall(r"`(\w+)`", sentence.group(1))


def test_the_outcome_priority_is_the_documented_one():
    assert _documented_priority() == list(Rules._fields)
    assert [OUTCOMES[code] for code in PRIORITY] == list(Rules._fields)
    assert sorted(PRIORITY) == list(range(len(OUTCOMES)))  # every outcome has its rule


def test_decide_takes_the_first_rule_that_holds_and_never_changes_a_decision():
    running = Outcome(
        status=jnp.int32(RUNNING), t_out=jnp.asarray(np.nan), overturn_side=jnp.int32(0)
    )
    names = _documented_priority()
    for i, a in enumerate(names):
        for b in names[i:]:
            rules = Rules(**{n: jnp.asarray(n in (a, b)) for n in Rules._fields})
            out = decide(running, rules, 2.5, -0.3)
            assert OUTCOMES[int(out.status)] == a, (a, b)
            assert np.isnan(float(out.t_out)) if a == "undecided" else float(out.t_out) == 2.5
            assert int(out.overturn_side) == (-1 if a == "overturned" else 0)
            again = decide(out, Rules(**{n: jnp.asarray(True) for n in Rules._fields}), 3.0, 1.0)
            for f, g in zip(again, out):  # decided: nothing changes
                np.testing.assert_array_equal(np.asarray(f), np.asarray(g))
    none = decide(running, Rules(**{n: jnp.asarray(False) for n in Rules._fields}), 2.5, 0.3)
    assert int(none.status) == RUNNING and np.isnan(float(none.t_out))


def test_a_lane_that_overturns_and_jackknifes_in_one_step_has_overturned():
    """docs/model.md §6: overturned before jackknifed (a roll and a heading beyond their limits
    at one instant)."""
    out, _, ob = _events(_lane(STATE_N, [1.7, 0, 0.9, 0, 0, 0], t=0.7), 4, 5)
    assert abs(float(ob.alpha)) > P.alpha_over and abs(float(ob.chi)) > P.psi_max
    assert int(out.outcome.status) == OVERTURNED and float(out.outcome.t_out) == 0.7


# --------------------------------------------------------------------------- capture clocks
def test_dwell_clock_runs_only_while_resting_and_not_right_after_lift_off():
    free, on, rest = jnp.array([True, True]), jnp.array([True, True]), jnp.array([True, True])
    F, zd = jnp.array([5.0, 5.0]), jnp.array([0.0, 0.0])
    half = P.t_dwell / 2
    clock, _, due, rest2 = dwell(
        P, free, on, F, zd, rest, jnp.full(2, half), jnp.array([1.0, 0.0]), half
    )
    assert np.asarray(clock).tolist() == pytest.approx([P.t_dwell, P.t_dwell])
    assert np.asarray(due).tolist() == [True, False]  # R lifted off only t_dwell / 2 ago
    assert np.asarray(rest2).tolist() == [True, True]
    # a wheel faster than v_capture at the step's end has stopped resting: its clock restarts
    # and its rest flag is cleared; a capture that fell due inside the step is still reported
    # `due` (the complete step then lands on its instant and checks the rest there)
    clock, _, due, rest3 = dwell(
        P, free, on, F, jnp.array([0.0, 1.0]), rest, clock, jnp.ones(2), 0.01
    )
    assert float(clock[1]) == 0.0 and float(clock[0]) == pytest.approx(P.t_dwell + 0.01)
    assert np.asarray(rest3).tolist() == [True, False] and np.asarray(due).tolist() == [True, True]
    # a wheel whose rest has not begun (flag off), with no force, or not engaged: not resting
    clock, _, due, _ = dwell(
        P, free, on, F, zd, jnp.array([True, False]), jnp.ones(2), jnp.ones(2), 0.01
    )
    assert float(clock[1]) == 0.0 and np.asarray(due).tolist() == [True, False]
    _, _, due, _ = dwell(
        P,
        free,
        jnp.array([True, False]),
        jnp.array([0.0, 5.0]),
        zd,
        rest,
        jnp.ones(2),
        jnp.ones(2),
        0.01,
    )
    assert np.asarray(due).tolist() == [False, False]


def test_dwell_clock_starts_at_the_event_that_ends_a_sub_step():
    """A sub-step that ends at an event had its start's rest state: a rest that begins at the
    event (guards 6, 7, or an engagement slower than v_capture) starts the clock at 0 there,
    whatever the sub-step's length: the clock measures the rest from its located start."""
    free, on, F = jnp.array([True, True]), jnp.array([True, True]), jnp.array([5.0, 5.0])
    zd, rest = jnp.zeros(2), jnp.array([True, True])
    clock, _, due, _ = dwell(
        P,
        free,
        on,
        F,
        zd,
        rest,
        jnp.full(2, P.t_dwell),
        jnp.ones(2),
        7e-4,
        jnp.array([False, True]),
    )
    assert np.asarray(clock).tolist() == [0.0, P.t_dwell + 7e-4]
    assert np.asarray(due).tolist() == [False, True]


@pytest.mark.parametrize(
    "resting,zdot,fires",
    [
        (True, 0.005, False),
        (True, -0.0101, False),
        (False, 0.02, False),
        (False, -0.0099, True),
        (False, 0.01, False),
        (False, 0.01 - EPS_V / 2, False),
    ],
)
def test_rest_guard_of_an_engaged_free_wheel(resting, zdot, fires):
    """Guards 6, 7: the engaged free wheel's |zdot| falls to v_capture - EPS_V while its rest
    flag is off (a rest begins); while it is on the guard is 1 (a rest's end is not located:
    `dwell` clears the flag at the first step end faster than v_capture)."""
    flags, rest = np.array([False, True]), np.array([False, resting])
    g = np.asarray(
        guards(
            P,
            STATE_L,
            flags,
            jnp.array([10.0, 0.0]),
            _obs(z=(0.0, -1e-3), zdot=(0.0, zdot), F=(0.0, 5.0)),
            rest,
        )
    )
    assert g[6] == 1.0  # L rolls: no rest guard
    assert (g[7] <= 0) == fires
    expected = 1.0 if resting and abs(zdot) < P.v_capture else abs(zdot) - P.v_capture + EPS_V
    assert g[7] == pytest.approx(expected, abs=1e-15)
    # not engaged: no rest guard
    g = np.asarray(
        guards(P, STATE_L, NO, jnp.array([10.0, 0.0]), _obs(z=(0.0, 1e-3), zdot=(0.0, zdot)), rest)
    )
    assert g[7] == 1.0


def test_rest_flag_is_set_by_its_guard_and_the_clock_starts_there():
    """Guard 7 (R's |zdot| fell below v_capture): R's rest begins at the event, and its dwell
    clock measures it from there (0 at the event, whatever it held)."""
    c = _lane(STATE_L, SLOW, flags=np.array([False, True]), clock=np.array([0.0, 0.03]))
    out, _, _ = _events(c, 7)
    assert np.asarray(out.d.resting).tolist() == [False, True]
    assert int(out.d.mode) == STATE_L and np.asarray(out.d.flags).tolist() == [False, True]
    assert np.asarray(out.d.clock).tolist() == [0.0, 0.0]
    np.testing.assert_array_equal(np.asarray(out.x), np.asarray(c.x))  # no jump


# --------------------------------------------------------------------------- the locator
def _linear_step(mode, x0, x1, h):
    x0, x1 = jnp.asarray(x0, float), jnp.asarray(x1, float)
    f = (x1 - x0) / h  # consistent slopes: the Hermite interpolant is the straight line
    return x0, f, x1, f


def test_locator_finds_a_pose_guard_crossing_on_the_dense_output():
    h = 1e-3
    chi0 = P.psi_max - 0.01
    x0, f0, x1, f1 = _linear_step(STATE_B, [0, chi0, 0, 0, 0, 0], [0, chi0 + 0.04, 0, 0, 0, 0], h)
    d = fresh_discrete(STATE_B)
    g0 = guards(P, STATE_B, NO, jnp.array([10.0, 10.0]), _obs(chi=chi0), NO)
    g1 = guards(P, STATE_B, NO, jnp.array([10.0, 10.0]), _obs(chi=chi0 + 0.04), NO)
    tau = float(_locate(P, DER, d, x0, f0, x1, f1, g0, g1, _mask(5), h))
    assert tau == pytest.approx(h / 4, rel=1e-9)  # the guard crosses a quarter into the step
    assert LOCATE_ITERATIONS >= 8


def test_locator_interpolates_the_normal_forces_and_takes_the_earliest_guard():
    h = 1e-3
    x = [0, 0.1, 0, 0, 0, 0]
    x0, f0, x1, f1 = _linear_step(STATE_B, x, x, h)
    d = fresh_discrete(STATE_B)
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
    assert int(fl.d.mode) == STATE_N and int(fl.outcome.status) == RUNNING and float(fl.t) == 0.0
    f0, g0 = lane_cache(P, DER, fl)
    assert f0.shape == (6,) and g0.shape == (N_GUARDS,)
