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


def enable_compilation_cache() -> None:
    """Keep XLA's compiled programs between runs (each batch shape compiles for 10-30 s).

    Uses $JAX_COMPILATION_CACHE_DIR when set, else ~/.cache/suitcase_jax/jax;
    SUITCASE_JAX_NO_CACHE=1 turns it off.  The cache holds compiled code only, never results.
    """
    import os

    if os.environ.get("SUITCASE_JAX_NO_CACHE") or os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return
    import jax

    path = os.path.join(os.path.expanduser("~"), ".cache", "suitcase_jax", "jax")
    try:
        os.makedirs(path, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
    except (OSError, AttributeError):  # read-only home or an old jax: run without the cache
        pass


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: usage errors exit 2, --help/--version exit 0
        return int(exc.code or 0)
    enable_compilation_cache()
    try:
        return int(args.func(args))
    except (UserError, ParamError, ValueError) as exc:
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
