"""Cost of the engine's no-event rounds per lane-step, by motion-state class and block size.

    python benchmarks/fast_step_cost.py [--blocks 8 32 128 512] [--reps 40]

The lanes are real ones: the Fig. 9 suitcase's 32 x 32 v x beta0 map (t_end 10, dt 1 ms,
zeta 0.5, heading 0) run for `--warm-steps` steps of the engine, so the one-wheel (L/R) and
flight (N) lanes are in the states a map integrates.  For each class and block size, a block of
that many such lanes (repeated if the class has fewer) is advanced by `schedule._fast_rows`
(rounds of `batch.INNER` steps) 16 times in one compiled loop; the table gives the best of
`--reps` calls in microseconds per lane-step (each lane's attempted steps, a lane frozen after
its first event included) and the compile time of each program.  Run it before and after an
engine change, in the same session: the box's speed varies from hour to hour.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import suitcase_jax as sj
from suitcase_jax import batch
from suitcase_jax.integrate.lanes import const_width, lane_width
from suitcase_jax.integrate.schedule import _fast_rows, lane_fields
from suitcase_jax.outcomes import RUNNING, STATE_L, STATE_N

sj.configure()  # this script owns its process: float64, devices, XLA flags

from map_speed import FIG9, grid  # noqa: E402 (after configure: it imports the package) the map of benchmarks/map_speed.py (same folder)

CALLS = 16


def map_lanes(n: int, warm_rounds: int):
    """(constant rows, lane rows) of the n x n Fig. 9 map after `warm_rounds` engine rounds."""
    v, beta0 = grid(n)
    consts, rows = batch.prepare_rows(
        sj.Params(**FIG9, t_end=10.0).replace(v=v), "L", beta0, 0.0, chi0=0.0, batch_size=n * n
    )
    prog, (rows_at, _, rounds_at) = batch.mesh_program(
        n * n,
        lane_width(),
        const_width(),
        batch.BLOCK,
        batch.SLOW_BLOCK,
        batch.INNER,
        (jax.devices()[0],),
    )
    out, _ = prog(
        jax.device_put(consts, rows_at),
        jax.device_put(rows, rows_at),
        jax.device_put(np.int32(warm_rounds), rounds_at),
    )
    return consts, np.asarray(out)


def measure(consts, rows, idx, flight: bool, reps: int):
    C, R = jnp.asarray(consts[idx]), jnp.asarray(rows[idx])
    fn = jax.jit(
        lambda c, r: jax.lax.fori_loop(
            0, CALLS, lambda i, r: _fast_rows(c, r, flight, batch.INNER)[0], r
        )
    )
    t0 = time.process_time()
    fn = fn.lower(C, R).compile()
    t_compile = time.process_time() - t0
    fn(C, R).block_until_ready()
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        fn(C, R).block_until_ready()
        best = min(best, time.perf_counter() - t0)
    return best / (CALLS * batch.INNER * len(idx)) * 1e6, t_compile


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, nargs="+", default=[8, 32, 128, 512])
    ap.add_argument("--reps", type=int, default=40)
    ap.add_argument(
        "--warm-steps",
        type=int,
        default=160,
        help="engine steps (0.16 s of the map) before the lanes are taken",
    )
    args = ap.parse_args()
    print(
        f"machine: {platform.platform()}, {os.cpu_count()} CPUs; JAX {jax.__version__} "
        f"({jax.devices()[0].platform}), x64 {jax.config.jax_enable_x64}; "
        f"INNER {batch.INNER}"
    )
    consts, rows = map_lanes(32, -(-args.warm_steps // batch.INNER))
    mode, status = map(np.asarray, lane_fields(jnp.asarray(rows)))
    running = status == RUNNING
    classes = {
        "one wheel (L/R)": (running & (mode >= STATE_L) & (mode < STATE_N), False),
        "flight (N)": (running & (mode == STATE_N), True),
    }
    print("| class | lanes in the map | block | us per lane-step | compile s |")
    print("|---|---|---|---|---|")
    for name, (mask, flight) in classes.items():
        pool = np.nonzero(mask)[0]
        if pool.size == 0:
            print(f"| {name} | 0 | - | - | - |")
            continue
        for block in args.blocks:
            us, tc = measure(consts, rows, np.resize(pool, block), flight, args.reps)
            print(f"| {name} | {pool.size} | {block} | {us:.2f} | {tc:.1f} |")


if __name__ == "__main__":
    main()
