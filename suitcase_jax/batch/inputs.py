"""The engine's inputs: validation of parameters, initial conditions and batch settings, and
the preparation of lane rows (`prepare_rows`, through the compiled initial-state program).

Everything here refuses bad input with a `ParamError` naming the offending value before any
work is done.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..integrate.initial import resolve_angle, start_error
from ..model.params import FIELD_NAMES, ParamError, Params
from ..outcomes import state_code
from ..runtime import require_x64
from . import programs
from .programs import MIN_BATCH

# The most lanes of one batch on one device (batch_size): a lane is ~1 kB of rows on the device
# and in host copies; a bigger batch is no faster and a typo (10^8) must be one line, not an
# allocation that ends in std::bad_alloc.
MAX_BATCH_SIZE = 1 << 16


def lane_params(params: Params, n: int) -> Params:
    """Params with every leaf broadcast to shape (n,) (flight as bool, the rest float64)."""
    leaves = {}
    for name in FIELD_NAMES:
        a = np.asarray(getattr(params, name))
        if a.ndim > 1 or (a.ndim == 1 and a.size not in (1, n)):
            raise ParamError(f"parameter {name} has shape {a.shape}; expected a scalar or ({n},)")
        dtype = bool if name == "flight" else np.float64
        leaves[name] = jnp.asarray(
            np.broadcast_to(a.reshape(-1) if a.ndim else a, (n,)), dtype=dtype
        )
    return jax.tree_util.tree_unflatten(
        jax.tree_util.tree_structure(Params()), [leaves[k] for k in FIELD_NAMES]
    )


def check_param_shapes(params: Params, n: int) -> None:
    """Every Params leaf a scalar or of shape (n,) (as `lane_params` requires)."""
    for name in FIELD_NAMES:
        a = np.asarray(getattr(params, name))
        if a.ndim > 1 or (a.ndim == 1 and a.size not in (1, n)):
            raise ParamError(f"parameter {name} has shape {a.shape}; expected a scalar or ({n},)")


def param_slice(params: Params, n: int, lo: int, hi: int) -> Params:
    """Trajectories lo..hi-1 of `params` (leaves of shape (n,) sliced, the others kept)."""

    def cut(a):
        a = np.asarray(a)
        return a[lo:hi] if a.ndim == 1 and a.size == n and n > 1 else a

    return jax.tree_util.tree_unflatten(
        jax.tree_util.tree_structure(Params()), [cut(getattr(params, k)) for k in FIELD_NAMES]
    )


def resolve_devices(devices=None) -> tuple:
    """The JAX devices a batch runs on: None or "all" -> every local device of the default
    backend (on CPU, one per core after `configure()`); an int N -> the first N of them."""
    avail = tuple(jax.local_devices())
    if devices is None or (isinstance(devices, str) and devices.strip().lower() == "all"):
        return avail
    try:
        n = int(devices)
        if isinstance(devices, bool) or n != devices and str(n) != str(devices).strip():
            raise ValueError
    except (TypeError, ValueError):
        raise ParamError(f"invalid devices={devices!r}: use 'all' or a positive integer") from None
    if not 1 <= n <= len(avail):
        raise ParamError(
            f"invalid devices={devices!r}: this process has {len(avail)} "
            f"{avail[0].platform} device(s) (1..{len(avail)})"
        )
    return avail[:n]


def batch_lanes(batch_size) -> int:
    """The batch shape used for `batch_size`: a multiple of MIN_BATCH (see there), at most
    MAX_BATCH_SIZE lanes."""
    try:
        ok = (
            not isinstance(batch_size, bool)
            and int(batch_size) == batch_size
            and int(batch_size) >= 1
        )
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ParamError(f"invalid batch_size={batch_size!r}: must be a positive integer")
    if int(batch_size) > MAX_BATCH_SIZE:
        raise ParamError(
            f"invalid batch_size={batch_size!r}: more than the limit of "
            f"{MAX_BATCH_SIZE} lanes on each device"
        )
    return -(-int(batch_size) // MIN_BATCH) * MIN_BATCH


def check_chunk_steps(chunk_steps) -> int:
    """`chunk_steps` as a positive int of at most 2^20 (a device int32 counts its rounds)."""
    try:
        ok = (
            not isinstance(chunk_steps, bool)
            and int(chunk_steps) == chunk_steps
            and 1 <= int(chunk_steps) <= 1 << 20
        )
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise ParamError(
            f"invalid chunk_steps={chunk_steps!r}: must be a positive integer of at most {1 << 20}"
        )
    return int(chunk_steps)


def _inputs(params: Params, mode: str, beta0, omega0, psi0, chi0):
    try:
        code = state_code(mode) if isinstance(mode, str) else -1
    except ValueError:
        code = -1
    if code not in (1, 2, 0):
        raise ParamError(f"invalid start state {mode!r}: use L, R or B")
    given, angle0 = resolve_angle(psi0, chi0)
    arrs = []
    for name, a in (("beta0", beta0), ("omega0", omega0), (given, angle0)):
        try:
            a = np.atleast_1d(np.asarray(a, dtype=np.float64))
        except (TypeError, ValueError):
            raise ParamError(
                f"invalid initial condition {name}={a!r}: must be a number or an array of numbers"
            ) from None
        if a.ndim != 1:
            raise ParamError(
                f"initial condition {name} has shape {a.shape}; expected a scalar or a 1-d array"
            )
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.nonzero(bad)[0][0])
            raise ParamError(f"invalid initial condition {name}={a[i]} (index {i}): must be finite")
        arrs.append(a)
    try:
        b, o, s = np.broadcast_arrays(*arrs)
    except ValueError:
        raise ParamError(
            f"initial conditions beta0, omega0, {given} have shapes "
            f"{[a.shape for a in arrs]} that do not broadcast"
        ) from None
    return code, given, b, o, s


class StartError(ParamError):
    """A start refused by its state (`check_starts`, `prepare_rows`); ``index`` is the refused
    start's (counted from the caller's `first`)."""

    def __init__(self, message: str, index: int):
        super().__init__(message)
        self.index = index


def _refuse_sunk(code: int, b, z, zc, lo: int, first: int, total: int | None, n: int) -> None:
    """`StartError` naming the first start (of the group at `lo`) whose free wheel is more
    than z_capture below the ground (z < -z_capture)."""
    bad = z < -zc
    if bad.any():
        i = int(np.nonzero(bad)[0][0])
        raise StartError(
            start_error(
                code, b[lo + i], -z[i], zc[i], first + lo + i, n if total is None else total
            ),
            first + lo + i,
        )


def check_starts(
    params: Params,
    mode: str,
    beta0,
    omega0,
    psi0=None,
    *,
    chi0=None,
    first: int = 0,
    total: int | None = None,
) -> None:
    """The start checks of `prepare_rows` without building any row: raises `ParamError` naming
    the first start that state `mode` refuses (a free wheel below the ground, docs/model.md
    §7).  Runs the small start-check program (`programs.start_check_program`, one shape:
    CHECK_LANES lanes), not the initial-state program, so that a caller that checks every start
    before any work (the sweep config) and prepares the rows later (`prepare_rows(...,
    check=False)`) runs the initial-state program once.  The heights are those the
    initial-state program computes (tests/test_sweep_io.py)."""
    require_x64("check_starts")
    code, given, b, o, s = _inputs(params, mode, beta0, omega0, psi0, chi0)
    n = b.size
    if code == 0:  # B: both wheels on the ground, nothing to check
        return
    lanes = jax.tree_util.tree_map(np.asarray, lane_params(params, n))
    B = programs.CHECK_LANES
    fn = programs.start_check_program(code, given)
    for lo in range(0, n, B):
        sel = np.minimum(np.arange(lo, lo + B), n - 1)  # the last group repeats its last lane
        p = jax.tree_util.tree_map(lambda a, sel=sel: a[sel], lanes)
        k = min(B, n - lo)
        z = np.asarray(fn(p, b[sel], o[sel], s[sel]))[:k]
        _refuse_sunk(code, b, z, np.asarray(p.z_capture)[:k], lo, first, total, n)


def prepare_rows(
    params: Params,
    mode: str,
    beta0,
    omega0,
    psi0=None,
    batch_size=1024,
    *,
    chi0=None,
    check: bool = True,
    first: int = 0,
    total: int | None = None,
):
    """Validate every start and build its rows: (constant rows, lane rows) as numpy, (n, .).

    psi0 is the paper's L/R coordinate, chi0 the heading: one of them (psi0 = 0 if neither).
    Runs the compiled initial-state program `batch_size` lanes at a time (one shape, compiled
    once); raises `ParamError` naming the first refused start before anything is integrated.
    `check=False` skips the start-height check (for starts already checked by `check_starts`,
    as a sweep config's are when it is resolved: one validation pass per tile).  `first`/`total`:
    these starts are trajectories first.. of total (for the message naming a refused one).
    """
    require_x64("prepare_rows")
    code, given, b, o, s = _inputs(params, mode, beta0, omega0, psi0, chi0)
    n = b.size
    # numpy leaves: picking a group's lanes must not compile a gather per group shape
    lanes = jax.tree_util.tree_map(np.asarray, lane_params(params, n))
    B = batch_lanes(batch_size)
    fn = programs.init_program(code, given, B)
    consts, rows = [], []
    for lo in range(0, n, B):
        sel = np.minimum(np.arange(lo, lo + B), n - 1)  # the last group repeats its last lane
        p = jax.tree_util.tree_map(lambda a, sel=sel: a[sel], lanes)
        cr, lr, z = fn(p, b[sel], o[sel], s[sel])
        k = min(B, n - lo)
        z = np.asarray(z)[:k]
        zc = np.asarray(p.z_capture)[:k]
        if check and code != 0:
            _refuse_sunk(code, b, z, zc, lo, first, total, n)
        consts.append(np.asarray(cr)[:k])
        rows.append(np.asarray(lr)[:k])
    return np.concatenate(consts), np.concatenate(rows)
