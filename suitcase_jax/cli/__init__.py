"""``suitcase-jax`` command line: simulate, run, info, plot (one module per sub-command).

One error policy for every sub-command (`main`):

* the project's own input errors (`suitcase_jax.errors.InputError`: `UserError`, `ParamError`)
  print one line ``error: ...`` naming the value and exit with status 2;
* Ctrl-C prints one line and exits with status 130; a closed stdout (``| head``) exits quietly;
* anything else is a bug: its traceback stays visible and the status is 1.

Nothing outside this package imports it (the import direction is cli -> everything else).

Imports sit at module top, except matplotlib and `suitcase_jax.plot` (which imports it):
`build_parser` imports every sub-command module, so a top-level matplotlib would add 0.44 s
(wall, 1.59 -> 2.04 s for ``import suitcase_jax.cli``) to commands that draw nothing.
"""

from __future__ import annotations

import argparse
import os
import sys

from .._version import __version__
from ..errors import InputError
from ..runtime import configure
from . import boundary, entropy, fractions, info, plot, run, simulate

EXIT_INPUT = 2
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, what `yes | head` gives


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="suitcase-jax",
        description="The towed two-wheeled suitcase: simulate one "
        "trajectory, run a sweep, describe (info) or plot a results file.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (simulate, run, info, plot, boundary, fractions, entropy):
        module.register(sub)
    return parser


def configure_process() -> dict:
    """The command line owns its process: the engine's JAX settings first
    (`suitcase_jax.configure`; ``SUITCASE_JAX_XLA_DEFAULTS=0`` writes no XLA flags), then the
    compilation cache.  Returns what `configure` applied."""
    xla = "none" if os.environ.get("SUITCASE_JAX_XLA_DEFAULTS", "1") == "0" else "engine"
    applied = configure(xla=xla)
    enable_compilation_cache()
    return applied


def enable_compilation_cache() -> None:
    """Keep XLA's compiled programs between runs (each batch shape compiles for 10-30 s).

    Uses $JAX_COMPILATION_CACHE_DIR when set, else ~/.cache/suitcase_jax/jax;
    SUITCASE_JAX_NO_CACHE=1 turns it off.  The cache holds compiled code only, never results.
    """
    if os.environ.get("SUITCASE_JAX_NO_CACHE") or os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return
    import jax

    path = os.path.join(os.path.expanduser("~"), ".cache", "suitcase_jax", "jax")
    try:
        os.makedirs(path, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", path)
    except (OSError, AttributeError):  # read-only home or an old jax: run without the cache
        pass


def one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def _quiet_broken_pipe() -> None:
    """stdout went away: point it at /dev/null so that the final flush does not complain."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # no real file descriptor (e.g. captured)
        pass


def main(argv: list[str] | None = None) -> int:
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # argparse: usage errors exit 2, --help/--version exit 0
            return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        configure_process()
        status = int(args.func(args))
        sys.stdout.flush()
        return status
    except InputError as exc:
        print(f"error: {one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        _quiet_broken_pipe()
        return EXIT_BROKEN_PIPE


if __name__ == "__main__":
    sys.exit(main())
