"""Memory and fixed cost per tile of a sweep (issue 8): RSS flat over tiles, peak RSS of 10^6.

    python benchmarks/sweep_memory.py tiles [--tiles 256]   # RSS after each tile, s per tile
    python benchmarks/sweep_memory.py big [--points 1000000] # peak RSS of a 10^6-point sweep

`tiles`: a sweep of `--tiles` tiles of 8 trajectories (batch_size 8) that each end after two
steps (t_end = 2 dt), so a tile's wall time is the sweep's fixed cost per tile (inputs, initial
rows, one chunk call, the file write).  Prints RSS after the first tiles and the last, its
growth per tile over the second half, and the median wall time per tile (compilation is in the
first tile).  `big`: `--points` trajectories (v x beta0) at the default tile size (4096) and
batch size (1024), t_end = 2 ms; prints the peak RSS (ru_maxrss) and the wall time.

Runs the `suitcase_jax` on sys.path (point PYTHONPATH at another checkout to compare).  Writes
only into a temporary folder.  Use one process per measurement (peak RSS is per process).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def config(n_v: int, n_beta: int, tile_size: int, batch_size: int, out: Path) -> dict:
    return {
        "sweep": {"name": "mem", "mode": "L", "out": str(out), "tile_size": tile_size},
        "params": {"e": 0.135, "f": 0.06, "m": 7.2},
        "initial": {"omega0": 0.0, "psi0": 0.0},
        "integration": {"dt": 1e-3, "t_end": 2e-3, "batch_size": batch_size},
        "axes": {
            "v": {"start": 0.5, "stop": 3.0, "num": n_v},
            "beta0": {"start": -0.35, "stop": -0.05, "num": n_beta},
        },
    }


def run(cfg_dict: dict, per_tile: list | None = None):
    import suitcase_jax

    suitcase_jax.configure()
    from suitcase_jax.io import hdf5
    from suitcase_jax.sweep import resolve_config, run_sweep

    t0 = time.perf_counter()
    cfg = resolve_config(cfg_dict)
    t_resolve = time.perf_counter() - t0
    if per_tile is not None:
        write = hdf5.write_tile

        def spy(*a, **k):
            write(*a, **k)
            per_tile.append((time.perf_counter(), rss_mb()))

        hdf5.write_tile = spy
    t1 = time.perf_counter()
    res = run_sweep(cfg, progress=False, log=lambda s: None)
    return cfg, res, t_resolve, time.perf_counter() - t1, t1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("what", choices=["tiles", "big"])
    ap.add_argument("--tiles", type=int, default=256)
    ap.add_argument("--points", type=int, default=1_000_000)
    args = ap.parse_args(argv)
    import jax

    print(
        f"python {sys.version.split()[0]}, jax {jax.__version__}, {os.cpu_count()} CPUs, "
        f"suitcase_jax from {Path(__import__('suitcase_jax').__file__).parent}"
    )
    with tempfile.TemporaryDirectory(prefix="sweep_memory_") as tmp:
        out = Path(tmp) / "mem.h5"
        if args.what == "tiles":
            n = args.tiles * 8
            per: list = []
            cfg, res, t_res, wall, t1 = run(config(n // 16, 16, 8, 8, out), per)
            times = [b[0] - a[0] for a, b in zip(per, per[1:])]
            rss = [r for _, r in per]
            half = len(rss) // 2
            growth = (rss[-1] - rss[half]) / max(1, len(rss) - 1 - half)
            print(
                f"{cfg.n_tiles} tiles of 8 trajectories (t_end 2 ms), {res.status}; "
                f"resolve {t_res:.2f} s, run_sweep {wall:.1f} s"
            )
            print(
                f"RSS after tile 1: {rss[0]:.1f} MB, tile 10: {rss[min(9, len(rss) - 1)]:.1f} "
                f"MB, tile {len(rss)}: {rss[-1]:.1f} MB; growth over the second half "
                f"{growth * 1024:.1f} kB/tile"
            )
            print(
                f"wall time per tile (tiles 2..): median {statistics.median(times):.4f} s, "
                f"mean {statistics.fmean(times):.4f} s; first tile (pre-check and "
                f"compilation) done {per[0][0] - t1:.1f} s into run_sweep"
            )
        else:
            import math

            n_beta = 1000
            n_v = math.ceil(args.points / n_beta)
            cfg, res, t_res, wall, _ = run(config(n_v, n_beta, 4096, 1024, out))
            print(
                f"{cfg.n_points} trajectories in {cfg.n_tiles} tiles (t_end 2 ms), "
                f"{res.status}; resolve {t_res:.1f} s, run_sweep {wall:.1f} s; "
                f"file {out.stat().st_size / 2**20:.0f} MB"
            )
            print(f"peak RSS {peak_mb():.0f} MB (ru_maxrss), RSS at the end {rss_mb():.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
