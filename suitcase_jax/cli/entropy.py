"""``suitcase-jax entropy``: basin entropy and the uncertainty exponent of a results map."""

from __future__ import annotations

import argparse
import json
import math

from ..basins import fractal as fr
from ..errors import UserError, parse_assignments
from ..io.hdf5 import provenance
from ..io.paths import check_image_path, check_output_path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "entropy",
        help="how fractal a map's boundaries are: basin entropy S_b, boundary basin "
        "entropy S_bb and the uncertainty exponent alpha, with intervals",
        description="From the outcome map of a complete results file: the basin entropy S_b "
        "and boundary basin entropy S_bb in boxes of --box cells (Daza et al. "
        "2016; S_bb > ln 2: fractal), and the uncertainty exponent alpha of the "
        "fraction f(eps) of pairs of cells eps apart that end differently "
        "(f ~ eps^alpha, alpha < 1: fractal; Grebogi et al. 1983), with bootstrap "
        "intervals (docs/basins.md).",
    )
    p.add_argument("results", help="results file of a sweep (suitcase-jax run)")
    p.add_argument(
        "--classes",
        default="stable,unstable",
        metavar="SPEC",
        help="the classes told apart: stable,unstable (default), all (every "
        "outcome), or outcome names and +-groups, e.g. jackknifed,overturned "
        "(cells in no class are left out)",
    )
    p.add_argument(
        "--window",
        action="append",
        default=[],
        metavar="AXIS=LO:HI",
        help="keep the values of AXIS in [LO, HI] (repeatable)",
    )
    p.add_argument(
        "--sel",
        action="append",
        default=[],
        metavar="AXIS=VALUE",
        help="fix an axis of a map of more than two axes (repeatable)",
    )
    p.add_argument(
        "--box",
        default="5",
        metavar="N[,N...]",
        help="box side in cells for S_b/S_bb (default 5; a list gives one line each)",
    )
    p.add_argument(
        "--eps",
        default=None,
        metavar="E1,E2,...",
        help="cell distances of f(eps) (default: ~8 log-spaced from 1 to a "
        "sixteenth of the shorter axis)",
    )
    p.add_argument(
        "--along",
        default="both",
        metavar="AXIS|both",
        help="the axis the pairs run along (default both, pooled)",
    )
    p.add_argument("--confidence", type=float, default=0.95, metavar="C")
    p.add_argument("--boot", type=int, default=2000, metavar="N", help="bootstrap resamples")
    p.add_argument(
        "--block",
        type=int,
        default=None,
        metavar="CELLS",
        help="bootstrap block side for alpha (default: max(eps), at least an "
        "eighth of the shorter axis)",
    )
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    p.add_argument("--plot", metavar="PNG", help="f(eps) with its fit")
    p.add_argument("--json", metavar="OUT", help="every number, with the source's identity")
    p.set_defaults(func=cmd_entropy)


def _ints(text: str, what: str) -> list[int]:
    try:
        vals = [int(t) for t in str(text).split(",") if t.strip()]
    except ValueError:
        raise UserError(f"{what} {text!r}: give whole numbers of cells, comma separated") from None
    if not vals or any(v < 1 for v in vals):
        raise UserError(f"{what} {text!r}: give whole numbers of cells >= 1")
    return vals


def cmd_entropy(args: argparse.Namespace) -> int:
    if not (0 < args.confidence < 1):
        raise UserError(f"--confidence {args.confidence:g} must lie between 0 and 1")
    if args.boot < 100:
        raise UserError(f"--boot {args.boot} must be at least 100")
    if args.block is not None and args.block < 1:
        raise UserError(f"--block {args.block} must be a positive number of cells")
    boxes = _ints(args.box, "--box")
    eps = _ints(args.eps, "--eps") if args.eps is not None else None
    window = fr.parse_window(args.window)
    sel = parse_assignments(args.sel)
    png = None
    if args.plot:
        png = check_image_path(args.plot, "--plot")
    if args.json:
        check_output_path(args.json, "--json", make_parents=True)
    m = fr.load_label_map(args.results, args.classes, window, sel)
    if args.along == "both":
        axes = None
    elif args.along in m.dims:
        axes = m.dims.index(args.along)
    else:
        raise UserError(
            f"--along {args.along!r} is not an axis of the map; its axes: "
            f"{', '.join(m.dims)}, or both"
        )
    lab = m.labels
    n_out = int((lab < 0).sum())
    shape = " x ".join(
        f"{n} {d} ({m.coords[d].min():g} .. {m.coords[d].max():g})"
        for d, n in zip(m.dims, lab.shape)
    )
    print(f"{m.source}: {shape}")
    print(
        f"  classes: {m.classes.describe()}; cells: "
        + ", ".join(f"{nm} {int((lab == k).sum())}" for k, nm in enumerate(m.classes.names))
        + f", left out {n_out}"
    )
    report: dict = {
        "source": m.source,
        "source_identity": m.attrs,
        "dims": list(m.dims),
        "shape": list(lab.shape),
        "window": {k: list(v) for k, v in window.items()},
        "sel": {k: v for k, v in sel.items()},
        "classes": list(m.classes.names),
        "class_codes": [list(c) for c in m.classes.codes],
        "cells_left_out": n_out,
        "spacing": {d: m.spacing(d) for d in m.dims},
        "entropy": [],
        "uncertainty": None,
    }
    ln2 = math.log(2)
    for b in boxes:
        be = fr.basin_entropy(lab, b, n_boot=args.boot, confidence=args.confidence, seed=args.seed)
        size = " x ".join(f"{b * m.spacing(d):.3g}" for d in m.dims)
        verdict = (
            "S_bb > ln 2: fractal boundary"
            if be.fractal
            else "S_bb <= ln 2: the criterion does not show a fractal boundary"
        )
        c = int(args.confidence * 100)
        print(
            f"  basin entropy, boxes of {b} x {b} cells ({size} in {', '.join(m.dims)}): "
            f"S_b = {be.S_b:.4f} [{be.S_b_ci[0]:.4f}, {be.S_b_ci[1]:.4f}], "
            f"S_bb = {be.S_bb:.4f} [{be.S_bb_ci[0]:.4f}, {be.S_bb_ci[1]:.4f}] ({c} %, "
            f"bootstrap over boxes); {be.n_boundary} of {be.n_boxes} boxes on a boundary; "
            f"{verdict} (ln 2 = {ln2:.4f})"
        )
        report["entropy"].append(
            {**be.to_dict(), "box_size": {d: b * m.spacing(d) for d in m.dims}}
        )
    u = fr.uncertainty_exponent(
        lab,
        eps,
        axes,
        confidence=args.confidence,
        n_boot=args.boot,
        block=args.block,
        seed=args.seed,
    )
    along = "both axes, pooled" if axes is None else m.dims[axes]
    c = int(args.confidence * 100)
    print(
        f"  uncertainty exponent (pairs along {along}, eps {int(u.eps[u.fit].min())}.."
        f"{int(u.eps[u.fit].max())} cells): alpha = {u.alpha:.4f}, {c} % interval "
        f"[{u.ci_bootstrap[0]:.4f}, {u.ci_bootstrap[1]:.4f}] (block bootstrap, "
        f"{u.n_blocks} blocks of {u.block} cells), regression [{u.ci_regression[0]:.4f}, "
        f"{u.ci_regression[1]:.4f}] (r^2 {u.r2:.4f}); "
        + (
            "alpha < 1: fractal boundary"
            if u.fractal
            else "the interval reaches 1: not shown fractal"
        )
    )
    print("    eps  f(eps)      pairs  uncertain")
    for e, f, t, d in zip(u.eps, u.f, u.n_pairs, u.n_differ):
        print(f"  {int(e):5d}  {f:.6f}  {int(t):9d}  {int(d):9d}")
    report["uncertainty"] = {**u.to_dict(), "along": along}
    if png is not None:
        # lazy: matplotlib (suitcase_jax.plot imports it) adds 0.44 s to every command's start-up
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from ..plot import plot_uncertainty

        ax = plot_uncertainty(
            {" | ".join(m.classes.names): u}, title=f"{m.source}: pairs along {along}"
        )
        png.parent.mkdir(parents=True, exist_ok=True)
        ax.figure.savefig(png, dpi=130)
        plt.close(ax.figure)
        print(f"  plot: {png}")
    if args.json:
        report["provenance"] = {
            k: (int(v) if hasattr(v, "dtype") else v) for k, v in provenance().items()
        }
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(report, fh, indent=1, default=float)
        print(f"  json: {args.json}")
    return 0
