"""``suitcase-jax run``: a parameter sweep from a TOML config into an HDF5/netCDF file."""

from __future__ import annotations

import argparse
import shlex
import sys

from ..batch import resolve_devices
from ..errors import InputError, UserError
from ..sweep import runner  # (the module: tests/fake_cli.py replaces runner.run_sweep)
from ..sweep.config import load_config
from ..sweep.distributed import check_devices, check_options, import_distributed


def register(subparsers) -> None:
    """Add ``run`` to an argparse subparsers object."""
    p = subparsers.add_parser(
        "run",
        help="run a parameter sweep from a TOML config into an HDF5/netCDF file",
        description="Run a basin-of-attraction sweep (see docs/sweeps.md).",
    )
    p.add_argument("config", help="sweep config (TOML)")
    p.add_argument("--out", metavar="PATH", help="output file (default: sweep.out of the config)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue PATH.partial, recomputing only unfinished tiles",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="overwrite an existing output (or discard an existing .partial)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value: params.v=1.5, axes.v.num=8, sweep.tile_size=64,"
        " or a bare parameter name (v=1.5, beta0=-0.2); repeatable",
    )
    p.add_argument(
        "--max-points",
        type=int,
        default=None,
        metavar="N",
        help="refuse a grid of more than N points (default: sweep.max_points, else 10^7)",
    )
    p.add_argument(
        "--devices",
        default="all",
        metavar="all|N",
        help="JAX devices to spread the lanes over (default all: on CPU one per "
        "core); the results do not depend on it",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        default=None,
        metavar="N",
        help="run the tiles as Dask tasks on a local cluster of N worker "
        "processes (needs the [dask] extra; --devices then counts each "
        "worker's devices, default: the cores shared out)",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run the tiles as Dask tasks on the running cluster of this "
        "scheduler (tcp://host:8786; needs the [dask] extra)",
    )
    p.add_argument(
        "--dashboard",
        nargs="?",
        const=True,
        default=None,
        metavar="ADDRESS",
        help="with --workers: serve the local cluster's Dask dashboard (default "
        "127.0.0.1:8787; without this flag the cluster opens no HTTP port)",
    )
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    if args.resume and args.force:
        raise UserError("--resume and --force exclude each other")
    if args.max_points is not None and args.max_points < 1:
        raise UserError(f"--max-points {args.max_points} must be a positive integer")
    if args.dashboard is not None and args.workers is None:
        raise UserError("--dashboard needs --workers (it serves the local cluster's dashboard)")

    cluster = args.workers is not None or args.scheduler is not None
    try:
        if cluster:  # the devices of each worker: checked there
            args.workers = check_options(args.workers, args.scheduler)
            check_devices(args.devices)
            import_distributed()
        else:
            resolve_devices(args.devices)
    except InputError as exc:
        msg = str(exc)
        raise UserError(msg if msg.startswith("--") else f"--devices: {msg}") from None
    cfg = load_config(args.config, args.overrides, out=args.out, max_points=args.max_points)
    res = runner.run_sweep(
        cfg,
        resume=args.resume,
        force=args.force,
        progress=not args.quiet,
        devices=args.devices,
        workers=args.workers,
        scheduler=args.scheduler,
        dashboard=args.dashboard,
    )
    print(runner.format_summary(res))
    if res.status == "interrupted":
        cmd = ["suitcase-jax", "run", args.config, "--resume"]
        if args.out:
            cmd += ["--out", args.out]
        for o in args.overrides:
            cmd += ["--set", o]
        if args.max_points is not None:
            cmd += ["--max-points", str(args.max_points)]
        if args.devices != "all":
            cmd += ["--devices", str(args.devices)]
        if args.workers is not None:
            cmd += ["--workers", str(args.workers)]
        if args.scheduler is not None:
            cmd += ["--scheduler", args.scheduler]
        print(f"resume with: {shlex.join(cmd)}", file=sys.stderr)
        return runner.EXIT_INTERRUPTED
    return 0
