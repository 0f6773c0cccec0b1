"""``suitcase-jax boundary``: the refined stability boundary of a sweep, in a netCDF-4 file.

Two methods, from a coarse map (the sweep config's grid, computed here, or a complete results
file of the same config):

``quadtree`` (the default): adaptive refinement in the plane of two axes, *across* (x, default
the last axis other than *along*) and *along* (y, beta0 by default), repeated over any further
axes (`quadtree.refine_quadtree`): every cell whose samples disagree (stable vs not) is split,
with a ring of ``pad`` cells around it, level by level down to ``tol`` along and
``tol_across`` across (default: as many halvings as along), all new points of a sweep in one
engine batch.  It finds loops and thin filaments that lie between the coarse grid's points
near the boundary.  The file (format ``suitcase_jax.boundary_quadtree/1``) holds

* ``coarse_outcome`` on the sweep's axes, with the axis coordinates;
* dimension ``sample``: every trajectory computed (``sample_<axis>`` coordinates,
  ``sample_i``/``sample_j`` fine-lattice indices, ``sample_layer``, ``sample_outcome``,
  ``sample_level``, ``sample_call``), the coarse map first (call 0);
* dimension ``crossing``: every class change along *along* between two samples one fine step
  apart, per fine column: ``column_<axis>`` (each other axis), ``column_index``,
  ``column_layer``, ``branch`` (order in its column going up the axis), ``location``,
  ``lower``/``upper`` (upper - lower = the fine step <= tol), ``outcome_below``/``_above``,
  ``kind``;
* dimension ``loop``: ``loop_<axis>`` of every *loop column* (its stable set along *along*,
  read from the axis' first value, is not one interval starting there); attribute
  ``columns_with_loops``;
* dimension ``level``: cells split, sweeps and trajectories per level.

``bisect``: every stable/non-stable change along the refined axis of the coarse map's columns
is bisected to ``tol`` (`refine.refine_map`: all brackets of all columns in one engine batch
per round) -- cheaper for a smooth boundary, blind to features between the coarse points.
Its file (``suitcase_jax.boundary/1``) holds

* dimension ``crossing``; per crossing the column's coordinates ``column_<axis>`` (each other
  axis), ``branch`` (its order in its column, 0 = first going up the axis), ``location`` (the
  midpoint of the final bracket), ``lower``/``upper`` (the final bracket, upper - lower <= tol),
  ``outcome_below``/``outcome_above`` (the outcome codes at lower/upper), ``kind`` (+1 stable
  below, -1 stable above);
* ``coarse_outcome`` on the sweep's axes (the coarse map), with the axis coordinates;
* ``round_point``/``round_outcome`` (round, crossing): every bisection round's midpoints and
  their outcomes (NaN / -127 where a bracket was not bisected in that round), and the file
  attribute ``rounds_done``: the rounds completed; ``columns_with_loops``, ``loop_columns``.

Both files carry the resolved config (JSON) and its SHA-256, ``along``, ``tol``, versions of
the package and of JAX, the trajectories computed, the creation time.  Each is written as
``OUT.partial`` and renamed when complete.  Each round (bisect) or call (quadtree) is written
and flushed before ``rounds_done``/``calls_done`` counts it, so ``--resume`` replays the
recorded ones (no trajectory computed again) and goes on (a round or call cut off by a kill is
recomputed).  The coarse map is computed before the partial file is created (a kill during it
leaves nothing; run the coarse grid with ``suitcase-jax run``, which resumes by tiles, and pass
it as ``--coarse``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ..batch import resolve_devices
from ..errors import InputError, UserError
from ..io import hdf5
from ..io.lock import output_lock
from ..io.paths import check_input_file, check_output_path, os_cause
from ..outcomes import OUTCOMES, STABLE
from ..schema import long_name_of, units_of
from ..sweep.config import SweepConfig
from ..sweep.runner import creating_path, make_folders, remove_empty_folders
from . import quadtree as qt
from . import refine as rf
from .engine import EngineClassifier

FILE_FORMAT = "suitcase_jax.boundary/1"


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def default_out(cfg: SweepConfig) -> Path:
    return cfg.out.with_name(cfg.out.stem + "_boundary.nc")


def make_classifier(cfg: SweepConfig, devices=None):
    """The engine as a classifier of full grid-coordinate rows (the config's axis order)."""
    return EngineClassifier(cfg, cfg.axis_names, devices=devices)


@dataclasses.dataclass
class BoundaryResult:
    path: Path
    status: str  # "complete" or "interrupted"
    boundary: rf.RefinedBoundary | None
    n_coarse: int  # trajectories of the coarse map computed by this call
    n_refine: int  # trajectories of the refinement computed by this call
    rounds_done: int
    n_rounds: int
    wall_s: float
    method: str = "bisect"
    quadtree: qt.QuadtreeResult | None = None  # method "quadtree": the refinement
    loops: np.ndarray | None = None  # method "bisect": loop columns (flat index)

    @property
    def columns_with_loops(self) -> int:
        if self.quadtree is not None:
            return self.quadtree.columns_with_loops
        return int(self.loops.size) if self.loops is not None else 0


def check_along(cfg: SweepConfig, along: str) -> int:
    if along not in cfg.axis_names:
        raise UserError(
            f"--along {along!r} is not an axis of the sweep {cfg.name!r}; its axes: "
            f"{', '.join(cfg.axis_names)}"
        )
    k = cfg.axis_names.index(along)
    ax = cfg.axes[k]
    if ax.values.dtype == bool:
        raise UserError(f"--along {along!r}: a true/false axis cannot be refined")
    if ax.size < 2:
        raise UserError(
            f"--along {along!r} has {ax.size} value; a coarse map needs at least 2 "
            "along the refined axis"
        )
    return k


def read_coarse(path: str | os.PathLike, cfg: SweepConfig) -> np.ndarray:
    """The outcome map of a complete results file of the same config (hash checked)."""
    p = Path(path)
    with hdf5.open_results(p, "coarse map") as f:
        old = str(f.attrs.get("config_sha256", ""))
        if old != cfg.sha256:
            raise UserError(
                f"coarse map {str(p)!r} is from a different config (hash "
                f"{old[:12]} vs {cfg.sha256[:12]}): give the config it was run "
                "with"
            )
        if not hdf5.done_mask(f).all():
            raise UserError(
                f"coarse map {str(p)!r} is not complete: finish it with "
                "`suitcase-jax run --resume` first"
            )
        return np.asarray(f["outcome"][...], dtype=np.int64)


def coarse_rows(cfg: SweepConfig) -> np.ndarray:
    """Every grid point's coordinates (n_points, n_axes), C order."""
    mesh = np.meshgrid(*[a.values.astype(np.float64) for a in cfg.axes], indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


METHODS = ("quadtree", "bisect")


def run_boundary(
    cfg: SweepConfig,
    *,
    method: str = "quadtree",
    along: str = "beta0",
    tol: float = 1e-3,
    across: str | None = None,
    tol_across: float | None = None,
    pad: int = 1,
    out: str | os.PathLike | None = None,
    coarse: str | os.PathLike | None = None,
    resume: bool = False,
    force: bool = False,
    devices=None,
    classifier: Callable | None = None,
    stable: Sequence[int] = (STABLE,),
    log: Callable[[str], None] = _stderr,
) -> BoundaryResult:
    """Refine the boundary of `cfg` into `out` (see the module doc): ``method="quadtree"``
    (default) in the plane of `across` x `along`, every cell whose samples disagree split down
    to `tol` (along) and `tol_across`; ``"bisect"``: every change of the coarse map's columns
    bisected along `along` to `tol`."""
    if method not in METHODS:
        raise UserError(f"--method {method!r}: use one of {', '.join(METHODS)}")
    t0 = time.perf_counter()
    tol = rf.check_tol(tol)
    k = check_along(cfg, along)
    if method == "quadtree":
        kx = check_across(cfg, along, across)
        if tol_across is not None:
            tol_across = rf.check_tol(tol_across)
        pad = qt.check_pad(pad)
    out = _check_out(cfg, out, resume, force)

    made = make_folders(out.parent)
    try:
        with output_lock(out):  # one writer per output, before the output is looked at
            part = _check_existing(out, resume, force)
            if classifier is None:
                resolve_devices(devices)
            if method == "quadtree":
                return _run_quadtree(
                    cfg,
                    k,
                    kx,
                    tol,
                    tol_across,
                    pad,
                    out,
                    part,
                    coarse,
                    resume,
                    devices,
                    classifier,
                    stable,
                    log,
                    t0,
                )
            return _run_bisect(
                cfg, k, along, tol, out, part, coarse, resume, devices, classifier, stable, log, t0
            )
    finally:
        remove_empty_folders(made)


def _check_out(cfg, out, resume, force) -> Path:
    if resume and force:
        raise UserError("--resume and --force exclude each other")
    out = check_output_path(default_out(cfg) if out is None else out, "output", make_parents=True)
    if out.name.endswith(".partial"):
        raise UserError(f"output path {str(out)!r} must not end in .partial")
    return out


def _check_existing(out: Path, resume: bool, force: bool) -> Path:
    """Under the output's lock: the partial path, once an existing output or partial run is
    allowed by the flags."""
    part = hdf5.partial_path(out)
    if out.exists() and not force:
        raise UserError(f"output {str(out)!r} exists; use --force to overwrite it")
    if part.exists() and not (resume or force):
        raise UserError(
            f"a partial run {str(part)!r} exists; use --resume to continue it or "
            "--force to start over"
        )
    return part


def check_across(cfg: SweepConfig, along: str, across: str | None) -> int:
    """The index of the second refined axis (default: the last axis other than `along`)."""
    others = [n for n in cfg.axis_names if n != along]
    if not others:
        raise UserError(
            f"the sweep {cfg.name!r} has only the axis {along!r}: the quadtree "
            "refines two axes (use --method bisect for one)"
        )
    if across is None:
        across = others[-1]
    if across not in others:
        raise UserError(
            f"--across {across!r} is not an axis of the sweep {cfg.name!r} other "
            f"than --along {along!r}; its axes: {', '.join(cfg.axis_names)}"
        )
    ax = cfg.axes[cfg.axis_names.index(across)]
    if ax.values.dtype == bool:
        raise UserError(f"--across {across!r}: a true/false axis cannot be refined")
    if ax.size < 2:
        raise UserError(f"--across {across!r} has {ax.size} value; the quadtree needs at least 2")
    return cfg.axis_names.index(across)


def _coarse_map(cfg, coarse, classifier, devices, log):
    """(coarse outcome codes, the classifier, trajectories computed): read from `coarse`, or
    computed (its starts were checked with the config, `sweep.config.check_starts`, before
    any work or file)."""
    if coarse is not None:
        return read_coarse(coarse, cfg), classifier, 0
    clf = classifier or make_classifier(cfg, devices)
    log(f"coarse map: {cfg.n_points} trajectories ({' x '.join(map(str, cfg.shape))})")
    return np.asarray(clf(coarse_rows(cfg))).reshape(cfg.shape), clf, cfg.n_points


def _create_partial(part: Path, make):
    """`make(path)` (the open new file) made beside `part` and renamed to it once created
    (as for `run`): a failed create leaves nothing; any old partial run is removed first
    (only with --force, checked under the output's lock)."""
    new = creating_path(part)
    for old in (part, new):
        if os.path.lexists(old):
            old.unlink()
    f = None
    try:
        f = make(new)
        hdf5.sync_file(new)
        os.rename(new, part)
    except (OSError, RuntimeError) as exc:
        if not hdf5.is_write_failure(exc):
            raise
        if f is not None:
            with contextlib.suppress(Exception):
                f.close()
        if os.path.lexists(new):
            new.unlink()
        raise UserError(
            f"cannot create {str(part)!r}: {os_cause(exc)}; nothing was written"
        ) from None
    return f


def _run_bisect(
    cfg, k, along, tol, out, part, coarse, resume, devices, classifier, stable, log, t0
) -> BoundaryResult:
    axes = [a.values.astype(np.float64) for a in cfg.axes]
    n_coarse = 0
    if resume and part.exists():
        codes, recorded = _open_resume(part, cfg, along, tol)
        if coarse is not None:
            log(f"resuming {part}: its recorded coarse map is used, --coarse ignored")
    else:
        if resume:
            log(f"no partial run {part} to resume; starting a new one")
        codes, classifier, n_coarse = _coarse_map(cfg, coarse, classifier, devices, log)
        recorded = None
    cb = rf.column_brackets(axes, codes, k, stable)
    br = rf.make_brackets(cb.lo, cb.hi, cb.lab_lo, cb.lab_hi, stable) if cb.n else None
    n_rounds = rf.rounds_needed(br.width, tol) if br is not None else 0
    if recorded is None:
        f = _create_partial(
            part, lambda new: _create(new, cfg, along, tol, codes, cb, n_rounds, coarse, stable)
        )
        rounds_done = 0
    else:
        f = recorded
        rounds_done = int(f.attrs["rounds_done"])
        if (
            int(f.dimensions["round"].size) != n_rounds
            or int(f.dimensions["crossing"].size) != cb.n
        ):
            f.close()
            raise UserError(
                f"cannot resume {str(part)!r}: its brackets do not match this "
                "config's coarse map; rerun with --force"
            )
        for r in range(rounds_done):  # replay the recorded rounds
            assert br is not None  # rounds were recorded: there are brackets
            pts = np.asarray(f["round_point"][r, :])
            oc = np.asarray(f["round_outcome"][r, :]).astype(np.int64)
            act = np.nonzero(np.isfinite(pts))[0]
            mid = br.lo[act].copy()
            mid[:, k] = pts[act]
            rf.apply_round(br, act, mid, oc[act], stable)
        log(f"resuming {part}: {rounds_done} of {n_rounds} rounds done")
    n_before = br.evaluations if br is not None else 0
    interrupted = False
    ident = hdf5.file_identity(f)
    try:
        if br is not None and rounds_done < n_rounds:
            clf = classifier or make_classifier(cfg, devices)
            while (br.width > tol).any():
                active, mid, oc = rf.bisect_round(br, clf, tol, stable)
                r = br.rounds - 1
                row = np.full(cb.n, np.nan)
                row[active] = mid[:, k]
                orow = np.full(cb.n, hdf5.INT8_FILL, dtype=np.int8)
                orow[active] = oc
                f["round_point"][r, :] = row
                f["round_outcome"][r, :] = orow
                f.flush()  # the round first ...
                f.attrs["rounds_done"] = np.int64(br.rounds)  # ... then its count
                f.flush()
                rounds_done = br.rounds
                log(
                    f"round {br.rounds}/{n_rounds}: {active.size} brackets bisected, "
                    f"widest now {br.width.max():.3g}"
                )
        rounds_done = br.rounds if br is not None else 0
        n_refine = (br.evaluations if br is not None else 0) - n_before
        rb = rf.finish(cb, br, k) if br is not None else _empty(cb, k)
        loops = bisect_loops(cfg, k, cb, rb, stable)
        _write_final(f, rb, n_coarse, n_refine, loops)
        f.close()
    except KeyboardInterrupt:
        interrupted = True
        n_refine = (br.evaluations if br is not None else 0) - n_before
        rb = None
    except OSError as exc:  # disk full, file size limit, folder gone
        with contextlib.suppress(Exception):
            f.close()
        cause = os_cause(exc)
        if not part.parent.exists():
            raise UserError(
                f"cannot write {str(part)!r}: its folder was removed during the "
                f"run ({cause}); the results are lost"
            ) from None
        if rounds_done == 0:
            with contextlib.suppress(OSError):
                part.unlink()
            raise UserError(
                f"cannot write {str(part)!r}: {cause}; no round was finished, nothing was kept"
            ) from None
        raise UserError(
            f"cannot write {str(part)!r}: {cause}; the {rounds_done} rounds "
            "finished before are kept in it: fix the cause and continue with "
            "--resume"
        ) from None
    finally:
        with contextlib.suppress(Exception):
            f.close()
    wall = time.perf_counter() - t0
    if interrupted:
        log(
            f"interrupted: {rounds_done} of {n_rounds} rounds done, kept in {part}; "
            "continue with --resume"
        )
        return BoundaryResult(
            path=part,
            status="interrupted",
            boundary=None,
            n_coarse=n_coarse,
            n_refine=n_refine,
            rounds_done=rounds_done,
            n_rounds=n_rounds,
            wall_s=wall,
        )
    hdf5.rename_into_place(part, out, ident)
    return BoundaryResult(
        path=out,
        status="complete",
        boundary=rb,
        n_coarse=n_coarse,
        n_refine=n_refine,
        rounds_done=rounds_done,
        n_rounds=n_rounds,
        wall_s=wall,
        loops=loops,
    )


def bisect_loops(
    cfg: SweepConfig, k: int, cb: rf.ColumnBrackets, rb: rf.RefinedBoundary, stable
) -> np.ndarray:
    """The loop columns (flat column indices) of a bisected boundary: read from the along
    axis' first value, the stable set of the column is not one interval starting there."""
    if not rb.n:
        return np.empty(0, np.int64)
    y = cfg.axes[k].values
    rising = bool(y[-1] > y[0])
    start = rb.outcome_below if rising else rb.outcome_above
    pos = cb.cell if rising else -cb.cell
    return qt.loop_columns(rb.column, pos, start, stable)


def _empty(cb: rf.ColumnBrackets, k: int) -> rf.RefinedBoundary:
    e = np.empty(0)
    ei = np.empty(0, dtype=np.int64)
    return rf.RefinedBoundary(
        along=k,
        coords=np.empty((0, cb.lo.shape[1])),
        location=e,
        lo=e,
        hi=e,
        outcome_below=ei,
        outcome_above=ei,
        column=ei,
        branch=ei,
        evaluations=0,
        rounds=0,
    )


def _flag_attrs(var) -> None:
    var.attrs["flag_values"] = np.arange(len(OUTCOMES), dtype=np.int8)
    var.attrs["flag_meanings"] = " ".join(OUTCOMES)


def _create(
    path: Path,
    cfg: SweepConfig,
    along: str,
    tol: float,
    codes: np.ndarray,
    cb: rf.ColumnBrackets,
    n_rounds: int,
    coarse,
    stable,
):
    import h5netcdf

    def ck(shape) -> dict:
        """HDF5's per-chunk Fletcher-32 checksums (not on an empty variable: no chunks)."""
        return {"fletcher32": True} if all(int(n) > 0 for n in shape) else {}

    path.parent.mkdir(parents=True, exist_ok=True)
    f = h5netcdf.File(path, "w")
    try:
        f.dimensions = {**{a.name: a.size for a in cfg.axes}, "crossing": cb.n, "round": n_rounds}
        for a in cfg.axes:
            vals = a.values.astype(np.int8) if a.values.dtype == bool else a.values
            v = f.create_variable(a.name, (a.name,), data=vals, **ck((a.size,)))
            v.attrs["units"] = units_of(a.name)
            v.attrs["long_name"] = long_name_of(a.name)
        v = f.create_variable(
            "coarse_outcome",
            cfg.axis_names,
            dtype=np.int8,
            **ck(cfg.shape),
            data=codes.astype(np.int8),
        )
        v.attrs["long_name"] = "outcome of the coarse map"
        _flag_attrs(v)
        k = cfg.axis_names.index(along)
        for j, a in enumerate(cfg.axes):
            if j == k:
                continue
            v = f.create_variable(
                f"column_{a.name}", ("crossing",), data=cb.lo[:, j], **ck((cb.n,))
            )
            v.attrs["units"] = units_of(a.name)
            v.attrs["long_name"] = f"{a.name} of the crossing's column"
        v = f.create_variable(
            "branch", ("crossing",), data=cb.branch.astype(np.int32), **ck((cb.n,))
        )
        v.attrs["long_name"] = f"order of the crossing in its column, going up {along} (0 = first)"
        v = f.create_variable(
            "coarse_cell", ("crossing",), data=cb.cell.astype(np.int32), **ck((cb.n,))
        )
        v.attrs["long_name"] = f"index along {along} of one of the two coarse cells bracketed"
        for name, long in (
            ("location", f"{along} at the crossing (midpoint of the final bracket)"),
            ("lower", f"lower end of the final bracket in {along}"),
            ("upper", f"upper end of the final bracket in {along}"),
        ):
            v = f.create_variable(
                name, ("crossing",), dtype=np.float64, fillvalue=np.nan, **ck((cb.n,))
            )
            v.attrs["units"] = units_of(along)
            v.attrs["long_name"] = long
        for name, long in (
            ("outcome_below", f"outcome at the lower end ({along} = lower)"),
            ("outcome_above", f"outcome at the upper end ({along} = upper)"),
        ):
            v = f.create_variable(name, ("crossing",), dtype=np.int8, **ck((cb.n,)))
            v[...] = np.full(cb.n, hdf5.INT8_FILL, dtype=np.int8)
            v.attrs["long_name"] = long
            _flag_attrs(v)
        v = f.create_variable("kind", ("crossing",), dtype=np.int8, **ck((cb.n,)))
        v.attrs["long_name"] = "+1: stable below the crossing, non-stable above; -1: reverse"
        v = f.create_variable(
            "round_point",
            ("round", "crossing"),
            dtype=np.float64,
            **ck((n_rounds, cb.n)),
            fillvalue=np.nan,
        )
        v.attrs["units"] = units_of(along)
        v.attrs["long_name"] = f"{along} bisected in that round (NaN: bracket not bisected)"
        v = f.create_variable(
            "round_outcome", ("round", "crossing"), dtype=np.int8, **ck((n_rounds, cb.n))
        )
        v[...] = np.full((n_rounds, cb.n), hdf5.INT8_FILL, dtype=np.int8)
        v.attrs["long_name"] = "outcome at round_point"
        _flag_attrs(v)
        a = f.attrs
        hdf5.identity_attrs(
            a, cfg, f"suitcase_jax refined boundary of {cfg.name} along {along}", FILE_FORMAT
        )
        a["along"] = along
        a["tol"] = np.float64(tol)
        a["stable_codes"] = np.asarray(tuple(stable), dtype=np.int8)
        a["coarse_source"] = str(coarse) if coarse is not None else "computed"
        a["n_rounds"] = np.int64(n_rounds)
        a["rounds_done"] = np.int64(0)
        f.flush()
    except BaseException:
        f.close()
        raise
    return f


def _open_resume(path: Path, cfg: SweepConfig, along: str, tol: float):
    import h5netcdf

    check_input_file(path, "partial run")
    try:
        f = h5netcdf.File(path, "r+")
    except OSError as exc:
        raise UserError(
            f"cannot open {str(path)!r} to resume: {' '.join(str(exc).split())}; rerun with --force"
        ) from None
    except hdf5.READ_ERRORS as exc:
        raise hdf5.damaged(path, exc, "rerun with --force") from None
    try:
        if f.attrs.get("file_format") != FILE_FORMAT or "rounds_done" not in f.attrs:
            raise UserError(
                f"cannot resume {str(path)!r}: not a complete suitcase_jax "
                "boundary file (killed while creating it?); rerun with --force"
            )
        old = str(f.attrs.get("config_sha256", ""))
        if old != cfg.sha256:
            raise UserError(
                f"cannot resume {str(path)!r}: its config hash {old[:12]} differs "
                f"from this config's {cfg.sha256[:12]}; rerun with --force"
            )
        if "build_identity" not in f.attrs:
            raise UserError(
                f"cannot resume {str(path)!r}: it was written by an older "
                "suitcase_jax (no build record); rerun with --force"
            )
        diff = hdf5.identity_difference(
            json.loads(f.attrs["build_identity"]), hdf5.build_identity()
        )
        if diff:
            raise UserError(
                f"cannot resume {str(path)!r}: it was written by another build "
                f"({diff}); resume with the build that wrote it, or rerun with "
                "--force"
            )
        if str(f.attrs["along"]) != along or float(f.attrs["tol"]) != tol:
            raise UserError(
                f"cannot resume {str(path)!r}: it refines {f.attrs['along']} to "
                f"tol {float(f.attrs['tol']):g}, not {along} to {tol:g}; rerun "
                "with those or with --force"
            )
        codes = np.asarray(f["coarse_outcome"][...], dtype=np.int64)
        np.asarray(f["round_point"][...])  # every chunk's checksum read once
        np.asarray(f["round_outcome"][...])
    except InputError:
        f.close()
        raise
    except hdf5.READ_ERRORS as exc:
        f.close()
        raise hdf5.damaged(path, exc, "rerun with --force") from None
    except BaseException:
        f.close()
        raise
    return codes, f


def _write_final(
    f, rb: rf.RefinedBoundary, n_coarse: int, n_refine: int, loops: np.ndarray
) -> None:
    f["location"][...] = rb.location
    f["lower"][...] = rb.lo
    f["upper"][...] = rb.hi
    f["outcome_below"][...] = rb.outcome_below.astype(np.int8)
    f["outcome_above"][...] = rb.outcome_above.astype(np.int8)
    f["kind"][...] = np.where(
        rf.is_stable(rb.outcome_below, f.attrs["stable_codes"]), 1, -1
    ).astype(np.int8)
    a = f.attrs
    a["n_trajectories_coarse"] = np.int64(n_coarse + int(a.get("n_trajectories_coarse", 0)))
    a["n_trajectories_refine"] = np.int64(n_refine + int(a.get("n_trajectories_refine", 0)))
    a["columns_with_loops"] = np.int64(loops.size)
    a["loop_columns"] = np.asarray(loops, dtype=np.int64)
    a["date_completed"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    f.flush()


# --------------------------------------------------------------------------- quadtree
FILE_FORMAT_QUADTREE = "suitcase_jax.boundary_quadtree/1"
FINE_MAP_LIMIT = 50_000_000  # fine-lattice points up to which the file keeps fine_stable


class _Plane:
    """The geometry of a quadtree run: along (y) and across (x) axes, the layers (every other
    axis), and the map from fine-lattice indices to full coordinate rows (the config's order)."""

    def __init__(self, cfg: SweepConfig, k: int, kx: int, tol: float, tol_across):
        self.cfg, self.k, self.kx = cfg, k, kx
        self.names = cfg.axis_names
        self.layer_axes = [j for j in range(len(cfg.axes)) if j not in (k, kx)]
        self.layer_shape = tuple(cfg.axes[j].size for j in self.layer_axes)
        self.n_layers = int(np.prod(self.layer_shape)) if self.layer_shape else 1
        self.x = cfg.axes[kx].values.astype(np.float64)
        self.y = cfg.axes[k].values.astype(np.float64)
        self.ly = qt.levels_for(self.y, tol)
        self.lx = self.ly if tol_across is None else qt.levels_for(self.x, tol_across)
        self.nx = (self.x.size - 1) * (1 << self.lx) + 1
        self.ny = (self.y.size - 1) * (1 << self.ly) + 1

    def layer_codes(self, codes: np.ndarray) -> np.ndarray:
        """The coarse map (config axis order) as (n_layers, nx0, ny0)."""
        moved = np.moveaxis(codes, self.layer_axes + [self.kx, self.k], list(range(codes.ndim)))
        return moved.reshape(self.n_layers, self.x.size, self.y.size)

    def layer_values(self, layer) -> dict[str, np.ndarray]:
        layer = np.asarray(layer, np.int64)
        if not self.layer_axes:
            return {}
        multi = np.unravel_index(layer, self.layer_shape)
        return {
            self.names[j]: self.cfg.axes[j].values.astype(np.float64)[m]
            for j, m in zip(self.layer_axes, multi)
        }

    def rows(self, layer, i, j) -> np.ndarray:
        m = np.asarray(i).size
        out = np.empty((m, len(self.names)))
        for name, vals in self.layer_values(layer).items():
            out[:, self.names.index(name)] = vals
        out[:, self.kx] = qt.fine_coords(self.x, self.lx, i)
        out[:, self.k] = qt.fine_coords(self.y, self.ly, j)
        return out


def _run_quadtree(
    cfg,
    k,
    kx,
    tol,
    tol_across,
    pad,
    out,
    part,
    coarse,
    resume,
    devices,
    classifier,
    stable,
    log,
    t0,
) -> BoundaryResult:
    plane = _Plane(cfg, k, kx, tol, tol_across)
    if float(plane.n_layers) * plane.nx * plane.ny >= qt.MAX_FINE_POINTS:
        raise UserError(
            f"the fine lattice ({plane.nx} x {plane.ny}) is too large: use a "
            "larger --tol / --tol-across"
        )
    n_coarse = 0
    cache: dict[int, int] = {}
    recorded = None
    if resume and part.exists():
        codes, recorded, cache = _open_resume_quadtree(
            part, cfg, plane, tol, tol_across, pad, stable
        )
        if coarse is not None:
            log(f"resuming {part}: its recorded coarse map is used, --coarse ignored")
    else:
        if resume:
            log(f"no partial run {part} to resume; starting a new one")
        codes, classifier, n_coarse = _coarse_map(cfg, coarse, classifier, devices, log)
    if recorded is None:
        f = _create_partial(
            part,
            lambda new: _create_quadtree(
                new, cfg, plane, tol, tol_across, pad, codes, coarse, stable
            ),
        )
        calls_done = 0
    else:
        f = recorded
        calls_done = int(f.attrs["calls_done"])
        log(f"resuming {part}: {calls_done} refinement calls recorded, {len(cache)} samples")
    counter = {"computed": 0}

    def evaluate(layer, i, j):
        nonlocal classifier
        keys = (np.asarray(layer) * plane.nx + np.asarray(i)) * plane.ny + np.asarray(j)
        got = (
            np.array([cache.get(int(q), -9999) for q in keys], dtype=np.int64)
            if cache
            else np.full(keys.size, -9999, np.int64)
        )
        miss = got == -9999
        if miss.any():
            classifier = classifier or make_classifier(cfg, devices)
            rows = plane.rows(np.asarray(layer)[miss], np.asarray(i)[miss], np.asarray(j)[miss])
            got[miss] = np.asarray(classifier(rows)).astype(np.int64).reshape(-1)
            counter["computed"] += int(miss.sum())
        return got

    def on_call(layer, i, j, oc, level, call):
        nonlocal calls_done
        if call <= calls_done:  # replayed from the file
            return
        _append_samples(f, plane, layer, i, j, oc, level, call)
        f.flush()  # the samples first ...
        f.attrs["calls_done"] = np.int64(call)  # ... then their count
        f.flush()
        calls_done = call

    interrupted = False
    res = None
    ident = hdf5.file_identity(f)
    try:
        res = qt.refine_quadtree(
            evaluate,
            plane.x,
            plane.y,
            plane.layer_codes(codes),
            tol,
            tol_across,
            stable=stable,
            pad=pad,
            on_call=on_call,
            log=log,
        )
        _write_final_quadtree(f, plane, res, n_coarse, counter["computed"], stable)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        f.close()
    wall = time.perf_counter() - t0
    if interrupted:
        log(
            f"interrupted: {calls_done} refinement calls done, kept in {part}; continue with "
            "--resume"
        )
        return BoundaryResult(
            path=part,
            status="interrupted",
            boundary=None,
            n_coarse=n_coarse,
            n_refine=counter["computed"],
            rounds_done=calls_done,
            n_rounds=0,
            wall_s=wall,
            method="quadtree",
        )
    assert res is not None
    hdf5.rename_into_place(part, out, ident)
    return BoundaryResult(
        path=out,
        status="complete",
        boundary=None,
        n_coarse=n_coarse,
        n_refine=counter["computed"],
        rounds_done=res.calls,
        n_rounds=res.calls,
        wall_s=wall,
        method="quadtree",
        quadtree=res,
    )


def _var(f, name, dims, dtype, long_name, units=None, data=None, fill=None, flags=False):
    kw = {} if fill is None else {"fillvalue": fill}
    v = f.create_variable(name, dims, dtype=dtype, data=data, **kw)
    v.attrs["long_name"] = long_name
    if units is not None:
        v.attrs["units"] = units
    if flags:
        _flag_attrs(v)
    return v


def _create_quadtree(
    path: Path,
    cfg: SweepConfig,
    plane: _Plane,
    tol,
    tol_across,
    pad,
    codes: np.ndarray,
    coarse,
    stable,
):
    import h5netcdf

    path.parent.mkdir(parents=True, exist_ok=True)
    f = h5netcdf.File(path, "w")
    try:
        along, across = cfg.axis_names[plane.k], cfg.axis_names[plane.kx]
        f.dimensions = {**{a.name: a.size for a in cfg.axes}, "sample": None}
        for a in cfg.axes:
            vals = a.values.astype(np.int8) if a.values.dtype == bool else a.values
            _var(
                f, a.name, (a.name,), vals.dtype, long_name_of(a.name), units_of(a.name), data=vals
            )
        _var(
            f,
            "coarse_outcome",
            cfg.axis_names,
            np.int8,
            "outcome of the coarse map",
            data=codes.astype(np.int8),
            flags=True,
        )
        for a in cfg.axes:
            _var(
                f,
                f"sample_{a.name}",
                ("sample",),
                np.float64,
                f"{a.name} of the sample",
                units_of(a.name),
                fill=np.nan,
            )
        _var(
            f,
            "sample_layer",
            ("sample",),
            np.int32,
            "layer of the sample (flat index over "
            "the axes other than along and across; 0 when there are none)",
        )
        _var(f, "sample_i", ("sample",), np.int32, f"fine-lattice index along {across}")
        _var(f, "sample_j", ("sample",), np.int32, f"fine-lattice index along {along}")
        _var(f, "sample_outcome", ("sample",), np.int8, "outcome of the sample", flags=True)
        _var(
            f,
            "sample_level",
            ("sample",),
            np.int8,
            "0: the coarse map; l + 1: computed when level l's cells were split",
        )
        _var(
            f,
            "sample_call",
            ("sample",),
            np.int32,
            "classifier call that computed it (0: the coarse map)",
        )
        a = f.attrs
        hdf5.identity_attrs(
            a,
            cfg,
            f"suitcase_jax adaptive (quadtree) boundary of {cfg.name} in {across} x {along}",
            FILE_FORMAT_QUADTREE,
        )
        a["method"] = "quadtree"
        a["along"] = along
        a["across"] = across
        a["tol"] = np.float64(tol)
        a["tol_across"] = np.float64(np.nan if tol_across is None else tol_across)
        a["levels_along"] = np.int64(plane.ly)
        a["levels_across"] = np.int64(plane.lx)
        a["fine_size_along"] = np.int64(plane.ny)
        a["fine_size_across"] = np.int64(plane.nx)
        a["pad"] = np.int64(pad)
        a["stable_codes"] = np.asarray(tuple(stable), dtype=np.int8)
        a["coarse_source"] = str(coarse) if coarse is not None else "computed"
        a["calls_done"] = np.int64(0)
        # the coarse map is the first batch of samples (call 0, level 0)
        lay, ii, jj = np.meshgrid(
            np.arange(plane.n_layers),
            np.arange(plane.x.size) << plane.lx,
            np.arange(plane.y.size) << plane.ly,
            indexing="ij",
        )
        lc = plane.layer_codes(codes).ravel()
        ok = lc >= 0
        _append_samples(f, plane, lay.ravel()[ok], ii.ravel()[ok], jj.ravel()[ok], lc[ok], 0, 0)
        f.flush()
    except BaseException:
        f.close()
        raise
    return f


def _append_samples(f, plane: _Plane, layer, i, j, codes, level, call) -> None:
    n0 = int(f.dimensions["sample"].size)
    m = int(np.asarray(i).size)
    f.resize_dimension("sample", n0 + m)
    rows = plane.rows(layer, i, j)
    for c, name in enumerate(plane.names):
        f[f"sample_{name}"][n0 : n0 + m] = rows[:, c]
    f["sample_layer"][n0 : n0 + m] = np.asarray(layer, np.int32)
    f["sample_i"][n0 : n0 + m] = np.asarray(i, np.int32)
    f["sample_j"][n0 : n0 + m] = np.asarray(j, np.int32)
    f["sample_outcome"][n0 : n0 + m] = np.asarray(codes, np.int8)
    f["sample_level"][n0 : n0 + m] = np.full(m, level, np.int8)
    f["sample_call"][n0 : n0 + m] = np.full(m, call, np.int32)


def _open_resume_quadtree(path: Path, cfg, plane: _Plane, tol, tol_across, pad, stable):
    import h5netcdf

    try:
        f = h5netcdf.File(path, "r+")
    except OSError as exc:
        raise UserError(f"cannot open {str(path)!r} to resume: {exc}; rerun with --force") from None
    try:
        if f.attrs.get("file_format") != FILE_FORMAT_QUADTREE or "calls_done" not in f.attrs:
            raise UserError(
                f"cannot resume {str(path)!r}: not a complete suitcase_jax "
                "quadtree boundary file (killed while creating it, or made with "
                "--method bisect?); rerun with --force"
            )
        old = str(f.attrs.get("config_sha256", ""))
        if old != cfg.sha256:
            raise UserError(
                f"cannot resume {str(path)!r}: its config hash {old[:12]} differs "
                f"from this config's {cfg.sha256[:12]}; rerun with --force"
            )
        want = {
            "along": cfg.axis_names[plane.k],
            "across": cfg.axis_names[plane.kx],
            "tol": tol,
            "pad": pad,
            "tol_across": np.nan if tol_across is None else tol_across,
        }
        for key, val in want.items():
            got = f.attrs[key]
            same = (
                (str(got) == val)
                if isinstance(val, str)
                else (np.isnan(float(got)) and np.isnan(float(val)) or float(got) == float(val))
            )
            if not same:
                raise UserError(
                    f"cannot resume {str(path)!r}: it was made with {key} "
                    f"{got}, not {val}; rerun with that or with --force"
                )
        if np.atleast_1d(f.attrs["stable_codes"]).tolist() != list(stable):
            raise UserError(f"cannot resume {str(path)!r}: other stable codes; rerun with --force")
        codes = np.asarray(f["coarse_outcome"][...], dtype=np.int64)
        done = int(f.attrs["calls_done"])
        call = np.asarray(f["sample_call"][...])
        keep = call <= done
        n_keep = int(keep.sum())
        if not keep[:n_keep].all():
            raise UserError(
                f"cannot resume {str(path)!r}: its samples are out of order; rerun with --force"
            )
        if n_keep < call.size:  # a call cut off while being written
            f.resize_dimension("sample", n_keep)
        lay = np.asarray(f["sample_layer"][:n_keep], np.int64)
        ii = np.asarray(f["sample_i"][:n_keep], np.int64)
        jj = np.asarray(f["sample_j"][:n_keep], np.int64)
        oc = np.asarray(f["sample_outcome"][:n_keep], np.int64)
        keys = (lay * plane.nx + ii) * plane.ny + jj
        cache = dict(zip(keys.tolist(), oc.tolist()))
    except BaseException:
        f.close()
        raise
    return codes, f, cache


def _write_final_quadtree(
    f, plane: _Plane, res: qt.QuadtreeResult, n_coarse: int, n_refine: int, stable
) -> None:
    cfg = plane.cfg
    along = cfg.axis_names[plane.k]
    n = res.n
    f.dimensions["crossing"] = n
    f.dimensions["loop"] = res.columns_with_loops
    f.dimensions["level"] = len(res.stats)
    lv = plane.layer_values(res.c_layer)
    for name in cfg.axis_names:
        if name == along:
            continue
        data = res.c_x if name == cfg.axis_names[plane.kx] else lv[name]
        _var(
            f,
            f"column_{name}",
            ("crossing",),
            np.float64,
            f"{name} of the crossing's column",
            units_of(name),
            data=np.asarray(data, float),
        )
    _var(
        f,
        "column_index",
        ("crossing",),
        np.int32,
        f"fine-lattice index of the crossing's column along {cfg.axis_names[plane.kx]}",
        data=res.c_i.astype(np.int32),
    )
    _var(
        f,
        "column_layer",
        ("crossing",),
        np.int32,
        "layer of the crossing's column",
        data=res.c_layer.astype(np.int32),
    )
    _var(
        f,
        "branch",
        ("crossing",),
        np.int32,
        f"order of the crossing in its column, going up {along} (0 = first)",
        data=res.branch.astype(np.int32),
    )
    for name, data, long in (
        ("location", res.location, f"{along} at the crossing (midpoint of the final bracket)"),
        ("lower", res.lo, f"lower end of the final bracket in {along}"),
        ("upper", res.hi, f"upper end of the final bracket in {along}"),
    ):
        _var(f, name, ("crossing",), np.float64, long, units_of(along), data=data)
    _var(
        f,
        "outcome_below",
        ("crossing",),
        np.int8,
        f"outcome at the lower end ({along} = lower)",
        data=res.outcome_below.astype(np.int8),
        flags=True,
    )
    _var(
        f,
        "outcome_above",
        ("crossing",),
        np.int8,
        f"outcome at the upper end ({along} = upper)",
        data=res.outcome_above.astype(np.int8),
        flags=True,
    )
    kind = np.where(rf.is_stable(res.outcome_below, stable), 1, -1).astype(np.int8)
    _var(
        f,
        "kind",
        ("crossing",),
        np.int8,
        "+1: stable below the crossing, non-stable above; -1: reverse",
        data=kind,
    )
    lvl = plane.layer_values(res.loop_layer)
    for name in cfg.axis_names:
        if name == along:
            continue
        data = (
            qt.fine_coords(plane.x, plane.lx, res.loop_i)
            if name == cfg.axis_names[plane.kx]
            else lvl[name]
        )
        _var(
            f,
            f"loop_{name}",
            ("loop",),
            np.float64,
            f"{name} of a loop column (its stable "
            f"set along {along}, read from the axis' first value, is not one interval "
            "starting there)",
            units_of(name),
            data=np.asarray(data, float),
        )
    _var(
        f,
        "level_cells_refined",
        ("level",),
        np.int64,
        "cells split at this level",
        data=np.array([s.cells_refined for s in res.stats], np.int64),
    )
    _var(
        f,
        "level_sweeps",
        ("level",),
        np.int32,
        "sweeps (classifier calls at most) of the level",
        data=np.array([s.sweeps for s in res.stats], np.int32),
    )
    _var(
        f,
        "level_trajectories",
        ("level",),
        np.int64,
        "new samples the level computed",
        data=np.array([s.points for s in res.stats], np.int64),
    )
    if plane.n_layers * res.nx * res.ny <= FINE_MAP_LIMIT:
        fx, fy = f"fine_{cfg.axis_names[plane.kx]}", f"fine_{along}"
        f.dimensions["layer"] = plane.n_layers
        f.dimensions[fx] = res.nx
        f.dimensions[fy] = res.ny
        _var(
            f,
            fx,
            (fx,),
            np.float64,
            f"{cfg.axis_names[plane.kx]} on the fine lattice",
            units_of(cfg.axis_names[plane.kx]),
            data=qt.fine_coords(plane.x, plane.lx, np.arange(res.nx)),
        )
        _var(
            f,
            fy,
            (fy,),
            np.float64,
            f"{along} on the fine lattice",
            units_of(along),
            data=qt.fine_coords(plane.y, plane.ly, np.arange(res.ny)),
        )
        v = _var(
            f,
            "fine_stable",
            ("layer", fx, fy),
            np.int8,
            "class on the fine lattice: each sample's, else that of the unrefined cell "
            "holding the point (assumed uniform)",
            data=np.stack([res.painted(k, stable) for k in range(plane.n_layers)]),
        )
        v.attrs["flag_values"] = np.array([-1, 0, 1], np.int8)
        v.attrs["flag_meanings"] = "unknown not_stable stable"
    a = f.attrs
    a["fine_map"] = np.int8(plane.n_layers * res.nx * res.ny <= FINE_MAP_LIMIT)
    a["columns_with_loops"] = np.int64(res.columns_with_loops)
    a["n_columns"] = np.int64(res.n_columns)
    a["fine_step_along"] = np.float64(res.step_y)
    a["fine_step_across"] = np.float64(res.step_x)
    a["n_samples"] = np.int64(res.n_samples)
    a["n_calls"] = np.int64(res.calls)
    a["n_trajectories_coarse"] = np.int64(n_coarse + int(a.get("n_trajectories_coarse", 0)))
    a["n_trajectories_refine"] = np.int64(n_refine + int(a.get("n_trajectories_refine", 0)))
    a["date_completed"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    f.flush()


# --------------------------------------------------------------------------- reading, plotting
def open_boundary(path):
    """A boundary file as an `xarray.Dataset`."""
    import xarray as xr

    p = os.fspath(path)
    if not os.path.exists(p):
        raise UserError(f"boundary file {p!r} does not exist")
    return xr.open_dataset(p, engine="h5netcdf", mask_and_scale=False)


def plot_refined(
    data,
    ax=None,
    *,
    x: str | None = None,
    coarse: bool = True,
    samples: bool = True,
    xlim=None,
    ylim=None,
):
    """The refined crossings (one colour per branch) over the coarse map (2-D sweeps).

    Quadtree files also show every sample (a dot in its outcome's colour, ``samples=``) and
    mark the crossings of the loop columns (black).  ``xlim``/``ylim`` zoom in.
    """
    import matplotlib.pyplot as plt

    # lazy: suitcase_jax.plot imports matplotlib (+0.15 s on 1.35 s, python -X importtime)
    from ..plot import plot_basin
    from ..plot.basin import basin_legend_handles, draw_cells
    from ..plot.colors import BOUNDARY_CYCLE, OUTCOME_COLORS, codes_to_rgba
    from ..plot.data import axis_label, names_of

    ds = open_boundary(data) if isinstance(data, (str, os.PathLike)) else data
    along = str(ds.attrs["along"])
    quad = str(ds.attrs.get("method", "bisect")) == "quadtree"
    dims = list(ds["coarse_outcome"].dims)
    others = [d for d in dims if d != along]
    if len(others) != 1 and x is None:
        raise UserError(
            f"the sweep has {len(dims)} axes; plot_refined draws 2-D maps (give x= "
            "and select the other axes yourself)"
        )
    x = x or (str(ds.attrs["across"]) if quad else others[0])
    if ax is None:
        _, ax = plt.subplots(figsize=(7.0, 4.8), layout="constrained")
    fine = quad and "fine_stable" in ds and ds.sizes.get("layer", 0) == 1
    class_handles = []
    if coarse and fine:  # the fine class map as the background
        from matplotlib.colors import to_rgba
        from matplotlib.patches import Patch

        fs = ds["fine_stable"].values[0]
        fxv, fyv = ds[f"fine_{x}"].values, ds[f"fine_{along}"].values
        ox, oy = np.argsort(fxv), np.argsort(fyv)
        rgba = np.empty(fs.shape + (4,))
        rgba[...] = to_rgba("#ffffff")
        rgba[fs == 1] = to_rgba(OUTCOME_COLORS["stable"])
        rgba[fs == 0] = to_rgba("#f3d9c9")
        draw_cells(ax, fxv[ox], fyv[oy], rgba[ox][:, oy].transpose(1, 0, 2))
        ax.set_xlabel(axis_label(ds, x))
        ax.set_ylabel(axis_label(ds, along))
        class_handles = [
            Patch(color=OUTCOME_COLORS["stable"], label="stable"),
            Patch(color="#f3d9c9", label="not stable"),
        ]
    elif coarse:
        plot_basin(
            ds,
            x=x,
            y=along,
            var="coarse_outcome",
            ax=ax,
            boundary=False,
            statics=False,
            title="",
            legend=False,
        )
        class_handles = basin_legend_handles(
            ds["coarse_outcome"].values, names_of(ds["coarse_outcome"])
        )
    if quad and samples and ds.sizes.get("sample", 0):
        sc = ds["sample_outcome"].values
        ax.scatter(
            ds[f"sample_{x}"].values,
            ds[f"sample_{along}"].values,
            s=0.5,
            lw=0,
            c=codes_to_rgba(sc) * [0.8, 0.8, 0.8, 1.0],
            marker="s",
            rasterized=True,
            zorder=2,
        )
    cx = ds[f"column_{x}"].values
    loc = ds["location"].values
    br = ds["branch"].values
    colors = [BOUNDARY_CYCLE[int(b) % len(BOUNDARY_CYCLE)] for b in br]
    # a branch index is an order within a column: crossings are joined across neighbouring
    # columns only where both have the same number of crossings (else the k-th crossing of
    # one column need not continue the k-th of the other, e.g. at the end of a loop)
    col_id = ds["column_index"].values if quad else None
    order = np.lexsort((loc, cx))
    sx, sl = cx[order], loc[order]
    xs, first, count = np.unique(sx, return_index=True, return_counts=True)
    join = count[:-1] == count[1:]
    if col_id is not None and xs.size > 1:  # quadtree: only neighbouring fine columns
        cid = col_id[order][first]
        join &= np.diff(cid) == 1
    pairs = np.nonzero(join)[0]
    if pairs.size:
        from matplotlib.collections import LineCollection

        n_k = count[pairs]
        a = np.repeat(first[pairs], n_k) + (
            np.arange(n_k.sum()) - np.repeat(np.cumsum(n_k) - n_k, n_k)
        )
        b = a - first[pairs].repeat(n_k) + first[pairs + 1].repeat(n_k)
        k = a - np.repeat(first[pairs], n_k)
        segs = np.stack([np.stack([sx[a], sl[a]], 1), np.stack([sx[b], sl[b]], 1)], 1)
        for kk in np.unique(k):
            ax.add_collection(
                LineCollection(
                    segs[k == kk], lw=0.9, zorder=3, colors=BOUNDARY_CYCLE[kk % len(BOUNDARY_CYCLE)]
                )
            )
    ms = 2.5 if xs.size <= 300 else 1.2
    ub = np.unique(br)
    for b in ub:
        m = br == b
        ax.plot(
            cx[m],
            loc[m],
            "o",
            ms=ms,
            ls="none",
            color=colors[int(np.argmax(m))],
            label=f"branch {int(b)}" if b < 4 or ub.size <= 5 else None,
            zorder=4,
        )
    if ub.size > 5:  # a legend of four branches and the rest
        ax.plot([], [], "o", ms=ms, ls="none", color="0.5", label=f"branches 4-{int(ub.max())}")
    n_loops = int(ds.attrs.get("columns_with_loops", 0))
    if quad and n_loops:  # a rug of ticks along the bottom
        from matplotlib.transforms import blended_transform_factory

        lx = ds[f"loop_{x}"].values
        ax.plot(
            lx,
            np.full(lx.size, 0.015),
            "|",
            ms=7,
            mew=0.6,
            color="black",
            zorder=5,
            transform=blended_transform_factory(ax.transData, ax.transAxes),
            label=f"loop columns ({n_loops})",
        )
    if br.size or class_handles:
        handles, _ = ax.get_legend_handles_labels()
        ax.legend(handles=list(class_handles) + handles, fontsize="small", loc="lower right")
    if xlim is not None:
        ax.set_xlim(*xlim)
    if ylim is not None:
        ax.set_ylim(*ylim)
    what = (
        f"quadtree, fine steps {float(ds.attrs['fine_step_across']):.2g} x "
        f"{float(ds.attrs['fine_step_along']):.2g}, {int(ds.sizes.get('sample', 0))} "
        f"trajectories, {n_loops} loop columns"
        if quad
        else f"bisection, tol {float(ds.attrs['tol']):g}"
    )
    ax.set_title(
        f"refined boundary along {along}: {what}"
        + ("" if fine or not quad else " (background: the coarse map)"),
        fontsize="small",
    )
    return ax
