"""User-facing errors: the CLI prints them as one line and exits with status 2."""
from __future__ import annotations

import tomllib
from typing import Any


class UserError(ValueError):
    """Bad input from a user (config, command line, parameter); the message names the value."""


def parse_assignment(text: str) -> tuple[str, Any]:
    """Parse ``NAME=VALUE`` (value as a TOML literal: 1.5, true, "x", [1, 2]; bare words as text)."""
    if "=" not in text:
        raise UserError(f"expected NAME=VALUE, got {text!r}")
    name, raw = text.split("=", 1)
    name, raw = name.strip(), raw.strip()
    if not name:
        raise UserError(f"missing name in {text!r}")
    try:
        value = tomllib.loads(f"x = {raw}")["x"]
    except tomllib.TOMLDecodeError:
        value = raw
    return name, value


def parse_assignments(items: list[str] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or []:
        k, v = parse_assignment(item)
        out[k] = v
    return out
