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
* file attributes: the resolved config (JSON), its SHA-256, versions, dt, device, creation time,
  the build that wrote it (`build_identity`, JSON) and ``integrity_sha256``.

Damage is caught on read (`verify`): every dataset carries HDF5's per-chunk Fletcher-32
checksum (a damaged chunk fails to read), ``integrity_sha256`` is the SHA-256 of the file's
layout and every attribute (`layout_digest`: names, shapes, types, chunking, dimension scales,
all attributes but itself; HDF5's own metadata has no checksums in this file format), the
config hash is checked against the stored config, and ``done`` and the outcome codes of done
tiles are range-checked.  A damaged file is a `UserError` (one line), never a traceback or a
silently different summary.

Every dataset is created at full shape up front, filled with its fill value: NaN for floats
(with a ``_FillValue`` attribute), the netCDF default fill (-127 for int8, -2147483647 for int32)
for integers, *without* a ``_FillValue`` attribute so that xarray keeps them integers.  Cells of
tiles not yet done hold the fill value; ``done`` says which tiles are valid.
"""

from __future__ import annotations

import contextlib
import copy
import datetime as _dt
import errno
import hashlib
import itertools
import json
import os
import signal
import struct
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import jax
import jaxlib
import numpy as np

from .. import schema
from .._version import __version__
from ..errors import InputError, UserError
from ..model.statics import beta_overturn, beta_tip
from ..outcomes import OUTCOMES
from ..programs import source_digest  # (the same digest as the program keys)
from ..runtime import settings
from .paths import check_input_file, os_cause

# format 2: Fletcher-32 checksums, build_identity, integrity_sha256.  Format 1 files (without
# them) are still read (info, plot, --coarse), with the checks they allow; never resumed.
FILE_FORMAT = "suitcase_jax.sweep/2"
LEGACY_FORMATS = ("suitcase_jax.sweep/1",)
SWEEP_FORMATS = (FILE_FORMAT,) + LEGACY_FORMATS
INTEGRITY_ATTR = "integrity_sha256"
# The first USERBLOCK bytes of a sweep file are an HDF5 user block (HDF5 skips it): a complete
# file carries the SHA-256 of everything after it there (`seal_file`), checked before HDF5
# parses the file (`check_whole_file`): a damaged file must not reach the library, whose
# parser can crash on one flipped bit.  A partial file (still written, or killed) has none;
# it is read once by a child process first (`probe_in_child`), so that a crash is a message.
USERBLOCK = 512
SEAL_MAGIC = b"suitcase_jax results file\n"
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
# the variables, their attributes and fill values are declared in suitcase_jax/schema.py
VARIABLES = schema.VARIABLES
DATA_VARS = schema.DATA_VARS
INT8_FILL, INT32_FILL = schema.INT8_FILL, schema.INT32_FILL


def partial_path(path: str | Path) -> Path:
    p = Path(path)
    return p.with_name(p.name + ".partial")


def flat_range_selections(
    start: int, stop: int, shape: tuple[int, ...]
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
        yield (
            (slice(full0, i1),) + tuple(slice(0, s) for s in shape[1:]),
            full0 * inner,
            i1 * inner,
        )
    if r1:  # partial tail row
        for sel, a, b in flat_range_selections(0, r1, shape[1:]):
            yield (slice(i1, i1 + 1),) + sel, a + i1 * inner, b + i1 * inner


def selection_shape(sel: tuple[slice, ...]) -> tuple[int, ...]:
    return tuple(s.stop - s.start for s in sel)


def canonical_json(d: dict[str, Any]) -> str:
    """The recorded config's encoding (file attribute ``config``; its hash is the config's)."""
    return json.dumps(d, sort_keys=True, separators=(",", ":"), allow_nan=False)


def config_sha256(resolved: dict[str, Any]) -> str:
    """SHA-256 of a resolved config without ``sweep.out`` (where the file goes is not what it
    contains); `sweep.config.config_hash` is this."""
    d = copy.deepcopy(resolved)
    if isinstance(d.get("sweep"), dict):
        d["sweep"].pop("out", None)
    return hashlib.sha256(canonical_json(d).encode("utf-8")).hexdigest()


def _flat_write(ds: h5py.Dataset, start: int, stop: int, data: np.ndarray) -> None:
    for sel, a, b in flat_range_selections(start, stop, ds.shape):
        ds[sel] = data[a - start : b - start].reshape(selection_shape(sel))


def flat_read(ds: h5py.Dataset, start: int, stop: int) -> np.ndarray:
    """Points ``start..stop-1`` of the C-order flattened dataset (reads only those)."""
    out = np.empty(stop - start, dtype=ds.dtype)
    for sel, a, b in flat_range_selections(start, stop, ds.shape):
        out[a - start : b - start] = ds[sel].ravel()
    return out


def device_description() -> str:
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


def build_identity(prov: dict[str, Any] | None = None) -> dict[str, str]:
    """What must be the same for two processes to write the same numbers into one file: the
    package (version and a digest of its source), JAX and jaxlib, the XLA settings, x64, and
    the schema's result variables.  Taken from `provenance` (so from wherever that learns the
    applied settings).  Stored in every file (attribute ``build_identity``, JSON); ``--resume``
    refuses a file whose identity differs (`identity_difference`)."""
    p = provenance() if prov is None else prov
    return {
        "suitcase_jax_version": str(p["suitcase_jax_version"]),
        "suitcase_jax_source": source_digest(),
        "jax_version": str(p["jax_version"]),
        "jaxlib_version": str(p["jaxlib_version"]),
        "xla_flags": str(p["xla_flags"]),
        "jax_enable_x64": str(bool(p["jax_enable_x64"])),
        "variables": ",".join(v.name for v in schema.RESULTS),
    }


def identity_difference(stored: dict[str, Any], current: dict[str, str]) -> str:
    """ "" if ``stored`` equals ``current``, else the differences in one line:
    ``xla_flags '--a' (file) vs '--b' (this run); ...`` (digests shortened)."""
    out = []
    for k in sorted(set(stored) | set(current)):
        a, b = stored.get(k), current.get(k)
        if a == b:
            continue
        if k == "suitcase_jax_source":
            a, b = (str(x)[:12] if x is not None else x for x in (a, b))
        out.append(
            f"{k} {'missing' if a is None else repr(a)} (file) vs "
            f"{'missing' if b is None else repr(b)} (this run)"
        )
    return "; ".join(out)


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
    prov = provenance()
    for k, v in prov.items():
        attrs[k] = v
    attrs["build_identity"] = canonical_json(build_identity(prov))
    attrs["date_created"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


MIN_CHUNK = 4096  # points per chunk of a result variable, at least (tiles may be tiny)


def result_chunks(shape: tuple[int, ...], tile_size: int) -> tuple[int, ...]:
    """Chunks of a result variable: about max(tile_size, MIN_CHUNK) points of the C-order
    flattened grid (trailing axes first), so that a tile's write touches few chunks."""
    target = max(int(tile_size), MIN_CHUNK)
    chunks = [1] * len(shape)
    left = target
    for i in range(len(shape) - 1, -1, -1):
        chunks[i] = max(1, min(int(shape[i]), left))
        if chunks[i] < shape[i]:
            break
        left //= max(1, int(shape[i]))
    return tuple(chunks)


def _checked(**kw) -> dict[str, Any]:
    """Dataset options: HDF5's Fletcher-32 checksum on every chunk."""
    return dict(fletcher32=True, **kw)


def create(
    path: str | Path, cfg, derived: dict[str, tuple[tuple[str, ...], np.ndarray]]
) -> h5py.File:
    """Create the (partial) results file at ``path`` with every dataset at full shape.  The
    file must not exist (the caller removed an old one, under the output's lock)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    f = h5py.File(path, "w-", track_order=True, libver="earliest", userblock_size=USERBLOCK)
    try:
        # the whole file's room first (`reserve_space`): a full disk or a file-size limit is
        # an OSError of this call, before HDF5 has written more than its superblock
        _fallocate(f.id.get_vfd_handle(), estimate_size(cfg, derived))
    except OSError:
        with contextlib.suppress(Exception):
            f.close()
        raise
    try:
        coords = {}
        for ax in cfg.axes:
            vals = ax.values.astype(np.int8) if ax.values.dtype == bool else ax.values
            c = f.create_dataset(ax.name, data=vals, **_checked(chunks=(min(vals.size, 1 << 16),)))
            c.attrs["units"] = schema.units_of(ax.name)
            c.attrs["long_name"] = schema.long_name_of(ax.name)
            if ax.values.dtype == bool:
                c.attrs["flag_values"] = np.array([0, 1], dtype=np.int8)
                c.attrs["flag_meanings"] = "false true"
            c.make_scale(ax.name)
            coords[ax.name] = c
        tile = f.create_dataset(
            "tile",
            data=np.arange(cfg.n_tiles, dtype=np.int32),
            **_checked(chunks=(min(cfg.n_tiles, 1 << 16),)),
        )
        tile.attrs["long_name"] = "tile index (tiles of the C-order flattened grid)"
        tile.attrs["units"] = "1"
        tile.attrs["tile_size"] = np.int64(cfg.tile_size)
        tile.make_scale("tile")

        chunks = result_chunks(cfg.shape, cfg.tile_size)
        for v in schema.RESULTS:
            ds = f.create_dataset(
                v.name, shape=cfg.shape, dtype=v.dtype, fillvalue=v.fill, **_checked(chunks=chunks)
            )
            if np.dtype(v.dtype).kind == "f":
                ds.attrs["_FillValue"] = np.asarray(v.fill, dtype=v.dtype)
            for k, val in v.attrs().items():
                ds.attrs[k] = val
            for i, ax in enumerate(cfg.axes):
                ds.dims[i].attach_scale(coords[ax.name])
        for name, (dims, arr) in derived.items():
            ds = f.create_dataset(
                name, data=np.asarray(arr, dtype=np.float64), **_checked(chunks=True)
            )
            meta = schema.DERIVED_FIELDS[name]
            ds.attrs["units"] = meta.units
            ds.attrs["long_name"] = meta.long_name
            for i, dn in enumerate(dims):
                ds.dims[i].attach_scale(coords[dn])
        done = f.create_dataset(
            "done",
            shape=(cfg.n_tiles,),
            dtype=np.int8,
            fillvalue=0,
            **_checked(chunks=(min(cfg.n_tiles, 1 << 16),)),
        )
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
        seal(f)
        f.flush()
    except BaseException:
        f.close()
        raise
    return f


# --------------------------------------------------------------------------- integrity
def _plain(v: Any) -> Any:
    """An attribute value as exact JSON (numbers as their bytes: NaN and -0.0 compare)."""
    if isinstance(v, bytes):
        return ["bytes", v.hex()]
    if isinstance(v, str):
        return v
    a = np.asarray(v)
    if a.dtype.kind in "OSU":
        return ["text", [str(x) for x in a.ravel().tolist()], list(a.shape)]
    return [a.dtype.str, list(a.shape), a.tobytes().hex()]


_REFERENCES = ("DIMENSION_LIST", "REFERENCE_LIST")


def layout_digest(f: h5py.File) -> str:
    """SHA-256 of everything in the file but the data: every object's name, kind, shape, type,
    chunks, filters, fill value, dimension scales and attributes, and the file's attributes
    (but `INTEGRITY_ATTR` itself).  The data have their per-chunk checksums."""
    rec: list[Any] = [
        ["/", {k: _plain(f.attrs[k]) for k in sorted(f.attrs) if k != INTEGRITY_ATTR}]
    ]
    names: list[str] = []
    f.visit(names.append)
    for name in sorted(names):
        obj = f[name]
        if isinstance(obj, h5py.Dataset):
            dims = [[str(s.name) for s in d.values()] for d in obj.dims]
            rec.append(
                [
                    name,
                    "dataset",
                    list(obj.shape),
                    obj.dtype.str,
                    list(obj.chunks) if obj.chunks else None,
                    bool(obj.fletcher32),
                    obj.compression,
                    _plain(obj.fillvalue),
                    dims,
                    {k: _plain(obj.attrs[k]) for k in sorted(obj.attrs) if k not in _REFERENCES},
                ]
            )
        else:
            rec.append(
                [
                    name,
                    type(obj).__name__,
                    {k: _plain(obj.attrs[k]) for k in sorted(obj.attrs) if k not in _REFERENCES},
                ]
            )
    return hashlib.sha256(
        json.dumps(rec, sort_keys=True, separators=(",", ":")).encode("utf-8")
    ).hexdigest()


def seal(f: h5py.File) -> None:
    """Record `layout_digest` (after the layout or an attribute changed)."""
    f.attrs[INTEGRITY_ATTR] = layout_digest(f)


class DamagedFile(Exception):
    """Raised inside the checks; turned into a `UserError` naming the file."""


# what reading a damaged HDF5 file can raise from h5py, numpy or json (besides UserError)
READ_ERRORS = (
    OSError,
    KeyError,
    ValueError,
    TypeError,
    IndexError,
    RuntimeError,
    OverflowError,
    UnicodeError,
    DamagedFile,
)


def damaged(path: str | Path, exc: BaseException | str, hint: str = "") -> Exception:
    """The `UserError` for a damaged or inconsistent file (one line; `hint`: what to do)."""
    cause = exc if isinstance(exc, str) else " ".join(str(exc).split()) or type(exc).__name__
    if len(cause) > 300:
        cause = cause[:300] + "..."
    return UserError(
        f"results file {str(path)!r} is damaged or not a valid suitcase_jax file: "
        f"{cause}" + (f"; {hint}" if hint else "")
    )


def verify(f: h5py.File) -> None:
    """Check a sweep file (see the module): raises `DamagedFile` (or an h5py error) if its
    layout, attributes, config hash, done mask or shapes are not what was written."""
    fmt = f.attrs.get("file_format")
    if fmt == FILE_FORMAT:
        stored = f.attrs.get(INTEGRITY_ATTR)
        if not isinstance(stored, str):
            raise DamagedFile(f"its {INTEGRITY_ATTR} record is missing")
        if layout_digest(f) != stored:
            raise DamagedFile("its layout or attributes do not match their recorded digest")
        try:
            json.loads(f.attrs["build_identity"])
        except (KeyError, ValueError, TypeError):
            raise DamagedFile("its build_identity record is missing or unreadable") from None
    cfg = read_config(f)
    if config_sha256(cfg) != str(f.attrs.get("config_sha256", "")):
        raise DamagedFile("its config does not match its config_sha256")
    shape = tuple(len(ax["values"]) for ax in cfg["axes"])
    tile_size = int(cfg["sweep"]["tile_size"])
    n_points = int(np.prod(shape, dtype=np.int64))
    n_tiles = -(-n_points // tile_size)
    if int(f.attrs["n_points"]) != n_points or int(f.attrs["n_tiles"]) != n_tiles:
        raise DamagedFile("its n_points/n_tiles do not match its config")
    if int(f["tile"].attrs["tile_size"]) != tile_size:
        raise DamagedFile("its tile size does not match its config")
    for v in schema.RESULTS:
        if v.name in f and (f[v.name].shape != shape or f[v.name].dtype != v.dtype):
            raise DamagedFile(
                f"variable {v.name} has shape {f[v.name].shape} "
                f"{f[v.name].dtype}, not {shape} {np.dtype(v.dtype)}"
            )
    if "outcome" not in f:
        raise DamagedFile("it has no outcome variable")
    d = f["done"]
    if d.shape != (n_tiles,) or d.dtype.kind not in "iu":
        raise DamagedFile(f"its done mask has shape {d.shape} {d.dtype}, not ({n_tiles},) int")
    vals = d[...]
    bad = (vals != 0) & (vals != 1)
    if bad.any():
        t = int(np.argmax(bad))
        raise DamagedFile(f"done[{t}] = {vals[t]} is neither 0 nor 1")


def open_for_resume(path: str | Path, cfg) -> h5py.File:
    """Open a partial file for appending; refuse (`UserError`, one line) one made from a
    different config, by a different build (`build_identity`), of an older format or schema,
    or damaged -- all before anything is computed."""
    check_input_file(path, "partial run")
    hint = "rerun with --force to start over"
    screen(path, "partial run", f"it cannot be resumed: {hint}")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:  # e.g. killed while the file was being created
        raise UserError(
            f"cannot open {str(path)!r} to resume: {' '.join(str(exc).split())}; "
            f"it cannot be resumed: {hint}"
        ) from None
    try:
        fmt = f.attrs.get("file_format")
        if fmt in LEGACY_FORMATS:
            raise UserError(
                f"cannot resume {str(path)!r}: it was written by an older "
                f"suitcase_jax (file format {fmt}, this one writes {FILE_FORMAT}); "
                f"{hint}"
            )
        if fmt != FILE_FORMAT or "done" not in f:
            raise UserError(
                f"cannot resume {str(path)!r}: it is not a complete suitcase_jax "
                f"sweep file (was the run killed while creating it?); {hint}"
            )
        verify(f)
        outcome_counts(f)  # the done tiles' codes (and their chunks' checksums)
        old = str(f.attrs.get("config_sha256", ""))
        if old != cfg.sha256:
            raise UserError(
                f"cannot resume {str(path)!r}: its config hash {old[:12]} differs from this "
                f"config's {cfg.sha256[:12]}; rerun with the original config, or with --force "
                "to start over"
            )
        if f["done"].shape != (cfg.n_tiles,):
            raise UserError(
                f"cannot resume {str(path)!r}: it has {f['done'].shape[0]} tiles, "
                f"this config {cfg.n_tiles}"
            )
        missing = [v.name for v in schema.RESULTS if v.name not in f]
        if missing:
            raise UserError(
                f"cannot resume {str(path)!r}: it lacks the variable(s) "
                f"{', '.join(missing)} of this version's schema; {hint}"
            )
        diff = identity_difference(json.loads(f.attrs["build_identity"]), build_identity())
        if diff:
            raise UserError(
                f"cannot resume {str(path)!r}: it was written by another build "
                f"({diff}); its tiles and this run's could differ: resume with the "
                f"build that wrote it, or {hint}"
            )
    except InputError:
        f.close()
        raise
    except READ_ERRORS as exc:
        f.close()
        raise damaged(path, exc, f"it cannot be resumed: {hint}") from None
    except BaseException:
        f.close()
        raise
    f.close()
    try:
        f = h5py.File(path, "r+")
    except OSError as exc:
        raise UserError(
            f"cannot open {str(path)!r} to resume: {' '.join(str(exc).split())}"
        ) from None
    try:
        dev = device_description()
        recorded = str(f.attrs.get("device", ""))
        if dev not in recorded.split("; "):
            f.attrs["device"] = f"{recorded}; {dev}" if recorded else dev
            seal(f)
            f.flush()
    except BaseException:
        f.close()
        raise
    return f


def _digest_after_userblock(fh) -> str:
    h = hashlib.sha256()
    fh.seek(USERBLOCK)
    while chunk := fh.read(1 << 20):
        h.update(chunk)
    return h.hexdigest()


def seal_file(path: str | Path) -> None:
    """Write the SHA-256 of everything after the user block into the user block of the closed
    file `path` (made by `create`: HDF5's signature follows the block)."""
    with open(path, "r+b") as fh:
        fh.seek(USERBLOCK)
        if fh.read(len(HDF5_SIGNATURE)) != HDF5_SIGNATURE:
            return  # no user block: nothing to seal
        head = SEAL_MAGIC + b"sha256 " + _digest_after_userblock(fh).encode("ascii") + b"\n"
        fh.seek(0)
        fh.write(head.ljust(USERBLOCK, b"\0"))


def check_whole_file(path: str | Path) -> bool:
    """True if `path` carries a whole-file checksum and matches it; False if it carries none
    (a partial or older file, or a user block damaged beyond reading: the checks after this
    one decide); `DamagedFile` if it does not match."""
    with open(path, "rb") as fh:
        head = fh.read(USERBLOCK)
        if not head.startswith(SEAL_MAGIC):
            return False
        rest = head[len(SEAL_MAGIC) :].split(b"\n", 1)[0]
        if not rest.startswith(b"sha256 ") or len(rest) != 7 + 64:
            return False
        if _digest_after_userblock(fh).encode("ascii") != rest[7:]:
            raise DamagedFile(
                "its contents do not match their recorded SHA-256 (damaged, or "
                "modified after it was written)"
            )
    return True


# Read every object, attribute and value of an HDF5 file (in a child process: `probe_in_child`)
_PROBE = r"""
import sys
import h5py
import numpy as np

def attrs(o):
    for k in o.attrs:
        o.attrs[k]

with h5py.File(sys.argv[1], "r") as f:
    attrs(f)
    names = []
    f.visit(names.append)
    for n in names:
        o = f[n]
        attrs(o)
        if isinstance(o, h5py.Dataset):
            [[s.name for s in d.values()] for d in o.dims]
        if isinstance(o, h5py.Dataset) and o.size:
            if o.ndim == 0:
                o[()]
            else:
                step = max(1, int(4e6 // max(1, o.size // max(1, o.shape[0]))))
                for i in range(0, o.shape[0], step):
                    o[i:i + step]
"""


def probe_in_child(path: str | Path, what: str = "results file") -> None:
    """Read all of `path` with h5py in a child process (no JAX: ~0.3 s), so that an HDF5 file
    damaged in a way that crashes the library (it can: one flipped bit of metadata, a double
    free) is reported as damaged instead of killing this process.  Python errors in the child
    are left to the checks in this process (they give the better message)."""
    size = os.path.getsize(path)
    timeout = 60 + size / 20e6
    env = {k: v for k, v in os.environ.items() if k != "PYTHONSTARTUP"}
    try:
        proc = subprocess.run(
            [sys.executable, "-I", "-c", _PROBE, os.fspath(path)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            timeout=timeout,
            env=env,
        )
    except subprocess.TimeoutExpired:
        raise DamagedFile(f"reading it did not finish in {timeout:.0f} s") from None
    if proc.returncode < 0:
        try:
            name = signal.Signals(-proc.returncode).name
        except ValueError:
            name = f"signal {-proc.returncode}"
        raise DamagedFile(f"reading it crashed the HDF5 library ({name})")


def file_identity(f) -> tuple[int, int]:
    """(device, inode) of the open file `f` (h5py, or h5netcdf's wrapper of it): what
    `rename_into_place` must rename at the end."""
    h = getattr(f, "_h5file", f)
    st = os.fstat(h.id.get_vfd_handle())
    return st.st_dev, st.st_ino


def rename_into_place(
    part: Path, out: Path, ident: tuple[int, int] | None = None, *, seal: bool = False
) -> None:
    """fsync the closed partial file and rename it to `out` -- if `part` is still the file
    this run wrote (`ident`, from `file_identity`); a `UserError` (one line) if not, or if the
    rename fails (the partial file is then kept, complete: ``--resume`` renames it).  `seal`:
    write the whole-file checksum into its user block first (`seal_file`)."""
    part, out = Path(part), Path(out)
    try:
        st = os.stat(part)
    except FileNotFoundError:
        raise UserError(
            f"the partial file {str(part)!r} was removed during the run (its "
            f"folder {str(part.parent)!r} deleted?); the results are lost"
        ) from None
    except OSError as exc:
        raise UserError(f"cannot find {str(part)!r} to rename it: {os_cause(exc)}") from None
    if ident is not None and (st.st_dev, st.st_ino) != tuple(ident):
        raise UserError(
            f"{str(part)!r} is no longer the file this run wrote (replaced by "
            f"another process?); not renamed to {str(out)!r}"
        )
    try:
        if seal:
            trim_to_eoa(part)
            seal_file(part)
        sync_file(part)  # contents on disk before the rename makes the file "complete"
        os.replace(part, out)
    except OSError as exc:
        raise UserError(
            f"cannot rename {str(part)!r} to {str(out)!r}: {os_cause(exc)}; the "
            f"complete results are in {str(part)!r}: fix the cause and run "
            "again with --resume"
        ) from None


def write_tile(f: h5py.File, t: int, start: int, stop: int, result: dict[str, np.ndarray]) -> None:
    """Write one tile's run_batch result, flush, then mark it done and flush again.

    The order matters for a kill at any point: the data reaches the file before the flag, so a
    tile whose flag is on disk always has its data on disk (a kill before the second flush leaves
    the tile pending, and ``--resume`` recomputes it).
    """
    for name, arr in schema.file_columns(result, stop - start).items():
        ds = f[name]
        _flat_write(ds, start, stop, np.asarray(arr).astype(ds.dtype, copy=False))
    f.flush()  # the data first ...
    f["done"][t] = 1  # ... then the flag
    f.flush()


def is_write_failure(exc: BaseException) -> bool:
    """An h5py error that is a failed write of the file (an OSError, or one of the
    RuntimeErrors h5py raises for a failed flush or close: ``file write failed ... errno``)."""
    if isinstance(exc, OSError):
        return True
    text = str(exc)
    return isinstance(exc, RuntimeError) and ("write failed" in text or "errno =" in text)


def sync_file(path: str | Path) -> None:
    """fsync a closed file (before it is renamed into place: the rename must not reach the disk
    before the file's contents)."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


# ------------------------------------------------------------------ room on the disk, up front
def estimate_size(cfg, derived: dict[str, tuple[tuple[str, ...], np.ndarray]]) -> int:
    """A generous estimate of the final size of the sweep file of `cfg` (what `create` and
    the tiles will write): every chunk with its checksum, their index nodes, the coordinates,
    the attributes, plus a margin."""
    chunks = result_chunks(cfg.shape, cfg.tile_size)
    k = int(np.prod([-(-int(n) // int(c)) for n, c in zip(cfg.shape, chunks)], dtype=np.int64))
    per_chunk = int(np.prod(chunks, dtype=np.int64))
    data = sum(k * (per_chunk * np.dtype(v.dtype).itemsize + 4) for v in schema.RESULTS)
    data += sum(a.size * 8 for a in cfg.axes) + 5 * cfg.n_tiles
    data += sum(np.asarray(arr).nbytes for _, arr in derived.values())
    meta = (256 << 10) + 4 * len(canonical_json(cfg.resolved)) + 96 * k * len(schema.RESULTS)
    return int(1.1 * (data + meta))


def _fallocate(fd: int, size: int) -> int:
    """Make the file of `fd` at least `size` bytes, its blocks allocated (0 if the file system
    cannot: nothing reserved)."""
    if os.fstat(fd).st_size >= size:
        return size
    # past a file-size limit (ulimit -f) the kernel sends SIGXFSZ, which kills the process:
    # ignored here (main thread), the call fails with EFBIG instead, and is reported
    xfsz = getattr(signal, "SIGXFSZ", None)
    old: Any = None
    if xfsz is not None and threading.current_thread() is threading.main_thread():
        old = signal.signal(xfsz, signal.SIG_IGN)
    try:
        os.posix_fallocate(fd, 0, size)
    except OSError as exc:
        if exc.errno in (errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
            return 0
        raise
    finally:
        if old is not None and xfsz is not None:
            signal.signal(xfsz, old)
    return size


def expected_size(f: h5py.File) -> int:
    """A generous estimate of the final size of the sweep file `f` (open, every dataset made):
    its size now, every chunk of every chunked dataset (with its checksum) and their index
    nodes, plus a margin."""
    data = n_chunks = 0
    for name in f:
        ds = f[name]
        if not isinstance(ds, h5py.Dataset) or not ds.chunks:
            continue
        k = int(
            np.prod([-(-int(n) // int(c)) for n, c in zip(ds.shape, ds.chunks)], dtype=np.int64)
        )
        n_chunks += k
        data += k * (int(np.prod(ds.chunks, dtype=np.int64)) * ds.dtype.itemsize + 4)
    now = os.fstat(f.id.get_vfd_handle()).st_size
    return int(1.1 * (now + data + 96 * n_chunks)) + (256 << 10)


def reserve_space(f: h5py.File) -> int:
    """Reserve the disk space the sweep file `f` will need (`expected_size`), so that a full
    disk or a file-size limit shows here, as an `OSError` of this call, before anything is
    computed -- not inside HDF5, whose state after a failed write is not safe to use (its
    clean-up can crash the process).  Returns the size reserved."""
    return _fallocate(f.id.get_vfd_handle(), expected_size(f))


def trim_to_eoa(path: str | Path) -> None:
    """Cut the closed file `path` back to HDF5's end of allocation (the reserve not used),
    read from its superblock (version 0, 8-byte addresses: what `create` writes)."""
    with open(path, "r+b") as fh:
        fh.seek(USERBLOCK)
        sb = fh.read(48)
        if len(sb) < 48 or not sb.startswith(HDF5_SIGNATURE) or sb[8] != 0 or sb[13] != 8:
            return
        base, eoa = struct.unpack("<Q", sb[24:32])[0], struct.unpack("<Q", sb[40:48])[0]
        end = eoa if base == USERBLOCK else base + eoa
        size = os.fstat(fh.fileno()).st_size
        if USERBLOCK < end < size:
            fh.truncate(end)


def done_mask(f: h5py.File) -> np.ndarray:
    return np.asarray(f["done"][...], dtype=bool)


def outcome_counts(f: h5py.File, *, chunk: int | None = None) -> dict[str, int]:
    """Outcome counts over the finished tiles, read tile by tile.  A code of a done tile that
    is no outcome (fill, 77, -5, ...) raises `DamagedFile`."""
    ds = f["outcome"]
    tile_size = int(f["tile"].attrs["tile_size"])
    n = int(np.prod(ds.shape, dtype=np.int64))
    counts = np.zeros(len(OUTCOMES), dtype=np.int64)
    for t in np.nonzero(done_mask(f))[0]:
        a = int(t) * tile_size
        vals = flat_read(ds, a, min(a + tile_size, n))
        bad = (vals < 0) | (vals >= len(OUTCOMES))
        if bad.any():
            i = int(np.argmax(bad))
            raise DamagedFile(
                f"tile {int(t)} is marked done but point {a + i} has outcome "
                f"code {int(vals[i])} (codes are 0..{len(OUTCOMES) - 1})"
            )
        counts += np.bincount(vals.astype(np.int64), minlength=len(OUTCOMES))
    return {name: int(c) for name, c in zip(OUTCOMES, counts)}


def read_config(f: h5py.File) -> dict[str, Any]:
    return json.loads(f.attrs["config"])


def _static_lines(cfg) -> list[str]:
    """The static tipping angle and the overturn limit in beta (state L/R starts only)."""
    if cfg["sweep"]["mode"] not in ("L", "R"):
        return []
    names = ("l", "h", "b", "e", "f", "alpha_over")
    axes = {ax["name"]: ax["values"] for ax in cfg["axes"] if ax["name"] in names}
    fixed = {n: cfg["params"].get(n) for n in names if n not in axes}
    if any(v is None for v in fixed.values()):
        return []
    sign = -1.0 if cfg["sweep"]["mode"] == "L" else 1.0
    combos = list(itertools.product(*axes.values()))
    out = [
        f"  static limits in beta (state {cfg['sweep']['mode']}; beta_tip: C highest, "
        "beta_over: |roll| = alpha_over):"
    ]
    for vals in combos[:12]:
        g = {**fixed, **dict(zip(axes, vals))}
        alpha = float(g.pop("alpha_over"))
        g = {k: float(v) for k, v in g.items()}
        tip, over = sign * abs(beta_tip(**g)), sign * abs(beta_overturn(**g, alpha_over=alpha))
        where = ", ".join(f"{k}={v:g}" for k, v in zip(axes, vals))
        over_s = f"{over:.4f} rad" if np.isfinite(over) else "not reached"
        out.append(
            f"    {where + ': ' if where else ''}beta_tip = {tip:.4f} rad "
            f"({np.degrees(tip):.1f} deg), beta_over = {over_s}"
        )
    if len(combos) > 12:
        out.append(f"    ... ({len(combos) - 12} more geometries)")
    return out


def screen(path: str | Path, what: str = "results file", hint: str = "") -> bool:
    """Check a file before this process lets HDF5 parse it: its whole-file checksum if it has
    one (`check_whole_file`; returns True), else a read of all of it in a child process
    (`probe_in_child`, for a file that starts like HDF5; returns False).  A damaged file is
    a `UserError`."""
    try:
        if check_whole_file(path):
            return True
        _probe_if_hdf5(Path(path), what)
    except OSError as exc:
        raise UserError(f"cannot read {what} {str(path)!r}: {exc.strerror or exc}") from None
    except DamagedFile as exc:
        raise damaged(path, exc, hint) from None
    return False


def open_results(path: str | Path, what: str = "", *, screened: bool = False) -> h5py.File:
    """A sweep results file opened read-only and checked (`screen`, unless `screened`, then
    `verify`); a clear `UserError` (naming `what` and the path) if it is missing, not a
    regular file, not HDF5, not a suitcase_jax sweep file, or damaged."""
    label = what or "results file"
    path = check_input_file(path, label)
    name = f"{label} {str(path)!r}"
    if not screened:
        screen(path, label)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise UserError(f"cannot open {name} as HDF5: {' '.join(str(exc).split())}") from None
    except READ_ERRORS as exc:
        raise damaged(path, exc) from None
    try:
        fmt = f.attrs.get("file_format")
        if fmt not in SWEEP_FORMATS:
            raise UserError(f"{name} is not a suitcase_jax sweep file")
        verify(f)
    except UserError:
        f.close()
        raise
    except READ_ERRORS as exc:
        f.close()
        raise damaged(path, exc) from None
    except BaseException:
        f.close()
        raise
    return f


def _probe_if_hdf5(path: Path, what: str) -> None:
    """`probe_in_child` for a file that starts like HDF5 (anything else: h5py's own error)."""
    with open(path, "rb") as fh:
        head = fh.read(USERBLOCK + len(HDF5_SIGNATURE))
    if head.startswith(HDF5_SIGNATURE) or head[USERBLOCK:].startswith(HDF5_SIGNATURE):
        probe_in_child(path, what)


def check_results(path: str | Path, what: str = "", *, screened: bool = False) -> None:
    """`open_results` plus the outcome codes of every done tile (read in full, so every
    chunk's checksum is checked): the check a reader runs before trusting the file."""
    with open_results(path, what, screened=screened) as f:
        try:
            outcome_counts(f)
        except UserError:
            raise
        except READ_ERRORS as exc:
            raise damaged(path, exc) from None


def describe(path: str | Path) -> str:
    """A human-readable description of a results file (for ``suitcase-jax info``); a damaged
    file is a `UserError` (one line)."""
    f = open_results(path)
    try:
        return _describe(Path(path), f)
    except InputError:
        raise
    except READ_ERRORS as exc:
        raise damaged(path, exc) from None
    finally:
        f.close()


def _describe(path: Path, f: h5py.File) -> str:
    cfg = read_config(f)
    done = done_mask(f)
    n_tiles = done.size
    n_points = int(f.attrs["n_points"])
    complete = bool(done.all())
    lines = [f"{path}: sweep {cfg['sweep']['name']!r}, mode {cfg['sweep']['mode']}"]
    status = "complete" if complete else "partial"
    lines.append(
        f"  status: {status}, {int(done.sum())} of {n_tiles} tiles done "
        f"(tile size {cfg['sweep']['tile_size']}, {n_points} points)"
    )
    if not complete and not path.name.endswith(".partial"):
        lines.append("  warning: file is not complete but not named .partial")
    lines.append("  axes:")
    for ax in cfg["axes"]:
        vals = np.asarray(ax["values"], dtype=float)
        lines.append(
            f"    {ax['name']:<10} {vals.size:>5} values  "
            f"{vals.min():g} .. {vals.max():g} {ax['units']}"
        )
    fixed = {**cfg["integration"], **cfg["initial"]}
    lines.append(
        "  fixed: "
        + ", ".join(
            f"{k}={v:g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else f"{k}={v}"
            for k, v in fixed.items()
        )
    )
    geo = {
        k: cfg["params"][k]
        for k in ("l", "h", "b", "e", "f", "m", "v", "flight")
        if k in cfg["params"]
    }
    lines.append(
        "  params: "
        + ", ".join(f"{k}={v}" for k, v in geo.items())
        + " (all in the recorded config)"
    )
    angle = cfg.get("initial_angle")
    lines.append(
        "  initial angle: "
        + (
            "psi0 given (the paper's L/R coordinate, Q = Rz(psi0) Rot(a, beta0))"
            if angle == "psi0"
            else "chi0 given (the heading)"
            if angle == "chi0"
            else "psi0 = the heading (a file of model v2-v3, config format 1)"
        )
    )
    lines += _static_lines(cfg)
    lines.append(
        "  variables: "
        + ", ".join(
            v.name + (f" [{v.units}]" if v.units not in (None, "1") else "")
            for v in schema.RESULTS
            if v.name in f
        )
        + "; derived per point: "
        + (", ".join(d.name for d in schema.DERIVED if d.name in f) or "none")
    )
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
    lines.append(
        f"    suitcase_jax {a.get('suitcase_jax_version')}, jax "
        f"{a.get('jax_version')}, jax_enable_x64={bool(a.get('jax_enable_x64'))}"
    )
    lines.append(f"    dt {dt_s}, device {a.get('device')}")
    if a.get("xla_flags"):
        lines.append(f"    XLA_FLAGS {a.get('xla_flags')}")
    lines.append(f"    config sha256 {a.get('config_sha256')}")
    if "build_identity" in a:
        src = json.loads(a["build_identity"]).get("suitcase_jax_source", "")
        lines.append(f"    build: suitcase_jax source sha256 {str(src)[:16]}")
    else:
        lines.append(f"    (file format {a.get('file_format')}: no checksums, no build record)")
    lines.append(f"    created {a.get('date_created')}")
    return "\n".join(lines)
