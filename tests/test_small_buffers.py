"""The engine's step loops keep every buffer small, so XLA:CPU runs their kernels in sequence.

XLA:CPU runs a computation's kernels one after another in the calling thread only when none of
its buffers is larger than 512 bytes (its ThunkExecutor's `execute_sequential_buffer_threshold`);
otherwise each kernel goes through a dataflow executor, ~0.5 us more per kernel, and the
engine's steps are hundreds of small kernels (docs/performance-log.md, item 20).  These tests read
the compiled programs: they fail if a change brings a large buffer back into a step loop.

With the engine's XLA flags on jaxlib 0.10 these loops are now compiled whole (item 21, tests/
test_hoisting.py) and the executor does not run inside them; the small buffers still count
where the flag does not apply (another jaxlib, or `configure(xla="none")`), and they run faster
hoisted too (item 21's list: 0.85x without the split constants).
"""

import re

import jax
import jax.numpy as jnp
import numpy as np

import suitcase_jax as sj
from suitcase_jax import batch
from suitcase_jax.integrate import schedule
from suitcase_jax.integrate.lanes import (
    const_pieces,
    const_width,
    unpack_const,
    unpack_const_pieces,
)
from suitcase_jax.integrate.xla_cpu import SMALL_BYTES

FIG9 = dict(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2, dt=1e-3)
BYTES = {"f64": 8, "s64": 8, "u64": 8, "f32": 4, "s32": 4, "u32": 4, "pred": 1, "u8": 1, "s8": 1}


def _rows(n):
    params = sj.Params(v=np.linspace(0.8, 2.5, n), t_end=1.0, **FIG9)
    return batch.prepare_rows(params, "L", np.linspace(-0.4, -0.1, n), 0.0, chi0=0.0, batch_size=n)


def _computations(text):
    return dict(re.findall(r"\n(?:ENTRY )?%([\w.\-]+) [^\n]*\{\n(.*?)\n\}", text, re.S))


def _largest_buffer(body):
    """Bytes of the largest array any instruction of a computation produces or takes."""
    sizes = [
        BYTES[t] * int(np.prod([int(d) for d in dims.split(",") if d] or [1]))
        for t, dims in re.findall(r"\b(f64|s64|u64|f32|s32|u32|pred|u8|s8)\[([\d,]*)\]", body)
    ]
    return max(sizes, default=0)


def _called(comps, name, key):
    """The computations `name` calls through `key` (body=, branch_computations=...)."""
    out = []
    for line in comps[name].split("\n"):
        if key == "body":
            out += re.findall(r"body=%([\w.\-]+)", line)
        elif "branch_computations" in line:
            out += re.findall(r"%([\w.\-]+)", line.split("branch_computations=")[1])
    return out


def test_constant_row_pieces_are_small_and_give_the_same_leaves():
    consts, _ = _rows(4)
    row = jnp.asarray(consts[1])
    pieces = const_pieces(row)
    assert sum(p.shape[0] for p in pieces) == const_width()
    assert all(p.shape[0] * 8 <= SMALL_BYTES for p in pieces)
    assert const_width() * 8 > SMALL_BYTES  # (else there would be nothing to cut)
    whole, cut = unpack_const(row), unpack_const_pieces(pieces)
    assert jax.tree_util.tree_structure(whole) == jax.tree_util.tree_structure(cut)
    for a, b in zip(jax.tree_util.tree_leaves(whole), jax.tree_util.tree_leaves(cut)):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_the_complete_step_of_one_lane_runs_on_small_buffers():
    """`_slow_rows` of one lane is a conditional on the lane row and the constant row's
    pieces: every computation under its branches (the step's loops and branches) has only
    buffers of at most SMALL_BYTES."""
    consts, rows = _rows(1)
    text = jax.jit(schedule._slow_rows).lower(consts, rows).compile().as_text()
    comps = _computations(text)
    branches = [b for name in comps for b in _called(comps, name, "branch")]
    # the outermost conditional: the one whose branches hold the most instructions
    top = max(branches, key=lambda b: len(comps[b]))
    seen, todo = set(), [top]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        assert _largest_buffer(comps[name]) <= SMALL_BYTES, name
        todo += _called(comps, name, "body") + _called(comps, name, "branch")
        todo += re.findall(r"(?:to_apply|calls|condition)=%([\w.\-]+)", comps[name])
    assert len(seen) > 10  # the step's loops and branches were found and checked


def test_the_fast_steps_of_a_block_run_on_small_buffers():
    """The loop of a block's no-event steps (`_fast_rows`, batch.BLOCK lanes) and the loop
    of its RK4 stages take and make only arrays of at most SMALL_BYTES."""
    consts, rows = _rows(batch.BLOCK)
    for flight in (False, True):
        # (the closure is traced at once, in this iteration: B023's late binding cannot bite)
        fast = jax.jit(lambda c, r: schedule._fast_rows(c, r, flight, batch.INNER))  # noqa: B023
        text = fast.lower(consts, rows).compile().as_text()
        comps = _computations(text)
        bodies = [b for name in comps for b in _called(comps, name, "body")]
        assert len(bodies) >= 2  # the steps and the RK4 stages
        for body in bodies:
            assert _largest_buffer(comps[body]) <= SMALL_BYTES, (flight, body)
