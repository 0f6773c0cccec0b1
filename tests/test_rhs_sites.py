"""The one-RHS-site property of the two step routes (docs/engine.md, "Compiler dependencies").

XLA inlines every call, so the compiled step holds one copy of a motion state's right-hand side
per place the traced step calls it; compile and load time follow that number
(docs/performance-log.md item 24).  The complete step evaluates the RHS at ten points but from
one site (the iterations of one loop, `stepper.complete_step`); the no-event step evaluates it
four times, also from one site (`fast._rk4_cached`).  These tests count the sites in the traced
step: every RHS and `evaluate` is a `jax.jit` function, so each call site is one `pjit`
equation with that function's name, and nested jaxprs (loop bodies, branches, inner jits) are
walked once per site.
"""

from __future__ import annotations

from collections import Counter

import jax
import jax.numpy as jnp

import suitcase_jax as sj
from suitcase_jax.integrate.fast import fast_step
from suitcase_jax.integrate.initial import state_carry
from suitcase_jax.integrate.lanes import Lane
from suitcase_jax.integrate.stepper import complete_step, lane_cache
from suitcase_jax.model.derived import derive
from suitcase_jax.model.states import evaluate
from suitcase_jax.outcomes import STATE_L, STATE_N

RHS = ("rhs_one_wheel_t", "rhs_N_t", "_b_forces_t", "evaluate")


def _sub_jaxprs(value):
    # by shape, not by class: jax.core's Jaxpr classes moved between JAX versions
    if hasattr(value, "eqns"):
        yield value
    elif hasattr(value, "jaxpr") and hasattr(value.jaxpr, "eqns"):
        yield value.jaxpr
    elif isinstance(value, (tuple, list)):
        for v in value:
            yield from _sub_jaxprs(v)


def call_sites(jaxpr, names=RHS) -> Counter:
    """How many times each jitted function of `names` is called in `jaxpr`, nested calls
    counted once per enclosing site (the copies XLA's inlining makes)."""
    out: Counter = Counter()
    for eqn in jaxpr.eqns:
        name = eqn.params.get("name")
        if name in names:
            out[name] += 1
        for value in eqn.params.values():
            for sub in _sub_jaxprs(value):
                out.update(call_sites(sub, names))
    return out


P = sj.Params(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2, dt=1e-3, zeta=0.5)


def _lane(mode):
    p = jax.tree_util.tree_map(jnp.asarray, P)
    der = derive(p)
    x = (
        jnp.asarray([0.1, -0.2, 0.15, 0.5, -1.0, 2.0])
        if mode == STATE_N
        else jnp.asarray([-0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    )
    c = state_carry(x, mode)
    return p, der, c


def test_the_complete_step_calls_the_rhs_from_one_site():
    p, der, c = _lane(STATE_L)
    jaxpr = jax.make_jaxpr(lambda c: complete_step(p, der, c))(c).jaxpr
    sites = call_sites(jaxpr)
    # one evaluation site (the loop's), holding each state's RHS once
    assert sites["evaluate"] == 1, sites
    assert sites["rhs_one_wheel_t"] == 1 and sites["rhs_N_t"] == 1, sites


def test_the_fast_step_calls_its_rhs_from_one_site():
    for mode, flight, name in ((STATE_L, False, "rhs_one_wheel_t"), (STATE_N, True, "rhs_N_t")):
        p, der, c = _lane(mode)
        lane = Lane(c, *lane_cache(p, der, c))
        # (traced at once, in this iteration: B023's late binding cannot bite)
        jaxpr = jax.make_jaxpr(lambda lane: fast_step(p, der, lane, flight))(lane).jaxpr  # noqa: B023
        sites = call_sites(jaxpr)
        assert sites[name] == 1, sites
        assert sites["evaluate"] == 0, sites  # the no-event step needs no switch


def test_the_site_count_sees_straight_line_code():
    """The counter can fail: a step written as straight-line stages has four RHS sites."""
    p, der, c = _lane(STATE_L)

    def straight(c):
        x = c.x
        for _ in range(4):
            x = x + 1e-3 * evaluate(STATE_L, p, der, x, jnp.zeros(2, dtype=bool)).dx
        return x

    assert call_sites(jax.make_jaxpr(straight)(c).jaxpr)["evaluate"] == 4
