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

import datetime as _dt
import functools
import hashlib
import json
import os
from pathlib import Path
from typing import Any, Iterator

import h5py
import numpy as np

from .. import schema
from ..outcomes import OUTCOMES

# format 2: Fletcher-32 checksums, build_identity, integrity_sha256.  Format 1 files (without
# them) are still read (info, plot, --coarse), with the checks they allow; never resumed.
FILE_FORMAT = "suitcase_jax.sweep/2"
LEGACY_FORMATS = ("suitcase_jax.sweep/1",)
SWEEP_FORMATS = (FILE_FORMAT,) + LEGACY_FORMATS
INTEGRITY_ATTR = "integrity_sha256"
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


def config_sha256(resolved: dict[str, Any]) -> str:
    """SHA-256 of a resolved config without ``sweep.out`` (where the file goes is not what it
    contains); `sweep.config.config_hash` is this."""
    import copy

    d = copy.deepcopy(resolved)
    if isinstance(d.get("sweep"), dict):
        d["sweep"].pop("out", None)
    return hashlib.sha256(canonical_json(d).encode("utf-8")).hexdigest()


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
    """What the numbers depend on besides the config: versions, x64, the XLA settings (the
    package's defaults from `_xla.py` plus the user's own, as this process runs them) and the
    device."""
    import jax
    import jaxlib

    from .._version import __version__

    return {
        "suitcase_jax_version": __version__,
        "jax_version": jax.__version__,
        "jaxlib_version": jaxlib.__version__,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "jax_enable_x64": np.int8(bool(jax.config.jax_enable_x64)),
        "h5py_version": h5py.__version__,
        "numpy_version": np.__version__,
        "device": device_description(),
    }


@functools.lru_cache(maxsize=None)
def source_digest() -> str:
    """SHA-256 of the package's Python sources (path and bytes of every ``*.py``): two builds
    with the same version but different code (a checkout, a patch) differ here."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        if "__pycache__" in p.parts:
            continue
        h.update(p.relative_to(root).as_posix().encode("utf-8") + b"\0")
        h.update(p.read_bytes() + b"\0")
    return h.hexdigest()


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
    """"" if ``stored`` equals ``current``, else the differences in one line:
    ``xla_flags '--a' (file) vs '--b' (this run); ...`` (digests shortened)."""
    out = []
    for k in sorted(set(stored) | set(current)):
        a, b = stored.get(k), current.get(k)
        if a == b:
            continue
        if k == "suitcase_jax_source":
            a, b = (str(x)[:12] if x is not None else x for x in (a, b))
        out.append(f"{k} {'missing' if a is None else repr(a)} (file) vs "
                   f"{'missing' if b is None else repr(b)} (this run)")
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
    attrs["date_created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


MIN_CHUNK = 4096          # points per chunk of a result variable, at least (tiles may be tiny)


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


def create(path: str | Path, cfg, derived: dict[str, tuple[tuple[str, ...], np.ndarray]]
           ) -> h5py.File:
    """Create the (partial) results file at ``path`` with every dataset at full shape.  The
    file must not exist (the caller removed an old one, under the output's lock)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    f = h5py.File(path, "w-", track_order=True, libver="earliest")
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
        tile = f.create_dataset("tile", data=np.arange(cfg.n_tiles, dtype=np.int32),
                                **_checked(chunks=(min(cfg.n_tiles, 1 << 16),)))
        tile.attrs["long_name"] = "tile index (tiles of the C-order flattened grid)"
        tile.attrs["units"] = "1"
        tile.attrs["tile_size"] = np.int64(cfg.tile_size)
        tile.make_scale("tile")

        chunks = result_chunks(cfg.shape, cfg.tile_size)
        for v in schema.RESULTS:
            ds = f.create_dataset(v.name, shape=cfg.shape, dtype=v.dtype, fillvalue=v.fill,
                                  **_checked(chunks=chunks))
            if np.dtype(v.dtype).kind == "f":
                ds.attrs["_FillValue"] = np.asarray(v.fill, dtype=v.dtype)
            for k, val in v.attrs().items():
                ds.attrs[k] = val
            for i, ax in enumerate(cfg.axes):
                ds.dims[i].attach_scale(coords[ax.name])
        for name, (dims, arr) in derived.items():
            ds = f.create_dataset(name, data=np.asarray(arr, dtype=np.float64),
                                  **_checked(chunks=True))
            meta = schema.DERIVED_FIELDS[name]
            ds.attrs["units"] = meta.units
            ds.attrs["long_name"] = meta.long_name
            for i, dn in enumerate(dims):
                ds.dims[i].attach_scale(coords[dn])
        done = f.create_dataset("done", shape=(cfg.n_tiles,), dtype=np.int8, fillvalue=0,
                                **_checked(chunks=(min(cfg.n_tiles, 1 << 16),)))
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
    rec: list[Any] = [["/", {k: _plain(f.attrs[k]) for k in sorted(f.attrs)
                             if k != INTEGRITY_ATTR}]]
    names: list[str] = []
    f.visit(names.append)
    for name in sorted(names):
        obj = f[name]
        if isinstance(obj, h5py.Dataset):
            dims = [[str(s.name) for s in d.values()] for d in obj.dims]
            rec.append([name, "dataset", list(obj.shape), obj.dtype.str,
                        list(obj.chunks) if obj.chunks else None, bool(obj.fletcher32),
                        obj.compression, _plain(obj.fillvalue), dims,
                        {k: _plain(obj.attrs[k]) for k in sorted(obj.attrs)
                         if k not in _REFERENCES}])
        else:
            rec.append([name, type(obj).__name__,
                        {k: _plain(obj.attrs[k]) for k in sorted(obj.attrs)
                         if k not in _REFERENCES}])
    return hashlib.sha256(json.dumps(rec, sort_keys=True, separators=(",", ":"))
                          .encode("utf-8")).hexdigest()


def seal(f: h5py.File) -> None:
    """Record `layout_digest` (after the layout or an attribute changed)."""
    f.attrs[INTEGRITY_ATTR] = layout_digest(f)


class DamagedFile(Exception):
    """Raised inside the checks; turned into a `UserError` naming the file."""


# what reading a damaged HDF5 file can raise from h5py, numpy or json (besides UserError)
READ_ERRORS = (OSError, KeyError, ValueError, TypeError, IndexError, RuntimeError,
               OverflowError, UnicodeError, DamagedFile)


def damaged(path: str | Path, exc: BaseException | str) -> Exception:
    """The `UserError` for a damaged or inconsistent file (one line)."""
    from ..errors import UserError

    cause = exc if isinstance(exc, str) else " ".join(str(exc).split()) or type(exc).__name__
    if len(cause) > 300:
        cause = cause[:300] + "..."
    return UserError(f"results file {str(path)!r} is damaged or not a valid suitcase_jax file: "
                     f"{cause}")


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
            raise DamagedFile(f"variable {v.name} has shape {f[v.name].shape} "
                              f"{f[v.name].dtype}, not {shape} {np.dtype(v.dtype)}")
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
    from ..errors import InputError, UserError
    from .paths import check_input_file

    check_input_file(path, "partial run")
    hint = "rerun with --force to start over"
    try:
        f = h5py.File(path, "r")
    except OSError as exc:  # e.g. killed while the file was being created
        raise UserError(f"cannot open {str(path)!r} to resume: {' '.join(str(exc).split())}; "
                        f"it cannot be resumed: {hint}") from None
    try:
        fmt = f.attrs.get("file_format")
        if fmt in LEGACY_FORMATS:
            raise UserError(f"cannot resume {str(path)!r}: it was written by an older "
                            f"suitcase_jax (file format {fmt}, this one writes {FILE_FORMAT}); "
                            f"{hint}")
        if fmt != FILE_FORMAT or "done" not in f:
            raise UserError(f"cannot resume {str(path)!r}: it is not a complete suitcase_jax "
                            f"sweep file (was the run killed while creating it?); {hint}")
        verify(f)
        old = str(f.attrs.get("config_sha256", ""))
        if old != cfg.sha256:
            raise UserError(
                f"cannot resume {str(path)!r}: its config hash {old[:12]} differs from this "
                f"config's {cfg.sha256[:12]}; rerun with the original config, or with --force "
                "to start over")
        if f["done"].shape != (cfg.n_tiles,):
            raise UserError(f"cannot resume {str(path)!r}: it has {f['done'].shape[0]} tiles, "
                            f"this config {cfg.n_tiles}")
        missing = [v.name for v in schema.RESULTS if v.name not in f]
        if missing:
            raise UserError(f"cannot resume {str(path)!r}: it lacks the variable(s) "
                            f"{', '.join(missing)} of this version's schema; {hint}")
        diff = identity_difference(json.loads(f.attrs["build_identity"]), build_identity())
        if diff:
            raise UserError(f"cannot resume {str(path)!r}: it was written by another build "
                            f"({diff}); its tiles and this run's could differ: resume with the "
                            f"build that wrote it, or {hint}")
    except InputError:
        f.close()
        raise
    except READ_ERRORS as exc:
        f.close()
        raise damaged(path, exc) from None
    except BaseException:
        f.close()
        raise
    f.close()
    try:
        f = h5py.File(path, "r+")
    except OSError as exc:
        raise UserError(f"cannot open {str(path)!r} to resume: {' '.join(str(exc).split())}"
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


def file_identity(f) -> tuple[int, int]:
    """(device, inode) of the open file `f` (h5py, or h5netcdf's wrapper of it): what
    `rename_into_place` must rename at the end."""
    h = getattr(f, "_h5file", f)
    st = os.fstat(h.id.get_vfd_handle())
    return st.st_dev, st.st_ino


def rename_into_place(part: Path, out: Path, ident: tuple[int, int] | None = None) -> None:
    """fsync the closed partial file and rename it to `out` -- if `part` is still the file
    this run wrote (`ident`, from `file_identity`); a `UserError` (one line) if not, or if the
    rename fails (the partial file is then kept, complete: ``--resume`` renames it)."""
    from ..errors import UserError
    from .paths import os_cause

    part, out = Path(part), Path(out)
    try:
        st = os.stat(part)
    except FileNotFoundError:
        raise UserError(f"the partial file {str(part)!r} was removed during the run (its "
                        f"folder {str(part.parent)!r} deleted?); the results are lost") from None
    except OSError as exc:
        raise UserError(f"cannot find {str(part)!r} to rename it: {os_cause(exc)}") from None
    if ident is not None and (st.st_dev, st.st_ino) != tuple(ident):
        raise UserError(f"{str(part)!r} is no longer the file this run wrote (replaced by "
                        f"another process?); not renamed to {str(out)!r}")
    try:
        sync_file(part)   # contents on disk before the rename makes the file "complete"
        os.replace(part, out)
    except OSError as exc:
        raise UserError(f"cannot rename {str(part)!r} to {str(out)!r}: {os_cause(exc)}; the "
                        f"complete results are in {str(part)!r}: fix the cause and run "
                        "again with --resume") from None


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
            raise DamagedFile(f"tile {int(t)} is marked done but point {a + i} has outcome "
                              f"code {int(vals[i])} (codes are 0..{len(OUTCOMES) - 1})")
        counts += np.bincount(vals.astype(np.int64), minlength=len(OUTCOMES))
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
    """A sweep results file opened read-only and checked (`verify`); a clear `UserError`
    (naming `what` and the path) if it is missing, not a regular file, not HDF5, not a
    suitcase_jax sweep file, or damaged."""
    from ..errors import UserError
    from .paths import check_input_file

    label = what or "results file"
    path = check_input_file(path, label)
    name = f"{label} {str(path)!r}"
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


def check_results(path: str | Path, what: str = "") -> None:
    """`open_results` plus the outcome codes of every done tile (read in full, so every
    chunk's checksum is checked): the check a reader runs before trusting the file."""
    from ..errors import UserError

    with open_results(path, what) as f:
        try:
            outcome_counts(f)
        except UserError:
            raise
        except READ_ERRORS as exc:
            raise damaged(path, exc) from None


def describe(path: str | Path) -> str:
    """A human-readable description of a results file (for ``suitcase-jax info``); a damaged
    file is a `UserError` (one line)."""
    from ..errors import InputError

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
    if "build_identity" in a:
        src = json.loads(a["build_identity"]).get("suitcase_jax_source", "")
        lines.append(f"    build: suitcase_jax source sha256 {str(src)[:16]}")
    else:
        lines.append(f"    (file format {a.get('file_format')}: no checksums, no build "
                     "record)")
    lines.append(f"    created {a.get('date_created')}")
    return "\n".join(lines)

