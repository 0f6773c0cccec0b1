"""Sweep configuration: read a TOML file, apply ``--set`` overrides, validate, resolve.

The result of `load_config` / `resolve_config` is a `SweepConfig`: the validated settings plus
the *resolved* configuration, a plain JSON-able dict with every default filled in, the axis
values listed explicitly and the derived damping ``c`` and inertias ``J_*`` made explicit (via
`Params.resolved`).  That dict is what an output file records and what its SHA-256 hash is
computed from (see `config_hash`); `docs/sweeps.md` is the user-facing reference.

Every error is a `UserError` whose message names the offending key and value.  Nothing here
writes anything.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from .. import batch
from ..errors import UserError, check_nesting, parse_assignments
from ..io.hdf5 import config_sha256
from ..io.paths import check_input_file
from ..model.params import FIELDS, ParamError, Params
from ..schema import ANGLE_NAMES, DERIVED_FIELDS, DERIVED_NAMES, INITIAL_NAMES, Initial, units_of
from .grid import point_values, tile_inputs, tile_range

# version of the resolved-config layout recorded in files.  2 (model v4): psi0 is the paper's
# L/R coordinate (it was the heading in 1), chi0 the heading, and `initial_angle` says which
FORMAT = 2

INTEGRATION_FIELDS = ("dt", "t_end")  # Params fields that live in [integration]
PARAM_FIELDS = tuple(n for n in FIELDS if n not in INTEGRATION_FIELDS)
AXIS_NAMES = tuple(FIELDS) + INITIAL_NAMES
MODES = ("L", "R", "B")

DEFAULT_TILE_SIZE = 4096
DEFAULT_BATCH_SIZE = 1024
DEFAULT_CHUNK_STEPS = 256
# The largest grid run without being asked (sweep.max_points or `run --max-points`): 10^7 points
# are ~2.5 days of the Fig. 9 map on 2 cores and a ~1 GB file; a typo (num = 10000000000) must
# not hang in validation or die of memory.  Checked before any axis is built.
DEFAULT_MAX_POINTS = 10_000_000
# Sizes bounded before anything is allocated (a typo such as 1e30 must be one line, not an
# allocation): a tile's inputs and rows are held at once (~1 kB a point), a batch's lanes
# live on every device (batch.MAX_BATCH_SIZE), a chunk's step count is an int32 on the device.
MAX_TILE_SIZE = 1 << 20
MAX_CHUNK_STEPS = 1 << 20
MAX_AXIS_VALUES = 10_000_000  # values of one axis (they are listed in the recorded config)
MAX_GRID_POINTS = 10**12  # the most sweep.max_points / --max-points may allow
MAX_DEPTH = 16  # tables/arrays nested deeper than this are no sweep config

SECTIONS = ("sweep", "params", "initial", "integration", "axes")
SWEEP_KEYS = ("name", "mode", "out", "tile_size", "max_points")
INTEGRATION_KEYS = INTEGRATION_FIELDS + ("batch_size", "chunk_steps")
AXIS_KEYS = ("start", "stop", "num", "values")

DERIVED = DERIVED_NAMES  # c, J_*: declared with what they depend on in suitcase_jax/schema.py


@dataclasses.dataclass(frozen=True)
class Axis:
    name: str
    values: np.ndarray  # float64, or bool for `flight`
    spec: dict[str, Any]  # as given: {start, stop, num} or {values}

    @property
    def size(self) -> int:
        return int(self.values.size)


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    name: str
    mode: str
    out: Path
    tile_size: int
    batch_size: int
    chunk_steps: int
    fixed: dict[str, Any]  # fixed Params fields as given (derived fields NaN unless given)
    initial: dict[str, float]  # fixed initial conditions (those not swept)
    axes: tuple[Axis, ...]
    resolved: dict[str, Any]  # the recorded, JSON-able resolved configuration

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(a.size for a in self.axes)

    @property
    def angle_given(self) -> str:
        """Which initial angle the sweep gives: "psi0" (the paper's coordinate) or "chi0"."""
        return "chi0" if ("chi0" in self.initial or "chi0" in self.axis_names) else "psi0"

    @property
    def n_points(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    @property
    def n_tiles(self) -> int:
        return -(-self.n_points // self.tile_size)

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.axes)

    @property
    def sha256(self) -> str:
        return config_hash(self.resolved)

    def derived_on_axes(self) -> dict[str, list[str]]:
        return dict(self.resolved.get("derived_on_axes", {}))


# --------------------------------------------------------------------------- reading
def read_toml(path: str | Path) -> dict[str, Any]:
    shown = str(path)
    if "\0" in shown:
        raise UserError(f"config file path {shown!r} contains a NUL character")
    if not Path(path).exists():
        raise UserError(f"config file not found: {shown!r}")
    p = check_input_file(path, "config file")  # a FIFO or a device: refused, not read
    try:
        text = p.read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read config file {str(p)!r}: {exc}") from None
    return parse_toml(text, f"config file {str(p)!r}")


def parse_toml(text: str, what: str) -> dict[str, Any]:
    """`tomllib.loads` with every failure one `UserError`: bad syntax, integers of more
    digits than Python converts (4300), nesting deeper than MAX_DEPTH."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{what} is not valid TOML: {exc}") from None
    except ValueError as exc:  # an integer of thousands of digits
        raise UserError(f"{what}: {' '.join(str(exc).split()[:12])}") from None
    except RecursionError:
        raise UserError(f"{what} is nested too deeply (more than {MAX_DEPTH} levels)") from None
    check_depth(raw, what)
    return raw


def check_depth(value: Any, what: str, limit: int = MAX_DEPTH) -> None:
    """Refuse tables/arrays nested more than `limit` deep (`errors.check_nesting`)."""
    check_nesting(value, what, limit)


def load_config(
    path: str | Path,
    overrides: list[str] | dict[str, Any] | None = None,
    out: str | Path | None = None,
    max_points: int | None = None,
) -> SweepConfig:
    """Read ``path``, apply ``--set`` overrides (``["params.v=1.5", ...]``) and resolve."""
    raw = read_toml(path)
    return resolve_config(
        raw, overrides, default_name=Path(path).stem, out=out, max_points=max_points
    )


# --------------------------------------------------------------------------- overrides
def _section_of_bare(name: str) -> str:
    if name in INITIAL_NAMES:
        return "initial"
    if name in INTEGRATION_FIELDS:
        return "integration"
    if name in FIELDS:
        return "params"
    raise UserError(
        f"unknown override {name!r}: use a dotted path (sweep.tile_size, params.v, axes.v.num, ...)"
        f" or a bare parameter name ({', '.join(AXIS_NAMES)})"
    )


def apply_overrides(
    raw: dict[str, Any], overrides: list[str] | dict[str, Any] | None
) -> dict[str, Any]:
    """Return a copy of ``raw`` with the overrides applied.

    A dotted key sets that path (``axes.v.num=8``); a bare parameter name goes to [params],
    [integration] (dt, t_end) or [initial] (beta0, omega0, psi0, chi0).  Giving one of
    psi0/chi0 drops the other from [initial] and [axes] (they are alternatives).  An override wins
    over the file:
    fixing a value that the file sweeps drops that axis, sweeping (``axes.X...``) a value the file
    fixes drops the fixed value, and setting ``values`` of an axis drops its start/stop/num (and
    vice versa).  Conflicts among the overrides themselves are reported by validation.
    """
    if overrides is None:
        return copy.deepcopy(raw)
    items = overrides if isinstance(overrides, dict) else parse_assignments(list(overrides))
    cfg = copy.deepcopy(raw)
    set_fixed: set[str] = set()
    set_axis_keys: dict[str, set[str]] = {}
    for key, value in items.items():
        parts = [p.strip() for p in key.split(".")]
        if any(not p for p in parts):
            raise UserError(f"bad override key {key!r}")
        if len(parts) == 1:
            parts = [_section_of_bare(parts[0]), parts[0]]
        section = parts[0]
        if section in ("initial", "axes") and len(parts) >= 2 and parts[1] in ANGLE_NAMES:
            # psi0 and chi0 are alternatives: the override's one replaces the file's other one
            other = ANGLE_NAMES[1 - ANGLE_NAMES.index(parts[1])]
            if other not in set_fixed and other not in set_axis_keys:
                for sec in ("initial", "axes"):
                    if isinstance(cfg.get(sec), dict):
                        cfg[sec].pop(other, None)
        if section not in SECTIONS:
            raise UserError(
                f"unknown config section {section!r} in override {key!r}; "
                f"known: {', '.join(SECTIONS)}"
            )
        if section == "axes":
            if len(parts) not in (2, 3):
                raise UserError(f"bad override key {key!r}: use axes.NAME.KEY or axes.NAME={{...}}")
            axname = parts[1]
            axes = cfg.setdefault("axes", {})
            if not isinstance(axes, dict):
                raise UserError("config: [axes] must be a table of tables")
            first = axname not in set_axis_keys
            set_axis_keys.setdefault(axname, set())
            if len(parts) == 2:
                axes[axname] = value
                set_axis_keys[axname].add("*")
            else:
                sub = parts[2]
                if first and isinstance(axes.get(axname), dict):
                    # the file's spec of the other form is superseded
                    drop = (
                        ("start", "stop", "num")
                        if sub == "values"
                        else (("values",) if sub in ("start", "stop", "num") else ())
                    )
                    for d in drop:
                        axes[axname].pop(d, None)
                ax = axes.setdefault(axname, {})
                if not isinstance(ax, dict):
                    raise UserError(f"config: axes.{axname} must be a table")
                ax[sub] = value
                set_axis_keys[axname].add(sub)
            # sweeping a value the file fixes: the override wins
            fixed_in = _section_of_bare(axname) if axname in AXIS_NAMES else None
            if fixed_in and isinstance(cfg.get(fixed_in), dict) and axname not in set_fixed:
                cfg[fixed_in].pop(axname, None)
        else:
            node = cfg
            for p in parts[:-1]:
                nxt = node.setdefault(p, {})
                if not isinstance(nxt, dict):
                    raise UserError(f"bad override key {key!r}: {p!r} is not a table")
                node = nxt
            node[parts[-1]] = value
            if len(parts) == 2 and section in ("params", "initial", "integration"):
                set_fixed.add(parts[1])
                axes = cfg.get("axes")
                if isinstance(axes, dict) and parts[1] in axes and parts[1] not in set_axis_keys:
                    del axes[parts[1]]  # fixing a value the file sweeps: the override wins
    return cfg


# --------------------------------------------------------------------------- validation
def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _shown(x: Any) -> str:
    """repr of a value, an integer of many digits shortened (its repr could be 4000 digits)."""
    if isinstance(x, int) and not isinstance(x, bool) and abs(x) >= 10**30:
        return f"an integer of {len(str(abs(x)))} digits"
    text = repr(x)
    return text if len(text) <= 200 else text[:200] + "..."


def _number(key: str, x: Any, *, finite: bool = True) -> float:
    if not _is_number(x):
        raise UserError(f"config: {key} = {_shown(x)} must be a number")
    try:
        v = float(x)
    except OverflowError:
        raise UserError(f"config: {key} = {_shown(x)} is too large for a float64") from None
    if finite and not math.isfinite(v):
        raise UserError(f"config: {key} = {_shown(x)} must be a finite number")
    return v


def _int(key: str, x: Any, lo: int = 1, hi: int | None = None, why: str = "") -> int:
    if isinstance(x, bool) or not isinstance(x, int):
        raise UserError(f"config: {key} = {_shown(x)} must be an integer")
    if x < lo:
        raise UserError(f"config: {key} = {_shown(x)} must be >= {lo}")
    if hi is not None and x > hi:
        raise UserError(
            f"config: {key} = {_shown(x)} is more than the limit of {hi}"
            + (f" ({why})" if why else "")
        )
    return int(x)


def _table(raw: dict[str, Any], name: str) -> dict[str, Any]:
    t = raw.get(name, {})
    if not isinstance(t, dict):
        raise UserError(f"config: [{name}] must be a table, got {t!r}")
    return t


def _check_keys(section: str, table: dict[str, Any], allowed: tuple[str, ...], hint: str = ""):
    for k in table:
        if k not in allowed:
            extra = f" ({hint})" if hint else ""
            raise UserError(
                f"config: unknown key {section}.{k} = {_shown(table[k])}{extra}; "
                f"known: {', '.join(allowed)}"
            )


def _param_value(key: str, name: str, x: Any) -> Any:
    if name == "flight":
        if not isinstance(x, bool):
            raise UserError(f"config: {key} = {_shown(x)} must be true or false")
        return x
    if name in ("c", "J_axle", "J_length", "J_normal"):
        return _number(key, x, finite=False)  # NaN = derive; Params says the rest
    return _number(key, x)


def _fmt(v: Any) -> str:
    return repr(bool(v)) if isinstance(v, (bool, np.bool_)) else f"{float(v):g}"


def _no_duplicates(key: str, arr: np.ndarray, how: str) -> None:
    _, first, counts = np.unique(arr, return_index=True, return_counts=True)
    if np.any(counts > 1):
        j = int(np.argmax(counts > 1))
        raise UserError(
            f"config: {key} {how} the value {_fmt(arr[first[j]])} {counts[j]} times; "
            "an axis needs distinct values"
        )


def _parse_axis(name: str, spec: Any, max_points: int = DEFAULT_MAX_POINTS) -> Axis:
    key = f"axes.{name}"
    if name not in AXIS_NAMES:
        raise UserError(
            f"config: unknown axis {key}: not a parameter or initial condition; "
            f"known: {', '.join(AXIS_NAMES)}"
        )
    if not isinstance(spec, dict):
        raise UserError(
            f"config: {key} = {_shown(spec)} must be a table with start/stop/num or values"
        )
    _check_keys(key, spec, AXIS_KEYS)
    if "values" in spec:
        other = [k for k in ("start", "stop", "num") if k in spec]
        if other:
            raise UserError(
                f"config: {key} gives both values and {other[0]} = {spec[other[0]]!r};"
                " use either values or start/stop/num"
            )
        vals = spec["values"]
        if not isinstance(vals, list) or not vals:
            raise UserError(f"config: {key}.values = {_shown(vals)} must be a non-empty list")
        if len(vals) > min(max_points, MAX_AXIS_VALUES):
            raise UserError(
                f"config: {key}.values lists {len(vals)} values, more than the limit "
                f"of {min(max_points, MAX_AXIS_VALUES)}"
            )
        if name == "flight":
            for i, v in enumerate(vals):
                if not isinstance(v, bool):
                    raise UserError(
                        f"config: {key}.values[{i}] = {_shown(v)} must be true or false"
                    )
            arr = np.asarray(vals, dtype=bool)
        else:
            arr = np.asarray(
                [_number(f"{key}.values[{i}]", v) for i, v in enumerate(vals)], dtype=np.float64
            )
        _no_duplicates(key, arr, "values = [...] lists")
        return Axis(name, arr, {"values": arr.tolist()})
    missing = [k for k in ("start", "stop", "num") if k not in spec]
    if missing:
        raise UserError(
            f"config: {key} needs start, stop and num (or values); {key}.{missing[0]} is missing"
        )
    if name == "flight":
        raise UserError(f"config: {key} must be given as values = [true, false]")
    start = _number(f"{key}.start", spec["start"])
    stop = _number(f"{key}.stop", spec["stop"])
    num = _int(f"{key}.num", spec["num"], 1)
    if num > max_points:  # before numpy allocates it
        raise UserError(
            f"config: {key}.num = {_shown(num)} is more than the grid limit of "
            f"{max_points} points; raise sweep.max_points (or run --max-points) if "
            "you mean it"
        )
    if num > MAX_AXIS_VALUES:
        raise UserError(
            f"config: {key}.num = {_shown(num)} is more than the limit of "
            f"{MAX_AXIS_VALUES} values of one axis"
        )
    arr = np.linspace(start, stop, num, dtype=np.float64)
    _no_duplicates(key, arr, f"(start = {start:g}, stop = {stop:g}, num = {num}) gives")
    return Axis(name, arr, {"start": start, "stop": stop, "num": num})


def resolve_config(
    raw: dict[str, Any],
    overrides: list[str] | dict[str, Any] | None = None,
    *,
    default_name: str = "sweep",
    out: str | Path | None = None,
    max_points: int | None = None,
) -> SweepConfig:
    """Validate a parsed TOML dict (plus overrides) and return the resolved `SweepConfig`.

    ``max_points`` (default: the config's sweep.max_points, else DEFAULT_MAX_POINTS) bounds the
    grid; it is not part of the recorded config (it does not change the results).
    """
    if not isinstance(raw, dict):
        raise UserError("config: top level must be a table")
    check_depth(raw, "config")
    raw = apply_overrides(raw, overrides)
    for k in raw:
        if k not in SECTIONS:
            raise UserError(
                f"config: unknown section or key {k!r} = {raw[k]!r}; "
                f"known sections: {', '.join(SECTIONS)}"
            )
    sweep = _table(raw, "sweep")
    params_t = _table(raw, "params")
    initial_t = _table(raw, "initial")
    integ_t = _table(raw, "integration")
    axes_t = _table(raw, "axes")

    _check_keys("sweep", sweep, SWEEP_KEYS)
    name = sweep.get("name", default_name)
    if not isinstance(name, str) or not name.strip():
        raise UserError(f"config: sweep.name = {_shown(name)} must be a non-empty string")
    if any(ord(c) < 32 or ord(c) == 127 for c in name):
        raise UserError(
            f"config: sweep.name = {name!r} must not contain control characters (NUL, newline, ...)"
        )
    mode = sweep.get("mode", "L")
    if not isinstance(mode, str) or mode.upper() not in MODES:
        raise UserError(f"config: sweep.mode = {mode!r} must be one of L, R, B")
    mode = mode.upper()
    if out is None:
        out = sweep.get("out", f"results/{name}.h5")
        if not isinstance(out, str) or not out.strip():
            raise UserError(f"config: sweep.out = {_shown(out)} must be a non-empty path string")
    elif not str(out).strip():
        raise UserError(f"output path {str(out)!r} is empty: give a file name")
    if "\0" in str(out):
        raise UserError(f"output path {str(out)!r} contains a NUL character")
    out_path = Path(out)
    if out_path.name.endswith(".partial"):
        raise UserError(f"config: output path {str(out_path)!r} must not end in .partial")
    tile_size = _int(
        "sweep.tile_size",
        sweep.get("tile_size", DEFAULT_TILE_SIZE),
        1,
        MAX_TILE_SIZE,
        "points a tile holds in memory at once",
    )
    if max_points is None:
        max_points = _int(
            "sweep.max_points", sweep.get("max_points", DEFAULT_MAX_POINTS), 1, MAX_GRID_POINTS
        )
    elif (
        isinstance(max_points, bool)
        or not isinstance(max_points, int)
        or not (1 <= max_points <= MAX_GRID_POINTS)
    ):
        raise UserError(
            f"max_points {_shown(max_points)} must be an integer from 1 to {MAX_GRID_POINTS}"
        )

    for k in params_t:
        if k in INTEGRATION_FIELDS:
            raise UserError(f"config: params.{k} = {params_t[k]!r}: {k} belongs in [integration]")
        if k in INITIAL_NAMES:
            raise UserError(f"config: params.{k} = {params_t[k]!r}: {k} belongs in [initial]")
    _check_keys("params", params_t, PARAM_FIELDS, "Params fields")
    _check_keys("initial", initial_t, INITIAL_NAMES)
    _check_keys("integration", integ_t, INTEGRATION_KEYS)
    batch_size = _int(
        "integration.batch_size",
        integ_t.get("batch_size", min(DEFAULT_BATCH_SIZE, tile_size)),
        1,
        batch.MAX_BATCH_SIZE,
        "lanes computed side by side on each device",
    )
    chunk_steps = _int(
        "integration.chunk_steps",
        integ_t.get("chunk_steps", DEFAULT_CHUNK_STEPS),
        1,
        MAX_CHUNK_STEPS,
        "steps between refills of the batch",
    )

    # axes (table order = dimension order)
    axes: list[Axis] = []
    n_points = 1
    for axname, spec in axes_t.items():
        axes.append(_parse_axis(axname, spec, max_points))
        n_points *= axes[-1].size  # a Python int: no overflow
        if n_points > max_points:
            shape = " x ".join(str(a.size) for a in axes)
            raise UserError(
                f"config: the grid has {n_points} points ({shape}"
                f"{' x ...' if len(axes) < len(axes_t) else ''}), more than the limit "
                f"of {max_points}; raise sweep.max_points (or run --max-points) if "
                "you mean it"
            )
    if not axes:
        raise UserError("config: no [axes.NAME] table: a sweep needs at least one axis")
    axis_set = {a.name for a in axes}

    given: dict[str, tuple[str, Any]] = {}
    for sec, table in (("params", params_t), ("integration", integ_t), ("initial", initial_t)):
        for k, v in table.items():
            if k in ("batch_size", "chunk_steps"):
                continue
            key = f"{sec}.{k}"
            if k in axis_set:
                raise UserError(
                    f"config: {key} = {_shown(v)} is also swept as axes.{k}; "
                    "a value is either fixed or an axis"
                )
            if k in INITIAL_NAMES:
                given[k] = (key, _number(key, v))
            else:
                given[k] = (key, _param_value(key, k, v))

    fixed = {n: FIELDS[n][0] for n in FIELDS if n not in axis_set}
    fixed.update({k: v for k, (_, v) in given.items() if k in FIELDS})
    angles = [
        f"initial.{n}" if n in initial_t else f"axes.{n}"
        for n in ANGLE_NAMES
        if n in initial_t or n in axis_set
    ]
    if len(angles) == 2:
        raise UserError(
            f"config: {angles[0]} and {angles[1]} are both given: give either psi0 "
            "(the paper's L/R coordinate) or chi0 (the heading), not both"
        )
    defaults = ("omega0", "psi0") if not angles else ("omega0",)
    initial = {n: 0.0 for n in defaults if n not in axis_set}
    initial.update({k: v for k, (_, v) in given.items() if k in INITIAL_NAMES})
    if "beta0" not in axis_set and "beta0" not in initial:
        raise UserError(
            "config: initial.beta0 is missing: give [initial] beta0 = ... or sweep "
            "it with [axes.beta0]"
        )

    cfg = SweepConfig(
        name=name,
        mode=mode,
        out=out_path,
        tile_size=tile_size,
        batch_size=batch_size,
        chunk_steps=chunk_steps,
        fixed=fixed,
        initial=initial,
        axes=tuple(axes),
        resolved={},
    )
    _validate_grid(cfg, given)
    resolved = _resolved_dict(cfg, given)
    return dataclasses.replace(cfg, resolved=resolved)


def _validate_grid(cfg: SweepConfig, given: dict[str, tuple[str, Any]]) -> None:
    """The one validation pass, tile by tile (memory bounded by the tile size): the `Params`
    of every grid point, then every start (`check_starts`).  Nothing is kept: the run builds
    each tile's inputs once more, unchecked (`tile_inputs(..., validate=False)`), and prepares
    its rows without checking the starts again."""
    for t in range(cfg.n_tiles):
        try:
            params, ic = tile_inputs(cfg, t)
        except ParamError as exc:
            raise UserError(f"config: {_param_hint(exc, cfg, given, t)}") from None
        check_starts(cfg, t, params, ic)


def check_starts(cfg: SweepConfig, t: int, params: Params, ic: Initial) -> None:
    """The engine's refusal of starts with a wheel below the ground (docs/model.md §7) for
    tile ``t``'s inputs (`batch.check_starts`: a small program of its own, not the
    initial-state program, which runs once per tile, in the run), as a `UserError` naming the
    start (its index in the flattened grid) and its grid point."""
    a, _ = tile_range(cfg, t)
    try:
        batch.check_starts(
            params,
            cfg.mode,
            ic.beta0,
            ic.omega0,
            first=a,
            total=cfg.n_points,
            **{cfg.angle_given: ic.angle},
        )
    except ParamError as exc:
        msg = " ".join(str(exc).split())
        if isinstance(exc, batch.StartError):
            pts = point_values(cfg, exc.index, exc.index + 1)
            msg += " at the grid point " + ", ".join(
                f"axes.{k} = {_fmt(v[0])}" for k, v in pts.items()
            )
        raise UserError(f"config: {msg}") from None


def _param_hint(
    exc: ParamError, cfg: SweepConfig, given: dict[str, tuple[str, Any]], t: int
) -> str:
    """The refusal with the grid point that caused it: the swept values at the first bad point
    of tile t (a fixed value such as params.h can only be wrong together with an axis value)."""
    msg = " ".join(str(exc).split())
    a, b = tile_range(cfg, t)
    for i in range(a, b):  # only on the error path: find the first bad point of the tile
        pts = point_values(cfg, i, i + 1)
        fields = {**cfg.fixed, **{k: v[0].item() for k, v in pts.items() if k in FIELDS}}
        try:
            Params(**fields)
        except ParamError as e:
            msg = " ".join(str(e).split())
            swept = [f"axes.{k} = {_fmt(v[0])}" for k, v in pts.items() if k in FIELDS]
            fixed = [key for n, (key, _) in given.items() if f" {n}=" in f" {msg}"]
            where = f" (from {fixed[0]})" if fixed else ""
            return f"{msg}{where} at the grid point {', '.join(swept)}" if swept else msg + where
    return msg


# --------------------------------------------------------------------------- resolution
def _resolved_dict(cfg: SweepConfig, given: dict[str, tuple[str, Any]]) -> dict[str, Any]:
    axis_set = set(cfg.axis_names)
    # derived values: one number if none of their inputs is swept, else per point
    derived_on_axes: dict[str, list[str]] = {}
    for n in DERIVED:
        if n in axis_set or not math.isnan(float(cfg.fixed[n])):
            continue  # swept or given explicitly
        on = [a for a in cfg.axis_names if a in DERIVED_FIELDS[n].depends_on]
        if on:
            derived_on_axes[n] = on
    first = {a.name: a.values[0].item() for a in cfg.axes if a.name in FIELDS}
    res = Params(**{**cfg.fixed, **first}).resolved()
    params: dict[str, Any] = {}
    for n in PARAM_FIELDS:
        if n in axis_set:
            continue
        if n in derived_on_axes:
            params[n] = None  # varies along axes: stored per point in the file
        elif n == "flight":
            params[n] = bool(res[n])
        else:
            params[n] = float(res[n])
    integration: dict[str, Any] = {
        n: float(cfg.fixed[n]) for n in INTEGRATION_FIELDS if n not in axis_set
    }
    integration["batch_size"] = cfg.batch_size
    integration["chunk_steps"] = cfg.chunk_steps
    axes = []
    for a in cfg.axes:
        entry: dict[str, Any] = {
            "name": a.name,
            "units": units_of(a.name),
            **a.spec,
            "values": a.values.tolist(),
        }
        axes.append(entry)
    return {
        "format": FORMAT,
        "sweep": {
            "name": cfg.name,
            "mode": cfg.mode,
            "out": str(cfg.out),
            "tile_size": cfg.tile_size,
        },
        "params": params,
        "initial": {k: float(v) for k, v in cfg.initial.items()},
        "initial_angle": cfg.angle_given,
        "integration": integration,
        "axes": axes,
        "derived_on_axes": derived_on_axes,
    }


def config_hash(resolved: dict[str, Any]) -> str:
    """SHA-256 of the resolved config without ``sweep.out`` (where the file goes is not what it
    contains)."""
    return config_sha256(resolved)
