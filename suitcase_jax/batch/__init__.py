"""The vectorised engine: many trajectories in the lanes of one fixed-shape batch.

`run_batch` integrates n trajectories (any Params field may vary per trajectory) in a batch of
`batch_size` lanes, whatever n: one compiled chunk program (a `lax.scan` of
`schedule.batch_step`) and one initial-state program per start state, so a sweep compiles the
same few programs for every tile.  Inside a step each lane costs only what it needs (its own
state's RHS; the complete hybrid step only where something happens; nothing once finished).
Between chunks the finished lanes are read out and replaced by waiting trajectories, so the
batch stays full.  A prepared trajectory is one row of ~50 numbers plus its ~70 constants;
`run_batch` prepares them a piece (`PIECE_LANES`) at a time, so beyond its inputs and results
(~100 bytes a trajectory) its memory does not grow with n (benchmarks/batch_memory.py), and
`batch_size` is bounded (`MAX_BATCH_SIZE`) before anything is allocated.

The package: `inputs` (validation, `check_starts`, `prepare_rows`), `programs` (the compiled
programs and the shapes they compile for), `pool` (the tile pool: `run_rows`, `run_stream`),
`lane` (`LaneState`, the typed handle of lanes' states, and the results read from them),
`history` (one lane's time histories and event log); the public API is here (`run_batch`,
`run_tiles`, and every name above, importable from `suitcase_jax.batch`).
"""

from __future__ import annotations

import numpy as np

from .. import schema
from ..integrate.lanes import const_width, lane_columns, lane_width
from ..model.params import ParamError, Params
from ..runtime import require_x64
from .inputs import (
    MAX_BATCH_SIZE,
    StartError,
    _inputs,
    batch_lanes,
    check_chunk_steps,
    check_param_shapes,
    check_starts,
    lane_params,
    param_slice,
    prepare_rows,
    resolve_devices,
)
from .lane import RESULT_FIELDS, LaneState, results_from_rows
from .pool import run_rows, run_stream
from .programs import (  # noqa: F401 (_chunk_spec: tests/test_gpu_lowering.py)
    BLOCK,
    INNER,
    MIN_BATCH,
    SLOW_BLOCK,
    _chunk_spec,
    init_function,
    init_program,
    init_specs,
    mesh_program,
    record_program,
    record_specs,
    set_state,
)

RESULT_KEYS = schema.RESULT_KEYS  # the result variables are declared in suitcase_jax/schema.py
# run_batch prepares and holds the rows of at most this many lanes at a time (a piece), so its
# memory is ~2 kB x PIECE_LANES (~35 MB) plus the caller's inputs and the results (~100 B a
# lane; benchmarks/batch_memory.py)
PIECE_LANES = 1 << 14

__all__ = [
    "BLOCK",
    "INNER",
    "LaneState",
    "MAX_BATCH_SIZE",
    "MIN_BATCH",
    "PIECE_LANES",
    "RESULT_FIELDS",
    "RESULT_KEYS",
    "SLOW_BLOCK",
    "StartError",
    "batch_lanes",
    "check_chunk_steps",
    "const_width",
    "check_param_shapes",
    "check_starts",
    "init_function",
    "init_program",
    "init_specs",
    "lane_columns",
    "lane_params",
    "lane_width",
    "mesh_program",
    "param_slice",
    "prepare_rows",
    "record_program",
    "record_specs",
    "resolve_devices",
    "results_from_rows",
    "run_batch",
    "run_rows",
    "run_stream",
    "run_tiles",
    "set_state",
]


def run_tiles(
    tiles,
    mode="L",
    *,
    angle_given="psi0",
    batch_size=1024,
    chunk_steps=256,
    progress=None,
    stats=None,
    devices=None,
    checked=False,
):
    """`run_batch` for a stream of tiles, the batches kept full across them (`run_stream`).

    `tiles`: an iterable of (key, params, beta0, omega0, angle0), angle0 being psi0 or chi0
    as `angle_given` says.  Yields (key, results keyed by RESULT_KEYS) as each tile completes,
    roughly in order.  Each tile is validated (unless `checked`: its starts were checked
    before, see `prepare_rows`) and prepared when the engine first needs its trajectories.
    """
    if angle_given not in ("psi0", "chi0"):
        raise ParamError(f"invalid angle_given={angle_given!r}: use psi0 or chi0")

    def prepared():
        for key, params, beta0, omega0, angle0 in tiles:
            consts, rows = prepare_rows(
                params,
                mode,
                beta0,
                omega0,
                batch_size=batch_size,
                check=not checked,
                **{angle_given: angle0},
            )
            yield key, consts, rows

    for key, rows in run_stream(
        prepared(),
        batch_size=batch_size,
        chunk_steps=chunk_steps,
        progress=progress,
        stats=stats,
        devices=devices,
    ):
        yield key, results_from_rows(rows)


def run_batch(
    params: Params,
    beta0,
    omega0,
    psi0=None,
    mode="L",
    *,
    chi0=None,
    batch_size=1024,
    chunk_steps=256,
    progress=None,
    stats=None,
    devices=None,
) -> dict[str, np.ndarray]:
    """Integrate every (params[i], beta0[i], omega0[i], psi0[i] or chi0[i]) to its outcome.

    psi0: the paper's L/R coordinate (docs/model.md §4, v4); chi0: the heading instead; not both.

    Returns numpy arrays keyed by `RESULT_KEYS` (see the sweep file schema for meanings).
    `batch_size` is the number of lanes computed side by side (the compiled shape, rounded up
    to a multiple of MIN_BATCH, at most MAX_BATCH_SIZE) on each of `devices` ("all", the
    default, or how many of the local devices): keep both fixed across calls to reuse the
    compiled programs.  Results do not depend on `devices`.

    Any number of trajectories: they are prepared and run in pieces of PIECE_LANES (streamed
    through one engine, `run_stream`, so the batch stays full across pieces), and only the
    results are kept, so the memory beyond the inputs and results (~100 bytes a trajectory)
    does not grow with their number.  Every start is checked before anything is integrated.
    """
    require_x64("run_batch")
    B = batch_lanes(batch_size)
    check_chunk_steps(chunk_steps)
    _, given, b, o, s = _inputs(params, mode, beta0, omega0, psi0, chi0)
    n = b.size
    check_param_shapes(params, n)
    piece = max(B, PIECE_LANES // B * B)
    if n <= piece:
        consts, rows = prepare_rows(params, mode, b, o, batch_size=batch_size, **{given: s})
        final = run_rows(
            consts,
            rows,
            batch_size=batch_size,
            chunk_steps=chunk_steps,
            progress=progress,
            stats=stats,
            devices=devices,
        )
        return results_from_rows(final)
    spans = [(lo, min(lo + piece, n)) for lo in range(0, n, piece)]

    # every start checked (nothing kept) before any work, by the small start-check program:
    # the initial-state program then runs once per piece
    for lo, hi in spans:
        check_starts(
            param_slice(params, n, lo, hi),
            mode,
            b[lo:hi],
            o[lo:hi],
            first=lo,
            total=n,
            **{given: s[lo:hi]},
        )

    def pieces():
        for lo, hi in spans:
            yield (
                (lo, hi),
                *prepare_rows(
                    param_slice(params, n, lo, hi),
                    mode,
                    b[lo:hi],
                    o[lo:hi],
                    batch_size=batch_size,
                    check=False,
                    first=lo,
                    total=n,
                    **{given: s[lo:hi]},
                ),
            )

    out: dict[str, np.ndarray] = {}
    for (lo, hi), rows in run_stream(
        pieces(),
        batch_size=batch_size,
        chunk_steps=chunk_steps,
        progress=progress,
        stats=stats,
        devices=devices,
    ):
        res = results_from_rows(rows)
        for k, v in res.items():
            if k not in out:
                out[k] = np.empty((n,) + v.shape[1:], dtype=v.dtype)
            out[k][lo:hi] = v
    return {k: out[k] for k in RESULT_KEYS}
