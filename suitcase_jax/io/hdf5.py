"""Sweep result files: HDF5 written with h5py that is also a valid netCDF-4 file.

Layout (see docs/sweeps.md):

* one 1-D coordinate variable per axis (dimension scale, CF ``units``/``long_name``), in the
  config's axis order, plus a ``tile`` coordinate (index of the tiles of the flattened grid);
* data variables on the axis dimensions: ``outcome`` (int8, ``flag_values``/``flag_meanings``),
  ``overturn_side``, ``final_state`` (int8 flags), ``t_outcome`` and the diagnostics, with
  ``time_in_state`` split into ``time_in_B``, ``time_in_L``, ``time_in_R``, ``time_in_N``;
* ``done(tile)``: 1 once that tile is written: its data is written and flushed, then the flag is
  set and flushed again, so a kill at any point never leaves a tile marked done without its data;
* derived damping/inertia (``c``, ``J_*``) as variables on the axes they depend on, only when
  they vary along an axis (otherwise they are single numbers in the recorded config);
* file attributes: the resolved config (JSON), its SHA-256, versions, dt, device, creation time.

Every dataset is created at full shape up front, filled with its fill value: NaN for floats
(with a ``_FillValue`` attribute), the netCDF default fill (-127 for int8, -2147483647 for int32)
for integers, *without* a ``_FillValue`` attribute so that xarray keeps them integers.  Cells of
tiles not yet done hold the fill value; ``done`` says which tiles are valid.
"""
from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..outcomes import OUTCOMES, STATES

FILE_FORMAT = "suitcase_jax.sweep/1"
INT8_FILL = np.int8(-127)
INT32_FILL = np.int32(-2147483647)

# name -> (dtype, units or None, long_name, extra attrs)
VARIABLES: dict[str, tuple[Any, str | None, str, dict[str, Any]]] = {
    "outcome": (np.int8, None, "outcome of the trajectory",
                {"flag_values": np.arange(len(OUTCOMES), dtype=np.int8),
                 "flag_meanings": " ".join(OUTCOMES)}),
    "overturn_side": (np.int8, None, "side of overturning (+1 left wheel up, -1 right wheel up)",
                      {"flag_values": np.array([-1, 0, 1], dtype=np.int8),
                       "flag_meanings": "right_up none left_up"}),
    "t_outcome": (np.float64, "s", "time of the outcome (NaN if undecided)", {}),
    "impacts_L": (np.int32, "1", "number of impacts of the left wheel", {}),
    "impacts_R": (np.int32, "1", "number of impacts of the right wheel", {}),
    "liftoffs": (np.int32, "1", "number of wheel lift-offs", {}),
    "captures": (np.int32, "1", "number of wheel captures", {}),
    "energy_jumps": (np.float64, "J",
                     "energy changed by captures and instant switches", {}),
    "max_roll": (np.float64, "rad", "maximum absolute roll angle", {}),
    "max_heading": (np.float64, "rad", "maximum absolute heading angle", {}),
    **{f"time_in_{s}": (np.float64, "s", f"time spent in motion state {s}", {}) for s in STATES},
    "final_state": (np.int8, None, "motion state at the end of the trajectory",
                    {"flag_values": np.arange(len(STATES), dtype=np.int8),
                     "flag_meanings": " ".join(STATES)}),
}
DATA_VARS = tuple(VARIABLES)
DERIVED_META = {
    "c": ("N s/m", "contact damping coefficient (derived from zeta)"),
    "J_axle": ("kg m2", "moment of inertia about C, axle axis (box formula)"),
    "J_length": ("kg m2", "moment of inertia about C, length axis (box formula)"),
    "J_normal": ("kg m2", "moment of inertia about C, normal axis (box formula)"),
}


def partial_path(path: str | Path) -> Path:
    p = Path(path)
    return p.with_name(p.name + ".partial")


def _fill(dtype) -> Any:
    dt = np.dtype(dtype)
    if dt == np.int8:
        return INT8_FILL
    if dt == np.int32:
        return INT32_FILL
    return np.float64(np.nan)


def _flat_write(ds: h5py.Dataset, start: int, stop: int, data: np.ndarray) -> None:
    from ..sweep.grid import flat_range_selections, selection_shape

    for sel, a, b in flat_range_selections(start, stop, ds.shape):
        ds[sel] = data[a - start:b - start].reshape(selection_shape(sel))


def flat_read(ds: h5py.Dataset, start: int, stop: int) -> np.ndarray:
    """Points ``start..stop-1`` of the C-order flattened dataset (reads only those)."""
    from ..sweep.grid import flat_range_selections

    out = np.empty(stop - start, dtype=ds.dtype)
    for sel, a, b in flat_range_selections(start, stop, ds.shape):
        out[a - start:b - start] = ds[sel].ravel()
    return out


def device_description() -> str:
    import jax

    d = jax.devices()[0]
    kind = str(getattr(d, "device_kind", "") or "")
    if kind and kind.lower() != d.platform.lower():
        return f"{d.platform} {kind} ({d})"
    return f"{d.platform} ({d})"


def provenance() -> dict[str, Any]:
    import jax

    from .. import __version__

    return {
        "suitcase_jax_version": __version__,
        "jax_version": jax.__version__,
        "jax_enable_x64": np.int8(bool(jax.config.jax_enable_x64)),
        "h5py_version": h5py.__version__,
        "numpy_version": np.__version__,
        "device": device_description(),
    }


def create(path: str | Path, cfg, derived: dict[str, tuple[tuple[str, ...], np.ndarray]]
           ) -> h5py.File:
    """Create the (partial) results file at ``path`` with every dataset at full shape."""
    from ..sweep.config import canonical_json, long_name_of, units_of

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    f = h5py.File(path, "w", track_order=True, libver="earliest")
    try:
        coords = {}
        for ax in cfg.axes:
            vals = ax.values.astype(np.int8) if ax.values.dtype == bool else ax.values
            c = f.create_dataset(ax.name, data=vals)
            c.attrs["units"] = units_of(ax.name)
            c.attrs["long_name"] = long_name_of(ax.name)
            if ax.values.dtype == bool:
                c.attrs["flag_values"] = np.array([0, 1], dtype=np.int8)
                c.attrs["flag_meanings"] = "false true"
            c.make_scale(ax.name)
            coords[ax.name] = c
        tile = f.create_dataset("tile", data=np.arange(cfg.n_tiles, dtype=np.int32))
        tile.attrs["long_name"] = "tile index (tiles of the C-order flattened grid)"
        tile.attrs["units"] = "1"
        tile.attrs["tile_size"] = np.int64(cfg.tile_size)
        tile.make_scale("tile")

        for name, (dtype, units, long_name, extra) in VARIABLES.items():
            fill = _fill(dtype)
            ds = f.create_dataset(name, shape=cfg.shape, dtype=dtype, fillvalue=fill)
            if np.dtype(dtype).kind == "f":
                ds.attrs["_FillValue"] = np.asarray(fill, dtype=dtype)
            ds.attrs["long_name"] = long_name
            if units is not None:
                ds.attrs["units"] = units
            for k, v in extra.items():
                ds.attrs[k] = v
            for i, ax in enumerate(cfg.axes):
                ds.dims[i].attach_scale(coords[ax.name])
        for name, (dims, arr) in derived.items():
            ds = f.create_dataset(name, data=np.asarray(arr, dtype=np.float64))
            units, long_name = DERIVED_META[name]
            ds.attrs["units"] = units
            ds.attrs["long_name"] = long_name
            for i, dn in enumerate(dims):
                ds.dims[i].attach_scale(coords[dn])
        done = f.create_dataset("done", shape=(cfg.n_tiles,), dtype=np.int8, fillvalue=0)
        done.attrs["long_name"] = "tile finished and written"
        done.attrs["flag_values"] = np.array([0, 1], dtype=np.int8)
        done.attrs["flag_meanings"] = "pending done"
        done.dims[0].attach_scale(tile)

        a = f.attrs
        a["Conventions"] = "CF-1.8"
        a["title"] = f"suitcase_jax basin sweep {cfg.name}"
        a["file_format"] = FILE_FORMAT
        a["sweep_name"] = cfg.name
        a["mode"] = cfg.mode
        # which initial angle the sweep gives (MODEL.md §4 v4): psi0 = the paper's L/R
        # coordinate, chi0 = the heading
        a["initial_angle"] = cfg.angle_given
        a["config"] = canonical_json(cfg.resolved)
        a["config_sha256"] = cfg.sha256
        for k, v in provenance().items():
            a[k] = v
        dt = cfg.resolved["integration"].get("dt")
        if dt is not None:
            a["dt"] = np.float64(dt)
        else:
            a["dt"] = next(ax.values for ax in cfg.axes if ax.name == "dt").astype(np.float64)
        a["n_points"] = np.int64(cfg.n_points)
        a["n_tiles"] = np.int64(cfg.n_tiles)
        a["date_created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        f.flush()
    except BaseException:
        f.close()
        raise
    return f


def open_for_resume(path: str | Path, cfg) -> h5py.File:
    """Open a partial file for appending; refuse one made from a different config."""
    from ..errors import UserError

    try:
        f = h5py.File(path, "r+")
    except OSError as exc:  # e.g. killed while the file was being created
        raise UserError(f"cannot open {str(path)!r} to resume: {exc}; it cannot be resumed: "
                        "rerun with --force to start over") from None
    try:
        if f.attrs.get("file_format") != FILE_FORMAT or "done" not in f:
            raise UserError(f"cannot resume {str(path)!r}: it is not a complete suitcase_jax "
                            "sweep file (was the run killed while creating it?); rerun with "
                            "--force to start over")
        old = str(f.attrs.get("config_sha256", ""))
        if old != cfg.sha256:
            raise UserError(
                f"cannot resume {str(path)!r}: its config hash {old[:12]} differs from this "
                f"config's {cfg.sha256[:12]}; rerun with the original config, or with --force "
                "to start over")
        if f["done"].shape != (cfg.n_tiles,):
            raise UserError(f"cannot resume {str(path)!r}: it has {f['done'].shape[0]} tiles, "
                            f"this config {cfg.n_tiles}")
        dev = device_description()
        recorded = str(f.attrs.get("device", ""))
        if dev not in recorded.split("; "):
            f.attrs["device"] = f"{recorded}; {dev}" if recorded else dev
    except BaseException:
        f.close()
        raise
    return f


def write_tile(f: h5py.File, t: int, start: int, stop: int, result: dict[str, np.ndarray]
               ) -> None:
    """Write one tile's run_batch result, flush, then mark it done and flush again.

    The order matters for a kill at any point: the data reaches the file before the flag, so a
    tile whose flag is on disk always has its data on disk (a kill before the second flush leaves
    the tile pending, and ``--resume`` recomputes it).
    """
    n = stop - start
    cols = dict(result)
    tis = np.asarray(cols.pop("time_in_state"))
    if tis.shape != (n, len(STATES)):
        raise RuntimeError(f"run_batch returned time_in_state of shape {tis.shape}, "
                           f"expected {(n, len(STATES))}")
    for i, s in enumerate(STATES):
        cols[f"time_in_{s}"] = tis[:, i]
    for name in DATA_VARS:
        arr = np.asarray(cols[name])
        if arr.shape != (n,):
            raise RuntimeError(f"run_batch returned {name} of shape {arr.shape}, expected {(n,)}")
        ds = f[name]
        _flat_write(ds, start, stop, arr.astype(ds.dtype, copy=False))
    f.flush()            # the data first ...
    f["done"][t] = 1     # ... then the flag
    f.flush()


def sync_file(path: str | Path) -> None:
    """fsync a closed file (before it is renamed into place: the rename must not reach the disk
    before the file's contents)."""
    import os

    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def done_mask(f: h5py.File) -> np.ndarray:
    return np.asarray(f["done"][...], dtype=bool)


def outcome_counts(f: h5py.File, *, chunk: int | None = None) -> dict[str, int]:
    """Outcome counts over the finished tiles, read tile by tile."""
    ds = f["outcome"]
    tile_size = int(f["tile"].attrs["tile_size"])
    n = int(np.prod(ds.shape, dtype=np.int64))
    counts = np.zeros(len(OUTCOMES), dtype=np.int64)
    for t in np.nonzero(done_mask(f))[0]:
        a = int(t) * tile_size
        vals = flat_read(ds, a, min(a + tile_size, n))
        counts += np.bincount(vals[vals >= 0].astype(np.int64), minlength=len(OUTCOMES))[
            :len(OUTCOMES)]
    return {name: int(c) for name, c in zip(OUTCOMES, counts)}


def read_config(f: h5py.File) -> dict[str, Any]:
    return json.loads(f.attrs["config"])


def _static_lines(cfg) -> list[str]:
    """The static tipping angle and the overturn limit in beta (state L/R starts only)."""
    import itertools

    from ..model.statics import beta_overturn, beta_tip

    if cfg["sweep"]["mode"] not in ("L", "R"):
        return []
    names = ("l", "h", "b", "e", "f", "alpha_over")
    axes = {ax["name"]: ax["values"] for ax in cfg["axes"] if ax["name"] in names}
    fixed = {n: cfg["params"].get(n) for n in names if n not in axes}
    if any(v is None for v in fixed.values()):
        return []
    sign = -1.0 if cfg["sweep"]["mode"] == "L" else 1.0
    combos = list(itertools.product(*axes.values()))
    out = [f"  static limits in beta (state {cfg['sweep']['mode']}; beta_tip: C highest, "
           "beta_over: |roll| = alpha_over):"]
    for vals in combos[:12]:
        g = {**fixed, **dict(zip(axes, vals))}
        alpha = float(g.pop("alpha_over"))
        g = {k: float(v) for k, v in g.items()}
        tip, over = sign * abs(beta_tip(**g)), sign * abs(beta_overturn(**g, alpha_over=alpha))
        where = ", ".join(f"{k}={v:g}" for k, v in zip(axes, vals))
        over_s = f"{over:.4f} rad" if np.isfinite(over) else "not reached"
        out.append(f"    {where + ': ' if where else ''}beta_tip = {tip:.4f} rad "
                   f"({np.degrees(tip):.1f} deg), beta_over = {over_s}")
    if len(combos) > 12:
        out.append(f"    ... ({len(combos) - 12} more geometries)")
    return out


def describe(path: str | Path) -> str:
    """A human-readable description of a results file (for ``suitcase-jax info``)."""
    from ..errors import UserError

    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except FileNotFoundError:
        raise UserError(f"no such file: {str(path)!r}") from None
    except OSError as exc:
        raise UserError(f"cannot open {str(path)!r} as HDF5: {exc}") from None
    with f:
        if f.attrs.get("file_format") != FILE_FORMAT:
            raise UserError(f"{str(path)!r} is not a suitcase_jax sweep file")
        cfg = read_config(f)
        done = done_mask(f)
        n_tiles = done.size
        n_points = int(f.attrs["n_points"])
        complete = bool(done.all())
        lines = [f"{path}: sweep {cfg['sweep']['name']!r}, mode {cfg['sweep']['mode']}"]
        status = "complete" if complete else "partial"
        lines.append(f"  status: {status}, {int(done.sum())} of {n_tiles} tiles done "
                     f"(tile size {cfg['sweep']['tile_size']}, {n_points} points)")
        if not complete and not path.name.endswith(".partial"):
            lines.append("  warning: file is not complete but not named .partial")
        lines.append("  axes:")
        for ax in cfg["axes"]:
            vals = np.asarray(ax["values"], dtype=float)
            lines.append(f"    {ax['name']:<10} {vals.size:>5} values  "
                         f"{vals.min():g} .. {vals.max():g} {ax['units']}")
        fixed = {**cfg["integration"], **cfg["initial"]}
        lines.append("  fixed: " + ", ".join(f"{k}={v:g}" if isinstance(v, (int, float)) and
                                             not isinstance(v, bool) else f"{k}={v}"
                                             for k, v in fixed.items()))
        geo = {k: cfg["params"][k] for k in ("l", "h", "b", "e", "f", "m", "v", "flight")
               if k in cfg["params"]}
        lines.append("  params: " + ", ".join(f"{k}={v}" for k, v in geo.items())
                     + " (all in the recorded config)")
        angle = cfg.get("initial_angle")
        lines.append("  initial angle: " + (
            "psi0 given (the paper's L/R coordinate, Q = Rz(psi0) Rot(a, beta0))"
            if angle == "psi0" else "chi0 given (the heading)" if angle == "chi0" else
            "psi0 = the heading (a file of model v2-v3, config format 1)"))
        lines += _static_lines(cfg)
        counts = outcome_counts(f)
        total = sum(counts.values())
        lines.append(f"  outcomes ({total} trajectories done):")
        for name, c in counts.items():
            pct = 100.0 * c / total if total else 0.0
            lines.append(f"    {name:<16} {c:>8}  {pct:5.1f}%")
        a = f.attrs
        dt = a.get("dt")
        dt_s = f"{float(dt):g} s" if np.ndim(dt) == 0 else f"swept ({np.size(dt)} values)"
        lines.append("  provenance:")
        lines.append(f"    suitcase_jax {a.get('suitcase_jax_version')}, jax "
                     f"{a.get('jax_version')}, jax_enable_x64={bool(a.get('jax_enable_x64'))}")
        lines.append(f"    dt {dt_s}, device {a.get('device')}")
        lines.append(f"    config sha256 {a.get('config_sha256')}")
        lines.append(f"    created {a.get('date_created')}")
    return "\n".join(lines)

