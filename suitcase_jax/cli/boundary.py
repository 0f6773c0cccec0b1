"""``suitcase-jax boundary``: refine the stability boundary of a sweep (quadtree or bisection)."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from pathlib import Path

from ..basins.boundary import check_across, check_along, default_out, plot_refined, run_boundary
from ..batch import resolve_devices
from ..errors import InputError, UserError
from ..io.paths import check_image_path, check_output_path
from ..sweep.config import load_config


def register(subparsers) -> None:
    """Add ``boundary`` to an argparse subparsers object."""
    p = subparsers.add_parser(
        "boundary",
        help="refine the stable/non-stable boundary of a sweep adaptively "
        "(quadtree, default) or by bisection into a netCDF-4 file of crossings (and a plot)",
        description="From the coarse map of CONFIG's grid, split every cell whose corners "
        "disagree (stable vs not) in the plane --across x --along, recursively, down to --tol "
        "(quadtree: finds loops and thin filaments between the coarse points), or bisect every "
        "change the coarse columns show along --along (--method bisect); every crossing of "
        "every column is kept and loop columns are counted (see docs/basins.md).",
    )
    p.add_argument("config", help="sweep config (TOML): its grid is the coarse map")
    p.add_argument(
        "--method",
        choices=("quadtree", "bisect"),
        default="quadtree",
        help="quadtree (default): adaptive in two axes, finds loops; bisect: along "
        "one axis from the coarse brackets only (cheaper, smooth boundaries)",
    )
    p.add_argument(
        "--along", default="beta0", metavar="AXIS", help="the axis to refine along (default beta0)"
    )
    p.add_argument(
        "--tol",
        type=float,
        default=1e-3,
        metavar="TOL",
        help="width of the final brackets, in the axis' units (default 1e-3)",
    )
    p.add_argument(
        "--across",
        default=None,
        metavar="AXIS",
        help="quadtree: the second refined axis (default: the last other axis)",
    )
    p.add_argument(
        "--tol-across",
        type=float,
        default=None,
        metavar="TOL",
        help="quadtree: final spacing across, in that axis' units (default: as "
        "many halvings of the coarse spacing as along)",
    )
    p.add_argument(
        "--pad",
        type=int,
        default=1,
        metavar="N",
        help="quadtree: also split the cells within N cells of a mixed one "
        "(default 1; 0 is cheaper and misses more)",
    )
    p.add_argument(
        "--out", metavar="PATH", help="output netCDF file (default: sweep.out with _boundary.nc)"
    )
    p.add_argument(
        "--coarse",
        metavar="RESULTS",
        help="take the coarse map from a complete results file of the same config "
        "(suitcase-jax run) instead of computing it",
    )
    p.add_argument(
        "--plot",
        metavar="IMAGE",
        help="plot of the branches over the coarse map (default: PATH with .png for 2-D sweeps)",
    )
    p.add_argument("--no-plot", action="store_true", help="no plot")
    p.add_argument(
        "--resume", action="store_true", help="continue PATH.partial from its last completed round"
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
        help="override a config value (as for run); repeatable",
    )
    p.add_argument(
        "--max-points",
        type=int,
        default=None,
        metavar="N",
        help="refuse a coarse grid of more than N points",
    )
    p.add_argument(
        "--devices",
        default="all",
        metavar="all|N",
        help="JAX devices to spread the lanes over (default all)",
    )
    p.add_argument("--quiet", "-q", action="store_true", help="no progress messages")
    p.set_defaults(func=cmd_boundary)


def cmd_boundary(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.tol) and args.tol > 0):
        raise UserError(f"--tol {args.tol:g} must be a positive number")
    if args.tol_across is not None and not (math.isfinite(args.tol_across) and args.tol_across > 0):
        raise UserError(f"--tol-across {args.tol_across:g} must be a positive number")
    if not 0 <= args.pad <= 8:
        raise UserError(f"--pad {args.pad} must be from 0 to 8")
    if args.method == "bisect" and (args.across or args.tol_across is not None):
        raise UserError("--across and --tol-across belong to --method quadtree")
    if args.resume and args.force:
        raise UserError("--resume and --force exclude each other")
    if args.max_points is not None and args.max_points < 1:
        raise UserError(f"--max-points {args.max_points} must be a positive integer")
    if args.plot and args.no_plot:
        raise UserError("--plot and --no-plot exclude each other")

    try:
        resolve_devices(args.devices)
    except InputError as exc:
        raise UserError(f"--devices: {exc}") from None
    cfg = load_config(args.config, args.overrides, max_points=args.max_points)
    check_along(cfg, args.along)
    if args.method == "quadtree":
        check_across(cfg, args.along, args.across)
    out = check_output_path(args.out or default_out(cfg), "output", make_parents=True)
    plot = None
    if not args.no_plot:
        if args.plot:
            plot = check_image_path(args.plot, "--plot")
        elif len(cfg.axes) == 2:
            plot = Path(out).with_suffix(".png")
    if args.plot and len(cfg.axes) != 2:
        raise UserError(f"--plot draws 2-D sweeps; {cfg.name!r} has {len(cfg.axes)} axes")
    log = (
        (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    )
    res = run_boundary(
        cfg,
        method=args.method,
        along=args.along,
        tol=args.tol,
        across=args.across,
        tol_across=args.tol_across,
        pad=args.pad,
        out=out,
        coarse=args.coarse,
        resume=args.resume,
        force=args.force,
        devices=args.devices,
        log=log,
    )
    if res.status == "interrupted":
        cmd = [
            "suitcase-jax",
            "boundary",
            args.config,
            "--resume",
            "--tol",
            repr(args.tol),
            "--along",
            args.along,
            "--method",
            args.method,
        ]
        if args.method == "quadtree":
            cmd += ["--pad", str(args.pad)]
            if args.across:
                cmd += ["--across", args.across]
            if args.tol_across is not None:
                cmd += ["--tol-across", repr(args.tol_across)]
        if args.out:
            cmd += ["--out", args.out]
        if args.coarse:
            cmd += ["--coarse", args.coarse]
        for o in args.overrides:
            cmd += ["--set", o]
        print(f"resume with: {shlex.join(cmd)}", file=sys.stderr)
        return 130
    if res.quadtree is not None:
        q = res.quadtree
        cols = len(set((q.c_layer * q.nx + q.c_i).tolist()))
        print(
            f"done: {res.path} ({q.n} crossings in {cols} of {q.n_columns} fine columns, at "
            f"most {int(q.branch.max()) + 1 if q.n else 0} per column; "
            f"columns_with_loops: {q.columns_with_loops}; {len(q.stats)} levels, {q.calls} "
            f"refinement calls, fine steps {q.step_x:.3g} x {q.step_y:.3g})"
        )
    else:
        rb = res.boundary
        assert rb is not None  # a run without a quadtree has a refined boundary
        print(
            f"done: {res.path} ({rb.n} crossings in {len(set(rb.column.tolist()))} columns, "
            f"at most {int(rb.branch.max()) + 1 if rb.n else 0} per column; "
            f"columns_with_loops: {res.columns_with_loops}; {res.n_rounds} rounds to tol "
            f"{args.tol:g})"
        )
    print(
        f"  trajectories: {res.n_coarse} coarse + {res.n_refine} refinement (this call); "
        f"wall time {res.wall_s:.1f} s"
    )
    if plot is not None:
        # lazy: matplotlib (suitcase_jax.plot imports it) adds 0.44 s to every command's start-up
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        ax = plot_refined(res.path)
        ax.figure.savefig(plot, dpi=130)
        plt.close(ax.figure)
        print(f"  plot: {plot}")
    return 0
