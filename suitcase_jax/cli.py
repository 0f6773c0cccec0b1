"""``suitcase-jax`` command line: simulate, run, info, plot.

Bad input prints one line ``error: ...`` naming the value and exits with status 2.
"""
from __future__ import annotations

import argparse
import sys

from .errors import UserError
from .model.params import ParamError


def build_parser() -> argparse.ArgumentParser:
    from . import __version__
    from .plot.cli import register as register_plot
    from .simulate_cli import register as register_simulate
    from .sweep.cli import register

    parser = argparse.ArgumentParser(prog="suitcase-jax", description=__doc__)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    register_simulate(sub)
    register(sub)
    register_plot(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: usage errors exit 2, --help/--version exit 0
        return int(exc.code or 0)
    try:
        return int(args.func(args))
    except (UserError, ParamError, ValueError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
