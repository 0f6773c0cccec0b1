"""Adaptive two-dimensional refinement of a boundary (quadtree), engine-agnostic.

The coarse map is a grid of ``nx0 x ny0`` points on two axes, *across* (x, e.g. v) and *along*
(y, e.g. beta0), repeated over any further axes (the *layers*, refined independently, in the
same engine calls).  Every cell whose known samples disagree in class (stable vs not, by
default) is split into four (two along an axis already at its tolerance), recursively, level by
level, down to the tolerances: the finest lattice has ``(nx0 - 1) * 2**Lx + 1`` by
``(ny0 - 1) * 2**Ly + 1`` points, ``Lx``/``Ly`` the halvings that bring the coarsest spacing of
each axis to its tolerance.  Only the samples near the boundary are computed.

**A level.**  The cells of level ``l`` have their corners on the lattice of level ``l`` and
their nine (or six, four) points of level ``l + 1`` -- corners, edge midpoints, centre --
inside them.  A cell is *mixed* when the known samples among those points (the lattices nest:
every sample computed so far is on the level ``l + 1`` lattice) do not all have one class.
Each *sweep* of a level refines the mixed cells and, with ``pad >= 1``, the cells within
``pad`` cells of them (a ring: it finds filaments and loops that pass between the corners of
the cell next to a mixed one), computing the unknown level ``l + 1`` points of all of them in
**one** classifier call.  The new points lie on the edges of the neighbouring cells, which are
tested again: a sweep is repeated until no cell is newly mixed (the *closure* of the level: a
thin filament that leaves a refined cell through an edge midpoint is followed into the next
cell).  Then the children of the refined cells are the candidate cells of level ``l + 1``.

After the last level, every cell not refined has samples of one class on its whole boundary
and is assumed uniform (the method's one assumption: a feature that no sample of any level
hits, within ``pad`` cells of a mixed cell, is not seen); every class change along a fine
column lies between two samples one fine step apart, and these pairs are the *crossings*.

`QuadtreeResult` keeps every sample (fine-lattice indices, coordinates, outcome, level, call),
every crossing per fine column, and the *loop columns*: columns in which the stable set along
the along axis, read from its first value (the config's ``start``), is not one interval
beginning there (e.g. stable, unstable, stable again, unstable: the paper's "loop").
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from ..errors import UserError
from ..outcomes import STABLE
from .refine import check_tol, is_stable

# evaluate(layer (m,), i (m,), j (m,)) -> outcome codes (m,): fine-lattice indices
Evaluate = Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray]
MAX_FINE_POINTS = 2**62


def levels_for(values: np.ndarray, tol: float) -> int:
    """Halvings of the widest coarse spacing of `values` that bring it to at most `tol`."""
    v = np.asarray(values, dtype=np.float64)
    if v.size < 2:
        return 0
    w = float(np.max(np.abs(np.diff(v))))
    return 0 if w <= tol else int(np.ceil(np.log2(w / tol) - 1e-12))


def fine_coords(coarse: np.ndarray, levels: int, idx) -> np.ndarray:
    """Coordinates of fine-lattice indices `idx` of an axis with coarse values `coarse` refined
    `levels` times (linear between neighbouring coarse values: uneven coarse axes work)."""
    c = np.asarray(coarse, dtype=np.float64)
    idx = np.asarray(idx, dtype=np.int64)
    s = 1 << levels
    k = np.minimum(idx // s, c.size - 1)
    frac = (idx - k * s) / s
    nxt = c[np.minimum(k + 1, c.size - 1)]
    return c[k] + frac * (nxt - c[k])


@dataclasses.dataclass
class LevelStats:
    level: int
    cells_refined: int
    sweeps: int
    points: int  # new samples computed by this level


@dataclasses.dataclass
class QuadtreeResult:
    """The refinement: samples, crossings along y per fine column, loop columns.

    Samples (``n_samples``): ``layer``, ``i``, ``j`` (fine-lattice indices), ``x``, ``y``
    (coordinates), ``code`` (outcome), ``level`` (0: the coarse map; l + 1: computed by level
    l's refinement), ``call`` (the classifier call that computed it; 0 = the coarse map).

    Crossings (``n``, one per pair of samples one fine step apart along y whose class differs),
    ordered by layer, column, then ascending y: ``c_layer``, ``c_i`` (fine column), ``c_x``,
    ``lo``/``hi`` (the bracket in y, lo < hi, hi - lo = the fine step <= tol_y), ``location``
    (its midpoint), ``outcome_below``/``outcome_above`` (the codes at lo / hi), ``branch``
    (order in its column by ascending y, 0 = first, as `refine.column_brackets`).

    ``loop``: (layer, i) of every loop column (see the module doc); ``n_columns``: the fine
    columns of all layers.
    """

    x_coarse: np.ndarray
    y_coarse: np.ndarray
    levels_x: int
    levels_y: int
    n_layers: int
    layer: np.ndarray
    i: np.ndarray
    j: np.ndarray
    code: np.ndarray
    level: np.ndarray
    call: np.ndarray
    c_layer: np.ndarray
    c_i: np.ndarray
    c_j: np.ndarray  # fine index of the crossing's lower sample along y (index order)
    lo: np.ndarray
    hi: np.ndarray
    outcome_below: np.ndarray
    outcome_above: np.ndarray
    branch: np.ndarray
    loop_layer: np.ndarray
    loop_i: np.ndarray
    stats: list[LevelStats]
    calls: int
    pad: int
    refined: list[np.ndarray] = dataclasses.field(default_factory=list)  # (k, 3) per level

    @property
    def nx(self) -> int:
        return (self.x_coarse.size - 1) * (1 << self.levels_x) + 1

    @property
    def ny(self) -> int:
        return (self.y_coarse.size - 1) * (1 << self.levels_y) + 1

    @property
    def n_samples(self) -> int:
        return int(self.code.size)

    @property
    def n(self) -> int:
        return int(self.lo.size)

    @property
    def n_columns(self) -> int:
        return self.n_layers * self.nx

    @property
    def columns_with_loops(self) -> int:
        return int(self.loop_i.size)

    @property
    def x(self) -> np.ndarray:
        return fine_coords(self.x_coarse, self.levels_x, self.i)

    @property
    def y(self) -> np.ndarray:
        return fine_coords(self.y_coarse, self.levels_y, self.j)

    @property
    def c_x(self) -> np.ndarray:
        return fine_coords(self.x_coarse, self.levels_x, self.c_i)

    @property
    def location(self) -> np.ndarray:
        return 0.5 * (self.lo + self.hi)

    @property
    def step_x(self) -> float:
        return (
            float(np.max(np.abs(np.diff(self.x_coarse)))) / (1 << self.levels_x)
            if self.x_coarse.size > 1
            else 0.0
        )

    @property
    def step_y(self) -> float:
        return float(np.max(np.abs(np.diff(self.y_coarse)))) / (1 << self.levels_y)

    def painted(self, layer: int = 0, stable: Sequence[int] = (STABLE,)) -> np.ndarray:
        """The class of every fine-lattice point of one layer, (nx, ny) int8: 1 stable, 0 not;
        each sample's own class, else the class of the unrefined cell that holds the point
        (uniform by the method's assumption).  For pictures and checks; (nx * ny) bytes."""
        return _paint(self, layer, stable)


def _decode(keys, n1, n2):
    a, r = np.divmod(keys, n1 * n2)
    b, c = np.divmod(r, n2)
    return a, b, c


class _Known:
    """Known samples as sorted fine keys with their codes."""

    def __init__(self):
        self.keys = np.empty(0, np.int64)
        self.codes = np.empty(0, np.int64)
        self.level = np.empty(0, np.int64)
        self.call = np.empty(0, np.int64)

    def lookup(self, keys):
        keys = np.asarray(keys, np.int64)
        pos = np.searchsorted(self.keys, keys)
        pos_c = np.minimum(pos, max(self.keys.size - 1, 0))
        found = (
            (pos < self.keys.size) & (self.keys[pos_c] == keys)
            if self.keys.size
            else np.zeros(keys.shape, bool)
        )
        codes = np.where(found, self.codes[pos_c] if self.keys.size else 0, -1)
        return found, codes

    def add(self, keys, codes, level, call):
        k = np.concatenate([self.keys, keys])
        order = np.argsort(k, kind="stable")
        self.keys = k[order]
        self.codes = np.concatenate([self.codes, codes])[order]
        self.level = np.concatenate([self.level, np.full(keys.size, level)])[order]
        self.call = np.concatenate([self.call, np.full(keys.size, call)])[order]


def check_pad(pad) -> int:
    try:
        p = int(pad)
    except (TypeError, ValueError):
        raise UserError(f"invalid pad={pad!r}: must be 0, 1, 2, ...") from None
    if p != pad or p < 0 or p > 8:
        raise UserError(f"invalid pad={pad!r}: must be an integer from 0 to 8")
    return p


def refine_quadtree(
    evaluate: Evaluate,
    x: np.ndarray,
    y: np.ndarray,
    codes: np.ndarray,
    tol_y: float,
    tol_x: float | None = None,
    *,
    stable: Sequence[int] = (STABLE,),
    pad: int = 1,
    max_sweeps: int = 1000,
    on_call: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, int], None]
    | None = None,
    log: Callable[[str], None] | None = None,
) -> QuadtreeResult:
    """Refine the class boundaries of the coarse maps `codes` (n_layers, nx0, ny0) (or
    (nx0, ny0): one layer) on coarse axes `x` (nx0,), `y` (ny0,), as the module doc says.

    ``evaluate(layer, i, j) -> codes`` classifies fine-lattice points (indices; see
    `fine_coords`), once per sweep with all of that sweep's new points.  ``tol_x`` defaults to
    the spacing that the same number of levels as y gives (a square quadtree in index space).
    ``on_call(layer, i, j, codes, level, call)`` runs after each call (to record it).
    """
    tol_y = check_tol(tol_y)
    pad = check_pad(pad)
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    codes = np.asarray(codes)
    if codes.ndim == 2:
        codes = codes[None]
    if codes.ndim != 3 or codes.shape[1:] != (x.size, y.size):
        raise UserError(
            f"coarse map of shape {codes.shape} does not match its axes ({x.size}, {y.size})"
        )
    if y.size < 2 or x.size < 2:
        raise UserError(
            f"the coarse map has {x.size} x {y.size} values; the quadtree needs at "
            "least 2 along each axis"
        )
    nl, nx0, ny0 = codes.shape
    ly = levels_for(y, tol_y)
    if tol_x is None:
        lx = ly
    else:
        lx = levels_for(x, check_tol(tol_x))
    nx = (nx0 - 1) * (1 << lx) + 1
    ny = (ny0 - 1) * (1 << ly) + 1
    if float(nl) * nx * ny >= MAX_FINE_POINTS:
        raise UserError(
            f"the fine lattice ({nl} x {nx} x {ny}) is too large: use a larger tolerance"
        )
    cls_stable = np.atleast_1d(np.asarray(stable)).ravel()

    def klass(c):
        return is_stable(c, cls_stable).astype(np.int8)

    known = _Known()
    # level 0: the coarse map (negative codes = not computed: such points stay unknown)
    L, Ii, Jj = np.meshgrid(
        np.arange(nl), np.arange(nx0) << lx, np.arange(ny0) << ly, indexing="ij"
    )
    keys0 = ((L * nx + Ii) * ny + Jj).ravel()
    c0 = codes.reshape(-1).astype(np.int64)
    ok = c0 >= 0
    known.add(keys0[ok], c0[ok], 0, 0)
    calls = 0
    stats: list[LevelStats] = []
    refined_cells: list[np.ndarray] = []
    n_levels = max(lx, ly)
    # candidate cells of level 0: every coarse cell; cell keys (layer, ci, cj) per level
    Lc, Ic, Jc = np.meshgrid(np.arange(nl), np.arange(nx0 - 1), np.arange(ny0 - 1), indexing="ij")
    cand = np.stack([Lc.ravel(), Ic.ravel(), Jc.ravel()], 1).astype(np.int64)
    for lev in range(n_levels):
        sx = 1 << max(lx - lev, 0)
        sy = 1 << max(ly - lev, 0)
        ncx, ncy = (nx - 1) // sx, (ny - 1) // sy
        ox = np.array([0, sx // 2, sx]) if sx > 1 else np.array([0, sx])
        oy = np.array([0, sy // 2, sy]) if sy > 1 else np.array([0, sy])
        OX, OY = np.meshgrid(ox, oy, indexing="ij")
        OX, OY = OX.ravel(), OY.ravel()

        def cell_keys(cells):
            return (cells[:, 0] * ncx + cells[:, 1]) * ncy + cells[:, 2]

        def from_keys(k):
            a, b, c = _decode(k, ncx, ncy)
            return np.stack([a, b, c], 1)

        def points_of(cells):
            li = cells[:, 0][:, None]
            pi = cells[:, 1][:, None] * sx + OX[None, :]
            pj = cells[:, 2][:, None] * sy + OY[None, :]
            return (li * nx + pi) * ny + pj

        def mixed(cells):
            if not cells.shape[0]:
                return np.zeros(0, bool)
            found, c = known.lookup(points_of(cells))
            k = np.where(found, klass(np.maximum(c, 0)), -1)
            hi = np.where(found, k, -1).max(axis=1)
            lo = np.where(found, k, 2).min(axis=1)
            return found.any(axis=1) & (hi != lo) & (hi >= 0)

        def dilate(cells, r):
            if not cells.shape[0] or r == 0:
                return cells
            d = np.arange(-r, r + 1)
            DX, DY = np.meshgrid(d, d, indexing="ij")
            out = (
                cells[:, None, :]
                + np.stack([np.zeros(DX.size, np.int64), DX.ravel(), DY.ravel()], 1)[None]
            )
            out = out.reshape(-1, 3)
            inb = (out[:, 1] >= 0) & (out[:, 1] < ncx) & (out[:, 2] >= 0) & (out[:, 2] < ncy)
            return out[inb]

        refined = np.empty(0, np.int64)
        test = cand
        sweeps = 0
        new_points = 0
        while True:
            m = test[mixed(test)]
            grow = dilate(m, pad)
            gk = np.unique(cell_keys(grow)) if grow.shape[0] else np.empty(0, np.int64)
            gk = gk[~np.isin(gk, refined, assume_unique=True)]
            if not gk.size:
                break
            if sweeps >= max_sweeps:
                raise RuntimeError(f"level {lev}: more than {max_sweeps} sweeps")
            refined = np.union1d(refined, gk)
            new = from_keys(gk)
            pk = np.unique(points_of(new).ravel())
            found, _ = known.lookup(pk)
            todo = pk[~found]
            sweeps += 1
            if todo.size:
                calls += 1
                tl, ti, tj = _decode(todo, nx, ny)
                oc = np.asarray(evaluate(tl, ti, tj)).astype(np.int64).reshape(-1)
                if oc.shape != todo.shape:
                    raise RuntimeError(
                        f"evaluate returned {oc.shape[0]} codes for {todo.size} points"
                    )
                known.add(todo, oc, lev + 1, calls)
                new_points += int(todo.size)
                if on_call is not None:
                    on_call(tl, ti, tj, oc, lev + 1, calls)
            nb = dilate(new, 1)
            tk = np.unique(cell_keys(nb)) if nb.shape[0] else np.empty(0, np.int64)
            tk = tk[~np.isin(tk, refined, assume_unique=True)]
            test = from_keys(tk)
        stats.append(LevelStats(lev, int(refined.size), sweeps, new_points))
        refined_cells.append(from_keys(refined))
        if log is not None:
            log(
                f"level {lev + 1}/{n_levels}: {refined.size} cells refined in {sweeps} "
                f"sweeps, {new_points} new trajectories"
            )
        # children of the refined cells: the candidates of the next level
        cells = from_keys(refined)
        fx = 2 if sx > 1 else 1
        fy = 2 if sy > 1 else 1
        kids = [
            np.stack([cells[:, 0], cells[:, 1] * fx + a, cells[:, 2] * fy + b], 1)
            for a in range(fx)
            for b in range(fy)
        ]
        cand = np.concatenate(kids) if kids else cells
    res = _finish(known, x, y, lx, ly, nl, nx, ny, calls, stats, pad, cls_stable)
    res.refined = refined_cells
    return res


def _finish(known: _Known, x, y, lx, ly, nl, nx, ny, calls, stats, pad, stable):
    keys, codes = known.keys, known.codes
    lay, i, j = _decode(keys, nx, ny)
    # crossings: a sample and the one a fine step further along y, classes differing
    nxt = keys + 1
    found, c2 = known.lookup(nxt)
    found &= j + 1 < ny
    differ = found & (is_stable(codes, stable) != is_stable(np.maximum(c2, 0), stable))
    a = np.nonzero(differ)[0]
    cl, ci, cj = lay[a], i[a], j[a]
    ya = fine_coords(y, ly, cj)
    yb = fine_coords(y, ly, cj + 1)
    swap = ya > yb
    lo = np.where(swap, yb, ya)
    hi = np.where(swap, ya, yb)
    below = np.where(swap, c2[a], codes[a])
    above = np.where(swap, codes[a], c2[a])
    start_code = codes[a]  # the code at the lower fine index
    # order: layer, column, ascending y
    order = np.lexsort((lo, ci, cl))
    cl, ci, cj, lo, hi, below, above, start_code = (
        q[order] for q in (cl, ci, cj, lo, hi, below, above, start_code)
    )
    col = cl * nx + ci
    branch = np.zeros(col.size, np.int64)
    if col.size:
        first = np.r_[True, col[1:] != col[:-1]]
        start = np.maximum.accumulate(np.where(first, np.arange(col.size), 0))
        branch = np.arange(col.size) - start
    ll, li = _loop_columns(col, cj, start_code, stable, nx)
    return QuadtreeResult(
        x_coarse=x,
        y_coarse=y,
        levels_x=lx,
        levels_y=ly,
        n_layers=nl,
        layer=lay,
        i=i,
        j=j,
        code=codes,
        level=known.level,
        call=known.call,
        c_layer=cl,
        c_i=ci,
        c_j=cj,
        lo=lo,
        hi=hi,
        outcome_below=below,
        outcome_above=above,
        branch=branch,
        loop_layer=ll,
        loop_i=li,
        stats=stats,
        calls=calls,
        pad=pad,
    )


def _loop_columns(col, cj, code_start_side, stable, nx):
    lc = loop_columns(col, cj, code_start_side, stable)
    return lc // nx, lc % nx


def loop_columns(col, pos, code_start_side, stable: Sequence[int] = (STABLE,)) -> np.ndarray:
    """The loop columns among crossings: ``col`` (n,) the column of each crossing, ``pos`` its
    position along the axis in reading order, ``code_start_side`` the outcome on its side
    towards the axis' first value.  A column is a loop column when its stable set, read from
    the first value, is not one interval starting there: two or more changes, or one change
    from non-stable to stable."""
    col = np.asarray(col, np.int64)
    if not col.size:
        return np.empty(0, np.int64)
    order = np.lexsort((np.asarray(pos), col))
    col, start_code = col[order], np.asarray(code_start_side)[order]
    ucol, first, count = np.unique(col, return_index=True, return_counts=True)
    start_stable = is_stable(start_code[first], stable)
    loop = (count >= 2) | ((count == 1) & ~start_stable)
    return ucol[loop]


def loop_columns_dense(stable_along: np.ndarray) -> np.ndarray:
    """Loop columns of a dense map: ``stable_along`` (..., n) booleans along the axis in the
    order it is read (from its first value); True where the stable set of a column is not one
    interval starting at index 0 (some stable point lies beyond a non-stable one)."""
    s = np.asarray(stable_along, bool)
    seen_unstable = np.logical_or.accumulate(~s, axis=-1)
    return np.any(s[..., 1:] & seen_unstable[..., :-1], axis=-1)


def _paint(res: QuadtreeResult, layer: int, stable) -> np.ndarray:
    """Coarse to fine: every coarse cell takes the class of its first corner, then the children
    of each level's refined cells the class of theirs (a mixed child is refined at the next
    level and painted over), and every sample its own class."""
    nx, ny = res.nx, res.ny
    if float(nx) * ny > 2e8:
        raise UserError(
            f"painting a {nx} x {ny} lattice needs {nx * ny / 1e9:.1f} GB; use a coarser tolerance"
        )
    keys = (res.layer * nx + res.i) * ny + res.j
    order = np.argsort(keys)
    skeys, scls = keys[order], is_stable(res.code[order], stable).astype(np.int8)

    def cls_at(i, j):
        k = (layer * nx + i) * ny + j
        pos = np.minimum(np.searchsorted(skeys, k), skeys.size - 1)
        return np.where(skeys[pos] == k, scls[pos], -1).astype(np.int8)

    out = np.full((nx, ny), -1, np.int8)
    sx0, sy0 = 1 << res.levels_x, 1 << res.levels_y
    ci = np.arange(max(res.x_coarse.size - 1, 1)) * sx0
    cj = np.arange(res.y_coarse.size - 1) * sy0
    CI, CJ = np.meshgrid(ci, cj, indexing="ij")
    _fill(out, CI.ravel(), CJ.ravel(), sx0, sy0, cls_at(CI.ravel(), CJ.ravel()))
    for lev, cells in enumerate(res.refined):
        cells = cells[cells[:, 0] == layer]
        if not cells.shape[0]:
            continue
        sx = 1 << max(res.levels_x - lev, 0)
        sy = 1 << max(res.levels_y - lev, 0)
        fx, fy = (2 if sx > 1 else 1), (2 if sy > 1 else 1)
        kx, ky = sx // fx, sy // fy
        for a in range(fx):
            for b in range(fy):
                i0 = cells[:, 1] * sx + a * kx
                j0 = cells[:, 2] * sy + b * ky
                _fill(out, i0, j0, kx, ky, cls_at(i0, j0))
    m = res.layer == layer
    out[res.i[m], res.j[m]] = is_stable(res.code[m], stable).astype(np.int8)
    return out


def _fill(out, i0, j0, kx, ky, val):
    """out[i0 : i0 + kx + 1, j0 : j0 + ky + 1] = val for every block (clipped to `out`)."""
    nx, ny = out.shape
    for a in range(kx + 1):
        ii = np.minimum(i0 + a, nx - 1)
        for b in range(ky + 1):
            out[ii, np.minimum(j0 + b, ny - 1)] = val
