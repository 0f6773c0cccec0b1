"""Throughput of the batch engine: trajectories/s and trajectory-steps/s of `run_batch` against
batch size and chunk_steps, and the compile time (first call minus second call).

    python benchmarks/sweep_throughput.py            # Fig. 9 suitcase, 1024 trajectories
    python benchmarks/sweep_throughput.py --quick    # a small run to check that it works

Steps are counted per trajectory as t_outcome/dt (t_end/dt when undecided), i.e. the steps the
trajectory needed, not the steps its lane spent waiting at the end of a chunk.  Every
(batch_size, chunk_steps) pair compiles once; the "first" column includes that compile.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np


def workload(n: int, t_end: float, seed: int = 0):
    """n trajectories of the Fig. 9 suitcase spread over the v x beta0 map (fixed seed)."""
    from suitcase_jax import Params

    rng = np.random.default_rng(seed)
    v = rng.uniform(0.3, 3.0, n)
    beta0 = rng.uniform(-0.4, -0.02, n)
    params = Params(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2, v=v, t_end=t_end)
    return params, beta0, np.zeros(n), np.zeros(n)


def trajectory_steps(res, t_end: float, dt: float) -> float:
    t = np.where(np.isnan(res["t_outcome"]), t_end, res["t_outcome"])
    return float(np.sum(np.ceil(t / dt - 1e-9)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke test)")
    ap.add_argument("--n", type=int, help="trajectories per call")
    ap.add_argument("--t-end", type=float, help="simulated time per trajectory (s)")
    ap.add_argument("--batch-sizes", type=lambda s: [int(x) for x in s.split(",")])
    ap.add_argument("--chunk-steps", type=lambda s: [int(x) for x in s.split(",")])
    args = ap.parse_args(argv)

    import jax

    import suitcase_jax

    suitcase_jax.configure()
    from suitcase_jax.batch import run_batch
    from suitcase_jax.io.hdf5 import device_description

    if args.quick:
        n, t_end, sizes, chunks = 64, 2.0, [16, 64], [128, 512]
    else:
        n, t_end, sizes, chunks = 1024, 8.0, [64, 256, 1024], [64, 256, 1024]
    n = args.n or n
    t_end = args.t_end or t_end
    sizes = args.batch_sizes or sizes
    chunks = args.chunk_steps or chunks
    dt = 1e-3
    params, beta0, omega0, psi0 = workload(n, t_end)

    print(f"machine: {platform.platform()}, {platform.machine()}, {os.cpu_count()} CPUs")
    print(
        f"python {platform.python_version()}, jax {jax.__version__}, "
        f"suitcase_jax {suitcase_jax.__version__}, x64={jax.config.jax_enable_x64}"
    )
    print(f"device: {device_description()}")
    print(
        f"workload: {n} trajectories, Fig. 9 suitcase, v in [0.3, 3], beta0 in [-0.4, -0.02],"
        f" t_end {t_end:g} s, dt {dt:g} s"
    )
    head = (
        f"{'batch':>6} {'chunk':>6} {'first s':>9} {'second s':>9} {'compile s':>9} "
        f"{'traj/s':>9} {'steps/s':>11} {'outcomes':>24}"
    )
    print(head)
    print("-" * len(head))
    for bs in sizes:
        for cs in chunks:
            t0 = time.perf_counter()
            run_batch(params, beta0, omega0, psi0, "L", batch_size=bs, chunk_steps=cs)
            t1 = time.perf_counter()
            res = run_batch(params, beta0, omega0, psi0, "L", batch_size=bs, chunk_steps=cs)
            t2 = time.perf_counter()
            first, second = t1 - t0, t2 - t1
            steps = trajectory_steps(res, t_end, dt)
            counts = np.bincount(res["outcome"].astype(int), minlength=6)
            oc = "/".join(str(c) for c in counts)
            print(
                f"{bs:>6} {cs:>6} {first:>9.2f} {second:>9.2f} {first - second:>9.2f} "
                f"{n / second:>9.1f} {steps / second:>11.3g} {oc:>24}",
                flush=True,
            )
    print("outcomes: stable/overturned/jackknifed/undecided/nonfinite/flight_excluded")
    return 0


if __name__ == "__main__":
    sys.exit(main())
