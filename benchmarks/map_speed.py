"""Speed of the engine on the paper's Fig. 9 map (v x beta0), with a baseline side by side.

    python benchmarks/map_speed.py --n 64 --t-end 10 [--reps 2] [--baseline-src DIR]
                                   [--numba DIR] [--json OUT]

Prints, for this checkout's engine (in this process) and optionally for a baseline checkout
(e.g. a git worktree of an older commit, run in a subprocess with that source first on the
path) and for the numba reference (its compare.py's `run_batch`, in a subprocess):

- wall time of the first call (compilation included) and of warm calls (medians of --reps,
  the runs interleaved A B A B so that a noisy machine hurts both alike);
- trajectories/s, useful lane-steps/s (sum of t_outcome / dt: the steps a trajectory needs),
  the idle fraction of computed lane-steps (this engine: lane slots computed in blocks but
  not used), the number of compiled XLA programs and their compile time, peak RSS;
- outcome agreement with the baseline lane by lane (the same model must give the same map;
  near-boundary rocking is sensitive to rounding, so a few cells may differ).

Both engines get the same explicit parameters: the Fig. 9 suitcase, dt = 1 ms, zeta = 0.5 and
the initial heading 0 (the numba reference implements the model of main at 42b326b).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

FIG9 = dict(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2, dt=1e-3, zeta=0.5)


def grid(n):
    V, B = np.meshgrid(np.linspace(0.5, 3.0, n), np.linspace(-0.45, -0.05, n), indexing="ij")
    return V.ravel(), B.ravel()


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _heading_kw(run_batch):
    import inspect

    return "chi0" if "chi0" in inspect.signature(run_batch).parameters else "psi0"


def measure_here(n, t_end, reps, batch_size, chunk_steps, label="this checkout", devices=None):
    """Run the engine importable as `suitcase_jax` in this process; returns a dict."""
    import jax
    from jax import monitoring

    compiles = []
    monitoring.register_event_duration_secs_listener(
        lambda name, secs, **kw: (
            compiles.append(secs) if name == "/jax/core/compile/backend_compile_duration" else None
        )
    )
    import suitcase_jax as sj

    getattr(
        sj, "configure", lambda: None
    )()  # this process owns its JAX (older checkouts: at import)

    stats_fn = None
    try:
        from suitcase_jax import batch as engine

        if hasattr(engine, "run_rows"):
            stats_fn = engine
    except ImportError:  # pragma: no cover
        pass
    v, b0 = grid(n)
    kw = {_heading_kw(sj.run_batch): 0.0}
    import inspect

    if devices is not None and "devices" in inspect.signature(sj.run_batch).parameters:
        kw["devices"] = devices
        from suitcase_jax.batch import resolve_devices

        label = f"{label} ({len(resolve_devices(devices))} device(s))"
    params = sj.Params(v=v, t_end=t_end, **FIG9)

    def run():
        if stats_fn is not None:
            stats = {}
            res = stats_fn.run_batch(
                params,
                beta0=b0,
                omega0=0.0,
                batch_size=batch_size,
                chunk_steps=chunk_steps,
                stats=stats,
                **kw,
            )
            return res, stats
        return sj.run_batch(
            params, beta0=b0, omega0=0.0, batch_size=batch_size, chunk_steps=chunk_steps, **kw
        ), {}

    t0 = time.perf_counter()
    res, stats = run()
    first = time.perf_counter() - t0
    n_compiles, compile_s = len(compiles), float(sum(compiles))
    walls = []
    for _ in range(reps):
        t0 = time.perf_counter()
        res, stats = run()
        walls.append(time.perf_counter() - t0)
    return summarize(
        label,
        res,
        first,
        walls,
        n,
        t_end,
        n_compiles,
        compile_s,
        stats,
        jax.__version__,
        len(compiles) - n_compiles,
    )


def summarize(
    label, res, first, walls, n, t_end, n_compiles, compile_s, stats, jax_version, recompiles
):
    t_out = np.where(np.isnan(res["t_outcome"]), t_end, res["t_outcome"])
    useful = float(np.sum(np.ceil(t_out / FIG9["dt"] - 1e-9)))
    wall = float(np.median(walls))
    out = {
        "engine": label,
        "n": n * n,
        "t_end": t_end,
        "first_call_s": first,
        "warm_s": wall,
        "warm_all_s": walls,
        "traj_per_s": n * n / wall,
        "useful_lane_steps_per_s": useful / wall,
        "useful_lane_steps": useful,
        "compiled_programs": n_compiles,
        "compile_s": compile_s,
        "recompiles_when_warm": recompiles,
        "peak_rss_mb": peak_rss_mb(),
        "jax": jax_version,
        "outcome": np.asarray(res["outcome"]).tolist(),
    }
    if stats:
        computed = stats["fast_slots"] + stats["slow_slots"]
        out["idle_fraction"] = 1 - (stats["fast_used"] + stats["slow_used"]) / max(computed, 1)
        out["slow_fraction"] = stats["slow_used"] / max(stats["fast_used"] + stats["slow_used"], 1)
    return out


def measure_subprocess(src, n, t_end, reps, batch_size, chunk_steps, label, devices=None):
    env = dict(os.environ, PYTHONPATH=str(src))
    cmd = [
        sys.executable,
        __file__,
        "--worker",
        "--n",
        str(n),
        "--t-end",
        str(t_end),
        "--reps",
        str(reps),
        "--batch-size",
        str(batch_size),
        "--chunk-steps",
        str(chunk_steps),
        "--label",
        label,
    ] + (["--devices", devices] if devices else [])
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure_numba(ref_dir, n, t_end, reps):
    code = f"""
import json, sys, time, resource
sys.path.insert(0, {str(ref_dir)!r})
import numpy as np
import suitcase_nb as snb
FIG9 = {FIG9!r}
V, B = np.meshgrid(np.linspace(0.5, 3.0, {n}), np.linspace(-0.45, -0.05, {n}), indexing="ij")
v, b0 = V.ravel(), B.ravel()
run = lambda: snb.run_batch(snb.param_rows(v=v, t_end={t_end}, **FIG9), b0, 0.0, 0.0, "L")
t0 = time.perf_counter(); res = run(); first = time.perf_counter() - t0
walls = []
for _ in range({reps}):
    t0 = time.perf_counter(); res = run(); walls.append(time.perf_counter() - t0)
print(json.dumps(dict(first=first, walls=walls, outcome=np.asarray(res["outcome"]).tolist(),
                      t_outcome=np.asarray(res["t_outcome"]).tolist(),
                      rss=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    d = json.loads(out.stdout.strip().splitlines()[-1])
    res = {"outcome": np.array(d["outcome"]), "t_outcome": np.array(d["t_outcome"])}
    return summarize(
        "numba reference", res, d["first"], d["walls"], n, t_end, 0, 0.0, {}, "-", 0
    ) | {"peak_rss_mb": d["rss"]}


def table(rows, base=None):
    lines = [
        "| engine | first call s | warm s | traj/s | useful lane-steps/s | idle | "
        "programs | compile s | peak RSS MB | outcomes = first row |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    ref = np.array(rows[0]["outcome"])
    for r in rows:
        agree = int((np.array(r["outcome"]) == ref).sum())
        idle = f"{r['idle_fraction']:.3f}" if "idle_fraction" in r else "-"
        lines.append(
            f"| {r['engine']} | {r['first_call_s']:.1f} | {r['warm_s']:.2f} | "
            f"{r['traj_per_s']:.0f} | {r['useful_lane_steps_per_s']:.3g} | {idle} | "
            f"{r['compiled_programs']} | {r['compile_s']:.1f} | {r['peak_rss_mb']:.0f} | "
            f"{agree}/{ref.size} |"
        )
    return "\n".join(lines)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=64)
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--batch-size", type=int, default=1024)
    ap.add_argument("--chunk-steps", type=int, default=256)
    ap.add_argument("--baseline-src", type=Path, help="a checkout of the engine to compare with")
    ap.add_argument("--numba", type=Path, help="folder of the numba reference (suitcase_nb.py)")
    ap.add_argument("--json", type=Path, help="write all measurements here")
    ap.add_argument(
        "--rounds",
        type=int,
        default=2,
        help="rounds of A B C (each engine in a fresh process per round)",
    )
    ap.add_argument(
        "--devices",
        nargs="+",
        default=["all"],
        help="device counts to run this checkout with, each a row (e.g. 1 all)",
    )
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--label", default="this checkout", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        print(
            json.dumps(
                measure_here(
                    a.n,
                    a.t_end,
                    a.reps,
                    a.batch_size,
                    a.chunk_steps,
                    a.label,
                    a.devices[0] if a.devices else None,
                )
            )
        )
        return 0
    import platform

    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
        f"{platform.python_version()}; map {a.n}x{a.n}, t_end {a.t_end} s, "
        f"batch {a.batch_size}, chunk {a.chunk_steps}",
        flush=True,
    )
    here = Path(__file__).resolve().parents[1]
    rows = []
    # every engine in a fresh process of its own, one after the other, then again: A B A B
    jobs = [
        (
            f"this checkout, devices {d}",
            lambda r, d=d: measure_subprocess(
                here, a.n, a.t_end, r, a.batch_size, a.chunk_steps, "this checkout", d
            ),
        )
        for d in a.devices
    ]
    if a.baseline_src:
        jobs.append(
            (
                f"baseline {a.baseline_src.name}",
                lambda r: measure_subprocess(
                    a.baseline_src,
                    a.n,
                    a.t_end,
                    r,
                    a.batch_size,
                    a.chunk_steps,
                    f"baseline ({a.baseline_src.name})",
                ),
            )
        )
    if a.numba:
        jobs.append(("numba", lambda r: measure_numba(a.numba, a.n, a.t_end, r)))
    results = {name: [] for name, _ in jobs}
    for rnd in range(a.rounds if len(jobs) > 1 else 1):
        for name, job in jobs:
            r = job(max(1, a.reps // 2) if len(jobs) > 1 else a.reps)
            results[name].append(r)
            print(f"  round {rnd + 1}: {name}: warm {r['warm_s']:.2f} s", flush=True)
    for rs in results.values():
        r = dict(rs[0])
        r["warm_all_s"] = [w for x in rs for w in x["warm_all_s"]]
        r["warm_s"] = float(np.median(r["warm_all_s"]))
        r["traj_per_s"] = r["n"] / r["warm_s"]
        r["useful_lane_steps_per_s"] = r["useful_lane_steps"] / r["warm_s"]
        rows.append(r)
    print(table(rows))
    for r in rows[1:]:
        print(
            f"throughput {rows[0]['engine']} / {r['engine']}: "
            f"{rows[0]['traj_per_s'] / r['traj_per_s']:.2f}"
        )
    if a.json:
        a.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
