"""The hybrid step: RK4 with the state's RHS chosen by lax.switch, events located inside it.

One step from t to t + dt, the same code for every lane (its `lax.cond`s — the locator only
where a guard fired, the stability test only in B, the maps of a transition only where the
state changes — are real branches for one lane and selects under `vmap`, same numbers).  Its
stages (`STAGES`), in the order they happen:

1. ``stage 1``-``stage 4`` (`rk4_stage`): a trial RK4 step to the step's end with the discrete
   state frozen (the RHS is then smooth);
2. ``trial end`` (`trial_end`): guards at both ends; those that went from > 0 to <= 0 fired.
   The earliest crossing is located by a fixed number of Illinois (regula falsi) iterations
   (`_locate`), the state there taken from the step's cubic Hermite dense output.  A step that
   meets an event ends there: the next step starts from it, so no event is applied late and
   the step grid is not assumed anywhere;
3. ``event`` (`at_event`): which guards apply there, and the transition planned
   (`events.transition_plan`: contact on/off, lift-off, the target state and its coordinates);
4. ``after event`` (`after_event`): with the state after the change evaluated, the transition
   applied (`events.transition_apply`); the diagnostics of the sub-step;
5. ``step end`` (`at_step_end`): the capture rule's dwell clocks and the captures that fall
   due, planned as a transition (a step also ends where a capture falls due, `capture_due`;
   the rest that the clocks measure starts at a located event, guards 6, 7, so capture does
   not depend on the step grid);
6. ``after step end`` (`after_step_end`): the capture applied, then the outcome rules
   (`outcome.rules`, `outcome.decide`: the event's overturn, jackknife or exclusion, chatter,
   nonfinite, the stability test in B, t_end, the step cap).  A decided lane is frozen (its
   carry passes through unchanged);
7. ``result`` (`result`): the guards at the new point (with its derivative: the lane's cache).

Each stage is handed the RHS evaluated at the point the stage before it asked for (or the last
evaluation where the point is the same, or no evaluation is needed).  `complete_step` runs the
ten stages as the iterations of one loop with one evaluation site; the stages that share a
transition call (at the event and at the step's end, after each) share one loop part (`_PART`),
which calls `transition_plan` or `transition_apply` once.  The compiled step then holds one copy
of the three states' RHS instead of seven (XLA inlines every call: compile and load time follow
the number of RHS call sites; docs/performance-log.md item 24).  Same operations in the same order
as straight-line code: the same numbers.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..model.states import StateEval, evaluate, pose
from ..outcomes import RUNNING
from .carry import Carry, Discrete, Tally
from .events import (
    N_GUARDS,
    Applied,
    Observed,
    Plan,
    guards,
    observe,
    rolling_in,
    transition_apply,
    transition_plan,
)
from .outcome import decide, rules
from .rk4 import STAGE_C, STAGE_W, hermite

LOCATE_ITERATIONS = 10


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
        secant = jnp.clip(
            jnp.where(jnp.isfinite(secant), secant, a + 0.5 * width),
            a + 1e-3 * width,
            b - 1e-3 * width,
        )
        c = jnp.where(bisect, a + 0.5 * width, secant)
        fc = phi(c)
        right = fc <= 0  # the crossing lies in (a, c]
        # Illinois: halve the value kept at the end point that stays twice in a row
        fa_new = jnp.where(right, jnp.where(last == 1, 0.5 * fa, fa), fc)
        fb_new = jnp.where(right, fc, jnp.where(last == -1, 0.5 * fb, fb))
        a_new, b_new = jnp.where(right, a, c), jnp.where(right, c, b)
        # safeguard: a step that did not halve the bracket is followed by a bisection, so the
        # bracket shrinks at least by 2 every two iterations whatever the guard's shape
        return (
            a_new,
            b_new,
            fa_new,
            fb_new,
            jnp.where(right, 1, -1),
            (b_new - a_new) > 0.5 * width,
        )

    _, b, *_ = jax.lax.fori_loop(
        0,
        LOCATE_ITERATIONS,
        body,
        (jnp.zeros_like(h), h, fa, fb, jnp.asarray(0), jnp.asarray(False)),
    )
    return b


class _Point(NamedTuple):
    """Where the next evaluation is: state, coordinates, contact flags; `reuse`: the last
    evaluation is already that point's (or the next stage does not read it)."""

    mode: jnp.ndarray
    x: jnp.ndarray
    flags: jnp.ndarray
    reuse: jnp.ndarray


class _From(NamedTuple):
    """Where a transition starts (at the event, or at the step's end)."""

    d: Discrete  # the discrete state
    tally: Tally
    x: jnp.ndarray  # the coordinates
    here: StateEval  # the evaluation there
    ob: Observed
    mask: jnp.ndarray  # (N_GUARDS,) the guards applied (none at the step's end)


class _Found(NamedTuple):
    """The outcome rules the event met (`outcome.rules` reads them at the step's end)."""

    overturned: jnp.ndarray
    jackknifed: jnp.ndarray
    flight_excluded: jnp.ndarray
    roll: jnp.ndarray  # the roll angle at the event (the overturn side)


class _Sub(NamedTuple):
    """The lane after the step's event (or at its end, if none), before the step-end rules."""

    t: jnp.ndarray
    x: jnp.ndarray
    d: Discrete
    tally: Tally
    found: _Found


class _Work(NamedTuple):
    """The complete step between its stages (`complete_step`)."""

    c: Carry  # the lane at the step's start
    h: jnp.ndarray  # length of the trial step
    at: _Point  # the next evaluation point
    last: StateEval  # the latest evaluation
    acc: jnp.ndarray  # RK4: the weighted sum of the stages so far
    e0: StateEval  # at the step's start (the first stage)
    tau: jnp.ndarray  # where the sub-step ends: at the event, else h
    fired: jnp.ndarray  # (N_GUARDS,) guards that crossed inside the trial step
    late: jnp.ndarray  # (N_GUARDS,) guards already violated at its start
    at_tr: _From  # where the transition starts
    plan: Plan
    s: _Sub  # the lane after the event
    out: Carry  # the step's result
    g: jnp.ndarray  # (N_GUARDS,) guards at the result


# ----------------------------------------------------------------- the stages, in their order
def rk4_stage(p, der, i, w: _Work) -> _Work:
    """Stages 1-4: RK4 stage i (rk4.rk4's operations); after the last, the trial step's end."""
    k = w.last.dx
    acc = w.acc + jnp.asarray(STAGE_W)[i] * k
    x = w.c.x
    point = jnp.where(
        i == 3, x + w.h * acc, x + jnp.asarray(STAGE_C)[jnp.minimum(i + 1, 3)] * w.h * k
    )
    e0 = jax.tree_util.tree_map(lambda a, b: jnp.where(i == 0, a, b), w.last, w.e0)
    return w._replace(acc=acc, e0=e0, at=w.at._replace(x=point))


def trial_end(p, der, w: _Work) -> _Work:
    """The trial step's end: the guards at both ends and the earliest crossing."""
    d, x, h, e0, e1, x1 = w.c.d, w.c.x, w.h, w.e0, w.last, w.at.x
    g0 = guards(p, d.mode, d.flags, e0.N, observe(p, der, e0.Q, e0.omega), d.resting)
    g1 = guards(p, d.mode, d.flags, e1.N, observe(p, der, e1.Q, e1.omega), d.resting)
    late = g0 <= 0
    fired = (g0 > 0) & (g1 <= 0) & ~jnp.any(late)
    any_fired = jnp.any(fired)
    h_safe = jnp.where(h > 0, h, 1.0)
    # the locator only where a guard fired (a real branch where the step is not vmapped)
    located = jax.lax.cond(
        any_fired,
        lambda: _locate(p, der, d, x, e0.dx, x1, e1.dx, g0, g1, fired, h_safe),
        lambda: h_safe,
    )
    tau = jnp.select([jnp.any(late), any_fired], [0.0, located], h)
    x_ev = jnp.where(
        any_fired,
        hermite(x, e0.dx, x1, e1.dx, h_safe, tau / h_safe),
        jnp.where(jnp.any(late), x, x1),
    )
    # no event: the point is x1, whose evaluation is the last one
    return w._replace(
        tau=tau,
        fired=fired,
        late=late,
        at=w.at._replace(x=x_ev, reuse=~(any_fired | jnp.any(late))),
    )


def at_event(p, der, w: _Work):
    """The event (or the trial's end, if none): the guards that apply there (those violated
    at the step's start, else the earliest that fired and any other crossed there); no
    capture (captures happen at step ends).  (Where the transition starts, ready)."""
    c, here = w.c, w.last
    ob = observe(p, der, here.Q, here.omega)
    g_ev = guards(p, c.d.mode, c.d.flags, here.N, ob, c.d.resting)
    first = jnp.argmin(jnp.where(w.fired, g_ev, jnp.inf))
    mask = w.late | (w.fired & ((g_ev <= 0) | (jnp.arange(g_ev.shape[0]) == first)))
    return (
        _From(d=c.d, tally=c.tally, x=w.at.x, here=here, ob=ob, mask=mask),
        jnp.zeros(2, dtype=bool),
    )


def after_event(p, der, w: _Work, a: Applied) -> _Work:
    """After the event's change: the lane at the event (the sub-step's end), its diagnostics,
    and the outcome rules it met; the step's end is evaluated next."""
    c, ob, mask = w.c, w.at_tr.ob, w.at_tr.mask
    tally = a.tally._replace(
        max_roll=jnp.maximum(c.tally.max_roll, jnp.abs(ob.alpha)),
        max_heading=jnp.maximum(c.tally.max_heading, jnp.abs(ob.chi)),
        time_in_state=c.tally.time_in_state.at[c.d.mode].add(w.tau),
    )
    found = _Found(
        overturned=mask[4], jackknifed=mask[5], flight_excluded=a.excluded, roll=ob.alpha
    )
    s = _Sub(t=c.t + w.tau, x=a.x, d=a.d, tally=tally, found=found)
    return w._replace(s=s, at=_Point(a.d.mode, a.x, a.d.flags, jnp.asarray(False)))


def at_step_end(p, der, w: _Work):
    """The step's end: the dwell clocks over the sub-step and the captures that fall due
    (no guard applies here).  (Where the transition starts, ready)."""
    s, here = w.s, w.last
    d = s.d
    ob = observe(p, der, here.Q, here.omega)
    c0 = w.c.d  # the rest of the sub-step: the wheel's at its start (an event ends it)
    clock, since_lo, due, resting = dwell(
        p,
        ~rolling_in(d.mode),
        d.flags,
        ob.F_raw,
        ob.zdot,
        d.resting,
        d.clock,
        d.since_lo,
        s.t - w.c.t,
        ~rolling_in(c0.mode) & c0.flags & c0.resting,
    )
    d = d._replace(clock=clock, since_lo=since_lo, resting=resting)
    return (
        _From(d=d, tally=s.tally, x=s.x, here=here, ob=ob, mask=jnp.zeros(N_GUARDS, dtype=bool)),
        due & resting,
    )


def after_step_end(p, der, w: _Work, a: Applied) -> _Work:
    """After the step end's change: the outcome decided (`outcome.decide`, every rule at
    once) and the step's result; a lane decided before the step passes through unchanged."""
    c, s = w.c, w.s
    n_steps = c.n_steps + 1
    found = s.found
    r = rules(
        p,
        der,
        c.outcome,
        overturned=found.overturned,
        jackknifed=found.jackknifed,
        flight_excluded=found.flight_excluded | a.excluded,
        switches=a.tally.switches,
        mode=a.d.mode,
        x=a.x,
        chi=w.at_tr.ob.chi,
        t=s.t,
        n_steps=n_steps,
    )
    new = Carry(
        t=s.t,
        x=a.x,
        d=a.d,
        outcome=decide(c.outcome, r, s.t, found.roll),
        tally=a.tally,
        n_steps=n_steps,
    )
    running = c.outcome.status == RUNNING
    out = jax.tree_util.tree_map(lambda a, b: jnp.where(running, a, b), new, c)
    return w._replace(out=out, at=_Point(out.d.mode, out.x, out.d.flags, jnp.asarray(False)))


def result(p, der, w: _Work) -> _Work:
    """The step's result: its guards (with its derivative: the lane's cache)."""
    here, d = w.last, w.out.d
    return w._replace(
        g=guards(p, d.mode, d.flags, here.N, observe(p, der, here.Q, here.omega), d.resting)
    )


# the complete step's stages in the order they happen (see the module docstring)
STAGES = (
    ("stage 1", rk4_stage),
    ("stage 2", rk4_stage),
    ("stage 3", rk4_stage),
    ("stage 4", rk4_stage),
    ("trial end", trial_end),
    ("event", at_event),
    ("after event", after_event),
    ("step end", at_step_end),
    ("after step end", after_step_end),
    ("result", result),
)
_STAGE = {name: i for i, (name, _) in enumerate(STAGES)}


# ------------------------------------------------------- the loop's parts (one call site each)
def _plan(p, der, i, w: _Work) -> _Work:
    """`at_event` or `at_step_end`, then the transition planned (one `transition_plan`)."""
    at_tr, ready = jax.lax.cond(
        i == _STAGE["event"],
        functools.partial(at_event, p, der),
        functools.partial(at_step_end, p, der),
        w,
    )
    plan = transition_plan(p, der, at_tr.d, at_tr.x, at_tr.here, at_tr.ob, at_tr.mask, ready)
    return w._replace(
        at_tr=at_tr,
        plan=plan,
        at=_Point(plan.after_mode, plan.after_x, plan.after_flags, ~plan.moving),
    )


def _apply(p, der, i, w: _Work) -> _Work:
    """The transition applied (one `transition_apply`, the last evaluation the state after a
    change), then `after_event` or `after_step_end`."""
    f = w.at_tr
    a = transition_apply(p, der, f.d, f.tally, f.x, f.here, f.ob, f.mask, w.plan, w.last)
    return jax.lax.cond(
        i == _STAGE["after event"],
        functools.partial(after_event, p, der),
        functools.partial(after_step_end, p, der),
        w,
        a,
    )


# each stage's part of the loop (stages that share a transition call share a part)
_PART = {
    rk4_stage: rk4_stage,
    trial_end: lambda p, der, i, w: trial_end(p, der, w),
    at_event: _plan,
    at_step_end: _plan,
    after_event: _apply,
    after_step_end: _apply,
    result: lambda p, der, i, w: result(p, der, w),
}
_PARTS = tuple(dict.fromkeys(_PART[f] for _, f in STAGES))
# the loop part of each stage (NumPy: importing starts no backend)
_POINTS = np.array([_PARTS.index(_PART[f]) for _, f in STAGES])


def _zeros(tree):
    return jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), tree)


def start_work(p, der, c: Carry) -> _Work:
    """The complete step's loop carry at the step's start: the trial step's length (to t + dt,
    t_end or a capture's instant, whichever is first) and the first RK4 point; every other
    field zero until its stage sets it."""
    dt = jnp.asarray(p.dt, dtype=jnp.float64)
    t_stop = jnp.minimum(c.t + dt, p.t_end)  # the last step lands on t_end
    t_stop = jnp.minimum(t_stop, capture_due(p, c))  # ... and a step on a capture's instant
    h = jnp.maximum(t_stop - c.t, 0.0)
    here = _zeros(jax.eval_shape(lambda: evaluate(c.d.mode, p, der, c.x, c.d.flags)))
    ob = _zeros(jax.eval_shape(lambda: observe(p, der, here.Q, here.omega)))
    mask = jnp.zeros(N_GUARDS, dtype=bool)
    at_tr = _From(d=c.d, tally=c.tally, x=c.x, here=here, ob=ob, mask=mask)
    plan = _zeros(
        jax.eval_shape(lambda: transition_plan(p, der, c.d, c.x, here, ob, mask, mask[:2]))
    )
    no = jnp.asarray(False)
    sub = _Sub(
        t=c.t,
        x=c.x,
        d=c.d,
        tally=c.tally,
        found=_Found(overturned=no, jackknifed=no, flight_excluded=no, roll=jnp.zeros_like(c.t)),
    )
    first = _Point(c.d.mode, c.x + STAGE_C[0] * h * jnp.zeros_like(c.x), c.d.flags, no)
    return _Work(
        c=c,
        h=h,
        at=first,
        last=here,
        acc=jnp.zeros_like(c.x),
        e0=here,
        tau=jnp.zeros_like(h),
        fired=mask,
        late=mask,
        at_tr=at_tr,
        plan=plan,
        s=sub,
        out=c,
        g=jnp.zeros(N_GUARDS, dtype=c.x.dtype),
    )


def run_stages(p, der, w: _Work, first: int = 0) -> _Work:
    """The stages of `STAGES` from `first` (static) to the last, as one loop whose iterations
    share one evaluation site: each evaluates the RHS at the point the stage before asked for
    (unless it may reuse the last evaluation) and hands it to its stage's part."""
    parts = [functools.partial(f, p, der) for f in _PARTS]

    def stage(i, w):
        at = w.at
        last = jax.lax.cond(
            at.reuse, lambda: w.last, lambda: evaluate(at.mode, p, der, at.x, at.flags)
        )
        return jax.lax.switch(jnp.asarray(_POINTS)[i], parts, i, w._replace(last=last))

    return jax.lax.fori_loop(first, len(STAGES), stage, w)


def complete_step(p, der, c: Carry):
    """One step of size dt (see the module docstring): (the new carry, its derivative f0 and
    guards g0: the lane's cache, as `lane_cache` computes them)."""
    w = run_stages(p, der, start_work(p, der, c))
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
    return here.dx, guards(
        p, c.d.mode, c.d.flags, here.N, observe(p, der, here.Q, here.omega), c.d.resting
    )
