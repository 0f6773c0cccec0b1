"""Peak memory of `run_batch` against the number of lanes (issue 25; run by hand, not a test).

    python benchmarks/batch_memory.py [--lanes 1e5,1e6,1e7] [--t-end 0.01] [--old 1e5,1e6]

Each count runs in a fresh process: it compiles and warms up on 64 lanes, reads its peak RSS
(``ru_maxrss``: the baseline, compilation included), then integrates N trajectories (v and
beta0 varying per lane, a short t_end so that it finishes) and reads the peak again.  The
growth over the baseline, per lane, is what the lanes cost: the caller's input arrays and the
results (~100 bytes a lane together) once `run_batch` streams its lanes in pieces of
`batch.PIECE_LANES`.  ``--old N,...`` runs those counts as one piece (`PIECE_LANES` = N: how
`run_batch` worked before, every lane's rows held at once) in the same session, for the
ratio.  Timings depend on the machine's load; memory much less.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def child(n: int, t_end: float, piece: int | None) -> dict:
    import numpy as np

    import suitcase_jax as sj

    getattr(sj, "configure", lambda **k: None)()
    from suitcase_jax import batch

    if piece:
        batch.PIECE_LANES = piece
    warm = sj.run_batch(
        sj.Params(v=np.linspace(0.5, 3.0, 64), t_end=t_end), np.linspace(-0.05, -0.3, 64), 0.0, 0.0
    )
    assert warm["outcome"].size == 64
    base = _rss_mb()
    t0 = time.perf_counter()
    params = sj.Params(v=np.linspace(0.5, 3.0, n), t_end=t_end)
    b0 = np.linspace(-0.05, -0.3, n)
    out = sj.run_batch(params, b0, 0.0, 0.0)
    wall = time.perf_counter() - t0
    peak = _rss_mb()
    result_bytes = sum(a.nbytes for a in out.values())
    return {
        "lanes": n,
        "piece": batch.PIECE_LANES,
        "baseline_mb": round(base, 1),
        "peak_mb": round(peak, 1),
        "growth_mb": round(peak - base, 1),
        "growth_bytes_per_lane": round((peak - base) * 2**20 / n, 1),
        "inputs_results_bytes_per_lane": round((params.v.nbytes + b0.nbytes + result_bytes) / n, 1),
        "wall_s": round(wall, 1),
        "outcomes": int(np.unique(out["outcome"]).size),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--lanes", default="1e5,1e6,1e7")
    ap.add_argument("--old", default="", help="counts to run as one piece (the old way)")
    ap.add_argument("--t-end", type=float, default=0.01)
    ap.add_argument("--json", default=None, help="write the rows here")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        n, piece = (int(float(x)) for x in args.child.split(":"))
        print(json.dumps(child(n, args.t_end, piece or None)), flush=True)
        return 0
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    # the command line's compilation cache: each child loads the programs, not compiles them
    env.setdefault(
        "JAX_COMPILATION_CACHE_DIR",
        os.path.join(os.path.expanduser("~"), ".cache", "suitcase_jax", "jax"),
    )
    runs = [(int(float(x)), 0) for x in args.lanes.split(",") if x.strip()]
    runs += [(int(float(x)), int(float(x))) for x in args.old.split(",") if x.strip()]
    print(
        f"{platform.node()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; "
        f"t_end {args.t_end}",
        flush=True,
    )
    rows = []
    for n, piece in runs:
        t0 = time.perf_counter()
        p = subprocess.run(
            [sys.executable, __file__, "--child", f"{n}:{piece}", "--t-end", str(args.t_end)],
            env=env,
            capture_output=True,
            text=True,
        )
        if p.returncode != 0:
            row = {
                "lanes": n,
                "piece": piece or "default",
                "failed": p.returncode,
                "stderr": p.stderr.strip().splitlines()[-1:],
            }
        else:
            row = json.loads(p.stdout.strip().splitlines()[-1])
        row["process_s"] = round(time.perf_counter() - t0, 1)
        rows.append(row)
        print(row, flush=True)
    print(
        "\n| lanes | lanes per piece | baseline MB | peak MB | growth MB | growth B/lane | "
        "inputs+results B/lane | run_batch s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "failed" in r:
            print(f"| {r['lanes']:.0e} | {r['piece']} | failed ({r['failed']}) | | | | | |")
            continue
        print(
            f"| {r['lanes']:.0e} | {r['piece']} | {r['baseline_mb']} | {r['peak_mb']} | "
            f"{r['growth_mb']} | {r['growth_bytes_per_lane']} | "
            f"{r['inputs_results_bytes_per_lane']} | {r['wall_s']} |"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
