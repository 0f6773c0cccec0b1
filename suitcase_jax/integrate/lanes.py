"""Lane rows: each lane's carry and constants packed into one float64 row.

The batch engine moves lanes around (the lanes of one motion state gathered into a block, the
rare lanes that need an event into another, finished lanes replaced by waiting trajectories).
With the per-lane carry packed into a single row of a (lanes, width) array, each such move is
one gather or one scatter instead of one per field.  Integer and boolean fields travel as
float64 (small integers and 0/1 are exact) and are cast back by the unravel functions.

- `Lane`: the integrator's `Carry` (carry.py) plus the state's derivative `f0` and guard vector
  `g0` at the current point (the next step's first RK4 stage and start guards, so the step-end
  RHS is evaluated once per step, not three times).
- constants: `(Params, Derived)` of the lane.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..model.derived import derive
from ..model.params import Params
from . import xla_cpu
from .carry import Carry
from .events import N_GUARDS
from .initial import state_carry


class Lane(NamedTuple):
    c: Carry
    f0: jnp.ndarray  # (6,) derivative of the state at the current point
    g0: jnp.ndarray  # (N_GUARDS,) guards at the current point


def _raveller(shapes):
    """(flat size, unravel) of `ravel_pytree` for a pytree of these shapes, found abstractly
    (`eval_shape`: no XLA compilation, where zeros and a concrete ravel compiled ~20 tiny
    programs in every process).  The unravel function holds only sizes, shapes and dtypes."""
    out = {}

    def ravel():
        flat, out["unravel"] = ravel_pytree(
            jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)
        )
        return flat

    return jax.eval_shape(ravel).shape[0], out["unravel"]


@functools.cache
def lane_shapes() -> Lane:
    """A lane's fields as shapes and dtypes: those of a fresh carry (`initial.state_carry`,
    which every start returns) and of the cache `lane_cache` returns, f0 (6,) and g0
    (N_GUARDS,) float64 (tests/test_engine.py checks them against a traced start).  No RHS is
    traced: the traced start took ~1.6 s of every process."""
    c = jax.eval_shape(lambda: state_carry(jnp.zeros(6), 1))
    return Lane(
        c, jax.ShapeDtypeStruct((6,), jnp.float64), jax.ShapeDtypeStruct((N_GUARDS,), jnp.float64)
    )


@functools.cache
def _lane_unravel():
    return _raveller(lane_shapes())


@functools.cache
def _const_unravel():
    def example():
        p = jax.tree_util.tree_map(
            lambda a: jnp.asarray(a, dtype=bool if isinstance(a, bool) else jnp.float64), Params()
        )
        return p, derive(p)

    return _raveller(jax.eval_shape(example))


def _named_leaves(tree):
    """(name, leaf) of every leaf of a tree of NamedTuples, by its own field name (a nested
    record's fields flattened in place), in `ravel_pytree`'s order."""
    for name, value in zip(tree._fields, tree):
        if isinstance(value, tuple) and hasattr(value, "_fields"):
            yield from _named_leaves(value)
        else:
            yield name, value


@functools.cache
def lane_columns() -> dict[str, int | slice]:
    """Column (scalar field) or slice (vector field) of every named field of a lane row.

    Names are the fields of `Carry` and of its records `Discrete`, `Outcome`, `Tally`
    (e.g. "status", "mode", "impacts"), and the cache ("f0", "g0"); numpy code reads results
    straight from the rows with them.  The names are unique; nothing may depend on the order
    of the columns.
    """
    out: dict[str, int | slice] = {}
    start = 0
    for name, s in _named_leaves(lane_shapes()):
        assert name not in out, f"lane field name {name!r} twice"
        size = int(np.prod(s.shape, dtype=int))
        out[name] = start if s.shape == () else slice(start, start + size)
        start += size
    assert start == lane_width(), "lane layout and ravel_pytree disagree"
    return out


def lane_width() -> int:
    return _lane_unravel()[0]


def const_width() -> int:
    return _const_unravel()[0]


def pack(tree) -> jnp.ndarray:
    """One lane's pytree (Lane, or (Params, Derived)) -> its float64 row."""
    return ravel_pytree(tree)[0].astype(jnp.float64)


def unpack_lane(row) -> Lane:
    return _lane_unravel()[1](row)


def unpack_const(row):
    """Row -> (Params, Derived)."""
    return _const_unravel()[1](row)


@functools.cache
def _const_pieces(limit: int | None):
    """(pieces, treedef): the constant row cut into pieces of whole leaves, each at most
    `limit` bytes (None: one piece; a list of ((start, stop), unravel of that piece's leaves)),
    and the tree structure of (Params, Derived)."""
    example = jax.eval_shape(lambda: _const_unravel()[1](jnp.zeros(const_width())))
    itemsize = jnp.dtype(jnp.float64).itemsize  # rows are float64 (`pack`)
    pieces: list = []
    group: list = []
    start = stop = 0
    for leaf in jax.tree_util.tree_leaves(example):
        if group and limit is not None and (stop + leaf.size - start) * itemsize > limit:
            pieces.append(((start, stop), _raveller(group)[1]))
            start, group = stop, []
        group.append(leaf)
        stop += leaf.size
    pieces.append(((start, stop), _raveller(group)[1]))
    return pieces, jax.tree_util.tree_structure(example)


def const_pieces(row) -> tuple:
    """A constant row as pieces of at most `xla_cpu.small_bytes()` each (one piece where the
    platform sets no limit; `unpack_const_pieces`)."""
    return tuple(row[a:b] for (a, b), _ in _const_pieces(xla_cpu.small_bytes())[0])


def unpack_const_pieces(pieces):
    """`unpack_const` of the row cut by `const_pieces` (the same leaves, the same values): a
    computation that takes the pieces keeps every buffer small."""
    cuts, treedef = _const_pieces(xla_cpu.small_bytes())
    leaves = [leaf for piece, (_, unravel) in zip(pieces, cuts) for leaf in unravel(piece)]
    return jax.tree_util.tree_unflatten(treedef, leaves)
