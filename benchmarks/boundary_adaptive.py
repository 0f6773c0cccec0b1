"""The adaptive (quadtree) boundary against a brute-force fine map of the same window.

    python benchmarks/boundary_adaptive.py --brute RESULTS.h5 [--brute-log LOG]
        [--tol 1e-3] [--tol-across 1e-3] [--pad 1] [--coarse 33x16] [--bisect]
        [--out-dir DIR] [--json OUT]

The window is `sweeps/fig9_window1024.toml`: the Fig. 9 suitcase (Omega0 = 0, psi0 = 0, t_end
10 s, dt 1 ms), v 1.0-2.0 m/s x |beta0| 0.05-0.4 rad.  The brute-force map is that config run
as it is (1024 x 1024 = 1,048,576 trajectories):

    nice -n 5 suitcase-jax run sweeps/fig9_window1024.toml --out /somewhere/w1024.h5

(its wall time: pass the `/usr/bin/time -v` log of that run as --brute-log, or --brute-wall S).
This script runs the adaptive boundary (`basins.boundary.run_boundary`, method quadtree) from a
coarse grid of the same window (--coarse NVxNB points) to --tol rad along beta0 and
--tol-across m/s along v, after a warm-up call that compiles the engine's programs (reported
apart), and compares:

- loop columns (speeds where the stable set along |beta0|, read from 0.05 rad, is not one
  interval starting there) of each, their clusters in v, the |beta0| of the loops and the
  thickness of the unstable filament (the first non-stable run of a loop column);
- which brute-force loop columns the adaptive run finds within one brute-force column, and the
  reverse;
- the first crossing (the edge of the domain of attraction) of each column against the brute
  force's nearest column;
- trajectories and wall time of each.

--bisect also runs the one-dimensional bisection from the same coarse grid (method bisect).
The box may be shared: say so when quoting the times; compare ratios measured the same way.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import suitcase_jax as sj

getattr(sj, "configure", lambda **k: None)()

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "sweeps" / "fig9_window1024.toml"


def clusters(v: np.ndarray, gap: float = 0.01) -> list[tuple[float, float, int]]:
    """(v_min, v_max, count) of runs of sorted values with steps <= gap."""
    v = np.sort(np.asarray(v, float))
    if not v.size:
        return []
    cut = np.nonzero(np.diff(v) > gap)[0] + 1
    return [(float(p[0]), float(p[-1]), int(p.size)) for p in np.split(v, cut)]


def cluster_table(v, where, thick, gap: float = 0.01) -> list[dict]:
    """Per cluster of loop columns: v range, count, |beta0| of the filaments, their thickness."""
    v, where, thick = (np.asarray(a, float) for a in (v, where, thick))
    order = np.argsort(v)
    v, where, thick = v[order], where[order], thick[order]
    out = []
    for idx in np.split(np.arange(v.size), np.nonzero(np.diff(v) > gap)[0] + 1):
        if not idx.size:
            continue
        out.append(
            {
                "v": [round(float(v[idx[0]]), 4), round(float(v[idx[-1]]), 4)],
                "columns": int(idx.size),
                "abs_beta0": [round(float(where[idx].min()), 4), round(float(where[idx].max()), 4)],
                "thickness_rad_min_median_max": [
                    round(float(np.min(thick[idx])), 5),
                    round(float(np.median(thick[idx])), 5),
                    round(float(np.max(thick[idx])), 5),
                ],
            }
        )
    return out


def dense_loops(st: np.ndarray, yabs: np.ndarray):
    """Loop columns of a dense map st[column, j] (j in reading order) and, per loop column, the
    |beta0| where its first non-stable run starts and that run's thickness."""
    from suitcase_jax.basins.quadtree import loop_columns_dense

    loops = np.nonzero(loop_columns_dense(st))[0]
    where, thick = [], []
    dy = float(np.abs(np.diff(yabs)).mean())
    for c in loops:
        s = st[c]
        a = int(np.argmin(s))  # first non-stable point
        b = a + int(np.argmax(s[a:]))  # next stable point
        where.append(float(yabs[a]))
        thick.append((b - a) * dy)  # a non-stable run of b - a points
    return loops, np.array(where), np.array(thick)


def first_edge(st: np.ndarray, yabs: np.ndarray) -> np.ndarray:
    """Per column the |beta0| midway between the last stable point before the first non-stable
    one and that one (NaN if the column starts non-stable or never turns)."""
    out = np.full(st.shape[0], np.nan)
    for c in range(st.shape[0]):
        s = st[c]
        if not s[0] or s.all():
            continue
        a = int(np.argmin(s))
        out[c] = 0.5 * (yabs[a - 1] + yabs[a])
    return out


def parse_wall(log: str | None) -> float | None:
    if not log or not os.path.exists(log):
        return None
    m = re.search(
        r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)",
        Path(log).read_text(errors="replace"),
    )
    if not m:
        return None
    parts = [float(p) for p in m.group(1).split(":")]
    return sum(p * 60**i for i, p in enumerate(reversed(parts)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--brute", required=True, help="results file of the 1024 x 1024 window")
    ap.add_argument("--brute-log", help="/usr/bin/time -v log of that run (its wall time)")
    ap.add_argument("--brute-wall", type=float, help="its wall time, s")
    ap.add_argument("--tol", type=float, default=1e-3, help="rad along beta0 (default 1e-3)")
    ap.add_argument(
        "--tol-across",
        type=float,
        default=1e-3,
        help="m/s along v (default 1e-3, the brute force's column spacing)",
    )
    ap.add_argument("--pad", type=int, default=1)
    ap.add_argument("--coarse", default="33x16", help="coarse points NVxNB (default 33x16)")
    ap.add_argument("--bisect", action="store_true", help="also run --method bisect")
    ap.add_argument("--devices", default="all")
    ap.add_argument("--out-dir", help="keep the boundary files and plots here")
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args(argv)

    import xarray as xr

    from suitcase_jax.basins import boundary as bd
    from suitcase_jax.basins import quadtree as qt
    from suitcase_jax.basins.engine import EngineClassifier
    from suitcase_jax.cli import enable_compilation_cache
    from suitcase_jax.outcomes import STABLE
    from suitcase_jax.sweep.config import load_config

    enable_compilation_cache()
    nv, nb = (int(t) for t in args.coarse.lower().split("x"))
    cfg = load_config(CONFIG, {"axes.v.num": nv, "axes.beta0.num": nb})
    out = {
        "config": str(CONFIG.relative_to(ROOT)),
        "coarse": [nv, nb],
        "tol": args.tol,
        "tol_across": args.tol_across,
        "pad": args.pad,
        "loadavg_before": [round(x, 2) for x in os.getloadavg()],
    }

    # ---- brute force
    ds = xr.open_dataset(args.brute, engine="h5netcdf")
    full = load_config(CONFIG)
    if ds.attrs.get("config_sha256") != full.sha256:
        print(f"warning: {args.brute} is not a run of {CONFIG.name} as shipped", file=sys.stderr)
    vb = ds["v"].values
    yb = np.abs(ds["beta0"].values)
    stb = ds["outcome"].values == STABLE  # (v, beta0), |beta0| ascending
    ds.close()
    b_loops, b_where, b_thick = dense_loops(stb, yb)
    b_edge = first_edge(stb, yb)
    wall_b = args.brute_wall or parse_wall(args.brute_log)
    out["brute"] = {
        "shape": list(stb.shape),
        "trajectories": int(stb.size),
        "wall_s": wall_b,
        "columns_with_loops": int(b_loops.size),
        "loop_clusters_v": clusters(vb[b_loops]),
        "loop_abs_beta0_range": [float(b_where.min()), float(b_where.max())]
        if b_loops.size
        else None,
        "filament_thickness_rad": [
            float(b_thick.min()),
            float(np.median(b_thick)),
            float(b_thick.max()),
        ]
        if b_loops.size
        else None,
        "step_v": float(np.diff(vb).mean()),
        "step_beta0": float(np.diff(yb).mean()),
        "clusters": cluster_table(vb[b_loops], b_where, b_thick),
    }

    # ---- adaptive
    clf = EngineClassifier(cfg, cfg.axis_names, devices=args.devices)
    t = time.perf_counter()
    clf(np.array([[1.5, -0.2]] * 2))  # compile (or load) the programs
    out["compile_or_load_s"] = round(time.perf_counter() - t, 1)
    calls = []

    def timed(points):
        t0 = time.perf_counter()
        r = clf(points)
        calls.append((len(points), round(time.perf_counter() - t0, 2)))
        return r

    keep = Path(args.out_dir) if args.out_dir else None
    tmp = tempfile.TemporaryDirectory()
    where = keep or Path(tmp.name)
    where.mkdir(parents=True, exist_ok=True)
    tag = f"quadtree_tol{args.tol:g}_pad{args.pad}"
    path = where / f"{tag}.nc"
    t0 = time.perf_counter()
    res = bd.run_boundary(
        cfg,
        method="quadtree",
        tol=args.tol,
        tol_across=args.tol_across,
        pad=args.pad,
        out=path,
        classifier=timed,
        force=True,
        log=lambda m: print(m, file=sys.stderr),
    )
    wall = time.perf_counter() - t0
    q = res.quadtree
    ya = np.abs(qt.fine_coords(q.y_coarse, q.levels_y, np.arange(q.ny)))
    va = qt.fine_coords(q.x_coarse, q.levels_x, np.arange(q.nx))
    sta = q.painted(0).astype(bool)  # (v, beta0) in reading order
    a_loops, a_where, a_thick = dense_loops(sta, ya)
    assert np.array_equal(np.sort(q.loop_i), a_loops)  # painted map == crossings
    a_edge = first_edge(sta, ya)
    n_traj = res.n_coarse + res.n_refine
    out["adaptive"] = {
        "trajectories": n_traj,
        "coarse": res.n_coarse,
        "refine": res.n_refine,
        "fraction_of_brute": round(n_traj / stb.size, 4),
        "fraction_of_its_fine_lattice": round(n_traj / (q.nx * q.ny), 4),
        "fine_lattice": [q.nx, q.ny],
        "step_v": q.step_x,
        "step_beta0": q.step_y,
        "calls": calls,
        "levels": [s.__dict__ for s in q.stats],
        "wall_s": round(wall, 1),
        "columns_with_loops": q.columns_with_loops,
        "n_columns": q.n_columns,
        "loop_clusters_v": clusters(va[a_loops]),
        "loop_abs_beta0_range": [float(a_where.min()), float(a_where.max())]
        if a_loops.size
        else None,
        "filament_thickness_rad": [
            float(a_thick.min()),
            float(np.median(a_thick)),
            float(a_thick.max()),
        ]
        if a_loops.size
        else None,
        "crossings": q.n,
        "clusters": cluster_table(va[a_loops], a_where, a_thick),
    }
    # ---- agreement
    db = np.diff(vb).mean()
    near_b = np.array(
        [np.abs(va[a_loops] - v).min() <= db if a_loops.size else False for v in vb[b_loops]], bool
    )
    near_a = np.array(
        [np.abs(vb[b_loops] - v).min() <= db if b_loops.size else False for v in va[a_loops]], bool
    )
    nb_of_a = np.abs(vb[None, :] - va[:, None]).argmin(axis=1)
    d_edge = np.abs(a_edge - b_edge[nb_of_a])
    out["agreement"] = {
        "brute_loop_columns_with_an_adaptive_one_within_a_column": [
            int(near_b.sum()),
            int(near_b.size),
        ],
        "adaptive_loop_columns_with_a_brute_one_within_a_column": [
            int(near_a.sum()),
            int(near_a.size),
        ],
        "first_edge_abs_diff_rad_median_p95_max": [
            float(np.nanmedian(d_edge)),
            float(np.nanpercentile(d_edge, 95)),
            float(np.nanmax(d_edge)),
        ],
    }
    if keep is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        for name, xl, yl in (
            ("full", None, None),
            ("loops_low", (1.09, 1.20), (-0.335, -0.27)),
            ("loops_high", (1.80, 1.87), (-0.135, -0.11)),
        ):
            ax = bd.plot_refined(path, xlim=xl, ylim=yl)
            ax.figure.savefig(where / f"{tag}_{name}.png", dpi=150)
            plt.close(ax.figure)
    if args.bisect:
        t0 = time.perf_counter()
        ncalls = len(calls)
        rb = bd.run_boundary(
            cfg,
            method="bisect",
            tol=args.tol,
            out=where / "bisect.nc",
            classifier=timed,
            force=True,
            log=lambda m: None,
        )
        out["bisect"] = {
            "trajectories": rb.n_coarse + rb.n_refine,
            "rounds": rb.n_rounds,
            "wall_s": round(time.perf_counter() - t0, 1),
            "columns_with_loops": rb.columns_with_loops,
            "n_columns": nv,
            "calls": calls[ncalls:],
        }
    tmp.cleanup()
    out["loadavg_after"] = [round(x, 2) for x in os.getloadavg()]
    if wall_b:
        out["wall_ratio_brute_over_adaptive"] = round(wall_b / wall, 1)
    out["trajectory_ratio_brute_over_adaptive"] = round(stb.size / n_traj, 1)
    print(json.dumps(out, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
