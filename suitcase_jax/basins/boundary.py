"""``suitcase-jax boundary``: the refined stability boundary of a sweep, in a netCDF-4 file.

From a coarse map (the sweep config's grid, computed here, or a complete results file of the
same config) every stable/non-stable change along the refined axis (beta0 by default) is
bisected to ``tol`` (`refine.refine_map`: all brackets of all columns in one engine batch per
round) and written as *crossings*:

* dimension ``crossing``; per crossing the column's coordinates ``column_<axis>`` (each other
  axis), ``branch`` (its order in its column, 0 = first going up the axis), ``location`` (the
  midpoint of the final bracket), ``lower``/``upper`` (the final bracket, upper - lower <= tol),
  ``outcome_below``/``outcome_above`` (the outcome codes at lower/upper), ``kind`` (+1 stable
  below, -1 stable above);
* ``coarse_outcome`` on the sweep's axes (the coarse map), with the axis coordinates;
* ``round_point``/``round_outcome`` (round, crossing): every bisection round's midpoints and
  their outcomes (NaN / -127 where a bracket was not bisected in that round), and the file
  attribute ``rounds_done``: the rounds completed;
* attributes: the resolved config (JSON) and its SHA-256, ``along``, ``tol``, versions of the
  package and of JAX, the trajectories computed, the creation time.

The file is written as ``OUT.partial`` and renamed when complete.  Each round is written and
flushed before ``rounds_done`` counts it, so ``--resume`` replays the recorded rounds and goes
on from the last completed one (a round cut off by a kill is recomputed).  The coarse map is
computed before the partial file is created (a kill during it leaves nothing; run the coarse
grid with ``suitcase-jax run``, which resumes by tiles, and pass it as ``--coarse``).
"""
from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import json
import os
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..errors import UserError
from ..io import hdf5
from ..outcomes import OUTCOMES, STABLE
from ..schema import long_name_of, units_of
from ..sweep.config import SweepConfig
from . import refine as rf

FILE_FORMAT = "suitcase_jax.boundary/1"


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def default_out(cfg: SweepConfig) -> Path:
    return cfg.out.with_name(cfg.out.stem + "_boundary.nc")


def make_classifier(cfg: SweepConfig, devices=None):
    """The engine as a classifier of full grid-coordinate rows (the config's axis order)."""
    from .engine import EngineClassifier

    return EngineClassifier(cfg, cfg.axis_names, devices=devices)


@dataclasses.dataclass
class BoundaryResult:
    path: Path
    status: str                  # "complete" or "interrupted"
    boundary: rf.RefinedBoundary | None
    n_coarse: int                # trajectories of the coarse map computed by this call
    n_refine: int                # trajectories of the refinement computed by this call
    rounds_done: int
    n_rounds: int
    wall_s: float


def check_along(cfg: SweepConfig, along: str) -> int:
    if along not in cfg.axis_names:
        raise UserError(f"--along {along!r} is not an axis of the sweep {cfg.name!r}; its axes: "
                        f"{', '.join(cfg.axis_names)}")
    k = cfg.axis_names.index(along)
    ax = cfg.axes[k]
    if ax.values.dtype == bool:
        raise UserError(f"--along {along!r}: a true/false axis cannot be refined")
    if ax.size < 2:
        raise UserError(f"--along {along!r} has {ax.size} value; a coarse map needs at least 2 "
                        "along the refined axis")
    return k


def read_coarse(path: str | os.PathLike, cfg: SweepConfig) -> np.ndarray:
    """The outcome map of a complete results file of the same config (hash checked)."""
    p = Path(path)
    with hdf5.open_results(p, "coarse map") as f:
        old = str(f.attrs.get("config_sha256", ""))
        if old != cfg.sha256:
            raise UserError(f"coarse map {str(p)!r} is from a different config (hash "
                            f"{old[:12]} vs {cfg.sha256[:12]}): give the config it was run "
                            "with")
        if not hdf5.done_mask(f).all():
            raise UserError(f"coarse map {str(p)!r} is not complete: finish it with "
                            "`suitcase-jax run --resume` first")
        return np.asarray(f["outcome"][...], dtype=np.int64)


def coarse_rows(cfg: SweepConfig) -> np.ndarray:
    """Every grid point's coordinates (n_points, n_axes), C order."""
    mesh = np.meshgrid(*[a.values.astype(np.float64) for a in cfg.axes], indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def run_boundary(cfg: SweepConfig, *, along: str = "beta0", tol: float = 1e-3,
                 out: str | os.PathLike | None = None, coarse: str | os.PathLike | None = None,
                 resume: bool = False, force: bool = False, devices=None,
                 classifier: Callable | None = None, stable: Sequence[int] = (STABLE,),
                 log: Callable[[str], None] = _stderr) -> BoundaryResult:
    """Refine the boundary of `cfg` along `along` to `tol` into `out` (see the module doc)."""
    from ..io.paths import check_output_path

    t0 = time.perf_counter()
    tol = rf.check_tol(tol)
    k = check_along(cfg, along)
    if resume and force:
        raise UserError("--resume and --force exclude each other")
    out = check_output_path(default_out(cfg) if out is None else out, "output",
                            make_parents=True)
    if out.name.endswith(".partial"):
        raise UserError(f"output path {str(out)!r} must not end in .partial")
    from ..io.lock import output_lock
    from ..sweep.runner import make_folders, remove_empty_folders

    made = make_folders(out.parent)
    try:
        with output_lock(out):      # one writer per output, before the output is looked at
            return _boundary_locked(cfg, k, along, tol, out, coarse, resume, force, devices,
                                    classifier, stable, log, t0)
    finally:
        remove_empty_folders(made)


def _boundary_locked(cfg, k, along, tol, out, coarse, resume, force, devices, classifier,
                     stable, log, t0) -> BoundaryResult:
    """`run_boundary` under the output's lock."""
    from ..io.paths import os_cause

    part = hdf5.partial_path(out)
    if out.exists() and not force:
        raise UserError(f"output {str(out)!r} exists; use --force to overwrite it")
    if part.exists() and not (resume or force):
        raise UserError(f"a partial run {str(part)!r} exists; use --resume to continue it or "
                        "--force to start over")
    if classifier is None:
        from ..batch import resolve_devices

        resolve_devices(devices)
    axes = [a.values.astype(np.float64) for a in cfg.axes]
    n_coarse = 0
    if resume and part.exists():
        codes, recorded = _open_resume(part, cfg, along, tol)
        if coarse is not None:
            log(f"resuming {part}: its recorded coarse map is used, --coarse ignored")
    else:
        if resume:
            log(f"no partial run {part} to resume; starting a new one")
        if coarse is not None:
            codes = read_coarse(coarse, cfg)
        else:
            from ..sweep.runner import precheck

            precheck(cfg)                       # refused starts: before any work or file
            clf = classifier or make_classifier(cfg, devices)
            log(f"coarse map: {cfg.n_points} trajectories ({' x '.join(map(str, cfg.shape))})")
            codes = np.asarray(clf(coarse_rows(cfg))).reshape(cfg.shape)
            classifier = clf
            n_coarse = cfg.n_points
        recorded = None
    cb = rf.column_brackets(axes, codes, k, stable)
    br = rf.make_brackets(cb.lo, cb.hi, cb.lab_lo, cb.lab_hi, stable) if cb.n else None
    n_rounds = rf.rounds_needed(br.width, tol) if br is not None else 0
    if recorded is None:
        from ..sweep.runner import creating_path

        new = creating_path(part)           # made there, renamed when complete (as for run)
        for old in (part, new):             # part: only with --force (checked above)
            if os.path.lexists(old):
                old.unlink()
        try:
            f = _create(new, cfg, along, tol, codes, cb, n_rounds, coarse, stable)
            hdf5.sync_file(new)
            os.rename(new, part)
        except (OSError, RuntimeError) as exc:
            if not hdf5.is_write_failure(exc):
                raise
            with contextlib.suppress(Exception):
                f.close()
            if os.path.lexists(new):
                new.unlink()
            raise UserError(f"cannot create {str(part)!r}: {os_cause(exc)}; nothing was "
                            "written") from None
        rounds_done = 0
    else:
        f = recorded
        rounds_done = int(f.attrs["rounds_done"])
        if int(f.dimensions["round"].size) != n_rounds or int(
                f.dimensions["crossing"].size) != cb.n:
            f.close()
            raise UserError(f"cannot resume {str(part)!r}: its brackets do not match this "
                            "config's coarse map; rerun with --force")
        for r in range(rounds_done):        # replay the recorded rounds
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
                f.flush()                                   # the round first ...
                f.attrs["rounds_done"] = np.int64(br.rounds)  # ... then its count
                f.flush()
                rounds_done = br.rounds
                log(f"round {br.rounds}/{n_rounds}: {active.size} brackets bisected, "
                    f"widest now {br.width.max():.3g}")
        rounds_done = br.rounds if br is not None else 0
        n_refine = (br.evaluations if br is not None else 0) - n_before
        rb = rf.finish(cb, br, k) if br is not None else _empty(cb, k)
        _write_final(f, rb, n_coarse, n_refine)
        f.close()
    except KeyboardInterrupt:
        interrupted = True
        n_refine = (br.evaluations if br is not None else 0) - n_before
        rb = None
    except OSError as exc:      # disk full, file size limit, folder gone
        with contextlib.suppress(Exception):
            f.close()
        cause = os_cause(exc)
        if not part.parent.exists():
            raise UserError(f"cannot write {str(part)!r}: its folder was removed during the "
                            f"run ({cause}); the results are lost") from None
        if rounds_done == 0:
            with contextlib.suppress(OSError):
                part.unlink()
            raise UserError(f"cannot write {str(part)!r}: {cause}; no round was finished, "
                            "nothing was kept") from None
        raise UserError(f"cannot write {str(part)!r}: {cause}; the {rounds_done} rounds "
                        "finished before are kept in it: fix the cause and continue with "
                        "--resume") from None
    finally:
        with contextlib.suppress(Exception):
            f.close()
    wall = time.perf_counter() - t0
    if interrupted:
        log(f"interrupted: {rounds_done} of {n_rounds} rounds done, kept in {part}; "
            "continue with --resume")
        return BoundaryResult(part, "interrupted", None, n_coarse, n_refine, rounds_done,
                              n_rounds, wall)
    hdf5.rename_into_place(part, out, ident)
    return BoundaryResult(out, "complete", rb, n_coarse, n_refine, rounds_done, n_rounds, wall)


def _empty(cb: rf.ColumnBrackets, k: int) -> rf.RefinedBoundary:
    e = np.empty(0)
    ei = np.empty(0, dtype=np.int64)
    return rf.RefinedBoundary(k, np.empty((0, cb.lo.shape[1])), e, e, e, ei, ei, ei, ei, 0, 0)


def _flag_attrs(var) -> None:
    var.attrs["flag_values"] = np.arange(len(OUTCOMES), dtype=np.int8)
    var.attrs["flag_meanings"] = " ".join(OUTCOMES)


def _create(path: Path, cfg: SweepConfig, along: str, tol: float, codes: np.ndarray,
            cb: rf.ColumnBrackets, n_rounds: int, coarse, stable):
    import h5netcdf

    def ck(shape) -> dict:
        """HDF5's per-chunk Fletcher-32 checksums (not on an empty variable: no chunks)."""
        return {"fletcher32": True} if all(int(n) > 0 for n in shape) else {}

    path.parent.mkdir(parents=True, exist_ok=True)
    f = h5netcdf.File(path, "w")
    try:
        f.dimensions = {**{a.name: a.size for a in cfg.axes}, "crossing": cb.n,
                        "round": n_rounds}
        for a in cfg.axes:
            vals = a.values.astype(np.int8) if a.values.dtype == bool else a.values
            v = f.create_variable(a.name, (a.name,), data=vals, **ck((a.size,)))
            v.attrs["units"] = units_of(a.name)
            v.attrs["long_name"] = long_name_of(a.name)
        v = f.create_variable("coarse_outcome", cfg.axis_names, dtype=np.int8, **ck(cfg.shape),
                              data=codes.astype(np.int8))
        v.attrs["long_name"] = "outcome of the coarse map"
        _flag_attrs(v)
        k = cfg.axis_names.index(along)
        for j, a in enumerate(cfg.axes):
            if j == k:
                continue
            v = f.create_variable(f"column_{a.name}", ("crossing",), data=cb.lo[:, j],
                                  **ck((cb.n,)))
            v.attrs["units"] = units_of(a.name)
            v.attrs["long_name"] = f"{a.name} of the crossing's column"
        v = f.create_variable("branch", ("crossing",), data=cb.branch.astype(np.int32),
                              **ck((cb.n,)))
        v.attrs["long_name"] = (f"order of the crossing in its column, going up {along} "
                                "(0 = first)")
        v = f.create_variable("coarse_cell", ("crossing",), data=cb.cell.astype(np.int32),
                              **ck((cb.n,)))
        v.attrs["long_name"] = f"index along {along} of one of the two coarse cells bracketed"
        for name, long in (("location", f"{along} at the crossing (midpoint of the final "
                                        "bracket)"),
                           ("lower", f"lower end of the final bracket in {along}"),
                           ("upper", f"upper end of the final bracket in {along}")):
            v = f.create_variable(name, ("crossing",), dtype=np.float64, fillvalue=np.nan,
                                  **ck((cb.n,)))
            v.attrs["units"] = units_of(along)
            v.attrs["long_name"] = long
        for name, long in (("outcome_below", f"outcome at the lower end ({along} = lower)"),
                           ("outcome_above", f"outcome at the upper end ({along} = upper)")):
            v = f.create_variable(name, ("crossing",), dtype=np.int8, **ck((cb.n,)))
            v[...] = np.full(cb.n, hdf5.INT8_FILL, dtype=np.int8)
            v.attrs["long_name"] = long
            _flag_attrs(v)
        v = f.create_variable("kind", ("crossing",), dtype=np.int8, **ck((cb.n,)))
        v.attrs["long_name"] = "+1: stable below the crossing, non-stable above; -1: reverse"
        v = f.create_variable("round_point", ("round", "crossing"), dtype=np.float64,
                              **ck((n_rounds, cb.n)),
                              fillvalue=np.nan)
        v.attrs["units"] = units_of(along)
        v.attrs["long_name"] = f"{along} bisected in that round (NaN: bracket not bisected)"
        v = f.create_variable("round_outcome", ("round", "crossing"), dtype=np.int8,
                              **ck((n_rounds, cb.n)))
        v[...] = np.full((n_rounds, cb.n), hdf5.INT8_FILL, dtype=np.int8)
        v.attrs["long_name"] = "outcome at round_point"
        _flag_attrs(v)
        a = f.attrs
        hdf5.identity_attrs(a, cfg, f"suitcase_jax refined boundary of {cfg.name} along {along}",
                            FILE_FORMAT)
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

    from ..errors import InputError
    from ..io.paths import check_input_file

    check_input_file(path, "partial run")
    try:
        f = h5netcdf.File(path, "r+")
    except OSError as exc:
        raise UserError(f"cannot open {str(path)!r} to resume: {' '.join(str(exc).split())}; "
                        "rerun with --force") from None
    except hdf5.READ_ERRORS as exc:
        raise hdf5.damaged(path, exc, "rerun with --force") from None
    try:
        if f.attrs.get("file_format") != FILE_FORMAT or "rounds_done" not in f.attrs:
            raise UserError(f"cannot resume {str(path)!r}: not a complete suitcase_jax "
                            "boundary file (killed while creating it?); rerun with --force")
        old = str(f.attrs.get("config_sha256", ""))
        if old != cfg.sha256:
            raise UserError(f"cannot resume {str(path)!r}: its config hash {old[:12]} differs "
                            f"from this config's {cfg.sha256[:12]}; rerun with --force")
        if "build_identity" not in f.attrs:
            raise UserError(f"cannot resume {str(path)!r}: it was written by an older "
                            "suitcase_jax (no build record); rerun with --force")
        diff = hdf5.identity_difference(json.loads(f.attrs["build_identity"]),
                                        hdf5.build_identity())
        if diff:
            raise UserError(f"cannot resume {str(path)!r}: it was written by another build "
                            f"({diff}); resume with the build that wrote it, or rerun with "
                            "--force")
        if str(f.attrs["along"]) != along or float(f.attrs["tol"]) != tol:
            raise UserError(f"cannot resume {str(path)!r}: it refines {f.attrs['along']} to "
                            f"tol {float(f.attrs['tol']):g}, not {along} to {tol:g}; rerun "
                            "with those or with --force")
        codes = np.asarray(f["coarse_outcome"][...], dtype=np.int64)
        np.asarray(f["round_point"][...])       # every chunk's checksum read once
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


def _write_final(f, rb: rf.RefinedBoundary, n_coarse: int, n_refine: int) -> None:
    f["location"][...] = rb.location
    f["lower"][...] = rb.lo
    f["upper"][...] = rb.hi
    f["outcome_below"][...] = rb.outcome_below.astype(np.int8)
    f["outcome_above"][...] = rb.outcome_above.astype(np.int8)
    f["kind"][...] = np.where(rf.is_stable(rb.outcome_below, f.attrs["stable_codes"]), 1,
                              -1).astype(np.int8)
    a = f.attrs
    a["n_trajectories_coarse"] = np.int64(n_coarse + int(a.get("n_trajectories_coarse", 0)))
    a["n_trajectories_refine"] = np.int64(n_refine + int(a.get("n_trajectories_refine", 0)))
    a["date_completed"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    f.flush()


# --------------------------------------------------------------------------- reading, plotting
def open_boundary(path):
    """A boundary file as an `xarray.Dataset`."""
    import xarray as xr

    p = os.fspath(path)
    if not os.path.exists(p):
        raise UserError(f"boundary file {p!r} does not exist")
    return xr.open_dataset(p, engine="h5netcdf", mask_and_scale=False)


def plot_refined(data, ax=None, *, x: str | None = None, coarse: bool = True):
    """The refined crossings (one colour per branch) over the coarse map (2-D sweeps)."""
    import matplotlib.pyplot as plt

    from ..plot import plot_basin
    from ..plot.colors import BOUNDARY_CYCLE

    ds = open_boundary(data) if isinstance(data, (str, os.PathLike)) else data
    along = str(ds.attrs["along"])
    dims = list(ds["coarse_outcome"].dims)
    others = [d for d in dims if d != along]
    if len(others) != 1 and x is None:
        raise UserError(f"the sweep has {len(dims)} axes; plot_refined draws 2-D maps (give x= "
                        "and select the other axes yourself)")
    x = x or others[0]
    if ax is None:
        _, ax = plt.subplots(figsize=(7.0, 4.8), layout="constrained")
    if coarse:
        plot_basin(ds, x=x, y=along, var="coarse_outcome", ax=ax, boundary=False,
                   statics=False, title="")
    cx = ds[f"column_{x}"].values
    loc = ds["location"].values
    br = ds["branch"].values
    colors = [BOUNDARY_CYCLE[int(b) % len(BOUNDARY_CYCLE)] for b in br]
    # a branch index is an order within a column: crossings are joined across neighbouring
    # columns only where both have the same number of crossings (else the k-th crossing of
    # one column need not continue the k-th of the other, e.g. at the end of a loop)
    xs = np.unique(cx)
    count = {xv: int((cx == xv).sum()) for xv in xs}
    for a, b in zip(xs[:-1], xs[1:]):
        if count[a] == count[b]:
            ya, yb = np.sort(loc[cx == a]), np.sort(loc[cx == b])
            for k in range(count[a]):
                ax.plot([a, b], [ya[k], yb[k]], "-", lw=0.9,
                        color=BOUNDARY_CYCLE[k % len(BOUNDARY_CYCLE)])
    for b in np.unique(br):
        m = br == b
        ax.plot(cx[m], loc[m], "o", ms=2.5, ls="none", color=colors[int(np.argmax(m))],
                label=f"branch {int(b)}")
    if br.size:
        outcomes = ax.get_legend()                  # plot_basin's legend of the outcomes
        ax.legend(fontsize="small", loc="lower right")
        if outcomes is not None:
            ax.add_artist(outcomes)
    ax.set_title(f"refined boundary along {along}, tol {float(ds.attrs['tol']):g}",
                 fontsize="small", loc="right")
    return ax
