"""A sweep's tiles as Dask tasks: a LocalCluster of worker processes or an existing scheduler.

Used by `runner.run_sweep` when it is given ``workers`` or ``scheduler`` (``suitcase-jax run
--workers N | --scheduler ADDRESS``); see docs/scaling.md.  The client stays the single writer
of the results file: the runner writes each tile, then its done flag, as its task completes
(`run_tiles` yields them in completion order, through `distributed.as_completed`), so a crash
of the client, a worker or the whole cluster loses at most the tiles in flight, and
``--resume`` computes the rest.

A task is one tile: `run_tile` builds the tile's inputs from the config and its index
(`grid.tile_inputs`) and runs them through the same engine function as the in-process route
(`batch.run_tiles`), with the same batch settings, so the numbers are the same bits: a lane's
results depend only on its own inputs and the compiled batch shape, not on the device, the
process or the other lanes.  A worker imports JAX once, on its first task, and keeps its
compiled programs (module-level caches of `batch`) and the persistent compilation cache for
the tasks after it.  A worker lost mid-tile: the scheduler runs the tile again elsewhere; its
result reaches the client once, when a run of it completes.

Dask (``pip install "suitcase_jax[dask]"``) is imported only here, and only when a cluster is
asked for.
"""

from __future__ import annotations

import contextlib
import os
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from .. import batch
from ..errors import UserError
from ..runtime import configure, cpu_cores
from .grid import tile_inputs

EXTRA_HINT = 'pip install "suitcase_jax[dask]" (or: pip install "dask[distributed]")'
# a task that raised is run again this many times (a lost worker is handled by the scheduler
# itself: a task whose workers died `distributed.scheduler.allowed-failures` + 1 times is
# given up as KilledWorker)
RETRIES = 2
CONNECT_TIMEOUT_S = 20


# --------------------------------------------------------------------------- options
def positive_int(value: Any, what: str) -> int:
    """``value`` as a positive int, or a UserError naming it."""
    try:
        if isinstance(value, bool):
            raise ValueError
        n = int(str(value).strip()) if isinstance(value, str) else int(value)
        if n != value and str(n) != str(value).strip():
            raise ValueError
    except (TypeError, ValueError):
        raise UserError(f"{what} {value!r}: must be a positive integer") from None
    if n < 1:
        raise UserError(f"{what} {value!r}: must be a positive integer")
    return n


def check_devices(devices) -> None:
    """The form of ``devices`` ("all" or a positive int); each worker checks the number."""
    if devices is None or (isinstance(devices, str) and devices.strip().lower() == "all"):
        return
    try:
        positive_int(devices, "--devices")
    except UserError:
        raise UserError(f"--devices {devices!r}: use 'all' or a positive integer") from None


def check_options(workers, scheduler) -> int | None:
    """Validate ``workers`` / ``scheduler`` (at most one); returns workers as an int."""
    if workers is not None and scheduler is not None:
        raise UserError(
            "--workers and --scheduler exclude each other: --workers starts a "
            "local cluster, --scheduler uses a running one"
        )
    if scheduler is not None and isinstance(scheduler, str) and not scheduler.strip():
        raise UserError("--scheduler '': give the scheduler's address, e.g. tcp://host:8786")
    return None if workers is None else positive_int(workers, "--workers")


def import_distributed():
    """The `distributed` module, or a UserError naming the missing extra."""
    try:
        import dask
        import distributed
    except ImportError as exc:
        raise UserError(
            f"--workers/--scheduler need Dask, which is not installed ({exc}): {EXTRA_HINT}"
        ) from None
    # worker processes are spawned, never forked: this process has JAX (and its threads)
    dask.config.set({"distributed.worker.multiprocessing-method": "spawn"})
    return distributed


# --------------------------------------------------------------------------- clusters
def worker_devices(n_workers: int, devices=None) -> int:
    """JAX devices each LocalCluster worker runs its tiles on: ``devices`` if a number, else
    the cores shared out (at least 1), so that the workers together use one device per
    core."""
    if devices is not None and not (isinstance(devices, str) and devices.strip().lower() == "all"):
        return positive_int(devices, "--devices")
    return max(1, cpu_cores() // n_workers)


LOOPBACK = "127.0.0.1"


def local_cluster(n_workers: int, *, dashboard: str | bool | None = None, **kwargs):
    """A local Dask cluster of ``n_workers`` spawned worker processes, one thread each (a task
    is a whole tile; the engine inside it drives the worker's devices), its scheduler and
    workers listening on 127.0.0.1 only.

    No HTTP server at all unless ``dashboard`` is given (an address, or True for
    127.0.0.1:8787): stock `distributed` opens one on the scheduler (port 8787) and on every
    worker even without a dashboard, serving unauthenticated routes; here the scheduler and
    workers are `_dask_services.QuietScheduler`/`QuietWorker`, which skip it.  With
    ``dashboard`` it is a `distributed.LocalCluster` with its dashboard on that address
    (``kwargs`` go to it).

    The workers inherit this process's environment, so their JAX has the same devices as
    this one (on CPU one per core) and their compiled programs have the same persistent-cache
    keys (the key has the device topology): a program compiled here, or by an earlier run, is
    loaded, not compiled.  Each uses only `worker_devices` of them (`connect`)."""
    distributed = import_distributed()
    if dashboard:
        address = f"{LOOPBACK}:8787" if dashboard is True else str(dashboard)
        opts = dict(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            host=LOOPBACK,
            dashboard_address=address,
        )
        opts.update(kwargs)
        return distributed.LocalCluster(**opts)
    if kwargs:
        raise TypeError(f"local_cluster without a dashboard takes no {sorted(kwargs)}")
    import logging

    from distributed.worker_memory import parse_memory_limit

    # lazy: it imports Dask (optional)
    from ._dask_services import QuietScheduler, QuietWorker

    scheduler = {
        "cls": QuietScheduler,
        "options": dict(
            host=LOOPBACK, port=0, protocol="tcp://", dashboard=False, dashboard_address=None
        ),
    }
    worker = {
        "cls": distributed.Nanny,
        "options": dict(
            host=LOOPBACK,
            protocol="tcp://",
            nthreads=1,
            dashboard=False,
            dashboard_address=None,
            worker_class=QuietWorker,
            memory_limit=parse_memory_limit(
                "auto", 1, n_workers, logger=logging.getLogger(__name__)
            ),
            silence_logs=logging.WARN,
        ),
    }
    return distributed.SpecCluster(
        scheduler=scheduler,
        worker=worker,
        workers={i: worker for i in range(n_workers)},
        silence_logs=logging.WARN,
    )


@contextlib.contextmanager
def connect(
    *,
    workers: int | None = None,
    scheduler=None,
    devices=None,
    log: Callable[[str], None] = lambda s: None,
    dashboard: str | bool | None = None,
) -> Iterator[tuple[Any, Any]]:
    """(client, devices for each worker's tiles): a `distributed.Client` of a new
    LocalCluster of ``workers`` processes (closed on exit), each running its tiles on
    `worker_devices`; or of ``scheduler``: an address (``tcp://host:8786``), a cluster
    object (e.g. dask-jobqueue's ``SLURMCluster``) or a Client (both left running on exit),
    whose workers run their tiles on ``devices`` of their own ("all" by default)."""
    distributed = import_distributed()
    if workers is not None:
        per = worker_devices(workers, devices)
        cluster = local_cluster(workers, dashboard=dashboard)
        try:
            # not the process's default Dask scheduler: the library leaves the user's Dask
            # configuration as it was (a default client stays in dask.config after a close
            # on another thread, and xarray then asks for it when writing a file)
            client = distributed.Client(cluster, set_as_default=False)
            try:
                log(
                    f"local Dask cluster: {workers} worker process(es), {per} JAX "
                    f"device(s) each, on {LOOPBACK}"
                    + (f"; dashboard {cluster.dashboard_link}" if dashboard else "")
                )
                yield client, per
            finally:
                client.close()
        finally:
            cluster.close()
        return
    if isinstance(scheduler, distributed.Client):
        yield scheduler, devices
        return
    try:
        client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        where = scheduler if isinstance(scheduler, str) else type(scheduler).__name__
        raise UserError(
            f"--scheduler {where!r}: cannot connect: {' '.join(str(exc).split())}"
        ) from None
    try:
        n = len(client.scheduler_info().get("workers", {}))
        log(f"Dask scheduler {client.scheduler.address}: {n} worker(s) now")
        yield client, devices
    finally:
        client.close()


# --------------------------------------------------------------------------- on a worker
def _worker_setup(cache_dir: str | None) -> None:
    """Once per worker process, before its first compilation: the engine's JAX settings
    (`suitcase_jax.configure`: float64, devices, XLA flags; the worker process is the owner
    here), then the client's persistent compilation cache, unless the worker has one of its
    own (JAX_COMPILATION_CACHE_DIR)."""
    import jax

    configure()

    if (
        cache_dir
        and not jax.config.jax_compilation_cache_dir
        and not os.environ.get("SUITCASE_JAX_NO_CACHE")
    ):
        try:
            os.makedirs(cache_dir, exist_ok=True)
            jax.config.update("jax_compilation_cache_dir", cache_dir)
        except OSError:  # not reachable from this machine: run without the cache
            pass


def run_tile(cfg, t: int, devices=None, cache_dir: str | None = None) -> dict[str, Any]:
    """The Dask task of tile ``t``: its results (keyed by `batch.RESULT_KEYS`), with the
    seconds the worker spent on it and the worker's process id."""
    t0 = time.perf_counter()
    _worker_setup(cache_dir)

    # Params and starts checked when the client resolved cfg: built once here, unchecked
    params, ic = tile_inputs(cfg, t, validate=False)
    out = list(
        batch.run_tiles(
            [(t, params, ic.beta0, ic.omega0, ic.angle)],
            cfg.mode,
            angle_given=cfg.angle_given,
            batch_size=cfg.batch_size,
            chunk_steps=cfg.chunk_steps,
            devices=devices,
            checked=True,
        )
    )
    if len(out) != 1 or out[0][0] != t:  # pragma: no cover - a bug, never silent
        raise RuntimeError(f"run_tile: the engine returned {len(out)} tiles for tile {t}")
    return {"result": out[0][1], "seconds": time.perf_counter() - t0, "pid": os.getpid()}


# --------------------------------------------------------------------------- on the client
def run_tiles(
    client,
    cfg,
    tiles: Iterable[int],
    *,
    stop: Callable[[], bool] = lambda: False,
    progress: Callable[[int], Any] | None = None,
    devices=None,
    stats: dict | None = None,
    log: Callable[[str], None] = lambda s: None,
) -> Iterator[tuple[int, dict]]:
    """Run the tiles (indices) of ``cfg`` as tasks on ``client``'s cluster; yields
    (tile, results) in completion order, each tile once.

    Every tile is submitted at once (earlier tiles first, by priority), so that an adaptive
    cluster sees the whole demand.  When ``stop()`` turns true (the runner's Ctrl-C), the
    tiles not yet running are cancelled and those running are still yielded.  Closing the
    generator cancels what is left.  ``stats`` receives the tiles' worker seconds and
    wall-clock spans (for benchmarks/cluster_scaling.py).
    """
    import jax

    distributed = import_distributed()
    cache_dir = jax.config.jax_compilation_cache_dir
    run = uuid.uuid4().hex[:8]
    futures = {}
    for t in tiles:
        key = f"suitcase-{cfg.name}-tile-{t}-{run}"
        futures[
            client.submit(
                run_tile, cfg, t, devices, cache_dir, key=key, priority=-t, retries=RETRIES
            )
        ] = t
    if stats is not None:
        stats.update(tiles=0, worker_s=0.0, first_s=None, submitted=time.perf_counter(), pids=set())
    stopped = False
    try:
        for fut in distributed.as_completed(list(futures), loop=client.loop):
            t = futures.pop(fut)
            if fut.cancelled():
                continue
            out = fut.result()  # a task's exception is raised here, after its retries
            fut.release()
            if stats is not None:
                stats["tiles"] += 1
                stats["worker_s"] += out["seconds"]
                stats["pids"].add(out["pid"])
                if stats["first_s"] is None:
                    stats["first_s"] = time.perf_counter() - stats["submitted"]
            if progress is not None:
                progress(len(out["result"]["outcome"]))
            yield t, out["result"]
            if stop() and not stopped:
                stopped = True
                running = {k for keys in client.processing().values() for k in keys}
                waiting = [f for f in futures if f.key not in running]
                client.cancel(waiting)
                n = len(futures) - len(waiting)
                log(f"stopping: {len(waiting)} tile(s) cancelled, waiting for {n} running")
    finally:
        if futures:
            client.cancel(list(futures))
