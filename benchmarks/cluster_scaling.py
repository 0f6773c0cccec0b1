"""A sweep in process vs on Dask LocalClusters of 1, 2, ... workers (run by hand, not a test).

    python benchmarks/cluster_scaling.py [--n 32] [--t-end 10] [--tile-size 128]
                                         [--batch-size 8] [--workers 1,2] [--json OUT]

The paper's Fig. 9 map (sweeps/fig9.toml) at n x n points, cut into tiles of --tile-size, run
by `run_sweep` (the real write path) in this process (all local devices) and on a LocalCluster
of each --workers count (each worker its share of the cores as JAX devices).  Every file must
equal the in-process one (outcomes and floats).  Prints, per route:

- start: the cluster's start plus one tiny tile on every worker, run before the timed sweep:
  spawning the worker processes, importing JAX and tracing the chunk program (its executable
  comes from the persistent compilation cache, which must be warm: the in-process warm-up run
  fills it);
- wall: the timed sweep (start excluded), trajectories/s and the ratio to the in-process run;
- worker s/tile: seconds a worker spent in a tile's task, mean (the engine on one tile: its
  batches drain at the tile's end, where the in-process stream refills them with the next tile);
- busy: sum of the tasks' seconds / (workers x wall);
- overhead/tile: (workers x wall - sum of the tasks' seconds) / tiles: the time per tile that a
  worker was not computing (scheduling, transfers, the client's write, the last tiles' tail).

The machine's load (os.getloadavg) is printed before and after each route: on a shared box the
numbers are only as good as it was idle.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def _load() -> str:
    return "/".join(f"{x:.1f}" for x in os.getloadavg())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=32, help="n x n map (default 32)")
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--tile-size", type=int, default=128)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--workers", default="1,2", help="LocalCluster sizes (default 1,2)")
    ap.add_argument("--json", metavar="OUT")
    args = ap.parse_args(argv)

    os.environ.setdefault(
        "JAX_COMPILATION_CACHE_DIR",
        os.path.join(os.path.expanduser("~"), ".cache", "suitcase_jax", "jax"),
    )
    import suitcase_jax
    from suitcase_jax.runtime import cpu_cores

    suitcase_jax.configure()
    from test_sweep_resume import file_content

    from suitcase_jax.sweep import distributed as dist
    from suitcase_jax.sweep import load_config, run_sweep

    sizes = [int(w) for w in args.workers.split(",") if w.strip()]
    tmp = Path(tempfile.mkdtemp(prefix="cluster_scaling_"))
    sets = [
        f"axes.v.num={args.n}",
        f"axes.beta0.num={args.n}",
        f"sweep.tile_size={args.tile_size}",
        f"integration.batch_size={args.batch_size}",
        f"integration.t_end={args.t_end}",
    ]

    def cfg(name, **more):
        extra = [f"{k}={v}" for k, v in more.items()]
        return load_config(ROOT / "sweeps" / "fig9.toml", sets + extra, out=tmp / f"{name}.h5")

    quiet = dict(progress=False, log=lambda s: None)
    print(
        f"{cpu_cores()} cores; map {args.n}x{args.n}, t_end {args.t_end}, tile "
        f"{args.tile_size}, batch {args.batch_size}; load {_load()}",
        flush=True,
    )
    # warm-up: compile (or load) the programs of this batch shape in this process
    t0 = time.perf_counter()
    run_sweep(cfg("warm", **{"axes.v.num": 1, "axes.beta0.num": 2}), **quiet)
    print(f"warm-up (compile or cache load) {time.perf_counter() - t0:.1f} s", flush=True)

    rows = []
    c0 = cfg("inproc")
    load0 = _load()
    res = run_sweep(c0, **quiet)
    base = res.wall_s
    rows.append(
        dict(
            route="in process",
            workers=0,
            start_s=0.0,
            wall_s=base,
            traj_s=res.throughput,
            ratio=1.0,
            tiles=c0.n_tiles,
            worker_s_tile=None,
            busy=None,
            overhead_tile_s=None,
            load=f"{load0} -> {_load()}",
        )
    )
    print(rows[-1], flush=True)
    ref = file_content(res.path)
    ref.pop("/attrs")  # the recorded config has the output path

    for k in sizes:
        load0 = _load()
        t0 = time.perf_counter()
        cluster = dist.local_cluster(k)
        per = dist.worker_devices(k)
        try:
            import distributed

            with distributed.Client(cluster) as client:
                # one tiny tile on every worker: JAX imported, programs loaded
                warm = cfg("w", **{"axes.v.num": 1, "axes.beta0.num": 2})
                futs = [
                    client.submit(
                        dist.run_tile,
                        warm,
                        0,
                        per,
                        os.environ["JAX_COMPILATION_CACHE_DIR"],
                        workers=[w],
                        pure=False,
                    )
                    for w in client.scheduler_info()["workers"]
                ]
                client.gather(futs)
                start = time.perf_counter() - t0
                stats = {}
                ck = cfg(f"cluster{k}")
                r = run_sweep(ck, scheduler=client, devices=per, stats=stats, **quiet)
        finally:
            cluster.close()
        got = file_content(r.path)
        got.pop("/attrs")
        same = got == ref
        rows.append(
            dict(
                route=f"LocalCluster({k})",
                workers=k,
                devices_each=per,
                start_s=start,
                wall_s=r.wall_s,
                traj_s=r.throughput,
                ratio=base / r.wall_s,
                tiles=ck.n_tiles,
                worker_s_tile=stats["worker_s"] / stats["tiles"],
                busy=stats["worker_s"] / (k * r.wall_s),
                overhead_tile_s=(k * r.wall_s - stats["worker_s"]) / stats["tiles"],
                identical=same,
                load=f"{load0} -> {_load()}",
            )
        )
        print(rows[-1], flush=True)
        if not same:
            print("FILES DIFFER from the in-process run", flush=True)

    print()
    print(
        "| route | start s | wall s | traj/s | vs in-process | worker s/tile | busy | "
        "overhead s/tile | load (1/5/15 min) before -> after |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        f = lambda x, p=2: "-" if x is None else f"{x:.{p}f}"  # noqa: E731
        print(
            f"| {r['route']} | {f(r['start_s'], 1)} | {f(r['wall_s'], 1)} | "
            f"{f(r['traj_s'], 1)} | {f(r['ratio'])} | {f(r['worker_s_tile'])} | "
            f"{f(r['busy'])} | {f(r['overhead_tile_s'])} | {r['load']} |"
        )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
