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
import os
from pathlib import Path
from typing import Any, Iterator

import h5py
import numpy as np

from .. import schema
from ..outcomes import OUTCOMES

FILE_FORMAT = "suitcase_jax.sweep/1"
# the variables, their attributes and fill values are declared in suitcase_jax/schema.py
VARIABLES = schema.VARIABLES
DATA_VARS = schema.DATA_VARS
INT8_FILL, INT32_FILL = schema.INT8_FILL, schema.INT32_FILL


def partial_path(path: str | Path) -> Path:
    p = Path(path)
    return p.with_name(p.name + ".partial")


def flat_range_selections(start: int, stop: int, shape: tuple[int, ...]
                          ) -> Iterator[tuple[tuple[slice, ...], int, int]]:
    """Cut the C-order flat range ``[start, stop)`` of an array of ``shape`` into hyperslabs.

    Yields ``(selection, a, b)``: ``arr[selection]`` (a box) holds the flat points ``a..b-1``
    in C order.  At most ``2*len(shape) - 1`` boxes.
    """
    if start >= stop:
        return
    if len(shape) == 1:
        yield (slice(start, stop),), start, stop
        return
    inner = int(np.prod(shape[1:], dtype=np.int64))
    i0, r0 = divmod(start, inner)
    i1, r1 = divmod(stop, inner)  # rows i0..i1-1 full-or-partial, row i1 partial (r1 points)
    if i0 == i1:  # within one row
        for sel, a, b in flat_range_selections(r0, r1, shape[1:]):
            yield (slice(i0, i0 + 1),) + sel, a + i0 * inner, b + i0 * inner
        return
    full0 = i0
    if r0:  # partial head row
        for sel, a, b in flat_range_selections(r0, inner, shape[1:]):
            yield (slice(i0, i0 + 1),) + sel, a + i0 * inner, b + i0 * inner
        full0 = i0 + 1
    if i1 > full0:  # full rows
        yield ((slice(full0, i1),) + tuple(slice(0, s) for s in shape[1:]),
               full0 * inner, i1 * inner)
    if r1:  # partial tail row
        for sel, a, b in flat_range_selections(0, r1, shape[1:]):
            yield (slice(i1, i1 + 1),) + sel, a + i1 * inner, b + i1 * inner


def selection_shape(sel: tuple[slice, ...]) -> tuple[int, ...]:
    return tuple(s.stop - s.start for s in sel)


def canonical_json(d: dict[str, Any]) -> str:
    """The recorded config's encoding (file attribute ``config``; its hash is the config's)."""
    return json.dumps(d, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _flat_write(ds: h5py.Dataset, start: int, stop: int, data: np.ndarray) -> None:
    for sel, a, b in flat_range_selections(start, stop, ds.shape):
        ds[sel] = data[a - start:b - start].reshape(selection_shape(sel))


def flat_read(ds: h5py.Dataset, start: int, stop: int) -> np.ndarray:
    """Points ``start..stop-1`` of the C-order flattened dataset (reads only those)."""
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
    """What the numbers depend on besides the config: versions, x64, the XLA settings that
    applied (`runtime.settings`: the XLA_FLAGS the backend started with, of which the engine's
    own from `integrate/xla_cpu.py`; "unknown: ..." where the backend started before
    `configure` ran) and the device."""
    import jax
    import jaxlib

    from .._version import __version__
    from ..runtime import settings

    applied = settings()
    return {
        "suitcase_jax_version": __version__,
        "jax_version": jax.__version__,
        "jaxlib_version": jaxlib.__version__,
        "xla_flags": applied["xla_flags"],
        "engine_xla_flags": applied["engine_xla_flags"],
        "jax_enable_x64": np.int8(bool(jax.config.jax_enable_x64)),
        "h5py_version": h5py.__version__,
        "numpy_version": np.__version__,
        "device": device_description(),
    }


def identity_attrs(attrs, cfg, title: str, file_format: str) -> None:
    """The attributes every file made from a sweep config carries: CF conventions, title,
    format, the sweep's name and start state, the full resolved config and its hash, the
    provenance (`provenance`) and the creation date."""
    attrs["Conventions"] = "CF-1.8"
    attrs["title"] = title
    attrs["file_format"] = file_format
    attrs["sweep_name"] = cfg.name
    attrs["mode"] = cfg.mode
    attrs["config"] = canonical_json(cfg.resolved)
    attrs["config_sha256"] = cfg.sha256
    for k, v in provenance().items():
        attrs[k] = v
    attrs["date_created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def create(path: str | Path, cfg, derived: dict[str, tuple[tuple[str, ...], np.ndarray]]
           ) -> h5py.File:
    """Create the (partial) results file at ``path`` with every dataset at full shape."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    f = h5py.File(path, "w", track_order=True, libver="earliest")
    try:
        coords = {}
        for ax in cfg.axes:
            vals = ax.values.astype(np.int8) if ax.values.dtype == bool else ax.values
            c = f.create_dataset(ax.name, data=vals)
            c.attrs["units"] = schema.units_of(ax.name)
            c.attrs["long_name"] = schema.long_name_of(ax.name)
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

        for v in schema.RESULTS:
            ds = f.create_dataset(v.name, shape=cfg.shape, dtype=v.dtype, fillvalue=v.fill)
            if np.dtype(v.dtype).kind == "f":
                ds.attrs["_FillValue"] = np.asarray(v.fill, dtype=v.dtype)
            for k, val in v.attrs().items():
                ds.attrs[k] = val
            for i, ax in enumerate(cfg.axes):
                ds.dims[i].attach_scale(coords[ax.name])
        for name, (dims, arr) in derived.items():
            ds = f.create_dataset(name, data=np.asarray(arr, dtype=np.float64))
            meta = schema.DERIVED_FIELDS[name]
            ds.attrs["units"] = meta.units
            ds.attrs["long_name"] = meta.long_name
            for i, dn in enumerate(dims):
                ds.dims[i].attach_scale(coords[dn])
        done = f.create_dataset("done", shape=(cfg.n_tiles,), dtype=np.int8, fillvalue=0)
        done.attrs["long_name"] = "tile finished and written"
        done.attrs["flag_values"] = np.array([0, 1], dtype=np.int8)
        done.attrs["flag_meanings"] = "pending done"
        done.dims[0].attach_scale(tile)

        a = f.attrs
        identity_attrs(a, cfg, f"suitcase_jax basin sweep {cfg.name}", FILE_FORMAT)
        # which initial angle the sweep gives (docs/model.md §4, v4): psi0 = the paper's L/R
        # coordinate, chi0 = the heading
        a["initial_angle"] = cfg.angle_given
        dt = cfg.resolved["integration"].get("dt")
        if dt is not None:
            a["dt"] = np.float64(dt)
        else:
            a["dt"] = next(ax.values for ax in cfg.axes if ax.name == "dt").astype(np.float64)
        a["n_points"] = np.int64(cfg.n_points)
        a["n_tiles"] = np.int64(cfg.n_tiles)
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
    for name, arr in schema.file_columns(result, stop - start).items():
        ds = f[name]
        _flat_write(ds, start, stop, np.asarray(arr).astype(ds.dtype, copy=False))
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


def open_results(path: str | Path, what: str = "") -> h5py.File:
    """A sweep results file opened read-only; a clear `UserError` (naming `what` and the path)
    if it is missing, not HDF5, or not a suitcase_jax sweep file."""
    from ..errors import UserError

    path = Path(path)
    name = f"{what} {str(path)!r}".strip()
    try:
        f = h5py.File(path, "r")
    except FileNotFoundError:
        raise UserError(f"{name} does not exist") from None
    except OSError as exc:
        raise UserError(f"cannot open {name} as HDF5: {exc}") from None
    if f.attrs.get("file_format") != FILE_FORMAT:
        f.close()
        raise UserError(f"{name} is not a suitcase_jax sweep file")
    return f


def describe(path: str | Path) -> str:
    """A human-readable description of a results file (for ``suitcase-jax info``)."""
    path = Path(path)
    with open_results(path) as f:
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
        lines.append("  variables: " + ", ".join(
            v.name + (f" [{v.units}]" if v.units not in (None, "1") else "")
            for v in schema.RESULTS if v.name in f) + "; derived per point: " + (
            ", ".join(d.name for d in schema.DERIVED if d.name in f) or "none"))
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
        if a.get("xla_flags"):
            lines.append(f"    XLA_FLAGS {a.get('xla_flags')}")
        lines.append(f"    config sha256 {a.get('config_sha256')}")
        lines.append(f"    created {a.get('date_created')}")
    return "\n".join(lines)

