"""Run a sweep: the flattened grid in tiles, streamed through the engine, written as they complete.

Memory is bounded by the tile size: a tile's inputs are built from its index range
(`grid.tile_inputs`) when the engine needs them, and its results are written to the (partial)
file, flushed, and dropped as it completes; at most a few tiles are in flight at a time (those
whose trajectories occupy the engine's lanes).  See docs/sweeps.md for the resume and
interruption semantics.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import numpy as np

from .. import batch
from ..errors import UserError
from ..io import hdf5
from ..io.lock import output_lock
from ..io.paths import check_output_path, errno_of, os_cause
from ..model.derived import derive
from ..model.params import FIELDS, Params
from ..runtime import require_x64
from . import distributed as dist
from .config import SweepConfig
from .grid import tile_inputs, tile_range

EXIT_INTERRUPTED = 130


@dataclasses.dataclass
class SweepResult:
    path: Path  # the complete file, or the .partial one when interrupted
    status: str  # "complete", "interrupted" or "already complete"
    counts: dict[str, int]
    tiles_done: int
    n_tiles: int
    n_computed: int  # trajectories computed by this call
    wall_s: float

    @property
    def complete(self) -> bool:
        return self.status in ("complete", "already complete")

    @property
    def throughput(self) -> float:
        return self.n_computed / self.wall_s if self.wall_s > 0 else float("nan")


# --------------------------------------------------------------------------- derived values
def derived_tables(cfg: SweepConfig) -> dict[str, tuple[tuple[str, ...], np.ndarray]]:
    """Derived c / J_* that vary along axes, on the sub-grid of the axes they depend on."""
    on = cfg.derived_on_axes()
    out: dict[str, tuple[tuple[str, ...], np.ndarray]] = {}
    for name, dims in on.items():
        axes = [a for a in cfg.axes if a.name in dims]
        shape = tuple(a.size for a in axes)
        mesh = np.meshgrid(*[a.values for a in axes], indexing="ij")
        k = int(np.prod(shape, dtype=np.int64))
        fields: dict[str, Any] = {n: np.full(k, cfg.fixed[n]) for n in cfg.fixed}
        for a in cfg.axes:  # axes not in dims: their values do not matter; take the first
            if a.name in FIELDS:
                fields[a.name] = np.full(k, a.values[0])
        for a, m in zip(axes, mesh):
            fields[a.name] = m.ravel()
        out[name] = (tuple(dims), _derive_values(fields, name, k).reshape(shape))
    return out


def _derive_values(fields: dict[str, Any], name: str, k: int) -> np.ndarray:
    d = jax.jit(jax.vmap(derive))(Params(**fields))
    if name == "c":
        return np.asarray(d.c, dtype=np.float64)
    i = ("J_axle", "J_length", "J_normal").index(name)
    return np.asarray(d.J[:, i], dtype=np.float64).reshape(k)


# --------------------------------------------------------------------------- Ctrl-C
class _StopFlag:
    """First Ctrl-C: start no new tile, finish those in flight, then stop.  Second Ctrl-C:
    abort at once."""

    def __init__(self, log: Callable[[str], None]):
        self.stop = False
        self._log = log
        self._old = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.stop:
            raise KeyboardInterrupt
        self.stop = True
        self._log("\ninterrupt: stopping after the tiles in flight (Ctrl-C again to abort them)")

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
        return False


# --------------------------------------------------------------------------- the sweep
def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def run_sweep(
    cfg: SweepConfig,
    *,
    resume: bool = False,
    force: bool = False,
    progress: bool = True,
    log: Callable[[str], None] = _stderr,
    devices=None,
    workers: int | None = None,
    scheduler=None,
    stats: dict | None = None,
    dashboard: str | bool | None = None,
) -> SweepResult:
    """Run (or resume) ``cfg`` into ``cfg.out``; see docs/sweeps.md.

    The pending tiles are streamed through the engine (`batch.run_tiles`: the batches stay
    full across tiles) on `devices` ("all" local devices by default, or how many); each tile
    is written, then marked done, as it completes.  The results do not depend on `devices`.

    With `workers` (a new Dask LocalCluster of that many worker processes) or `scheduler` (a
    running cluster: its address, a cluster object or a `distributed.Client`) the tiles are
    Dask tasks instead (`sweep.distributed`; `devices` then counts each worker's devices);
    this process still writes the file, through the same loop.  See docs/scaling.md.
    The local cluster opens no HTTP server unless `dashboard` (an address, or True for
    127.0.0.1:8787) is given.
    `stats`, a dict, receives the engine's counters (in process) or the tasks' timings.

    One writer per output: the output's lock (`io.lock.output_lock`) is taken before the
    output or its partial file is looked at and held to the end; a second run on the same
    output is refused at once.
    """
    require_x64("run_sweep")  # before any file is touched
    cluster = workers is not None or scheduler is not None
    if cluster:
        workers = dist.check_options(workers, scheduler)
        dist.check_devices(devices)  # the number is checked by each worker
        dist.import_distributed()  # a missing extra is refused before any work
        if dashboard and workers is None:
            raise UserError("--dashboard needs --workers (a --scheduler's cluster has its own)")
    else:
        if dashboard:
            raise UserError("--dashboard needs --workers (it is the local cluster's)")
        batch.resolve_devices(devices)  # a bad value is refused before any work

    out = check_output_path(cfg.out, "output", make_parents=True)
    part = check_output_path(hdf5.partial_path(out), "partial output", make_parents=True)
    made = make_folders(out.parent)
    try:
        # one writer per output: taken before the output or its partial is looked at, held
        # until the file is renamed (or kept) and closed
        with output_lock(out):
            return _sweep_locked(
                cfg,
                out,
                part,
                resume=resume,
                force=force,
                progress=progress,
                log=log,
                devices=devices,
                cluster=cluster,
                workers=workers,
                scheduler=scheduler,
                stats=stats,
                dashboard=dashboard,
            )
    finally:
        remove_empty_folders(made)


def make_folders(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; returns those made (innermost first), so
    that a run refused later can remove them again (`remove_empty_folders`)."""
    missing = []
    p = Path(folder)
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot make the output folder {str(folder)!r}: {os_cause(exc)}") from None
    return missing


def remove_empty_folders(folders: list[Path]) -> None:
    for d in folders:  # innermost first; a folder with anything in it stays
        try:
            d.rmdir()
        except OSError:
            return


class _WriteError(Exception):
    """An OSError while writing the results file (disk full, file too large, folder gone)."""

    def __init__(self, path: Path, exc: OSError, doing: str = "write"):
        super().__init__(str(exc))
        self.path, self.exc, self.doing = path, exc, doing


def _sweep_locked(
    cfg: SweepConfig,
    out: Path,
    part: Path,
    *,
    resume: bool,
    force: bool,
    progress: bool,
    log: Callable[[str], None],
    devices,
    cluster: bool,
    workers,
    scheduler,
    stats,
    dashboard=None,
) -> SweepResult:
    """`run_sweep` under the output's lock."""
    t0 = time.perf_counter()
    if resume and not os.path.lexists(part) and out.exists():
        with hdf5.open_results(out, "output") as f:
            try:
                old = str(f.attrs.get("config_sha256", ""))
                counts = hdf5.outcome_counts(f)
            except hdf5.READ_ERRORS as exc:
                raise hdf5.damaged(out, exc) from None
        if old != cfg.sha256:
            raise UserError(
                f"cannot resume: {str(out)!r} is complete but from a different "
                f"config (hash {old[:12]} vs {cfg.sha256[:12]}); use --force to "
                "overwrite it"
            )
        log(f"{out} is already complete; nothing to resume")
        return SweepResult(
            path=out,
            status="already complete",
            counts=counts,
            tiles_done=cfg.n_tiles,
            n_tiles=cfg.n_tiles,
            n_computed=0,
            wall_s=0.0,
        )

    f = derived = None
    if resume and os.path.lexists(part):
        f = hdf5.open_for_resume(part, cfg)
    else:
        if resume:
            log(f"no partial run {part} to resume; starting a new one")
        if out.exists() and not force:
            raise UserError(f"output {str(out)!r} exists; use --force to overwrite it")
        if os.path.lexists(part) and not force:
            raise UserError(
                f"a partial run {str(part)!r} exists; use --resume to continue it or "
                "--force to start over"
            )
        derived = derived_tables(cfg)

    try:
        with contextlib.ExitStack() as stack:
            client = None
            if cluster:  # connected before a new file is made: a bad address leaves none
                client, devices = stack.enter_context(
                    dist.connect(
                        workers=workers,
                        scheduler=scheduler,
                        devices=devices,
                        log=log,
                        dashboard=dashboard,
                    )
                )
            if f is None:
                f = _create(part, cfg, derived, force)  # its room reserved in there
            else:
                _reserve(f, part, cfg)
            # the file is closed (and, if complete, renamed) before the cluster is
            return _run_tiles(
                cfg,
                f,
                part,
                out,
                t0,
                progress=progress,
                log=log,
                devices=devices,
                client=client,
                stats=stats,
            )
    finally:
        if f is not None:
            _close_quietly(f)


def creating_path(part: Path) -> Path:
    """Where a new partial file is made: renamed to `part` once it is complete and flushed,
    so that a kill while it is made never leaves a partial file that cannot be resumed."""
    return part.with_name(part.name + ".creating")


def _create(part: Path, cfg: SweepConfig, derived, force: bool):
    """A new partial file (an old one removed first: only with --force, under the lock): made
    as `creating_path` and renamed into place when complete; a failed create leaves nothing
    behind."""
    new = creating_path(part)
    for old in (part, new):
        if os.path.lexists(old):
            assert force or old == new, "a partial file is removed only with --force"
            try:  # a killed create's leftover (`new`) goes whatever the flags
                old.unlink()
            except OSError as exc:
                raise UserError(f"cannot remove the old {str(old)!r}: {os_cause(exc)}") from None
    try:
        f = hdf5.create(new, cfg, derived)
    except (OSError, RuntimeError) as exc:
        if not hdf5.is_write_failure(exc):
            raise
        err = _plain_error(exc)
        gc_and_remove(new)
        need = hdf5.estimate_size(cfg, derived) / 1e6
        raise UserError(
            f"cannot write {str(part)!r}: {os_cause(err)} (the results need "
            f"about {need:.3g} MB); nothing was kept"
        ) from None
    try:
        hdf5.sync_file(new)
        os.rename(new, part)  # the open file keeps its inode: `file_identity` holds
    except OSError as exc:
        _close_quietly(f)
        with contextlib.suppress(OSError):
            new.unlink()
        raise UserError(f"cannot create {str(part)!r}: {os_cause(exc)}; nothing was kept") from None
    return f


def gc_and_remove(part: Path) -> None:
    """Remove a partial file that holds nothing (after its HDF5 objects are released)."""
    import gc

    hook = sys.unraisablehook
    sys.unraisablehook = lambda *a: None
    try:
        gc.collect()
    finally:
        sys.unraisablehook = hook
    with contextlib.suppress(OSError):
        part.unlink()


def _reserve(f, part: Path, cfg: SweepConfig) -> None:
    """The disk space a resumed file still needs, reserved before anything is computed
    (`hdf5.reserve_space`): a full disk or a file-size limit is one line here, and the
    partial file is kept."""
    try:
        hdf5.reserve_space(f)
    except OSError as exc:
        need = hdf5.expected_size(f) / 1e6
        done = int(hdf5.done_mask(f).sum())
        raise UserError(
            f"cannot write {str(part)!r}: {os_cause(exc)} (the results need "
            f"about {need:.3g} MB); its {done} of {cfg.n_tiles} tiles done are "
            "kept: make room and continue with --resume"
        ) from None


def _close_quietly(f) -> None:
    """Close `f`, whatever state a failed write left it in.  HDF5 can crash releasing
    objects after a failed close, so nothing is left referring to them then, and what it
    reports while releasing them (unraisable errors) is not printed."""
    import gc

    hook = sys.unraisablehook
    sys.unraisablehook = lambda *a: None
    try:
        gc.collect()  # objects of a failed write: released while f is open
        with contextlib.suppress(Exception):
            if f.id.valid:
                f.close()
        gc.collect()
    finally:
        sys.unraisablehook = hook


def _run_tiles(
    cfg: SweepConfig,
    f,
    part: Path,
    out: Path,
    t0: float,
    *,
    progress: bool,
    log: Callable[[str], None],
    devices,
    client,
    stats,
) -> SweepResult:
    """The pending tiles of the open (partial) file `f`, computed in this process or, with a
    Dask `client`, on its cluster; written here, each as it arrives; then the file is closed
    and, if every tile is done, renamed to `out`.  Every grid point and start was checked
    when `cfg` was resolved (`config.resolve_config`): the tiles' inputs are built unchecked
    and the engine does not check their starts again.

    A failed write (disk full, file size limit, the folder gone) ends the run with one line
    naming the file and the cause: the partial file is kept for ``--resume`` when it holds
    finished tiles, removed when it holds none."""
    interrupted = False
    n_computed = 0
    ident = hdf5.file_identity(f)  # the file this run writes: the one renamed at the end
    done = hdf5.done_mask(f)
    try:
        pending = [int(t) for t in np.nonzero(~done)[0]]
        done_points = sum(
            tile_range(cfg, t)[1] - tile_range(cfg, t)[0] for t in range(cfg.n_tiles) if done[t]
        )
        bar = _progress_bar(cfg, done_points, int(done.sum()), enabled=progress)
        try:
            with _StopFlag(log) as flag:

                def inputs():
                    # a tile's inputs are read when the engine needs its trajectories; after
                    # a Ctrl-C no new tile starts, the tiles in flight are finished
                    for t in pending:
                        if flag.stop:
                            return
                        params, ic = tile_inputs(cfg, t, validate=False)
                        yield t, params, ic.beta0, ic.omega0, ic.angle

                if client is None:
                    stream = batch.run_tiles(
                        inputs(),
                        cfg.mode,
                        angle_given=cfg.angle_given,
                        batch_size=cfg.batch_size,
                        chunk_steps=cfg.chunk_steps,
                        progress=bar.update,
                        devices=devices,
                        stats=stats,
                        checked=True,
                    )
                else:
                    # every tile is a task; after a Ctrl-C those not yet running are
                    # cancelled, those running are finished and written
                    stream = dist.run_tiles(
                        client,
                        cfg,
                        pending,
                        stop=lambda: flag.stop,
                        progress=bar.update,
                        devices=devices,
                        stats=stats,
                        log=log,
                    )
                try:
                    for t, res in stream:
                        missing = [k for k in batch.RESULT_KEYS if k not in res]
                        if missing:
                            raise RuntimeError(f"engine result lacks {missing}")
                        a, b = tile_range(cfg, t)
                        try:
                            hdf5.write_tile(f, t, a, b, res)
                        except (OSError, RuntimeError) as exc:
                            if not hdf5.is_write_failure(exc):
                                raise
                            raise _WriteError(part, _plain_error(exc)) from None
                        n_computed += b - a
                        done[t] = True
                        bar.set_postfix_str(f"tiles {int(done.sum())}/{cfg.n_tiles}", refresh=True)
                finally:
                    stream.close()  # stops the engine's devices after their chunk
                if flag.stop:
                    interrupted = True
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
        if interrupted or not done.all():
            interrupted = True
        counts = hdf5.outcome_counts(f)
        tiles_done = int(done.sum())
        try:
            f.close()
        except (OSError, RuntimeError) as exc:
            if not hdf5.is_write_failure(exc):
                raise
            raise _WriteError(part, _plain_error(exc)) from None
    except _WriteError as err:
        _close_quietly(f)
        raise _write_failed(err, int(done.sum()), cfg.n_tiles) from None
    finally:
        _close_quietly(f)
    wall = time.perf_counter() - t0

    if interrupted:
        log(f"interrupted: {tiles_done} of {cfg.n_tiles} tiles done, kept in {part}")
        return SweepResult(
            path=part,
            status="interrupted",
            counts=counts,
            tiles_done=tiles_done,
            n_tiles=cfg.n_tiles,
            n_computed=n_computed,
            wall_s=wall,
        )
    hdf5.rename_into_place(part, out, ident, seal=True)
    return SweepResult(
        path=out,
        status="complete",
        counts=counts,
        tiles_done=tiles_done,
        n_tiles=cfg.n_tiles,
        n_computed=n_computed,
        wall_s=wall,
    )


def _plain_error(exc: BaseException) -> OSError:
    """The cause of a failed write without its traceback (whose frames hold HDF5 objects that
    must be released before the file is closed: `_close_quietly`)."""
    import traceback

    if exc.__traceback__ is not None:
        traceback.clear_frames(exc.__traceback__)
    code = errno_of(exc)
    if code is not None:
        return OSError(code, os.strerror(code))
    return OSError(" ".join(str(exc).split())[:300])


def _write_failed(err: _WriteError, tiles_done: int, n_tiles: int) -> UserError:
    """The one-line error of a failed write; the partial file kept only if it holds tiles."""
    part = err.path
    cause = os_cause(err.exc)
    if not part.parent.exists():
        return UserError(
            f"cannot {err.doing} {str(part)!r}: its folder "
            f"{str(part.parent)!r} was removed during the run ({cause}); the "
            "results are lost"
        )
    if tiles_done == 0:
        with contextlib.suppress(OSError):
            part.unlink()
        return UserError(
            f"cannot {err.doing} {str(part)!r}: {cause}; no tile was finished, nothing was kept"
        )
    return UserError(
        f"cannot {err.doing} {str(part)!r}: {cause}; the {tiles_done} of "
        f"{n_tiles} tiles finished before are kept in it: fix the cause and "
        "continue with --resume"
    )


def _progress_bar(cfg: SweepConfig, initial: int, tiles_done: int, *, enabled: bool):
    from tqdm import tqdm

    bar = tqdm(
        total=cfg.n_points,
        initial=initial,
        unit="traj",
        desc=cfg.name,
        disable=not enabled,
        dynamic_ncols=True,
        file=sys.stderr,
        smoothing=0.1,
    )
    bar.set_postfix_str(f"tiles {tiles_done}/{cfg.n_tiles}", refresh=False)
    return bar


def format_summary(res: SweepResult) -> str:
    total = sum(res.counts.values())
    head = {"complete": "done", "interrupted": "interrupted", "already complete": "complete"}
    lines = [
        f"{head[res.status]}: {res.path} ({res.tiles_done}/{res.n_tiles} tiles, "
        f"{total} trajectories)"
    ]
    for name, c in res.counts.items():
        pct = 100.0 * c / total if total else 0.0
        lines.append(f"  {name:<16} {c:>8}  {pct:5.1f}%")
    if res.n_computed:
        lines.append(
            f"  wall time {res.wall_s:.2f} s, {res.n_computed} trajectories computed, "
            f"{res.throughput:.1f} trajectories/s"
        )
    return "\n".join(lines)


def run_or_reuse(cfg: SweepConfig, *, fresh: bool, progress: bool = True) -> SweepResult:
    """Run `cfg`; unless `fresh`, reuse a complete file of the same config or resume its
    ``.partial`` (a file of another config is refused, as with ``--resume``).  Prints the
    summary.  The notebooks' way of running a shipped config."""
    resume = not fresh and (cfg.out.exists() or hdf5.partial_path(cfg.out).exists())
    result = run_sweep(cfg, resume=resume, force=fresh, progress=progress)
    print(format_summary(result))
    return result


def notebook_output_dir(size: str, tag: str) -> Path:
    """Where a notebook writes: $SUITCASE_NOTEBOOK_OUT, else a fresh temporary folder for the
    tests' "tiny" size, else ``results/notebooks`` of the current directory's checkout."""
    import tempfile

    env = os.environ.get("SUITCASE_NOTEBOOK_OUT")
    if env:
        out = Path(env)
    elif size == "tiny":
        out = Path(tempfile.mkdtemp(prefix=f"suitcase_{tag}_"))
    else:
        out = Path(__file__).resolve().parents[2] / "results" / "notebooks"
    out.mkdir(parents=True, exist_ok=True)
    return out
