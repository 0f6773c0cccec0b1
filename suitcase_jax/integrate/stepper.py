"""The hybrid step: RK4 with the state's RHS chosen by lax.switch, events located inside it.

One step from t to t + dt, the same code for every lane (its `lax.cond`s — the locator only
where a guard fired, the stability test only in B, the maps of `transition` only where the
state changes — are real branches for one lane and selects under `vmap`, same numbers):

SUBSTEPS sub-steps, each:

1. a trial RK4 step to the step's end with the discrete state frozen (the RHS is then smooth);
2. guards at both ends; those that went from > 0 to <= 0 fired.  The earliest crossing is
   located by a fixed number of Illinois (regula falsi) iterations (`_locate`);
3. the state at the event from the step's cubic Hermite dense output, and the transition
   there (contact on/off, lift-off, outcome).  The next sub-step starts from it.

If every sub-step ended at an event the step ends early, at the last event: the next step
starts from there, so no event is applied late and the step grid is not assumed anywhere.
Then, at the step's end: the capture rule's dwell clocks and captures, the stability test in B,
undecided/nonfinite.  A decided lane is frozen (its carry passes through unchanged).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..model.states import b_forces, evaluate, pose
from ..outcomes import NONFINITE, RUNNING, STABLE, STATE_B, UNDECIDED, UNRESOLVED
from .events import N_GUARDS, ROLLING, Disc, guards, ground_force, observe, transition
from .rk4 import hermite, rk4

LOCATE_ITERATIONS = 10
SUBSTEPS = 1        # events located per step: a step that meets an event ends there
STEP_CAP = 3        # a lane is unresolved after STEP_CAP * t_end / dt steps short of t_end
STABLE_POINTS = 8   # extra headings between chi and 0 checked by the stability test


class Carry(NamedTuple):
    t: jnp.ndarray
    x: jnp.ndarray
    d: Disc
    max_roll: jnp.ndarray
    max_heading: jnp.ndarray
    time_in_state: jnp.ndarray   # (4,)
    n_steps: jnp.ndarray         # steps taken (a safety cap ends a lane that stalls)


class Record(NamedTuple):
    t: jnp.ndarray
    state: jnp.ndarray
    x: jnp.ndarray
    chi: jnp.ndarray
    alpha: jnp.ndarray
    z: jnp.ndarray
    force: jnp.ndarray   # (2,) vertical ground force on L, R
    flags: jnp.ndarray   # (2,) contact elements engaged
    ev_t: jnp.ndarray        # (SUBSTEPS,) time of each sub-step's end (an event if ev_mask)
    ev_mask: jnp.ndarray     # (SUBSTEPS, N_GUARDS) guards applied there
    ev_flags: jnp.ndarray    # (SUBSTEPS, 2) contact flags before the event
    ev_zdot: jnp.ndarray     # (SUBSTEPS, 2) wheel vertical speeds at the event
    ev_mode: jnp.ndarray     # (SUBSTEPS, 2) state before and after
    capture: jnp.ndarray     # state entered by a capture at the step end, -1 if none


def _locate(p, der, d, x0, f0, x1, f1, g0, g1, fired, h):
    """Earliest crossing time in (0, h] of the fired guards.

    Safeguarded Illinois (regula falsi) iterations on min(fired guards) along the step's dense
    output (bisection whenever a secant step failed to halve the bracket): the
    pose-derived guards (contact, roll, heading) are evaluated on the cubic Hermite interpolant,
    the normal forces (which need the full dynamics) interpolated linearly between the ends.
    Returns the far side of the final bracket, where the guard has crossed.
    """
    def phi(tau):
        s = tau / h
        Q, omega = pose(d.mode, p, der, hermite(x0, f0, x1, f1, h, s))
        N = (1 - s) * g0[2:4] + s * g1[2:4]
        g = guards(p, d.mode, d.flags, N, observe(p, der, Q, omega))
        return jnp.min(jnp.where(fired, g, jnp.inf))

    fa = jnp.min(jnp.where(fired, g0, jnp.inf))
    fb = jnp.min(jnp.where(fired, g1, jnp.inf))
    fa = jnp.where(jnp.isfinite(fa), fa, 1.0)
    fb = jnp.where(jnp.isfinite(fb), fb, -1.0)

    def body(_, st):
        a, b, fa, fb, last, bisect = st
        width = b - a
        secant = b - fb * width / (fb - fa)
        secant = jnp.clip(jnp.where(jnp.isfinite(secant), secant, a + 0.5 * width),
                          a + 1e-3 * width, b - 1e-3 * width)
        c = jnp.where(bisect, a + 0.5 * width, secant)
        fc = phi(c)
        right = fc <= 0            # the crossing lies in (a, c]
        # Illinois: halve the value kept at the end point that stays twice in a row
        fa_new = jnp.where(right, jnp.where(last == 1, 0.5 * fa, fa), fc)
        fb_new = jnp.where(right, fc, jnp.where(last == -1, 0.5 * fb, fb))
        a_new, b_new = jnp.where(right, a, c), jnp.where(right, c, b)
        # safeguard: a step that did not halve the bracket is followed by a bisection, so the
        # bracket shrinks at least by 2 every two iterations whatever the guard's shape
        return (a_new, b_new, fa_new, fb_new, jnp.where(right, 1, -1),
                (b_new - a_new) > 0.5 * width)

    _, b, *_ = jax.lax.fori_loop(0, LOCATE_ITERATIONS, body,
                                 (jnp.zeros_like(h), h, fa, fb, jnp.asarray(0),
                                  jnp.asarray(False)))
    return b


def _stable_in_B(p, der, chi):
    """Both normal forces positive at chi and at STABLE_POINTS headings between chi and 0."""
    s = jnp.linspace(0.0, 1.0, STABLE_POINTS + 1)
    N = jax.vmap(lambda f: b_forces(p, der, f * chi)[0][:2])(s)
    return jnp.all(N > 0)


class _Sub(NamedTuple):
    t: jnp.ndarray
    x: jnp.ndarray
    d: Disc
    max_roll: jnp.ndarray
    max_heading: jnp.ndarray
    time_in_state: jnp.ndarray


def _substep(p, der, s: _Sub, t_stop):
    """Advance to the first event before t_stop (or to t_stop) and apply it.

    Guards already violated at the start (an event the previous sub-step's remainder crossed)
    are applied at once, without moving.
    """
    d = s.d
    h = jnp.maximum(t_stop - s.t, 0.0)
    x1, e0 = rk4(p, der, d.mode, d.flags, s.x, h)
    ob0 = observe(p, der, e0.Q, e0.omega)
    e1 = evaluate(d.mode, p, der, x1, d.flags)
    g0 = guards(p, d.mode, d.flags, e0.N, ob0)
    g1 = guards(p, d.mode, d.flags, e1.N, observe(p, der, e1.Q, e1.omega))
    late = g0 <= 0
    fired = (g0 > 0) & (g1 <= 0) & ~jnp.any(late)
    any_fired = jnp.any(fired)
    h_safe = jnp.where(h > 0, h, 1.0)
    # the locator only where a guard fired (a real branch where the step is not vmapped)
    located = jax.lax.cond(
        any_fired, lambda: _locate(p, der, d, s.x, e0.dx, x1, e1.dx, g0, g1, fired, h_safe),
        lambda: h_safe)
    tau = jnp.select([jnp.any(late), any_fired], [0.0, located], h)
    x_ev = jnp.where(any_fired, hermite(s.x, e0.dx, x1, e1.dx, h_safe, tau / h_safe),
                     jnp.where(jnp.any(late), s.x, x1))
    at_event = evaluate(d.mode, p, der, x_ev, d.flags)
    ob = observe(p, der, at_event.Q, at_event.omega)
    g_ev = guards(p, d.mode, d.flags, at_event.N, ob)
    first = jnp.argmin(jnp.where(fired, g_ev, jnp.inf))
    mask = late | (fired & ((g_ev <= 0) | (jnp.arange(g_ev.shape[0]) == first)))
    d_new, x_new = transition(p, der, d, x_ev, at_event, ob, mask, jnp.zeros(2, dtype=bool),
                              s.t + tau)
    new = _Sub(s.t + tau, x_new, d_new, jnp.maximum(s.max_roll, jnp.abs(ob.alpha)),
               jnp.maximum(s.max_heading, jnp.abs(ob.chi)),
               s.time_in_state.at[d.mode].add(tau))
    return new, (s.t + tau, mask, d.flags, ob.zdot, jnp.stack([d.mode, d_new.mode]))


def dwell(p, free, engaged, F_raw, zdot, clock, since_lo, elapsed):
    """The capture rule's clocks over a step of length `elapsed` (docs/model.md §5), elementwise.

    A free wheel rests while engaged with a positive spring force and |zdot| < v_capture; its
    dwell clock runs while it rests.  Returns (clock, since_lo, ready to be captured).
    """
    resting = free & engaged & (F_raw > 0) & (jnp.abs(zdot) < p.v_capture)
    clock = jnp.where(resting, clock + elapsed, 0.0)
    since_lo = since_lo + elapsed
    ready = resting & (clock >= p.t_dwell - 1e-9) & (since_lo >= p.t_dwell - 1e-9)
    return clock, since_lo, ready


def step(p, der, c: Carry):
    """One step of size dt: SUBSTEPS event-to-event sub-steps, then captures and outcomes."""
    dt = jnp.asarray(p.dt, dtype=jnp.float64)
    running = c.d.status == RUNNING
    t_stop = jnp.minimum(c.t + dt, p.t_end)   # the last step lands on t_end
    s = _Sub(c.t, c.x, c.d, c.max_roll, c.max_heading, c.time_in_state)
    s, sub_log = jax.lax.scan(lambda s, _: _substep(p, der, s, t_stop), s, None,
                              length=SUBSTEPS)
    d = s.d
    # time left over if the sub-steps ended at events: the lane pauses there (the next step
    # starts at its own t, so no time is lost; the step grid is not assumed anywhere)
    t2 = s.t
    e2 = evaluate(d.mode, p, der, s.x, d.flags)
    ob2 = observe(p, der, e2.Q, e2.omega)
    rolling = ROLLING[d.mode]
    elapsed = t2 - c.t
    clock, since_lo, ready = dwell(p, ~rolling, d.flags, ob2.F_raw, ob2.zdot, d.clock,
                                   d.since_lo, elapsed)
    d = d._replace(clock=clock, since_lo=since_lo)
    no_event = jnp.zeros(N_GUARDS, dtype=bool)
    d2, x3 = transition(p, der, d, s.x, e2, ob2, no_event, ready, t2)
    # stability (docs/model.md §6) and the remaining outcomes
    in_B = (d2.mode == STATE_B) & (d2.status == RUNNING)
    chi = ob2.chi
    stable = in_B & (jax.lax.cond(in_B, lambda: _stable_in_B(p, der, chi),
                                  lambda: jnp.asarray(False))
                     | (jnp.abs(chi) <= p.psi_stable))
    nonfinite = ~jnp.all(jnp.isfinite(x3))
    n_steps = c.n_steps + 1
    reached = t2 >= p.t_end - 1e-9 * dt
    capped = n_steps >= STEP_CAP * p.t_end / dt   # stopped before t_end: no physical label
    status = jnp.select([d2.status != RUNNING, nonfinite, stable, reached, capped],
                        [d2.status, NONFINITE, STABLE, UNDECIDED, UNRESOLVED], RUNNING)
    t_out = jnp.where((d2.status == RUNNING) & (status != RUNNING),
                      jnp.where(status == UNDECIDED, jnp.nan, t2), d2.t_out)
    d2 = d2._replace(status=status.astype(jnp.int32), t_out=t_out)
    new = Carry(t2, x3, d2, s.max_roll, s.max_heading, s.time_in_state, n_steps)
    out = jax.tree_util.tree_map(lambda a, b: jnp.where(running, a, b), new, c)
    captured = d2.captures > d.captures
    # the record shows the state after the step's captures (its pose moved by the capture map;
    # the ground forces are those just before it)
    ob3 = observe(p, der, *pose(d2.mode, p, der, x3))
    rec = Record(t2, d2.mode, x3, ob3.chi, ob3.alpha, ob3.z,
                 ground_force(d.mode, d.flags, e2, ob2), d2.flags, *sub_log,
                 jnp.where(captured, d2.mode, -1))
    return out, rec


def lane_cache(p, der, c: Carry):
    """(f0, g0): the derivative and the guard vector at the carry's current point.

    Exactly the first RK4 stage and the start guards that `step` computes from the carry, kept
    with the lane so that a step needs no evaluation at its start (see `fast`).
    """
    here = evaluate(c.d.mode, p, der, c.x, c.d.flags)
    return here.dx, guards(p, c.d.mode, c.d.flags, here.N, observe(p, der, here.Q, here.omega))
