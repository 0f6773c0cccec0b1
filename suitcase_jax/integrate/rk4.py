"""Classical fixed-step RK4: its tableau (`STAGE_C`, `STAGE_W`), written once, and the plain step.

Every route of the engine uses this tableau: the complete step (`stepper.complete_step`, its
stages the iterations of its one evaluation loop) and the no-event step (`fast._rk4_cached`,
its first stage from the lane's cache).  `rk4` is the textbook step over the state selected
with lax.switch, discrete state frozen: the tests' reference route (tests/test_states.py and
tests/test_trajectories.py check convergence and exact solutions through it; the engine's two
loops equal it step for step, tests/test_engine.py).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..model.states import evaluate

# (NumPy: importing starts no JAX backend)
STAGE_C = np.array([0.0, 0.5, 0.5, 1.0])  # stage offsets
STAGE_W = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0  # weights


def rk4(p, der, mode, flags, x, h):
    """One RK4 step of size h (h may be 0: identity). Returns (x_new, StateEval at x)."""

    def stage(carry, cw):
        k_prev, acc = carry
        c, w = cw
        stage_eval = evaluate(mode, p, der, x + c * h * k_prev, flags)
        return (stage_eval.dx, acc + w * stage_eval.dx), stage_eval

    (_, acc), evs = jax.lax.scan(stage, (jnp.zeros_like(x), jnp.zeros_like(x)), (STAGE_C, STAGE_W))
    return x + h * acc, jax.tree_util.tree_map(lambda a: a[0], evs)


def hermite(x0, f0, x1, f1, h, s):
    """Cubic Hermite interpolant of one step at fraction s in [0, 1] (dense output)."""
    s2, s3 = s * s, s * s * s
    return (
        (2 * s3 - 3 * s2 + 1) * x0
        + (s3 - 2 * s2 + s) * h * f0
        + (-2 * s3 + 3 * s2) * x1
        + (s3 - s2) * h * f1
    )
