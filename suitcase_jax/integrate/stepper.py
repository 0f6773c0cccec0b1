"""The hybrid step: RK4 with the state's RHS chosen by lax.switch, events located inside it.

One step from t to t + dt, the same code for every lane (its `lax.cond`s — the locator only
where a guard fired, the stability test only in B, the maps of `transition` only where the
state changes — are real branches for one lane and selects under `vmap`, same numbers):

1. a trial RK4 step to the step's end with the discrete state frozen (the RHS is then smooth);
2. guards at both ends; those that went from > 0 to <= 0 fired.  The earliest crossing is
   located by a fixed number of Illinois (regula falsi) iterations (`_locate`);
3. the state at the event from the step's cubic Hermite dense output, and the transition
   there (contact on/off, lift-off, outcome).  A step that meets an event ends there: the
   next step starts from it, so no event is applied late and the step grid is not assumed
   anywhere.
4. at the step's end: the capture rule's dwell clocks and captures, the stability test in B,
   undecided/nonfinite.  A step also ends where a capture falls due (`capture_due`); the rest
   that the clocks measure starts at a located event (guards 6, 7), so capture does not
   depend on the step grid.  A decided lane is frozen (its carry passes through unchanged).

The RHS is evaluated at ten points in order (the four RK4 stages, the trial step's end, the
event, the state after the event's change, the step's end, the state after a capture, and the
new point: the lane's cache), each from the results before it.  `step` runs them as the
iterations of one loop with one evaluation site (`_POINTS`): each iteration evaluates the
RHS at the point the previous one asked for (or reuses the last evaluation where the point is
the same, or no evaluation is needed), then hands it to that point's part of the step.  The
compiled step then holds one copy of the three states' RHS instead of seven (XLA inlines
every call: compile and load time follow the number of RHS call sites; docs/performance.md
item 24).  Same operations in the same order as straight-line code: the same numbers.
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..model.states import StateEval, b_forces, evaluate, pose
from ..outcomes import NONFINITE, RUNNING, STABLE, STATE_B, UNDECIDED, UNRESOLVED
from .events import (N_GUARDS, Disc, Observed, Plan, guards, observe, rolling_in, transition_apply,
                     transition_plan)
from .rk4 import STAGE_C, STAGE_W, hermite

LOCATE_ITERATIONS = 10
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
        g = guards(p, d.mode, d.flags, N, observe(p, der, Q, omega), d.resting)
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
    """The lane after the step's event (or at its end, if none), before the step-end rules."""
    t: jnp.ndarray
    x: jnp.ndarray
    d: Disc
    max_roll: jnp.ndarray
    max_heading: jnp.ndarray
    time_in_state: jnp.ndarray


class _Point(NamedTuple):
    """Where the next evaluation is: state, coordinates, contact flags; `reuse`: the last
    evaluation is already that point's (or the next part does not read it)."""
    mode: jnp.ndarray
    x: jnp.ndarray
    flags: jnp.ndarray
    reuse: jnp.ndarray


class _Work(NamedTuple):
    """The complete step between its evaluation points (`step`)."""
    c: Carry             # the lane at the step's start
    h: jnp.ndarray       # length of the trial step
    at: _Point           # the next evaluation point
    last: StateEval      # the latest evaluation
    acc: jnp.ndarray     # RK4: the weighted sum of the stages so far
    e0: StateEval        # at the step's start (the first stage)
    tau: jnp.ndarray     # where the sub-step ends: at the event, else h
    fired: jnp.ndarray   # (N_GUARDS,) guards that crossed inside the trial step
    late: jnp.ndarray    # (N_GUARDS,) guards already violated at its start
    d: Disc              # the discrete state a transition starts from
    x_tr: jnp.ndarray    # the coordinates there
    here: StateEval      # the evaluation there
    ob: Observed
    mask: jnp.ndarray    # (N_GUARDS,) the events applied
    plan: Plan
    s: _Sub              # the lane after the event
    out: Carry           # the step's result
    g: jnp.ndarray       # (N_GUARDS,) guards at the result


def _stage(p, der, i, w: _Work) -> _Work:
    """Points 0-3: RK4 stage i (rk4.rk4's operations); after the last, the trial step's end."""
    k = w.last.dx
    acc = w.acc + jnp.asarray(STAGE_W)[i] * k
    x = w.c.x
    point = jnp.where(i == 3, x + w.h * acc,
                      x + jnp.asarray(STAGE_C)[jnp.minimum(i + 1, 3)] * w.h * k)
    e0 = jax.tree_util.tree_map(lambda a, b: jnp.where(i == 0, a, b), w.last, w.e0)
    return w._replace(acc=acc, e0=e0, at=w.at._replace(x=point))


def _trial_end(p, der, i, w: _Work) -> _Work:
    """Point 4, the trial step's end: the guards at both ends and the earliest crossing."""
    d, x, h, e0, e1, x1 = w.c.d, w.c.x, w.h, w.e0, w.last, w.at.x
    g0 = guards(p, d.mode, d.flags, e0.N, observe(p, der, e0.Q, e0.omega), d.resting)
    g1 = guards(p, d.mode, d.flags, e1.N, observe(p, der, e1.Q, e1.omega), d.resting)
    late = g0 <= 0
    fired = (g0 > 0) & (g1 <= 0) & ~jnp.any(late)
    any_fired = jnp.any(fired)
    h_safe = jnp.where(h > 0, h, 1.0)
    # the locator only where a guard fired (a real branch where the step is not vmapped)
    located = jax.lax.cond(
        any_fired, lambda: _locate(p, der, d, x, e0.dx, x1, e1.dx, g0, g1, fired, h_safe),
        lambda: h_safe)
    tau = jnp.select([jnp.any(late), any_fired], [0.0, located], h)
    x_ev = jnp.where(any_fired, hermite(x, e0.dx, x1, e1.dx, h_safe, tau / h_safe),
                     jnp.where(jnp.any(late), x, x1))
    # no event: the point is x1, whose evaluation is the last one
    return w._replace(tau=tau, fired=fired, late=late,
                      at=w.at._replace(x=x_ev, reuse=~(any_fired | jnp.any(late))))


def _plan(p, der, i, w: _Work) -> _Work:
    """Points 5 (the event) and 7 (the step's end): the transition up to the new state."""
    def at_event(w):
        here = w.last
        ob = observe(p, der, here.Q, here.omega)
        g_ev = guards(p, w.c.d.mode, w.c.d.flags, here.N, ob, w.c.d.resting)
        first = jnp.argmin(jnp.where(w.fired, g_ev, jnp.inf))
        mask = w.late | (w.fired & ((g_ev <= 0) | (jnp.arange(g_ev.shape[0]) == first)))
        return w.c.d, w.at.x, here, ob, mask, jnp.zeros(2, dtype=bool)

    def at_end(w):
        s, here = w.s, w.last
        d = s.d
        ob = observe(p, der, here.Q, here.omega)
        c0 = w.c.d   # the rest of the sub-step: the wheel's at its start (an event ends it)
        clock, since_lo, due, resting = dwell(p, ~rolling_in(d.mode), d.flags, ob.F_raw, ob.zdot,
                                              d.resting, d.clock, d.since_lo, s.t - w.c.t,
                                              ~rolling_in(c0.mode) & c0.flags & c0.resting)
        d = d._replace(clock=clock, since_lo=since_lo, resting=resting)
        return d, s.x, here, ob, jnp.zeros(N_GUARDS, dtype=bool), due & resting

    d, x, here, ob, mask, ready = jax.lax.cond(i == 5, at_event, at_end, w)
    plan = transition_plan(p, der, d, x, here, ob, mask, ready)
    return w._replace(d=d, x_tr=x, here=here, ob=ob, mask=mask, plan=plan,
                      at=_Point(plan.after_mode, plan.after_x, plan.after_flags, ~plan.moving))


def _apply(p, der, i, w: _Work) -> _Work:
    """Points 6 and 8, the state after a change (or none): the transition applied; after the
    event, the step's end is next; after the step's end, the step-end rules and the result."""
    c, d = w.c, w.d
    t_now = c.t + w.tau
    d_new, x_new = transition_apply(p, der, d, w.x_tr, w.here, w.ob, w.mask, t_now, w.plan,
                                    w.last)

    def after_event(w):
        ob = w.ob
        s = _Sub(t_now, x_new, d_new, jnp.maximum(c.max_roll, jnp.abs(ob.alpha)),
                 jnp.maximum(c.max_heading, jnp.abs(ob.chi)),
                 c.time_in_state.at[c.d.mode].add(w.tau))
        return w._replace(s=s, at=_Point(d_new.mode, x_new, d_new.flags, jnp.asarray(False)))

    def after_end(w):
        s, d2, x3 = w.s, d_new, x_new
        dt = jnp.asarray(p.dt, dtype=jnp.float64)
        running = c.d.status == RUNNING
        t2 = s.t
        # stability (docs/model.md §6) and the remaining outcomes
        in_B = (d2.mode == STATE_B) & (d2.status == RUNNING)
        chi = w.ob.chi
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
        return w._replace(out=out,
                          at=_Point(out.d.mode, out.x, out.d.flags, jnp.asarray(False)))

    return jax.lax.cond(i == 6, after_event, after_end, w)


def _cache(p, der, i, w: _Work) -> _Work:
    """Point 9, the step's result: its guards (with its derivative: the lane's cache)."""
    here = w.last
    return w._replace(g=guards(p, w.out.d.mode, w.out.d.flags, here.N,
                               observe(p, der, here.Q, here.omega), w.out.d.resting))


# the part of the step that each of the ten evaluation points hands its evaluation to
_PARTS = (_stage, _trial_end, _plan, _apply, _cache)
_POINTS = np.array([0, 0, 0, 0, 1, 2, 3, 2, 3, 4])   # (NumPy: importing starts no backend)


def _zeros(tree):
    return jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), tree)


def complete_step(p, der, c: Carry):
    """One step of size dt (see the module docstring): (the new carry, its derivative f0 and
    guards g0: the lane's cache, as `lane_cache` computes them)."""
    dt = jnp.asarray(p.dt, dtype=jnp.float64)
    t_stop = jnp.minimum(c.t + dt, p.t_end)   # the last step lands on t_end
    t_stop = jnp.minimum(t_stop, capture_due(p, c))   # ... and a step on a capture's instant
    h = jnp.maximum(t_stop - c.t, 0.0)
    # the loop's carry: every field of _Work, zero until its part of the step sets it
    here = _zeros(jax.eval_shape(lambda: evaluate(c.d.mode, p, der, c.x, c.d.flags)))
    ob = _zeros(jax.eval_shape(lambda: observe(p, der, here.Q, here.omega)))
    mask = jnp.zeros(N_GUARDS, dtype=bool)
    plan = _zeros(jax.eval_shape(lambda: transition_plan(p, der, c.d, c.x, here, ob, mask,
                                                         mask[:2])))
    sub = _Sub(c.t, c.x, c.d, c.max_roll, c.max_heading, c.time_in_state)
    first = _Point(c.d.mode, c.x + STAGE_C[0] * h * jnp.zeros_like(c.x), c.d.flags,
                   jnp.asarray(False))
    w = _Work(c, h, first, here, jnp.zeros_like(c.x), here, jnp.zeros_like(h), mask, mask,
              c.d, c.x, here, ob, mask, plan, sub, c, jnp.zeros(N_GUARDS, dtype=c.x.dtype))

    def point(i, w):
        at = w.at
        last = jax.lax.cond(at.reuse, lambda: w.last,
                            lambda: evaluate(at.mode, p, der, at.x, at.flags))
        return jax.lax.switch(jnp.asarray(_POINTS)[i], [functools.partial(f, p, der) for f in _PARTS], i,
                              w._replace(last=last))

    w = jax.lax.fori_loop(0, _POINTS.shape[0], point, w)
    return w.out, w.last.dx, w.g


def step(p, der, c: Carry) -> Carry:
    """The complete step's new carry (`complete_step` without the cache)."""
    return complete_step(p, der, c)[0]


def dwell(p, free, engaged, F_raw, zdot, resting, clock, since_lo, elapsed, rested=None):
    """The capture rule's clocks over a (sub-)step of length `elapsed` (docs/model.md §5),
    elementwise, with F_raw and zdot at its end.

    A free wheel rests while engaged with a positive spring force and |zdot| < v_capture, from
    the located instant its rest began (`resting`, the rest flag: set by guards 6, 7 of
    `events` or at engagement); its dwell clock runs while it rests.  A rest ends at the first
    (sub-)step end with |zdot| >= v_capture (when it ended does not matter, only that it did).
    `rested`: whether the wheel rested during the sub-step (default: the flag, engaged and free
    as at its end, a sub-step without an event); a sub-step that ends at an event has the
    state of its start, so a rest that begins there starts the clock at 0 there.

    Returns (clock, since_lo, due, the rest flag): `due`, the clocks reach t_dwell in this
    sub-step; the wheel is captured if it is still resting at the sub-step's end (the flag),
    which the complete step makes the instant the capture falls due (`capture_due`).
    """
    now = free & engaged & (F_raw > 0) & resting
    both = now if rested is None else now & rested
    due = both & (clock + elapsed >= p.t_dwell - 1e-9) & (since_lo + elapsed >= p.t_dwell - 1e-9)
    resting = resting & (jnp.abs(zdot) < p.v_capture)
    clock = jnp.where(both & resting, clock + elapsed, 0.0)
    return clock, since_lo + elapsed, due, resting


def capture_due(p, c: Carry):
    """The instant after c.t where a resting wheel's clocks reach t_dwell (inf if none): the
    complete step ends there, so a capture happens at its instant, not at the next step end
    (the no-event step hands such a step over: its `dwell` reports the wheel `due`)."""
    d = c.d
    wait = jnp.maximum(p.t_dwell - d.clock, p.t_dwell - d.since_lo)
    due = ~rolling_in(d.mode) & d.flags & d.resting & (wait > 1e-9)
    return c.t + jnp.min(jnp.where(due, wait, jnp.inf))


def lane_cache(p, der, c: Carry):
    """(f0, g0): the derivative and the guard vector at the carry's current point.

    Exactly the first RK4 stage and the start guards that `step` computes from the carry, kept
    with the lane so that a step needs no evaluation at its start (see `fast`).
    """
    here = evaluate(c.d.mode, p, der, c.x, c.d.flags)
    return here.dx, guards(p, c.d.mode, c.d.flags, here.N, observe(p, der, here.Q, here.omega),
                           c.d.resting)
