"""How fractal a basin boundary is: basin entropy, boundary basin entropy, uncertainty exponent.

All measures work on a *label map*: an N-D integer array (here the 2-D outcome map of a sweep)
of class labels 0, 1, ..., with -1 for cells left out (not computed, or of an outcome in no
class).  `labels_from_codes` makes one from outcome codes and a class spec (`parse_classes`):
``stable,unstable`` (stable against every other outcome), ``all`` (every outcome its own
class), or any comma list of outcome names and ``+``-joined groups (``jackknifed,overturned``:
the interface between those two, every other cell left out).

**Basin entropy** (Daza, Wagemakers, Georgeot, Guéry-Odelin, Sanjuán, Sci. Rep. 6, 31416,
2016).  The map is cut into boxes of ``box`` cells along every axis (``box`` x ``box`` cells on a
2-D map; the cells beyond the last whole box are left out).  In box i the class proportions
p_ij (over the box's labelled cells) give the Gibbs entropy S_i = -sum_j p_ij ln p_ij.  The
basin entropy S_b is the mean of S_i over the N boxes that hold a labelled cell, the boundary
basin entropy S_bb the mean over the N_b boxes that hold more than one class (S_b = S_bb N_b / N).
S_bb > ln 2 is a sufficient condition for a fractal boundary (with two classes a smooth
boundary gives boundary boxes with S_i < ln 2 mostly, so S_bb < ln 2).  Both depend on the box
size, which is always stated.  Intervals: bootstrap over the boxes.

**Uncertainty exponent** (Grebogi, McDonald, Ott, Yorke, Phys. Lett. A 99, 415, 1983;
McDonald et al., Physica D 17, 125, 1985).  The fraction f(eps) of pairs of starts at distance
eps that end in different classes scales as eps^alpha, alpha = d - D (d: the dimension of the
space, D: the box dimension of the boundary).  alpha = 1 for a smooth boundary, alpha < 1 for a
fractal one.  On a grid, eps is a whole number of cells along one axis: every pair of labelled
cells (x, x + eps e_a) along the chosen axes counts (pooled over the axes unless one is chosen).
alpha is the slope of log f against log eps by least squares (`scipy.stats.linregress`), with
two intervals: the regression's (t quantile times its standard error; the points of f(eps) are
correlated, so this is too narrow) and a block bootstrap (the map cut into blocks, the pair
counts of resampled blocks refitted; the one to quote).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Sequence

import numpy as np

from ..errors import UserError
from ..outcomes import OUTCOMES, STABLE

LN2 = math.log(2.0)


# --------------------------------------------------------------------------- classes
@dataclasses.dataclass(frozen=True)
class Classes:
    """A class spec resolved to outcome codes: ``names[k]`` and ``codes[k]`` of class k."""

    names: tuple[str, ...]
    codes: tuple[tuple[int, ...], ...]

    @property
    def n(self) -> int:
        return len(self.names)

    def describe(self) -> str:
        return " | ".join(
            f"{n}"
            + (
                f" ({'+'.join(OUTCOMES[c] for c in cs)})"
                if len(cs) > 1 or (len(cs) == 1 and OUTCOMES[cs[0]] != n)
                else ""
            )
            for n, cs in zip(self.names, self.codes)
        )


def parse_classes(
    spec: str | Sequence[str] = "stable,unstable", present: Sequence[int] | None = None
) -> Classes:
    """``"stable,unstable"`` (default), ``"all"`` (each outcome of `present`, or every outcome),
    or a comma list of outcome names, ``+``-joined groups, and ``unstable`` (every outcome
    other than stable)."""
    if isinstance(spec, str):
        text = spec.strip()
        if text == "all":
            got = (
                sorted(set(int(c) for c in present))
                if present is not None
                else list(range(len(OUTCOMES)))
            )
            got = [c for c in got if 0 <= c < len(OUTCOMES)]
            return Classes(tuple(OUTCOMES[c] for c in got), tuple((c,) for c in got))
        items = [s.strip() for s in text.split(",")]
    else:
        items = [str(s).strip() for s in spec]
    if not items or any(not s for s in items):
        raise UserError(
            f"--classes {spec!r}: give a comma list of outcome names (e.g. "
            "stable,unstable or jackknifed,overturned) or 'all'"
        )
    names: list[str] = []
    codes: list[tuple[int, ...]] = []
    used: set[int] = set()
    for item in items:
        if item == "unstable":
            group = [c for c in range(len(OUTCOMES)) if c != STABLE]
        else:
            group = []
            for part in item.split("+"):
                part = part.strip()
                if part not in OUTCOMES:
                    raise UserError(
                        f"--classes: unknown outcome {part!r}; known: "
                        f"{', '.join(OUTCOMES)}, unstable, all"
                    )
                group.append(OUTCOMES.index(part))
        dup = used.intersection(group)
        if dup:
            raise UserError(f"--classes {spec!r}: outcome {OUTCOMES[min(dup)]!r} is in two classes")
        used.update(group)
        names.append(item)
        codes.append(tuple(group))
    if len(names) < 2:
        raise UserError(f"--classes {spec!r}: at least two classes are needed")
    return Classes(tuple(names), tuple(codes))


def labels_from_codes(codes: np.ndarray, classes: Classes) -> np.ndarray:
    """Class labels (int8; -1 for negative codes and outcomes in no class)."""
    codes = np.asarray(codes)
    out = np.full(codes.shape, -1, np.int8)
    for k, cs in enumerate(classes.codes):
        out[np.isin(codes, cs)] = k
    return out


def _check_labels(labels) -> np.ndarray:
    lab = np.asarray(labels)
    if lab.dtype.kind not in "iu" or lab.ndim < 1:
        raise UserError(f"labels must be an integer array, got {lab.dtype} of shape {lab.shape}")
    return lab.astype(np.int64)


# --------------------------------------------------------------------------- basin entropy
@dataclasses.dataclass
class BasinEntropy:
    box: int  # cells per box side
    n_classes: int
    n_boxes: int  # boxes holding a labelled cell
    n_boundary: int  # boxes holding more than one class
    S_b: float
    S_bb: float  # NaN if no box holds two classes
    S_b_ci: tuple[float, float]
    S_bb_ci: tuple[float, float]
    confidence: float

    @property
    def fractal(self) -> bool:
        """The criterion S_bb > ln 2 (sufficient for a fractal boundary)."""
        return bool(self.S_bb > LN2)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["fractal_criterion_S_bb_gt_ln2"] = self.fractal
        return d


def box_entropies(labels, box: int) -> tuple[np.ndarray, np.ndarray]:
    """(S_i, boundary) of every box holding a labelled cell (boxes of `box` cells per axis)."""
    lab = _check_labels(labels)
    box = int(box)
    if box < 1:
        raise UserError(f"box size {box} must be a positive number of cells")
    if any(n < box for n in lab.shape):
        raise UserError(f"box size {box} cells is larger than the map ({lab.shape})")
    trim = tuple(slice(0, (n // box) * box) for n in lab.shape)
    lab = lab[trim]
    shape = []
    for n in lab.shape:
        shape += [n // box, box]
    lab = lab.reshape(shape)
    nd = lab.ndim // 2
    lab = lab.transpose(list(range(0, 2 * nd, 2)) + list(range(1, 2 * nd, 2)))
    lab = lab.reshape(-1, box**nd)  # (boxes, cells per box)
    n_cls = int(lab.max()) + 1 if lab.size and lab.max() >= 0 else 0
    counts = (
        np.stack([(lab == k).sum(axis=1) for k in range(n_cls)], axis=1)
        if n_cls
        else np.zeros((lab.shape[0], 0), int)
    )
    tot = counts.sum(axis=1)
    keep = tot > 0
    p = counts[keep] / tot[keep, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -np.where(p > 0, p * np.log(p), 0.0).sum(axis=1)
    return s, (counts[keep] > 0).sum(axis=1) > 1


def basin_entropy(
    labels, box: int = 5, *, n_boot: int = 2000, confidence: float = 0.95, seed: int = 0
) -> BasinEntropy:
    """S_b and S_bb of a label map with boxes of `box` cells per axis (module doc), with
    bootstrap intervals over the boxes."""
    s, bnd = box_entropies(labels, box)
    lab = _check_labels(labels)
    n_cls = int(len(np.unique(lab[lab >= 0])))
    if not s.size:
        raise UserError("no box holds a labelled cell: nothing to measure")
    S_b = float(s.mean())
    S_bb = float(s[bnd].mean()) if bnd.any() else math.nan
    rng = np.random.default_rng(seed)
    q = ((1 - confidence) / 2, (1 + confidence) / 2)
    idx = rng.integers(0, s.size, size=(n_boot, s.size))
    sb = s[idx].mean(axis=1)
    S_b_ci = (float(np.quantile(sb, q[0])), float(np.quantile(sb, q[1])))
    S_bb_ci = (math.nan, math.nan)
    if bnd.sum() >= 2:
        sbb_pop = s[bnd]
        j = rng.integers(0, sbb_pop.size, size=(n_boot, sbb_pop.size))
        m = sbb_pop[j].mean(axis=1)
        S_bb_ci = (float(np.quantile(m, q[0])), float(np.quantile(m, q[1])))
    return BasinEntropy(
        box=int(box),
        n_classes=n_cls,
        n_boxes=int(s.size),
        n_boundary=int(bnd.sum()),
        S_b=S_b,
        S_bb=S_bb,
        S_b_ci=S_b_ci,
        S_bb_ci=S_bb_ci,
        confidence=confidence,
    )


# --------------------------------------------------------------------------- uncertainty
def default_eps(shape: Sequence[int], n: int = 8, largest: int | None = None) -> np.ndarray:
    """About `n` log-spaced whole cell distances from 1 to `largest` (default: a sixteenth of
    the shortest axis, at least 3: beyond it the fraction saturates on banded maps)."""
    top = largest if largest is not None else max(3, min(shape) // 16)
    return np.unique(np.round(np.geomspace(1, top, n)).astype(int))


def _axes_arg(axes, ndim: int) -> tuple[int, ...]:
    if axes is None:
        return tuple(range(ndim))
    ax = (axes,) if np.ndim(axes) == 0 else tuple(axes)
    for a in ax:
        if not -ndim <= int(a) < ndim:
            raise UserError(f"axis {a} out of range for a {ndim}-D map")
    return tuple(sorted(int(a) % ndim for a in ax))


def pair_counts(labels, eps: Sequence[int], axes=None, *, block: int | None = None):
    """Pairs (x, x + eps e_a) of labelled cells and how many of them end differently.

    Returns (differ, total), each (n_blocks, len(eps)): counts of the pairs whose first cell
    lies in each block (blocks of `block` cells per axis, default the whole map: 1 block).
    """
    lab = _check_labels(labels)
    axes = _axes_arg(axes, lab.ndim)
    eps = [int(e) for e in eps]
    if any(e < 1 for e in eps):
        raise UserError(f"eps {eps}: distances are whole numbers of cells >= 1")
    if block is None:
        bid = np.zeros(lab.shape, np.int64)
        nb = 1
    else:
        b = int(block)
        grid = [np.arange(n) // b for n in lab.shape]
        nbs = [int(g[-1]) + 1 for g in grid]
        mesh = np.meshgrid(*grid, indexing="ij")
        bid = np.ravel_multi_index(mesh, nbs)
        nb = int(np.prod(nbs))
    differ = np.zeros((nb, len(eps)), np.int64)
    total = np.zeros((nb, len(eps)), np.int64)
    for k, e in enumerate(eps):
        for a in axes:
            n = lab.shape[a]
            if e >= n:
                continue
            first = [slice(None)] * lab.ndim
            second = [slice(None)] * lab.ndim
            first[a], second[a] = slice(0, n - e), slice(e, n)
            A, B = lab[tuple(first)], lab[tuple(second)]
            ok = (A >= 0) & (B >= 0)
            d = ok & (A != B)
            ids = bid[tuple(first)]
            total[:, k] += np.bincount(ids[ok], minlength=nb)
            differ[:, k] += np.bincount(ids[d], minlength=nb)
    return differ, total


@dataclasses.dataclass
class Uncertainty:
    eps: np.ndarray  # cells
    f: np.ndarray  # fraction of eps-uncertain pairs
    n_pairs: np.ndarray
    n_differ: np.ndarray
    fit: np.ndarray  # bool: the points the fit used (f > 0)
    alpha: float
    intercept: float
    stderr: float
    r2: float
    ci_regression: tuple[float, float]
    ci_bootstrap: tuple[float, float]
    confidence: float
    axes: tuple[int, ...]
    block: int
    n_blocks: int

    @property
    def fractal(self) -> bool:
        """alpha < 1 with the bootstrap interval below 1."""
        return bool(self.ci_bootstrap[1] < 1)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        for k in ("eps", "f", "n_pairs", "n_differ", "fit"):
            d[k] = np.asarray(d[k]).tolist()
        d["axes"] = list(self.axes)
        return d


def _slopes(logx: np.ndarray, logy: np.ndarray) -> np.ndarray:
    """Least-squares slopes of rows of logy (m, n) on logx (n,)."""
    xm = logx - logx.mean()
    return (logy - logy.mean(axis=1, keepdims=True)) @ xm / (xm @ xm)


def uncertainty_exponent(
    labels,
    eps: Sequence[int] | None = None,
    axes=None,
    *,
    confidence: float = 0.95,
    n_boot: int = 2000,
    block: int | None = None,
    seed: int = 0,
) -> Uncertainty:
    """f(eps) on the label map and the fit f ~ eps^alpha with its intervals (module doc).

    ``axes``: the axes the pairs run along (default all, pooled); ``eps``: cell distances
    (default `default_eps`); ``block``: cells per axis of a bootstrap block (default: an eighth
    of the shortest axis, at least max(eps))."""
    from scipy import stats

    lab = _check_labels(labels)
    e = np.asarray(default_eps(lab.shape) if eps is None else eps, dtype=np.int64)
    if e.size < 3:
        raise UserError(f"eps {e.tolist()}: at least three distances are needed for a fit")
    if np.unique(e).size != e.size:
        raise UserError(f"eps {e.tolist()} has repeated values")
    blk = int(block) if block is not None else max(int(e.max()), min(lab.shape) // 8, 1)
    differ, total = pair_counts(lab, e.tolist(), axes, block=blk)
    d, t = differ.sum(axis=0), total.sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(t > 0, d / np.maximum(t, 1), np.nan)
    use = (d > 0) & (t > 0)
    if use.sum() < 3:
        raise UserError(
            "fewer than three distances with an uncertain pair: the map has no "
            "boundary between the classes to measure"
        )
    lx, ly = np.log(e[use].astype(float)), np.log(f[use])
    reg = stats.linregress(lx, ly)
    tq = stats.t.ppf((1 + confidence) / 2, use.sum() - 2)
    ci_reg = (float(reg.slope - tq * reg.stderr), float(reg.slope + tq * reg.stderr))
    # block bootstrap: resample blocks (with replacement), refit
    keep = total.sum(axis=1) > 0
    D, T = differ[keep][:, use], total[keep][:, use]
    nb = D.shape[0]
    rng = np.random.default_rng(seed)
    w = rng.multinomial(nb, np.full(nb, 1.0 / nb), size=n_boot).astype(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        fb = (w @ D) / (w @ T)
    ok = np.all(fb > 0, axis=1) & np.all(np.isfinite(fb), axis=1)
    q = ((1 - confidence) / 2, (1 + confidence) / 2)
    ci_b = (math.nan, math.nan)
    if ok.sum() >= 10:
        sl = _slopes(lx, np.log(fb[ok]))
        ci_b = (float(np.quantile(sl, q[0])), float(np.quantile(sl, q[1])))
    return Uncertainty(
        eps=e,
        f=f,
        n_pairs=t,
        n_differ=d,
        fit=use,
        alpha=float(reg.slope),
        intercept=float(reg.intercept),
        stderr=float(reg.stderr),
        r2=float(reg.rvalue**2),
        ci_regression=ci_reg,
        ci_bootstrap=ci_b,
        confidence=confidence,
        axes=_axes_arg(axes, lab.ndim),
        block=blk,
        n_blocks=nb,
    )


# --------------------------------------------------------------------------- results files
@dataclasses.dataclass
class LabelMap:
    """A 2-D (or N-D) map read from a results file: labels, the axes and their values."""

    labels: np.ndarray
    codes: np.ndarray
    dims: tuple[str, ...]
    coords: dict[str, np.ndarray]
    classes: Classes
    source: str
    attrs: dict

    def spacing(self, dim: str) -> float:
        c = self.coords[dim]
        return float(np.abs(np.diff(c)).mean()) if c.size > 1 else math.nan


def parse_window(items: Sequence[str] | None) -> dict[str, tuple[float, float]]:
    """``AXIS=LO:HI`` items (either order) -> {axis: (lo, hi)}."""
    out: dict[str, tuple[float, float]] = {}
    for item in items or ():
        name, sep, rng = str(item).partition("=")
        lo, sep2, hi = rng.partition(":")
        try:
            if not (sep and sep2 and name.strip()):
                raise ValueError
            a, b = float(lo), float(hi)
        except ValueError:
            raise UserError(f"--window {item!r}: write AXIS=LO:HI, e.g. v=1.0:2.0") from None
        if not (math.isfinite(a) and math.isfinite(b)) or a == b:
            raise UserError(f"--window {item!r}: LO and HI must be finite and differ")
        if name.strip() in out:
            raise UserError(f"--window {name.strip()!r} given twice")
        out[name.strip()] = (min(a, b), max(a, b))
    return out


def load_label_map(
    path: str | os.PathLike,
    classes: str | Sequence[str] = "stable,unstable",
    window: dict[str, tuple[float, float]] | None = None,
    sel: dict | None = None,
) -> LabelMap:
    """The outcome map of a results file as labels: `sel` fixes axes (AXIS: value), `window`
    cuts ranges of the others; the remaining axes (of more than one value) are the map's."""
    # lazy: suitcase_jax.plot imports matplotlib (+0.15 s on 1.35 s, python -X importtime)
    from ..plot.data import open_results, outcome_codes, select

    ds = open_results(path)
    try:
        if "outcome" not in ds:
            raise UserError(
                f"{os.fspath(path)!r} has no variable 'outcome': not a results file of a sweep"
            )
        da = select(ds["outcome"], sel or {})
        for name, (lo, hi) in (window or {}).items():
            if name not in da.dims:
                raise UserError(
                    f"--window axis {name!r} is not an axis of the map; its axes: "
                    f"{', '.join(map(str, da.dims))}"
                )
            v = np.asarray(da[name].values, float)
            tol = 1e-9 * max(abs(lo), abs(hi), 1.0)
            keep = np.flatnonzero((v >= lo - tol) & (v <= hi + tol))
            if keep.size < 2:
                raise UserError(
                    f"--window {name}={lo:g}:{hi:g} holds {keep.size} value(s) of "
                    f"{name} ({v.min():g} .. {v.max():g}); a map needs two or more"
                )
            da = da.isel({name: keep})
        for d in list(da.dims):
            if da.sizes[d] == 1:
                da = da.isel({d: 0})
        if da.ndim < 1:
            raise UserError("the selection leaves no axis with more than one value")
        codes = outcome_codes(da)
        present = np.unique(codes[codes >= 0])
        cl = classes if isinstance(classes, Classes) else parse_classes(classes, present.tolist())
        labels = labels_from_codes(codes, cl)
        coords = {str(d): np.asarray(da[d].values, float) for d in da.dims}
        attrs = {
            k: ds.attrs[k]
            for k in ("config_sha256", "sweep_name", "suitcase_jax_version", "jax_version")
            if k in ds.attrs
        }
        return LabelMap(
            labels=labels,
            codes=codes,
            dims=tuple(map(str, da.dims)),
            coords=coords,
            classes=cl,
            source=os.fspath(path),
            attrs=attrs,
        )
    finally:
        ds.close()
