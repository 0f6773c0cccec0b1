"""Basin-fraction curve over the towing speed v with confidence bands (issue 10): the Fig. 9
suitcase, beta0 uniform on the Fig. 9 map's range [-0.4, -0.01] rad (omega0 = psi0 = 0),
sampled at each v until every outcome fraction's 95% Wilson half-width is <= --halfwidth.

    python benchmarks/fractions_curve.py                         # v = 1.0, 1.5, 2.5; h = 0.01
    python benchmarks/fractions_curve.py --v 0.5 1 1.5 2 2.5 3 --t-end 5
    python benchmarks/fractions_curve.py --quick                 # a small check that it works

The same as ``suitcase-jax fractions sweeps/fig9.toml --halfwidth 0.01 --set
axes.v.values=[...]``.  Prints the table, the wall time, the engine time and the samples; writes
results/bench/fractions_curve.nc and .png.  At p = 0.5 a half-width of 0.01 needs ~9604 samples.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--v", type=float, nargs="+", default=[1.0, 1.5, 2.5])
    ap.add_argument("--halfwidth", type=float, default=0.01)
    ap.add_argument("--t-end", type=float, default=None, help="default: fig9.toml's 10 s")
    ap.add_argument("--batch-size", type=int, default=1024)
    ap.add_argument("--round-size", type=int, default=2048)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--quick", action="store_true", help="v = 1.5 only, half-width 0.1")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench" / "fractions_curve.nc"))
    args = ap.parse_args(argv)
    if args.quick:
        args.v, args.halfwidth, args.batch_size, args.round_size = [1.5], 0.1, 8, 64

    from suitcase_jax.cli import configure_process

    configure_process()
    from suitcase_jax.basins.fractions import (
        format_table,
        load_fractions_config,
        plot_fractions,
        run_fractions,
        to_dataset,
        write_fractions,
    )

    sets = [
        f"axes.v.values={list(args.v)}",
        f"integration.batch_size={args.batch_size}",
        "sampling.beta0.low=-0.4",
        "sampling.beta0.high=-0.01",
    ]
    if args.t_end is not None:
        sets.append(f"integration.t_end={args.t_end}")
    cfg, sampling = load_fractions_config(
        ROOT / "sweeps" / "fig9.toml",
        sets,
        halfwidth=args.halfwidth,
        seed=args.seed,
        round_size=args.round_size,
    )
    print(
        f"machine: {platform.node()} {platform.machine()}, {os.cpu_count()} cores, "
        f"load {os.getloadavg()[0]:.1f}; batch {cfg.batch_size}, t_end "
        f"{cfg.fixed['t_end']} s, seed {sampling.seed}",
        flush=True,
    )
    t0 = time.perf_counter()
    res = run_fractions(cfg, sampling, progress=lambda m: print(m, flush=True))
    wall = time.perf_counter() - t0
    ds = to_dataset(res, cfg)
    out = write_fractions(args.out, ds, force=True)
    import matplotlib

    matplotlib.use("Agg")
    ax = plot_fractions(ds, "v", outcomes=("stable", "overturned", "jackknifed"))
    ax.figure.savefig(out.with_suffix(".png"), dpi=120)
    print(format_table(ds))
    n = int(res.n.sum())
    print(
        f"{n} samples ({', '.join(str(int(k)) for k in res.n)} per v) in {wall:.1f} s "
        f"wall ({res.engine_s:.1f} s in the engine): {n / wall:.0f} samples/s; "
        f"load now {os.getloadavg()[0]:.1f} -> {out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
