"""``suitcase-jax info``: describe a sweep results file."""

from __future__ import annotations

import argparse

from ..io import hdf5  # (the module: tests replace hdf5.describe)


def register(subparsers) -> None:
    q = subparsers.add_parser(
        "info",
        help="describe a sweep results file",
        description="Describe a sweep results file: axes, outcome counts, "
        "provenance, and whether it is complete.",
    )
    q.add_argument("path", help="results file (.h5 or .h5.partial)")
    q.set_defaults(func=cmd_info)


def cmd_info(args: argparse.Namespace) -> int:
    print(hdf5.describe(args.path))
    return 0
