"""The no-event step of one motion-state class: what almost every lane-step needs.

`step` (stepper.py) is the complete hybrid step: RK4 under `lax.switch`, the event locator,
transitions, captures and the stability test.  Under `vmap` every one of those runs for every
lane, although in a Fig. 9 map an event happens in under 1 % of the steps.  `fast_step` is the
same step for a lane that meets nothing: a trial RK4 step with its own state's RHS only (no
switch), the guards at its end and the dwell clocks.  It returns the committed lane, or
`slow = True` when anything happens in the step (a guard fired or was already violated, a
capture is due, the lane reaches t_end or the step cap (`outcome.time_limits`), a non-finite
value): then the caller
discards the trial and runs `step` on the lane instead, so the result is always exactly what
`step` gives.

The step's first RK4 stage and start guards come from the lane's cache (`Lane.f0`, `Lane.g0`);
the end-point evaluation becomes the next step's cache, so each step evaluates its RHS four
times instead of the complete step's six-plus (under vmap: times every branch).
"""

from __future__ import annotations

import functools
import operator

import jax
import jax.numpy as jnp
import numpy as np

from ..model.states import rhs_N_t, rhs_one_wheel_t
from ..outcomes import STATE_L, STATE_R
from .events import guards_t, observe_t
from .lanes import Lane
from .outcome import time_limits
from .rk4 import STAGE_C, STAGE_W
from .stepper import dwell


def _rk4_cached(rhs, x, k1, h):
    """rk4.rk4's arithmetic (same operations, same order) on tuples, first stage given, and
    the evaluation at the step's end: (x1, rhs(x1)).

    The three remaining stages and the end point are the four iterations of one loop whose
    body evaluates the RHS once (the last iteration's point is x1 = x + h acc, and it adds
    nothing to acc): XLA:CPU materialises the loop carry, so each stage's derivative is
    computed once, where straight-line code let it fuse every later stage's arithmetic into
    each component of x1 again, and the compiled step holds one copy of the state's RHS
    (compile and load time follow the number of RHS call sites; docs/performance-log.md item 24).
    """
    # the tableau of rk4.py: stages 2-4, then the end point (offset and weight unused there)
    c = jnp.asarray(np.append(STAGE_C[1:], 0.0))
    w = jnp.asarray(np.append(STAGE_W[1:], 0.0))

    def body(j, carry):
        k, acc, _, _ = carry
        end = j == 3
        a = c[j] * h
        point = tuple(jnp.where(end, xi + h * si, xi + a * ki) for xi, ki, si in zip(x, k, acc))
        here = rhs(point)
        acc = tuple(jnp.where(end, s, s + w[j] * b) for s, b in zip(acc, here.dx))
        return here.dx, acc, point, here

    acc = tuple(float(STAGE_W[0]) * a for a in k1)
    zero = jax.tree_util.tree_map(
        lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(lambda: rhs(x))
    )
    _, _, x1, end = jax.lax.fori_loop(0, 4, body, (k1, acc, x, zero))
    return x1, end


def _any(bools):
    return functools.reduce(operator.or_, bools)


def fast_step(p, der, lane: Lane, flight: bool, share=None):
    """(new lane, slow) for a running lane in state L/R (`flight=False`) or N (`flight=True`).

    The arithmetic is on tuples of scalars (elementwise, fused across lanes by XLA); the
    results are stacked into the lane's arrays at the end.  `share` goes to the RHS
    (`xla_cpu.share_for`: the block's shared values stored once; None for a lane alone).
    """
    c = lane.c
    d = c.d
    mode = d.mode
    flags = (d.flags[0], d.flags[1])
    if flight:
        rhs = lambda x: rhs_N_t(p, der, x, flags, share)  # noqa: E731
        rolling = (jnp.asarray(False), jnp.asarray(False))
    else:
        side = jnp.clip(mode - 1, 0, 1)
        rhs = lambda x: rhs_one_wheel_t(p, der, x, flags, side, share)  # noqa: E731
        rolling = (mode == STATE_L, mode == STATE_R)
    dt = jnp.asarray(p.dt, dtype=jnp.float64)
    t_stop = jnp.minimum(c.t + dt, p.t_end)
    h = jnp.maximum(t_stop - c.t, 0.0)
    x = tuple(c.x[i] for i in range(6))
    x1, e1 = _rk4_cached(rhs, x, tuple(lane.f0[i] for i in range(6)), h)
    ob1 = observe_t(p, der, e1.Q, e1.omega)
    g1 = guards_t(p, rolling, flags, e1.N, ob1, (d.resting[0], d.resting[1]))
    t2 = c.t + h
    elapsed = t2 - c.t
    clock, since_lo, due, resting = zip(
        *(
            dwell(
                p,
                ~rolling[i],
                flags[i],
                ob1.F_raw[i],
                ob1.zdot[i],
                d.resting[i],
                d.clock[i],
                d.since_lo[i],
                elapsed,
            )
            for i in range(2)
        )
    )
    n_steps = c.n_steps + 1
    reached, capped = time_limits(p, t2, n_steps)  # the complete step decides the outcome
    late = reached | capped
    slow = (
        _any([lane.g0[i] <= 0 for i in range(lane.g0.shape[0])])
        | _any([g <= 0 for g in g1])
        | _any(due)
        | late
        | _any([~jnp.isfinite(a) for a in x1])
    )
    st = jnp.stack
    tally = c.tally
    tis = st([tally.time_in_state[i] + jnp.where(mode == i, h, 0.0) for i in range(4)])
    new = c._replace(
        t=t2,
        x=st(x1),
        d=d._replace(clock=st(clock), since_lo=st(since_lo), resting=st(resting)),
        tally=tally._replace(
            max_roll=jnp.maximum(tally.max_roll, jnp.abs(ob1.alpha)),
            max_heading=jnp.maximum(tally.max_heading, jnp.abs(ob1.chi)),
            time_in_state=tis,
        ),
        n_steps=n_steps,
    )
    return Lane(new, st([jnp.asarray(a, dtype=jnp.float64) for a in e1.dx]), st(g1)), slow
