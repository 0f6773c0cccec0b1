"""``suitcase-jax plot``: draw the basin map of a results file with its stability boundary.

    suitcase-jax plot RESULTS.h5 [--x AXIS --y AXIS] [--sel NAME=VALUE ...] [--abs-y] -o FIG.png

Exit status 0 on success; bad input raises `suitcase_jax.errors.UserError` (`suitcase_jax.cli.main`
prints it as one line and returns 2).
"""

from __future__ import annotations

import argparse

from ..errors import UserError, parse_assignments
from ..io.hdf5 import damaged
from ..io.paths import check_image_path


def register(subparsers) -> argparse.ArgumentParser:
    """Add the ``plot`` sub-command to an argparse ``subparsers`` object; returns its parser."""
    p = subparsers.add_parser(
        "plot",
        help="draw the basin map of a results file",
        description="Draw the categorical basin map (one fixed colour per outcome) of a results "
        "file over two axes, with the stable/unstable boundary line.",
    )
    p.add_argument("results", help="results file (HDF5 / netCDF4)")
    p.add_argument(
        "--x",
        metavar="AXIS",
        default=None,
        help="axis on x (default: v if present, else the first axis)",
    )
    p.add_argument(
        "--y",
        metavar="AXIS",
        default=None,
        help="axis on y (default: beta0 if present, else the second axis)",
    )
    p.add_argument(
        "--sel",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="fix another axis at one of its values (repeatable)",
    )
    p.add_argument(
        "--abs-y",
        action="store_true",
        help="draw the y axis as a magnitude |y| (the paper's |beta0|); the axis must "
        "be one-signed unless --half is given",
    )
    p.add_argument(
        "--half",
        choices=["neg", "pos"],
        default=None,
        help="with a two-signed y axis: draw |y| of this half only (implies --abs-y)",
    )
    p.add_argument(
        "--var", default="outcome", help="categorical variable to draw (default outcome)"
    )
    p.add_argument("--no-boundary", action="store_true", help="do not draw the boundary line")
    p.add_argument("--title", default=None, help="figure title (default: the fixed axes)")
    p.add_argument("--dpi", type=int, default=150, help="resolution of the image (default 150)")
    p.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="FIG.png",
        help="output image (format from the extension: png, pdf, svg)",
    )
    p.set_defaults(func=run_plot)
    return p


def run_plot(args: argparse.Namespace) -> int:
    """Run ``plot`` for parsed arguments; returns the exit status (UserError on bad input)."""
    # lazy: matplotlib (suitcase_jax.plot imports it) adds 0.44 s to every command's start-up
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plot.basin import plot_basin
    from ..plot.data import open_results

    if args.dpi <= 0:
        raise UserError(f"--dpi {args.dpi} must be positive")
    check_image_path(args.output, "-o")
    sel = parse_assignments(args.sel)
    abs_y = args.half if args.half else bool(args.abs_y)
    ds = open_results(args.results)
    try:
        fig, ax = plt.subplots(figsize=(6.4, 4.8), layout="constrained")
        try:
            plot_basin(
                ds,
                args.x,
                args.y,
                sel=sel,
                abs_y=abs_y,
                ax=ax,
                var=args.var,
                boundary=not args.no_boundary,
                title=args.title,
            )
        except OSError as exc:  # a chunk that fails its checksum as it is read
            raise damaged(args.results, exc) from None
        try:
            fig.savefig(args.output, dpi=args.dpi)
        except (ValueError, OSError) as exc:
            raise UserError(f"cannot write {args.output!r}: {exc}") from None
        plt.close(fig)
    finally:
        ds.close()
    print(f"wrote {args.output}")
    return 0
