"""The project's input errors: the CLI prints them as one line ``error: ...`` and exits with 2.

`InputError` is the base of every error that means "bad input": `UserError` (config, command
line, files) and `ParamError` (a parameter or initial condition the model refuses).  Anything
else raised inside the package is a bug (the CLI shows its traceback).
"""

from __future__ import annotations

import tomllib
from typing import Any


class InputError(ValueError):
    """Bad input; the message names the offending value."""


class UserError(InputError):
    """Bad input from a user (config, command line, files); the message names the value."""


class ParamError(InputError):
    """A parameter value that the model refuses; the message names field and value."""


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse ``NAME=VALUE`` (the value a TOML literal: 1.5, true, "x", [1, 2]; bare words text)."""
    if "=" not in text:
        raise UserError(f"expected NAME=VALUE, got {text!r}")
    name, raw = text.split("=", 1)
    name, raw = name.strip(), raw.strip()
    if not name:
        raise UserError(f"missing name in {text!r}")
    if "\0" in text:
        raise UserError(f"{text!r} contains a NUL character")
    try:
        value = tomllib.loads(f"x = {raw}")["x"]
    except tomllib.TOMLDecodeError:
        value = raw
    except ValueError as exc:  # an integer of more digits than Python converts (4300)
        raise UserError(
            f"{name}=<{len(raw)} characters>: {' '.join(str(exc).split()[:12])}"
        ) from None
    except RecursionError:
        raise UserError(f"{name}=<{len(raw)} characters>: nested too deeply") from None
    check_nesting(value, f"{name}=...")
    return name, value


def check_nesting(value: Any, what: str, limit: int = 16) -> None:
    """Refuse tables/arrays nested more than `limit` deep (walked without recursion)."""
    stack = [(value, 0)]
    while stack:
        v, d = stack.pop()
        if d > limit:
            raise UserError(f"{what} is nested too deeply (more than {limit} levels)")
        if isinstance(v, dict):
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            stack.extend((x, d + 1) for x in v)


def parse_assignments(items: list[str] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or []:
        k, v = parse_assignment(item)
        out[k] = v
    return out
