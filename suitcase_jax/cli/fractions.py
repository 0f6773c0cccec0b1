"""``suitcase-jax fractions``: outcome fractions with confidence intervals, sampled."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..basins.fractions import (
    format_table,
    load_fractions_config,
    plot_fractions,
    run_fractions,
    to_dataset,
    write_fractions,
)
from ..batch import resolve_devices
from ..errors import InputError, UserError
from ..io.lock import output_lock
from ..io.paths import check_image_path, check_output_path
from ..sweep.runner import make_folders, remove_empty_folders


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "fractions",
        help="Monte-Carlo outcome fractions with confidence intervals per parameter value",
        description="Sample initial conditions from the config's [sampling] distribution at "
        "every value of its parameter axes (e.g. v) until the confidence interval "
        "of every outcome fraction has the requested half-width (docs/basins.md).",
    )
    p.add_argument("config", help="sweep config (TOML) with an optional [sampling] table")
    p.add_argument(
        "--halfwidth",
        type=float,
        default=None,
        metavar="H",
        help="target half-width of every interval (default sampling.halfwidth, else 0.01)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=None,
        help="random seed (default: sampling.seed, else a fresh one, recorded in the file)",
    )
    p.add_argument(
        "--max-samples",
        type=int,
        default=None,
        metavar="N",
        help="stop a parameter value after N samples (default 100000)",
    )
    p.add_argument(
        "--round-size",
        type=int,
        default=None,
        metavar="N",
        help="samples per value per round (default 1024)",
    )
    p.add_argument("--interval", choices=("wilson", "clopper-pearson"), default=None)
    p.add_argument(
        "--confidence",
        type=float,
        default=None,
        metavar="C",
        help="confidence level (default 0.95)",
    )
    p.add_argument(
        "--out",
        metavar="PATH",
        help="results file (default: sweep.out of the config with _fractions.nc)",
    )
    p.add_argument(
        "--plot",
        metavar="PNG",
        default=None,
        help="figure of the fractions with bands (default: next to the file)",
    )
    p.add_argument("--along", default=None, help="parameter axis of the plot (default: first)")
    p.add_argument("--force", action="store_true", help="overwrite an existing output")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value (as for run), sampling.KEY too",
    )
    p.add_argument("--devices", default="all", metavar="all|N")
    p.add_argument("--quiet", "-q", action="store_true")
    p.set_defaults(func=cmd_fractions)


def cmd_fractions(args: argparse.Namespace) -> int:
    try:
        resolve_devices(args.devices)
    except InputError as exc:
        raise UserError(f"--devices: {exc}") from None
    cfg, sampling = load_fractions_config(
        args.config,
        args.overrides,
        halfwidth=args.halfwidth,
        seed=args.seed,
        max_samples=args.max_samples,
        round_size=args.round_size,
        interval=args.interval,
        confidence=args.confidence,
    )
    out = Path(args.out) if args.out else cfg.out.with_name(cfg.out.stem + "_fractions.nc")
    out = check_output_path(out, "output", make_parents=True)
    if out.name.endswith(".partial"):
        raise UserError(f"output path {str(out)!r} must not end in .partial")
    png = check_image_path(args.plot, "--plot") if args.plot else out.with_suffix(".png")
    made = make_folders(out.parent)
    try:
        with output_lock(out):  # one writer per output, before the output is looked at
            if out.exists() and not args.force:
                raise UserError(f"output {str(out)!r} exists: use --force to overwrite it")
            say = None if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
            if say:
                say(
                    f"seed {sampling.seed}; distribution "
                    + ", ".join(f"{v.name}: {v.to_dict()}" for v in sampling.variables)
                )
            res = run_fractions(cfg, sampling, progress=say, devices=args.devices)
            ds = to_dataset(res, cfg)
            write_fractions(out, ds, force=args.force)
    finally:
        remove_empty_folders(made)
    # lazy: matplotlib (suitcase_jax.plot imports it) adds 0.44 s to every command's start-up
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ax = plot_fractions(ds, args.along)
    png.parent.mkdir(parents=True, exist_ok=True)
    tmp = png.with_name(png.name + ".partial.png")
    ax.figure.savefig(tmp, dpi=120)
    plt.close(ax.figure)
    tmp.replace(png)
    print(format_table(ds))
    print(
        f"{int(res.n.sum())} samples in {res.wall_s:.1f} s (seed {sampling.seed}) -> {out}, {png}"
    )
    return 0
