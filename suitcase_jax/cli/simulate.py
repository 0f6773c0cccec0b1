"""``suitcase-jax simulate``: one trajectory, a printed summary, optional JSON and Fig. 3 plot."""
from __future__ import annotations

import argparse
import json
import math

from ..errors import UserError, parse_assignments

INITIAL = ("beta0", "omega0", "psi0", "chi0", "mode")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "simulate", help="simulate one trajectory and summarise it",
        description="Simulate one trajectory of the towed suitcase.  Parameters and initial "
                    "conditions are given as --set NAME=VALUE (any Params field, and beta0, "
                    "omega0, mode and psi0 = the paper's L/R coordinate or chi0 = the heading, "
                    "not both).  Defaults: the paper's Fig. 3 suitcase, state L.")
    p.add_argument("--set", dest="assignments", action="append", default=[],
                   metavar="NAME=VALUE", help="e.g. --set v=1.5 --set beta0=-0.2 (repeatable)")
    p.add_argument("--json", metavar="PATH", help="write the result summary as JSON")
    p.add_argument("--plot", metavar="PATH", help="write the time histories (Fig. 3 layout) as PNG")
    p.add_argument("--events", action="store_true", help="print the event log")
    p.set_defaults(func=cmd_simulate)


def _number(name, value):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise UserError(f"{name}={value!r} is not a number")
    try:
        return float(value)
    except OverflowError:
        raise UserError(f"{name}=<an integer of {len(str(abs(value)))} digits> is too large "
                        "for a float64") from None


def cmd_simulate(args: argparse.Namespace) -> int:
    from ..model.params import FIELD_NAMES, Params
    from ..simulation import simulate

    values = parse_assignments(args.assignments)
    unknown = sorted(set(values) - set(FIELD_NAMES) - set(INITIAL))
    if unknown:
        raise UserError(f"unknown name {unknown[0]!r} in --set; known: beta0, omega0, psi0, chi0, "
                        f"mode and the parameters {', '.join(FIELD_NAMES)}")
    ic = {k: values.pop(k) for k in INITIAL if k in values}
    mode = str(ic.pop("mode", "L"))
    ic = {k: _number(k, v) for k, v in ic.items()}
    for k, v in values.items():
        if k == "flight":
            if not isinstance(v, bool):
                raise UserError(f"flight={v!r} must be true or false")
        else:
            values[k] = _number(k, v)
    from ..io.paths import check_image_path, check_output_path

    if args.json is not None:
        check_output_path(args.json, "--json")
    if args.plot is not None:
        check_image_path(args.plot, "--plot")
    params = Params(**values)
    ic.setdefault("beta0", -0.2 if mode.upper() == "L" else (0.2 if mode.upper() == "R" else 0.0))
    res = simulate(params, mode=mode, record=bool(args.plot or args.events), **ic)
    angle = res.initial["angle_given"]
    print(f"state {mode.upper()}, beta0={ic.get('beta0', 0.0):g}, omega0={ic.get('omega0', 0.0):g}, "
          f"{angle}={res.initial[angle]:g}, v={float(params.v):g} m/s, dt={float(params.dt):g} s")
    print(res)
    if args.events and res.events is not None:
        for e in res.events:
            extra = ", ".join(f"{k}={v}" for k, v in e.items() if k not in ("t", "event"))
            print(f"  t={e['t']:.5f} s  {e['event']}  {extra}")
    if args.json:
        summary = res.summary()
        summary["events"] = res.events
        with open(args.json, "w") as fh:
            json.dump(summary, fh, indent=2, default=_jsonable)
        print(f"wrote {args.json}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        from ..plot import plot_history

        t_out = "" if math.isnan(res.t_outcome) else f" at {res.t_outcome:.3f} s"
        fig = plot_history(res, title=f"{res.outcome}{t_out} — β0={ic['beta0']:g}, "
                                      f"{'ψ0' if angle == 'psi0' else 'χ0'}="
                                      f"{res.initial[angle]:g}, v={float(params.v):g} m/s")
        fig.savefig(args.plot, dpi=130)
        print(f"wrote {args.plot}")
    return 0


def _jsonable(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)
