"""One step of a whole batch of lanes, paying for each lane only what it needs.

Under `vmap`, `lax.switch` is a select that evaluates every branch for every lane, and the rare
parts of the hybrid step (event location, transitions, captures, stability test) run for every
lane at every step.  This module schedules the work of one step over the batch instead:

1. the running lanes of each motion-state class (one wheel: L/R; flight: N) are gathered, a
   block of `block` lanes at a time, and advanced by that class's no-event step (`fast_step`:
   one RHS, no switch);
2. the lanes that need more — an event, a capture, state B, the end of their time — and only
   they are gathered, `slow_block` at a time, and run through the complete step (`step`), from
   the same starting point (the trial of phase 1 is discarded for them).

Each gather/scatter moves whole lane rows (`lanes.py`).  The blocks are a `lax.while_loop`
over the compacted lane indices (`jnp.nonzero(..., size=B)`), so a finished lane costs nothing
and a class with no lanes costs nothing.  A lane's numbers depend only on its own row: every
block has the same static shape, and which other lanes share it does not matter.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..outcomes import RUNNING, STATE_L, STATE_N, STATE_R
from . import xla_cpu
from .fast import fast_step
from .lanes import Lane, const_pieces, pack, unpack_const, unpack_const_pieces, unpack_lane
from .stepper import complete_step


def _classes(mode, status):
    """(running, one wheel (L/R) and running, in flight (N) and running), elementwise."""
    running = status == RUNNING
    return (running, running & ((mode == STATE_L) | (mode == STATE_R)), running & (mode == STATE_N))


def _over_blocks(mask, size, body, carry):
    """carry = body(indices, carry) for the lanes where `mask`, `size` at a time.

    `indices` has static length `size`; past the last selected lane it holds B (out of range:
    gathers must clamp it, scatters drop it).
    """
    n_lanes = mask.shape[0]
    idx = jnp.nonzero(mask, size=n_lanes, fill_value=n_lanes)[0]
    idx = jnp.concatenate([idx, jnp.full(size, n_lanes, dtype=idx.dtype)])
    full = -(-jnp.sum(mask) // size)

    def cond(st):
        return st[0] < st[1]

    def step(st):
        i, stop, c = st
        return i + 1, stop, body(jax.lax.dynamic_slice(idx, (i * size,), (size,)), c)

    zero = jnp.asarray(0, dtype=idx.dtype)
    return jax.lax.while_loop(cond, step, (zero, full.astype(idx.dtype), carry))[2]


def _scalars(tree):
    """A pytree's leaves as a flat tuple of scalars (each vector leaf split into elements)."""
    out = []
    for leaf in jax.tree_util.tree_leaves(tree):
        out.extend([leaf] if leaf.ndim == 0 else [leaf[i] for i in range(leaf.shape[0])])
    return tuple(out)


def _restack(scalars, like):
    """`_scalars` undone: the pytree of `like`'s structure from its flat scalars."""
    leaves, treedef = jax.tree_util.tree_flatten(like)
    out, k = [], 0
    for leaf in leaves:
        if leaf.ndim == 0:
            out.append(scalars[k])
            k += 1
        else:
            out.append(jnp.stack(scalars[k : k + leaf.shape[0]]))
            k += leaf.shape[0]
    return jax.tree_util.tree_unflatten(treedef, out)


def _split(tree):
    """A pytree's vector and matrix leaves as (nested) tuples of scalars."""

    def split(a):
        return a if a.ndim == 0 else tuple(split(a[i]) for i in range(a.shape[0]))

    return jax.tree_util.tree_map(split, tree)


def _fast_rows(consts, rows, flight, inner: int = 1):
    """Up to `inner` no-event steps of a block of lanes of one class.

    A lane advances step by step until its next step is not a no-event one; it stops before
    that step (its row is the last committed one) and is returned `slow`, for the complete
    step.  Returns (rows, slow, lane-steps committed per lane).  The rows are unpacked once
    for the `inner` steps: a block pays its gather, scatter and unpacking once per `inner`
    steps, and each lane's arithmetic is exactly that of `inner` single steps.

    Between steps a lane is carried as a flat tuple of scalars (under `vmap`: one (block,)
    array per number), not as its stacked vectors: a select or loop carry on a stacked
    (block, 6) array makes XLA fuse the whole step into one loop over lanes x components,
    which branches on the component at every element and cannot be vectorised over lanes.
    The derived constants' vectors and matrices are split into scalars too (`_split`): with
    a block of at most 64 lanes every buffer of the step loop is then at most
    xla_cpu.SMALL_BYTES, and XLA:CPU runs its kernels one after another instead of through its
    dataflow executor (docs/performance-log.md, item 20; the same numbers).  With the package's
    XLA defaults the block loops are compiled whole anyway (item 21); the split still runs
    faster there.
    """

    def one(crow, row):
        p, der = unpack_const(crow)
        der = _split(der)
        like = unpack_lane(row)

        def body(i, carry):
            flat, active, n = carry
            new, slow = fast_step(p, der, _restack(flat, like), flight, xla_cpu.share_for(p))
            ok = active & ~slow
            flat = tuple(jnp.where(ok, a, b) for a, b in zip(_scalars(new), flat))
            return flat, ok, n + ok.astype(jnp.int32)

        carry = (_scalars(like), jnp.asarray(True), jnp.asarray(0, jnp.int32))
        flat, active, n = body(0, carry) if inner == 1 else jax.lax.fori_loop(0, inner, body, carry)
        return pack(_restack(flat, like)), ~active, n

    return jax.vmap(one)(consts, rows)


def _alone(crow):
    """(params, derived) of a lane computed alone, not vmapped."""
    return unpack_const(crow)


def _complete(p, der, row):
    """The complete step of one lane's row, its cache renewed."""
    return pack(Lane(*complete_step(p, der, unpack_lane(row).c)))


def _slow_row(crow, row):
    return _complete(*unpack_const(crow), row)


def _complete_alone(crow, row, do, otherwise):
    """The complete step of one lane (not vmapped) where `do`, else the row `otherwise`.

    The step runs as a conditional whose operands are the lane row and the constant row in
    pieces (`lanes.const_pieces`), so none of its buffers is larger than xla_cpu.SMALL_BYTES:
    XLA:CPU then runs its ~600 small kernels one after another instead of through its
    dataflow executor (1.4-1.6x faster per complete step, the same numbers;
    docs/performance-log.md, item 20).
    """

    def run(pieces, row, otherwise):
        return _complete(*unpack_const_pieces(pieces), row)

    return jax.lax.cond(
        do, run, lambda pieces, row, otherwise: otherwise, const_pieces(crow), row, otherwise
    )


def _slow_rows(consts, rows):
    """The complete step of a block of lanes.  A block of one lane is not vmapped: its
    `lax.switch` and `lax.cond` then run one branch, not all of them (a finished lane is
    returned unchanged)."""
    if rows.shape[0] == 1:
        running = unpack_lane(rows[0]).c.outcome.status == RUNNING
        return _complete_alone(consts[0], rows[0], running, rows[0])[None]
    return jax.vmap(_slow_row)(consts, rows)


def lane_fields(rows):
    """(mode, status) of every lane (the rest of the unpacked rows is dead code to XLA)."""
    lanes = jax.vmap(unpack_lane)(rows)
    return lanes.c.d.mode, lanes.c.outcome.status


def batch_step(consts, rows, block: int, slow_block: int, inner: int = 1):
    """Advance every running lane of `rows` (B, width) by one round; `consts` (B, const width).

    A round is up to `inner` no-event steps of each lane (`_fast_rows`), then one complete step
    of every lane whose next step needs it.  Returns the new rows and the round's counts (fast
    lane-step slots computed, fast lane-steps committed, complete-step slots computed,
    complete-step lanes), for the idle fraction.
    """
    n_lanes = rows.shape[0]
    mode, status = lane_fields(rows)
    running, one_wheel, flying = _classes(mode, status)

    def fast_body(flight):
        def body(idx, carry):
            rows, need, used = carry
            safe = jnp.minimum(idx, n_lanes - 1)
            new, slow, n = _fast_rows(consts[safe], rows[safe], flight, inner)
            rows = rows.at[idx].set(new, mode="drop")
            need = need.at[jnp.where(slow, idx, n_lanes)].set(True, mode="drop")
            return rows, need, used + jnp.sum(jnp.where(idx < n_lanes, n, 0)).astype(used.dtype)

        return body

    need = ~(one_wheel | flying) & running  # state B: always the complete step
    used = jnp.asarray(0, jnp.int32)
    rows, need, used = _over_blocks(one_wheel, block, fast_body(False), (rows, need, used))
    rows, need, used = _over_blocks(flying, block, fast_body(True), (rows, need, used))

    def slow_body(idx, rows):
        safe = jnp.minimum(idx, n_lanes - 1)
        return rows.at[idx].set(_slow_rows(consts[safe], rows[safe]), mode="drop")

    rows = _over_blocks(need, slow_block, slow_body, rows)
    n_one, n_fly, n_slow = (jnp.sum(m).astype(jnp.int64) for m in (one_wheel, flying, need))
    blocks = lambda k, size: -(-k // size) * size  # noqa: E731

    counts = jnp.stack(
        [
            (blocks(n_one, block) + blocks(n_fly, block)) * inner,
            used.astype(jnp.int64),
            blocks(n_slow, slow_block),
            n_slow,
        ]
    )
    return rows, counts


def run_steps(consts, rows, n_steps, block: int, slow_block: int, inner: int = 1):
    """Up to `n_steps` rounds of `batch_step`: (rows, counts summed over the rounds).

    `n_steps` may be a traced integer: one compiled program for every chunk length.  A while
    loop, not a fori_loop: a chunk whose lanes have all finished stops at once.
    """

    def advance(carry):
        r, counts = carry
        r, c = batch_step(consts, r, block, slow_block, inner)
        return r, counts + c

    def cond(st):
        i, (r, _) = st
        return (i < n_steps) & jnp.any(lane_fields(r)[1] == RUNNING)

    def body(st):
        return xla_cpu.not_hoisted(st[0], n_steps), advance(st[1])

    init = (rows, jnp.zeros(4, jnp.int64))
    return jax.lax.while_loop(cond, body, (jnp.asarray(0, jnp.int32), init))[1]


def lane_step(crow, row):
    """One step of one lane, not vmapped: the no-event step of its class, else the complete
    step from the same starting point (a finished lane is returned unchanged).

    The same two routes as `batch_step` in the same order, but without `vmap` its `lax.switch`
    and `lax.cond` are real branches: a step computes one class's fast step, and the complete
    step only when that one reports `slow`.  A lane's numbers equal those it gets in a batch
    (tests/test_engine.py: every field, bit for bit).
    """
    p, der = _alone(crow)
    lane = unpack_lane(row)
    mode, status = lane.c.d.mode, lane.c.outcome.status
    running, one_wheel, flying = _classes(mode, status)
    branch = jnp.where(~running, 3, jnp.where(one_wheel, 0, jnp.where(flying, 1, 2)))

    def fast(flight):
        def run(r):
            new, slow = fast_step(p, der, unpack_lane(r), flight)
            return pack(new), slow

        return run

    def skip(slow):
        return lambda r: (r, jnp.asarray(slow))

    # 0: one wheel, 1: flight, 2: state B (always the complete step), 3: finished
    trial, slow = jax.lax.switch(branch, [fast(False), fast(True), skip(True), skip(False)], row)
    return _complete_alone(crow, row, slow, trial)


def record_lane(crow, row, n_steps: int):
    """`n_steps` steps of one lane (`lane_step`): (row, the rows after each step
    (n_steps, width))."""

    def body(r, _):
        r = lane_step(crow, r)
        return r, r

    return jax.lax.scan(body, row, None, length=n_steps)
