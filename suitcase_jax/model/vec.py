"""3-vectors and 3 x 3 matrices as tuples of scalars: the hot path's small linear algebra.

Under `vmap`, a per-lane (3,) or (3, 3) array becomes a (lanes, 3[, 3]) array whose components
are strided, and a `@` becomes a batched `dot` (one tiny matrix product per lane, a fusion
barrier).  With every component a scalar of its own, each one is a contiguous (lanes,) array
after `vmap` and all the arithmetic is elementwise: XLA fuses it into a few loops over the
lanes (measured: ~2.5x faster per flop than the array form on XLA:CPU).  The functions are
also rank-polymorphic: components may be arrays of any common shape.

A vector is `(x, y, z)`; a matrix is a tuple of three rows.
"""

from __future__ import annotations

import jax.numpy as jnp


def v3(a):
    """A (3,) array (or any indexable) -> tuple of its three components."""
    return (a[0], a[1], a[2])


def m3(A):
    """A (3, 3) array (or rows of indexables) -> tuple of rows."""
    return tuple((A[i][0], A[i][1], A[i][2]) for i in range(3))


def arr(v):
    return jnp.stack(v)


def marr(M):
    return jnp.stack([jnp.stack(r) for r in M])


def add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def mv(M, x):
    """M @ x."""
    return (dot(M[0], x), dot(M[1], x), dot(M[2], x))


def col(M, j):
    return (M[0][j], M[1][j], M[2][j])


def mtv(M, x):
    """M.T @ x."""
    return add(add(scale(x[0], M[0]), scale(x[1], M[1])), scale(x[2], M[2]))


def transpose(M):
    return (col(M, 0), col(M, 1), col(M, 2))


def mm(A, B):
    """A @ B."""
    Bt = transpose(B)
    return tuple((dot(r, Bt[0]), dot(r, Bt[1]), dot(r, Bt[2])) for r in A)


def sandwich(Q, A):
    """Q A Q^T (a tensor A given in the body, seen in the world)."""
    return mm(mm(Q, A), transpose(Q))


def where(c, a, b):
    return tuple(jnp.where(c, x, y) for x, y in zip(a, b))


def shared(share, values):
    """`values` (a tuple of scalars, vectors or matrices) that several results use.

    `share` is the caller's: None (the values as they are) or a function of `values` that
    returns them unchanged in number, e.g. one that has them computed once and stored
    (the integrator's compiler seam supplies one, docs/engine.md).  The physics is the same
    whatever it is.
    """
    return values if share is None else share(values)
