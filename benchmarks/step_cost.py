"""Cost of one hybrid step per lane, and of its parts, against the batch size.

    python benchmarks/step_cost.py [--batch 8 64 256 1024]

Prints microseconds per lane for: one RHS evaluation through lax.switch (all branches run under
vmap), one RK4 step of the complete step's kind (switch), one no-event step of the one-wheel
class (fast.py: one RHS, no switch), and one step of the engine's schedule (schedule.py, the
Fig. 9 lanes from their start: blocks by state, the complete step where something happens),
with the ratio engine step / RK4.  Machine and JAX version are printed with the table.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import numpy as np

import suitcase_jax as sj
from suitcase_jax import batch
from suitcase_jax.integrate.rk4 import rk4
from suitcase_jax.model.states import evaluate

sj.configure()  # this script owns its process: float64, devices, XLA flags

REPS = 64


def _timed(fn, *args):
    fn(*args).block_until_ready()
    t0 = time.perf_counter()
    fn(*args).block_until_ready()
    return time.perf_counter() - t0


def measure(B: int):
    from suitcase_jax.integrate.lanes import unpack_const, unpack_lane
    from suitcase_jax.integrate.schedule import _fast_rows

    P = sj.Params(e=0.135, f=0.06, m=7.2)  # the Fig. 9 suitcase, a v x beta0 spread
    consts, rows = batch.prepare_rows(
        P.replace(v=np.linspace(0.5, 3, B)),
        "L",
        -np.linspace(0.02, 0.35, B),
        0.0,
        0.0,
        batch_size=B,
    )
    C, R = jax.numpy.asarray(consts), jax.numpy.asarray(rows)

    def looped(f):
        def body(crow, row):
            p, d = unpack_const(crow)
            c = unpack_lane(row).c
            return jax.lax.fori_loop(
                0, REPS, lambda i, x: x + 1e-12 * f(p, d, c._replace(x=x)), c.x
            )

        return jax.jit(jax.vmap(body))

    per = lambda s: s / REPS / B * 1e6  # noqa: E731  microseconds per lane and call
    t_eval = per(_timed(looped(lambda p, d, c: evaluate(c.d.mode, p, d, c.x, c.d.flags).dx), C, R))
    t_rk4 = per(_timed(looped(lambda p, d, c: rk4(p, d, c.d.mode, c.d.flags, c.x, 1e-3)[0]), C, R))
    fast = jax.jit(
        lambda c, r: jax.lax.fori_loop(0, REPS, lambda i, r: _fast_rows(c, r, False)[0] * 1.0, r)
    )
    t_fast = per(_timed(fast, C, R))
    chunk, (rows_at, _, rounds_at) = batch.mesh_program(
        B,
        R.shape[1],
        C.shape[1],
        min(batch.BLOCK, B),
        batch.SLOW_BLOCK,
        batch.INNER,
        (jax.devices()[0],),
    )
    rounds = jax.device_put(np.int32(-(-REPS // batch.INNER)), rounds_at)
    t_step = per(
        _timed(
            lambda c, r: chunk(jax.device_put(c, rows_at), jax.device_put(r, rows_at), rounds)[0],
            C,
            R,
        )
    )
    return t_eval, t_rk4, t_fast, t_step


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[8, 64, 256, 1024])
    args = ap.parse_args()
    print(
        f"machine: {platform.platform()}, {os.cpu_count()} CPUs; JAX {jax.__version__} "
        f"({jax.devices()[0].platform}), x64 {jax.config.jax_enable_x64}"
    )
    print(
        "| lanes | RHS eval (switch) [us/lane] | RK4 step (switch) [us/lane] | "
        "fast one-wheel step [us/lane] | engine step [us/lane] | step / RK4 | lane-steps/s |"
    )
    print("|---|---|---|---|---|---|---|")
    for B in args.batch:
        e, r, f, s = measure(B)
        print(f"| {B} | {e:.2f} | {r:.2f} | {f:.2f} | {s:.2f} | {s / r:.1f} | {1e6 / s:,.0f} |")


if __name__ == "__main__":
    main()
