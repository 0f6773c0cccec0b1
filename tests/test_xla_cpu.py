"""The compiler seam's trace-time tricks (suitcase_jax/integrate/xla_cpu.py): each changes no
number, and each does on XLA:CPU what it is there for (so that a JAX release on which it no
longer does shows here).  The XLA flags are tested in tests/test_runtime.py, the hoisting in
tests/test_hoisting.py, the small buffers in tests/test_small_buffers.py."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jaxlib
import numpy as np
import pytest

from suitcase_jax import Params
from suitcase_jax.integrate import xla_cpu
from suitcase_jax.model.derived import derive
from suitcase_jax.model.states import LEFT, rhs_N_t, rhs_one_wheel_t

P9 = Params(e=0.135, f=0.06, m=7.2)  # the Fig. 9 suitcase
STORE_APPLIES = (
    xla_cpu._version(xla_cpu.STORE_SHARED[0])
    <= xla_cpu._version(jaxlib.__version__)
    < xla_cpu._version(xla_cpu.STORE_SHARED[1])
)


def test_keep_is_the_identity_bit_for_bit():
    """x / 1.0 == x for every normal number, signed zero, infinity and NaN.  Subnormals are
    flushed to zero, as by every arithmetic operation of XLA:CPU (it computes with FTZ/DAZ:
    x * 1.0 flushes them too), so a kept value reads the same to every later operation."""
    normal = jnp.array([0.0, -0.0, -3.5e-308, 1.0 / 3.0, -7.25e300, jnp.inf, -jnp.inf, jnp.nan])
    tiny = jnp.array([1e-310, -(2.0**-1074)])
    bits = lambda a: np.asarray(a).view(np.int64)  # noqa: E731
    keep = jax.jit(lambda a, o: xla_cpu.keep(o, (a, (a, a))))
    for x in (normal, tiny):
        one = jnp.ones_like(x)
        for out in (xla_cpu.keep(one, (x,))[0], keep(x, one)[1][0]):
            like = x if x is normal else jax.jit(lambda a, o: a * o)(x, one)
            assert np.array_equal(bits(out), bits(like))


def test_the_store_hook_is_a_pytree_of_exactly_one():
    share = jax.vmap(lambda dt: xla_cpu.Store((dt == dt).astype(jnp.float64)))(
        jnp.array([1e-3, 5e-4])
    )
    assert np.array_equal(np.asarray(share.one), [1.0, 1.0])
    leaves, tree = jax.tree_util.tree_flatten(share)
    assert len(leaves) == 1 and isinstance(
        jax.tree_util.tree_unflatten(tree, leaves), xla_cpu.Store
    )


def _compiled_batched_rhs(rhs, stored):
    """The compiled text of `rhs` vmapped over 128 lanes of the Fig. 9 suitcase, with the
    seam's `Store` hook (per-lane one) or no hook."""
    X = jnp.asarray(np.random.default_rng(3).uniform(-0.3, 0.3, (128, 6)))

    def batch(x, dts):
        def lane(xi, dt):
            share = xla_cpu.Store((dt == dt).astype(jnp.float64)) if stored else None
            return rhs(P9, derive(P9), tuple(xi[i] for i in range(6)), share)

        return jax.vmap(lane)(x, dts)

    return jax.jit(batch).lower(X, jnp.full(128, 1e-3)).compile().as_text()


@pytest.mark.parametrize("state", ["N", "L"])
def test_stored_shared_values_compute_the_pose_trigonometry_once(state):
    """XLA:CPU has no multi-output fusion: without the store, every output of the RHS
    recomputes the pose's sines and cosines in its own fused loop (the flight RHS: 37 of them
    instead of 6 on jaxlib 0.10).  With the hook each is computed once."""
    if not STORE_APPLIES:
        pytest.skip(f"the seam stores nothing on jaxlib {jaxlib.__version__}")
    rhs = {
        "N": lambda p, der, x, s: rhs_N_t(p, der, x, (True, False), s).dx,
        "L": lambda p, der, x, s: rhs_one_wheel_t(p, der, x, (False, True), LEFT, s).dx,
    }[state]
    trig = lambda text: text.count(" sine(") + text.count(" cosine(")  # noqa: E731
    kept, plain = _compiled_batched_rhs(rhs, True), _compiled_batched_rhs(rhs, False)
    n_angles = 3 if state == "N" else 2  # N: yaw, pitch, roll; L: beta, psi
    # (+1 in N: the angle rates' tan(pitch), which XLA expands into a sine over a cosine)
    assert trig(kept) <= 2 * n_angles + (state == "N")
    assert trig(plain) >= 2 * trig(kept)


@pytest.mark.parametrize("state", ["N", "L"])
def test_the_store_changes_no_number(state):
    X = np.random.default_rng(5).uniform(-0.3, 0.3, (64, 6))
    rhs = {
        "N": lambda x, s: rhs_N_t(P9, derive(P9), x, (True, True), s),
        "L": lambda x, s: rhs_one_wheel_t(P9, derive(P9), x, (False, True), LEFT, s),
    }[state]

    def run(stored):
        def lane(x):
            share = xla_cpu.Store((x[0] == x[0]).astype(jnp.float64)) if stored else None
            return rhs(tuple(x[i] for i in range(6)), share)

        return jax.jit(jax.vmap(lane))(jnp.asarray(X))

    for a, b in zip(jax.tree_util.tree_leaves(run(True)), jax.tree_util.tree_leaves(run(False))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_share_for_follows_the_platform():
    p = jax.tree_util.tree_map(jnp.asarray, P9)
    with xla_cpu.for_platform("cuda"):
        assert xla_cpu.share_for(p) is None
    with xla_cpu.for_platform("cpu"):
        assert (xla_cpu.share_for(p) is not None) == STORE_APPLIES
