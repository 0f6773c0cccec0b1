"""``suitcase-jax simulate``: one trajectory, a printed summary, optional JSON, the Fig. 3 plot,
an animation, event snapshots (Fig. 6) and marker paths (Figs. 7-8); ``--from RESULTS.h5 --cell
v=1.2,beta0=-0.3`` takes the trajectory of a map cell, with the file's own config."""

from __future__ import annotations

import argparse
import json
import math
import time

from ..errors import UserError, parse_assignments
from ..io.hdf5 import provenance
from ..io.paths import check_animation_path, check_image_path, check_output_path
from ..model.params import FIELD_NAMES, Params
from ..simulation import simulate
from ..sweep.cell import parse_cell

INITIAL = ("beta0", "omega0", "psi0", "chi0", "mode")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate",
        help="simulate one trajectory and summarise it",
        description="Simulate one trajectory of the towed suitcase.  Parameters and initial "
        "conditions are given as --set NAME=VALUE (any Params field, and beta0, "
        "omega0, mode and psi0 = the paper's L/R coordinate or chi0 = the heading, "
        "not both).  Defaults: the paper's Fig. 3 suitcase, state L.",
    )
    p.add_argument(
        "--set",
        dest="assignments",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="e.g. --set v=1.5 --set beta0=-0.2 (repeatable)",
    )
    p.add_argument("--json", metavar="PATH", help="write the result summary as JSON")
    p.add_argument("--plot", metavar="PATH", help="write the time histories (Fig. 3 layout) as PNG")
    p.add_argument("--events", action="store_true", help="print the event log")
    p.add_argument(
        "--animate",
        metavar="OUT.gif",
        help="write a 3-D animation of the motion (.gif; .mp4 where ffmpeg is installed)",
    )
    p.add_argument(
        "--fps", type=float, default=25.0, help="frames per second of the animation (default 25)"
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        help="playback speed of the animation: 1 real time (default), 0.25 four times slower",
    )
    p.add_argument(
        "--camera",
        choices=("auto", "fixed", "follow"),
        default="auto",
        help="fixed: the whole motion in one view; follow: the view moves with the "
        "towing point A; auto (default): fixed unless the run travels far",
    )
    p.add_argument(
        "--snapshots",
        metavar="OUT.png",
        help="write a strip of poses at the run's events (the paper's Fig. 6)",
    )
    p.add_argument(
        "--paths",
        metavar="OUT.png",
        help="write the paths of the markers A, C, L, R (the paper's Figs. 7-8)",
    )
    p.add_argument(
        "--from",
        dest="results",
        metavar="RESULTS.h5",
        help="simulate a cell of this results file, with its own config (with --cell)",
    )
    p.add_argument(
        "--cell",
        metavar="NAME=VALUE,...",
        help="the cell of --from nearest to these axis values, e.g. v=1.2,beta0=-0.3",
    )
    p.set_defaults(func=cmd_simulate)


def _number(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{name}={value!r} is not a number")
    try:
        return float(value)
    except OverflowError:
        raise UserError(
            f"{name}=<an integer of {len(str(abs(value)))} digits> is too large for a float64"
        ) from None


def _check_outputs(args) -> None:
    """Every output path and animation setting, before anything is computed."""
    if args.json is not None:
        check_output_path(args.json, "--json")
    for opt in ("plot", "snapshots", "paths"):
        if getattr(args, opt) is not None:
            check_image_path(getattr(args, opt), f"--{opt}")
    if args.animate is not None:
        check_animation_path(args.animate, "--animate")
    for opt in ("fps", "speed"):
        x = getattr(args, opt)
        if not math.isfinite(x) or x <= 0:
            raise UserError(f"--{opt} {x:g} must be a positive number")


def _from_cell(args):
    """(params, mode, initial conditions, the line describing the cell) of --from/--cell."""
    # lazy: matplotlib (suitcase_jax.plot imports it) adds 0.44 s to every command's start-up
    from ..plot.explore import open_cell

    if args.assignments:
        raise UserError(
            f"--set {args.assignments[0]!r} cannot be combined with --from: the "
            "cell's parameters and initial conditions are the results file's"
        )
    if args.cell is None:
        raise UserError(
            f"--from {args.results!r} needs --cell NAME=VALUE,... (the cell's axis "
            "values, e.g. --cell v=1.2,beta0=-0.3)"
        )
    cell, file_outcome = open_cell(args.results, **parse_cell(args.cell))
    line = (
        f"cell {cell.label()} of {args.results} (index {cell.index}, nearest to "
        f"{args.cell}); the file's outcome there: {file_outcome}"
    )
    origin = {
        "results_file": str(args.results),
        "cell": cell.coords,
        "cell_index": list(cell.index),
        "file_outcome": file_outcome,
    }
    return cell.params, cell.mode, dict(cell.initial), line, origin


def cmd_simulate(args: argparse.Namespace) -> int:
    if args.cell is not None and args.results is None:
        raise UserError(f"--cell {args.cell!r} needs --from RESULTS.h5 (the file whose cell it is)")
    if args.results is not None:
        _check_outputs(args)
        params, mode, ic, line, origin = _from_cell(args)
        print(line)
        return _run(args, params, mode, ic, origin)
    values = parse_assignments(args.assignments)
    unknown = sorted(set(values) - set(FIELD_NAMES) - set(INITIAL))
    if unknown:
        raise UserError(
            f"unknown name {unknown[0]!r} in --set; known: beta0, omega0, psi0, chi0, "
            f"mode and the parameters {', '.join(FIELD_NAMES)}"
        )
    ic = {k: values.pop(k) for k in INITIAL if k in values}
    mode = str(ic.pop("mode", "L"))
    ic = {k: _number(k, v) for k, v in ic.items()}
    for k, v in values.items():
        if k == "flight":
            if not isinstance(v, bool):
                raise UserError(f"flight={v!r} must be true or false")
        else:
            values[k] = _number(k, v)
    _check_outputs(args)
    params = Params(**values)
    ic.setdefault("beta0", -0.2 if mode.upper() == "L" else (0.2 if mode.upper() == "R" else 0.0))
    return _run(args, params, mode, ic)


def _run(args, params, mode: str, ic: dict, origin: dict | None = None) -> int:
    """Simulate and write what was asked; ``origin``: the results file and cell (--from)."""
    drawn = (args.plot, args.animate, args.snapshots, args.paths)
    res = simulate(params, mode=mode, record=bool(any(drawn) or args.events), **ic)
    angle = res.initial["angle_given"]
    print(
        f"state {mode.upper()}, beta0={ic.get('beta0', 0.0):g}, "
        f"omega0={ic.get('omega0', 0.0):g}, "
        f"{angle}={res.initial[angle]:g}, v={float(params.v):g} m/s, dt={float(params.dt):g} s"
    )
    print(res)
    if args.events and res.events is not None:
        for e in res.events:
            extra = ", ".join(f"{k}={v}" for k, v in e.items() if k not in ("t", "event"))
            print(f"  t={e['t']:.5f} s  {e['event']}  {extra}")
    if args.json:
        summary = res.summary()
        summary["events"] = res.events
        if origin is not None:
            summary["from"] = origin
        summary["provenance"] = {
            k: (v.item() if hasattr(v, "item") else v) for k, v in provenance().items()
        }
        with open(args.json, "w") as fh:
            json.dump(summary, fh, indent=2, default=_jsonable)
        print(f"wrote {args.json}")
    if origin is not None and origin["file_outcome"] != res.outcome:
        print(
            f"note: the file's outcome for this cell is {origin['file_outcome']}, this run's "
            f"{res.outcome} (another package version or settings? see `suitcase-jax info`)"
        )
    if any(drawn):
        _draw(args, res, params, ic, angle, origin or {})
    return 0


def _draw(args, res, params, ic, angle, origin: dict) -> None:
    # lazy: matplotlib (suitcase_jax.plot imports it) adds 0.44 s to every command's start-up
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plot import plot_history
    from ..plot.motion import animate, output_metadata, plot_paths, plot_snapshots

    meta = output_metadata(res, **origin)
    t_out = "" if math.isnan(res.t_outcome) else f" at {res.t_outcome:.3f} s"
    title = (
        f"{res.outcome}{t_out} — β0={ic['beta0']:g}, "
        f"{'ψ0' if angle == 'psi0' else 'χ0'}={res.initial[angle]:g}, "
        f"v={float(params.v):g} m/s"
    )

    def save(fig, path, dpi):
        fig.savefig(path, dpi=dpi, metadata=meta if str(path).lower().endswith(".png") else None)
        plt.close(fig)
        print(f"wrote {path}")

    if args.plot:
        save(plot_history(res, title=title), args.plot, 130)
    if args.snapshots:
        save(plot_snapshots(res), args.snapshots, 110)
    if args.paths:
        save(plot_paths(res, title=f"marker paths — {title}"), args.paths, 110)
    if args.animate:
        t0 = time.perf_counter()
        anim = animate(res, fps=args.fps, speed=args.speed, camera=args.camera, title=title)
        anim.save(args.animate, metadata=meta)
        plt.close(anim.fig)
        print(
            f"wrote {args.animate} ({anim.n_frames} frames, {args.fps:g} fps, "
            f"{args.speed:g}x real time, camera {anim.camera}; rendered in "
            f"{time.perf_counter() - t0:.1f} s)"
        )


def _jsonable(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)
