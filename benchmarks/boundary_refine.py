"""The bisected boundary of the Fig. 9 suitcase: wall time and trajectories, against a grid
(the adaptive quadtree boundary against a brute-force map: benchmarks/boundary_adaptive.py).

    python benchmarks/boundary_refine.py [--speeds 256] [--coarse 16] [--tol 1e-3]
                                         [--devices all] [--json OUT]

`sweeps/fig9.toml` (mode L, v x beta0, t_end 10 s, dt 1 ms, beta0 from -0.01 to -0.4 rad) at
--speeds speeds and a coarse grid of --coarse tilts; every stable/non-stable change of each
column is bisected to --tol rad (`suitcase_jax.basins.boundary.run_boundary`: one engine call
for the coarse map, then one per bisection round for all brackets together), into a netCDF file
in a temporary folder.  Prints:

- the wall time of the coarse map, of the refinement (its rounds) and in all, after a warm-up
  call that compiles the engine's programs for the batch shape (reported separately);
- the trajectories computed (coarse + refinement) and those of a plain grid of the same
  resolution: --speeds x (ceil(0.39 / tol) + 1) tilts;
- the crossings found, their branches, and the load average of the machine (the box may be
  shared: say so when quoting the numbers).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speeds", type=int, default=256)
    ap.add_argument("--coarse", type=int, default=16, help="coarse tilts per speed")
    ap.add_argument("--tol", type=float, default=1e-3)
    ap.add_argument("--devices", default="all")
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args(argv)

    import numpy as np

    from suitcase_jax.cli import configure_process

    configure_process()  # the CLI's settings and persistent cache: compile once per shape
    import jax

    from suitcase_jax.basins import boundary as bd
    from suitcase_jax.basins.engine import EngineClassifier
    from suitcase_jax.sweep.config import load_config

    cfg = load_config(
        ROOT / "sweeps" / "fig9.toml", {"axes.v.num": args.speeds, "axes.beta0.num": args.coarse}
    )
    load0 = os.getloadavg()
    clf = EngineClassifier(cfg, cfg.axis_names, devices=args.devices)
    t = time.perf_counter()
    clf(np.array([[1.0, -0.1]] * 2))  # warm-up: compile (or load) programs
    compile_s = time.perf_counter() - t

    timings = {}

    def timed(points):
        t0 = time.perf_counter()
        out = clf(points)
        timings.setdefault("calls", []).append((len(points), time.perf_counter() - t0))
        return out

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = bd.run_boundary(
            cfg,
            method="bisect",
            tol=args.tol,
            out=Path(tmp) / "b.nc",
            classifier=timed,
            devices=args.devices,
            log=lambda m: print(m, file=sys.stderr),
        )
        wall = time.perf_counter() - t0
    rb = res.boundary
    calls = timings["calls"]
    span = abs(cfg.axes[1].values[-1] - cfg.axes[1].values[0])
    grid_n = args.speeds * (math.ceil(span / args.tol) + 1)
    out = {
        "speeds": args.speeds,
        "coarse": args.coarse,
        "tol": args.tol,
        "devices": len(jax.devices()) if args.devices == "all" else int(args.devices),
        "batch_size": cfg.batch_size,
        "t_end": cfg.resolved["integration"]["t_end"],
        "compile_or_load_s": round(compile_s, 1),
        "coarse_s": round(calls[0][1], 1),
        "coarse_traj": calls[0][0],
        "refine_s": round(sum(c[1] for c in calls[1:]), 1),
        "refine_traj": sum(c[0] for c in calls[1:]),
        "rounds": len(calls) - 1,
        "round_sizes": [c[0] for c in calls[1:]],
        "round_s": [round(c[1], 1) for c in calls[1:]],
        "wall_s": round(wall, 1),
        "grid_traj_same_resolution": grid_n,
        "crossings": rb.n,
        "max_branches_per_column": int(rb.branch.max()) + 1 if rb.n else 0,
        "columns_with_loops": int(len({int(c) for c in rb.column[rb.branch >= 2]})),
        "loadavg_before": [round(x, 2) for x in load0],
        "loadavg_after": [round(x, 2) for x in os.getloadavg()],
    }
    total = out["coarse_traj"] + out["refine_traj"]
    out["traj_total"] = total
    out["traj_per_s"] = round(total / wall, 1) if wall > 0 else None
    out["fraction_of_grid"] = round(total / grid_n, 4)
    for k, v in out.items():
        print(f"{k:>28}: {v}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
