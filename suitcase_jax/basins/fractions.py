"""Basin fractions with confidence: Monte-Carlo sampling of initial conditions.

At every point of the swept parameters (the Params axes of a sweep config, e.g. the speed v)
initial conditions (beta0, omega0, psi0 or chi0) are drawn from a declared distribution, run to
their outcomes, and the share of each outcome is reported with a binomial confidence interval
(Wilson score, or Clopper-Pearson).  Samples are drawn in rounds; a point stops when the
half-width of every outcome's interval is at most the requested one, or at `max_samples`.

Reproducibility: each parameter point has its own numpy Generator, spawned from one
`SeedSequence(seed)` (the seed is recorded in the results file), and every sample consumes the
same uniforms whatever the round size: the samples of a point are the same sequence for any
`round_size`, and do not depend on which other points are still sampling.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import batch
from ..errors import UserError, parse_assignment
from ..io.hdf5 import provenance, sync_file
from ..io.lock import output_lock
from ..io.paths import check_output_path, os_cause
from ..model.params import FIELDS, Params
from ..outcomes import OUTCOMES, STABLE
from ..schema import long_name_of, units_of
from ..sweep.config import read_toml, resolve_config

INTERVALS = ("wilson", "clopper-pearson")
SAMPLING_KEYS = (
    "seed",
    "halfwidth",
    "confidence",
    "interval",
    "round_size",
    "max_samples",
    "beta0",
    "omega0",
    "psi0",
    "chi0",
)
VAR_KEYS = ("dist", "low", "high", "mean", "std")
DISTS = ("fixed", "uniform", "normal")
FILE_FORMAT = "suitcase_jax.fractions/1"


# --------------------------------------------------------------------------- intervals
def _z(confidence: float) -> float:
    from scipy.special import ndtri

    return float(ndtri(0.5 + confidence / 2.0))


def wilson(k, n, confidence: float = 0.95):
    """Wilson score interval (lower, upper) for k successes in n trials (arrays broadcast).
    n = 0 gives (0, 1)."""
    k = np.asarray(k, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    z = _z(confidence)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = np.where(n > 0, k / n, 0.5)
        nn = np.where(n > 0, n, 1.0)
        den = 1.0 + z * z / nn
        centre = (p + z * z / (2 * nn)) / den
        half = z / den * np.sqrt(p * (1 - p) / nn + z * z / (4 * nn * nn))
    lo = np.where(n > 0, np.clip(centre - half, 0.0, 1.0), 0.0)
    hi = np.where(n > 0, np.clip(centre + half, 0.0, 1.0), 1.0)
    return lo, hi


def clopper_pearson(k, n, confidence: float = 0.95):
    """Exact (Clopper-Pearson) interval (lower, upper); conservative.  n = 0 gives (0, 1)."""
    from scipy.special import betaincinv

    k = np.asarray(k, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    a = (1.0 - confidence) / 2.0
    with np.errstate(invalid="ignore", divide="ignore"):
        lo = np.where(k > 0, betaincinv(k, n - k + 1, a), 0.0)
        hi = np.where(k < n, betaincinv(k + 1, n - k, 1 - a), 1.0)
    lo = np.where(n > 0, np.nan_to_num(lo), 0.0)
    hi = np.where(n > 0, np.nan_to_num(hi, nan=1.0), 1.0)
    return lo, hi


def interval(k, n, confidence: float = 0.95, method: str = "wilson"):
    if method == "wilson":
        return wilson(k, n, confidence)
    if method == "clopper-pearson":
        return clopper_pearson(k, n, confidence)
    raise UserError(f"unknown interval {method!r}; use one of {', '.join(INTERVALS)}")


# --------------------------------------------------------------------------- sampling spec
@dataclasses.dataclass(frozen=True)
class Variable:
    """One sampled initial condition: fixed (value), uniform (low, high) or normal (mean, std,
    optionally truncated to [low, high])."""

    name: str
    dist: str
    value: float = math.nan
    low: float = -math.inf
    high: float = math.inf
    mean: float = math.nan
    std: float = math.nan

    def transform(self, u: np.ndarray) -> np.ndarray:
        """Samples from uniforms u in [0, 1) (one uniform per sample, whatever the dist)."""
        if self.dist == "fixed":
            return np.full(u.shape, self.value)
        if self.dist == "uniform":
            return self.low + (self.high - self.low) * u
        from scipy.special import ndtr, ndtri

        a = ndtr((self.low - self.mean) / self.std) if math.isfinite(self.low) else 0.0
        b = ndtr((self.high - self.mean) / self.std) if math.isfinite(self.high) else 1.0
        q = np.clip(a + (b - a) * u, 1e-300, 1 - 1e-16)
        return np.clip(self.mean + self.std * ndtri(q), self.low, self.high)

    def to_dict(self) -> dict[str, Any]:
        if self.dist == "fixed":
            return {"dist": "fixed", "value": self.value}
        if self.dist == "uniform":
            return {"dist": "uniform", "low": self.low, "high": self.high}
        d = {"dist": "normal", "mean": self.mean, "std": self.std}
        if math.isfinite(self.low):
            d["low"] = self.low
        if math.isfinite(self.high):
            d["high"] = self.high
        return d


@dataclasses.dataclass(frozen=True)
class Sampling:
    variables: tuple[Variable, ...]  # beta0, omega0, and psi0 or chi0, in that order
    seed: int
    halfwidth: float = 0.01
    confidence: float = 0.95
    interval: str = "wilson"
    round_size: int = 1024
    max_samples: int = 100_000

    @property
    def angle_given(self) -> str:
        return self.variables[2].name

    def draw(self, rng: np.random.Generator, k: int) -> dict[str, np.ndarray]:
        """k samples: {name: (k,)}.  Consumes k x 3 uniforms, row by row (a sample's three
        numbers are consecutive), so that rounds of any size give the same sequence."""
        u = rng.random((k, len(self.variables)))
        return {v.name: v.transform(u[:, j]) for j, v in enumerate(self.variables)}

    def to_dict(self) -> dict[str, Any]:
        return {
            "seed": self.seed,
            "halfwidth": self.halfwidth,
            "confidence": self.confidence,
            "interval": self.interval,
            "round_size": self.round_size,
            "max_samples": self.max_samples,
            "distribution": {v.name: v.to_dict() for v in self.variables},
        }


def _num(key: str, x: Any) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
        raise UserError(f"sampling: {key} = {x!r} must be a finite number")
    return float(x)


def _posint(key: str, x: Any) -> int:
    if isinstance(x, bool) or not isinstance(x, int) or x < 1:
        raise UserError(f"sampling: {key} = {x!r} must be a positive integer")
    return int(x)


def parse_variable(name: str, spec: Any) -> Variable:
    key = f"sampling.{name}"
    if not isinstance(spec, dict):
        return Variable(name=name, dist="fixed", value=_num(key, spec))
    for k in spec:
        if k not in VAR_KEYS:
            raise UserError(
                f"sampling: unknown key {key}.{k} = {spec[k]!r}; known: "
                f"{', '.join(VAR_KEYS)} (uniform: low, high; normal: mean, std "
                "and optional low, high)"
            )
    dist = spec.get("dist", "normal" if ("mean" in spec or "std" in spec) else "uniform")
    if dist not in ("uniform", "normal"):
        raise UserError(
            f"sampling: {key}.dist = {dist!r} must be uniform or normal "
            "(a fixed value is a plain number)"
        )
    if dist == "uniform":
        extra = [k for k in ("mean", "std") if k in spec]
        if extra:
            raise UserError(
                f"sampling: {key}.{extra[0]} = {spec[extra[0]]!r} does not belong "
                "to a uniform distribution (low, high)"
            )
        for k in ("low", "high"):
            if k not in spec:
                raise UserError(
                    f"sampling: {key} (uniform) needs low and high; {key}.{k} is missing"
                )
        low, high = _num(f"{key}.low", spec["low"]), _num(f"{key}.high", spec["high"])
        if not low < high:
            raise UserError(
                f"sampling: {key}.low = {low:g} must be less than {key}.high = {high:g}"
            )
        return Variable(name=name, dist="uniform", low=low, high=high)
    for k in ("mean", "std"):
        if k not in spec:
            raise UserError(f"sampling: {key} (normal) needs mean and std; {key}.{k} is missing")
    mean, std = _num(f"{key}.mean", spec["mean"]), _num(f"{key}.std", spec["std"])
    if not std > 0:
        raise UserError(f"sampling: {key}.std = {std:g} must be positive")
    low = _num(f"{key}.low", spec["low"]) if "low" in spec else -math.inf
    high = _num(f"{key}.high", spec["high"]) if "high" in spec else math.inf
    if not low < high:
        raise UserError(f"sampling: {key}.low = {low:g} must be less than {key}.high = {high:g}")
    return Variable(name=name, dist="normal", low=low, high=high, mean=mean, std=std)


def parse_sampling(table: Mapping[str, Any] | None, cfg, **overrides: Any) -> Sampling:
    """The `[sampling]` table of a config (plus CLI overrides such as halfwidth=0.01).

    An initial condition that the table does not mention is taken from the sweep config: a fixed
    value stays fixed, an axis of the config (e.g. axes.beta0) becomes a uniform distribution
    over the axis' range.  Without a seed a fresh one is drawn (and recorded).
    """
    table = dict(table or {})
    if not isinstance(table, dict):
        raise UserError(f"config: [sampling] must be a table, got {table!r}")
    table.update({k: v for k, v in overrides.items() if v is not None})
    for k in table:
        if k not in SAMPLING_KEYS:
            raise UserError(
                f"sampling: unknown key sampling.{k} = {table[k]!r}; known: "
                f"{', '.join(SAMPLING_KEYS)}"
            )
    if "psi0" in table and "chi0" in table:
        raise UserError("sampling: sampling.psi0 and sampling.chi0 are both given: give one")
    angle = "chi0" if "chi0" in table else "psi0" if "psi0" in table else cfg.angle_given
    axes = {a.name: a for a in cfg.axes}
    variables = []
    for name in ("beta0", "omega0", angle):
        if name in table:
            variables.append(parse_variable(name, table[name]))
        elif name in axes:
            vals = axes[name].values
            variables.append(
                Variable(name=name, dist="uniform", low=float(vals.min()), high=float(vals.max()))
            )
        elif name in cfg.initial:
            variables.append(Variable(name=name, dist="fixed", value=float(cfg.initial[name])))
        else:
            variables.append(Variable(name=name, dist="fixed", value=0.0))
    if "seed" in table:
        seed = table["seed"]
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise UserError(f"sampling: seed = {seed!r} must be a non-negative integer")
    else:
        entropy = np.random.SeedSequence().entropy  # an int when none is given
        assert isinstance(entropy, int)
        seed = entropy % (2**63)
    hw = _num("halfwidth", table.get("halfwidth", 0.01))
    if not 0 < hw < 0.5:
        raise UserError(f"sampling: halfwidth = {hw:g} must be in (0, 0.5)")
    conf = _num("confidence", table.get("confidence", 0.95))
    if not 0 < conf < 1:
        raise UserError(f"sampling: confidence = {conf:g} must be in (0, 1)")
    method = table.get("interval", "wilson")
    if method not in INTERVALS:
        raise UserError(f"sampling: interval = {method!r} must be one of {', '.join(INTERVALS)}")
    rs = _posint("round_size", table.get("round_size", 1024))
    mx = _posint("max_samples", table.get("max_samples", 100_000))
    return Sampling(
        variables=tuple(variables),
        seed=int(seed),
        halfwidth=hw,
        confidence=conf,
        interval=method,
        round_size=rs,
        max_samples=mx,
    )


def fraction_points(cfg) -> tuple[list, list[dict[str, Any]]]:
    """The swept parameter points of a sweep config: (parameter axes, [{name: value}] in C
    order).  Initial-condition axes are not points (they are what is sampled)."""
    axes = [a for a in cfg.axes if a.name in FIELDS]
    if not axes:
        return [], [{}]
    grids = np.meshgrid(*[a.values for a in axes], indexing="ij")
    flat = [g.ravel() for g in grids]
    return axes, [
        {a.name: flat[j][i].item() for j, a in enumerate(axes)} for i in range(flat[0].size)
    ]


# --------------------------------------------------------------------------- the loop
@dataclasses.dataclass
class FractionsResult:
    axes: list  # the parameter axes (sweep.config.Axis)
    points: list[dict[str, Any]]  # parameter values of each point
    counts: np.ndarray  # (points, len(OUTCOMES)) int64
    n: np.ndarray  # (points,) samples run
    rounds: np.ndarray  # (points,) rounds run
    converged: np.ndarray  # (points,) bool: the half-width was reached
    samples: dict[str, np.ndarray]  # flat per sample: point, beta0, omega0, angle, outcome, ...
    sampling: Sampling
    wall_s: float
    engine_s: float

    def bounds(self):
        """(fraction, lower, upper) arrays (points, outcomes)."""
        s = self.sampling
        n = self.n[:, None]
        lo, hi = interval(self.counts, n, s.confidence, s.interval)
        with np.errstate(invalid="ignore", divide="ignore"):
            frac = np.where(n > 0, self.counts / np.maximum(n, 1), np.nan)
        return frac, lo, hi


def max_halfwidth(counts: np.ndarray, n: np.ndarray, sampling: Sampling) -> np.ndarray:
    """Per point, the largest half-width (upper - lower) / 2 over the outcome classes."""
    lo, hi = interval(counts, n[:, None], sampling.confidence, sampling.interval)
    return ((hi - lo) / 2.0).max(axis=1)


def run_fractions(
    cfg,
    sampling: Sampling,
    *,
    engine: Callable | None = None,
    progress: Callable[[str], None] | None = None,
    devices=None,
) -> FractionsResult:
    """Sample every parameter point of `cfg` in rounds until its half-width is reached.

    `engine(params, beta0, omega0, angle0, mode=..., batch_size=..., chunk_steps=...,
    devices=..., **{angle_given: angle0})` -> dict with "outcome" (and optionally
    "t_outcome", "max_roll"): `batch.run_batch` by default; tests pass a synthetic one.  One
    engine call per round covers all the points still sampling (the batches stay full).
    """
    if engine is None:
        engine = batch.run_batch  # looked up at the call: tests replace batch.run_batch
    t0 = time.perf_counter()
    axes, points = fraction_points(cfg)
    P = len(points)
    seqs = np.random.SeedSequence(sampling.seed).spawn(P)
    rngs = [np.random.Generator(np.random.PCG64(s)) for s in seqs]
    K = len(OUTCOMES)
    counts = np.zeros((P, K), dtype=np.int64)
    n = np.zeros(P, dtype=np.int64)
    rounds = np.zeros(P, dtype=np.int64)
    converged = np.zeros(P, dtype=bool)
    active = np.ones(P, dtype=bool)
    names = [v.name for v in sampling.variables]
    store: dict[str, list] = {k: [] for k in ("point", *names, "outcome", "t_outcome", "max_roll")}
    engine_s = 0.0
    while active.any():
        idx = np.flatnonzero(active)
        take = np.minimum(sampling.round_size, sampling.max_samples - n[idx])
        draws = [sampling.draw(rngs[i], int(k)) for i, k in zip(idx, take)]
        point = np.repeat(idx, take)
        ic = {nm: np.concatenate([d[nm] for d in draws]) for nm in names}
        fields = dict(cfg.fixed)
        for a in axes:
            fields[a.name] = np.asarray([points[i][a.name] for i in point])
        params = Params(**fields)
        t1 = time.perf_counter()
        res = engine(
            params,
            ic["beta0"],
            ic["omega0"],
            mode=cfg.mode,
            batch_size=cfg.batch_size,
            chunk_steps=cfg.chunk_steps,
            devices=devices,
            **{sampling.angle_given: ic[sampling.angle_given]},
        )
        engine_s += time.perf_counter() - t1
        out = np.asarray(res["outcome"]).astype(np.int64)
        np.add.at(counts, (point, out), 1)
        n[idx] += take
        rounds[idx] += 1
        store["point"].append(point)
        for nm in names:
            store[nm].append(ic[nm])
        store["outcome"].append(out.astype(np.int8))
        for k in ("t_outcome", "max_roll"):
            store[k].append(np.asarray(res.get(k, np.full(out.size, np.nan)), dtype=np.float64))
        hw = max_halfwidth(counts[idx], n[idx], sampling)
        converged[idx] = hw <= sampling.halfwidth
        active[idx] = ~converged[idx] & (n[idx] < sampling.max_samples)
        if progress is not None:
            progress(
                f"round {int(rounds.max())}: {int(n.sum())} samples, "
                f"{int(active.sum())} of {P} points still sampling, "
                f"widest half-width {float(hw.max()):.4f}"
            )
    samples = {k: np.concatenate(v) if v else np.zeros(0) for k, v in store.items()}
    return FractionsResult(
        axes=axes,
        points=points,
        counts=counts,
        n=n,
        rounds=rounds,
        converged=converged,
        samples=samples,
        sampling=sampling,
        wall_s=time.perf_counter() - t0,
        engine_s=engine_s,
    )


# --------------------------------------------------------------------------- file
def to_dataset(res: FractionsResult, cfg=None):
    """The result as an xarray Dataset (dims: the parameter axes, `outcome`, `sample`)."""
    import xarray as xr

    shape = tuple(a.size for a in res.axes)
    dims = tuple(a.name for a in res.axes)
    frac, lo, hi = res.bounds()
    K = len(OUTCOMES)

    def grid(a, extra=()):
        return a.reshape(shape + tuple(extra))

    coords: dict[str, tuple] = {
        a.name: (a.name, a.values, {"units": units_of(a.name), "long_name": long_name_of(a.name)})
        for a in res.axes
    }
    coords["outcome"] = ("outcome", np.array(OUTCOMES, dtype=object))
    od = dims + ("outcome",)
    data: dict[str, tuple] = {
        "count": (od, grid(res.counts, (K,)), {"long_name": "samples ending in the outcome"}),
        "fraction": (od, grid(frac, (K,)), {"long_name": "outcome fraction", "units": "1"}),
        "lower": (od, grid(lo, (K,)), {"long_name": "lower confidence bound", "units": "1"}),
        "upper": (od, grid(hi, (K,)), {"long_name": "upper confidence bound", "units": "1"}),
        "n_samples": (dims, grid(res.n), {"long_name": "samples run"}),
        "rounds": (dims, grid(res.rounds), {"long_name": "sampling rounds run"}),
        "converged": (
            dims,
            grid(res.converged.astype(np.int8)),
            {"long_name": "requested half-width reached (1) or max_samples hit (0)"},
        ),
    }
    s = res.samples
    names = [v.name for v in res.sampling.variables]
    data["sample_point"] = (
        "sample",
        s["point"].astype(np.int64),
        {"long_name": "flat (C-order) index of the sample's parameter point"},
    )
    for nm in names:
        data[f"sample_{nm}"] = ("sample", s[nm], {"units": units_of(nm)})
    data["sample_outcome"] = (
        "sample",
        s["outcome"].astype(np.int8),
        {"flag_values": np.arange(K, dtype=np.int8), "flag_meanings": " ".join(OUTCOMES)},
    )
    data["sample_t_outcome"] = ("sample", s["t_outcome"], {"units": "s"})
    data["sample_max_roll"] = ("sample", s["max_roll"], {"units": "rad"})
    ds = xr.Dataset(data, coords=coords)
    attrs = {
        "file_format": FILE_FORMAT,
        "title": "basin fractions with confidence intervals (suitcase_jax)",
        "sampling_json": json.dumps(res.sampling.to_dict(), sort_keys=True),
        "seed": str(res.sampling.seed),
        "interval": res.sampling.interval,
        "confidence": res.sampling.confidence,
        "halfwidth_target": res.sampling.halfwidth,
        "wall_s": res.wall_s,
        "engine_s": res.engine_s,
        "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    if cfg is not None:
        attrs["config_json"] = json.dumps(cfg.resolved, sort_keys=True)
        attrs["mode"] = cfg.mode
    for k, v in provenance().items():
        attrs[k] = v.item() if isinstance(v, np.generic) else v
    ds.attrs.update(attrs)
    return ds


def write_fractions(path: str | Path, ds, *, force: bool = False) -> Path:
    """Write `ds` to `path` (netCDF-4 via h5netcdf): into PATH.partial, renamed at the end, so
    that a failure leaves no half-written file under the final name; under the output's lock
    (`io.lock.output_lock`; re-entered when the caller holds it).  A disk error is one
    `UserError` naming the file and the cause, and leaves nothing."""
    path = check_output_path(path, "output", make_parents=True)
    if path.name.endswith(".partial"):
        raise UserError(f"output path {str(path)!r} must not end in .partial")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(
            f"cannot make the output folder {str(path.parent)!r}: {os_cause(exc)}"
        ) from None
    with output_lock(path):
        if path.exists() and not force:
            raise UserError(f"output {str(path)!r} exists: use --force to overwrite it")
        tmp = path.with_name(path.name + ".partial")
        try:
            if os.path.lexists(tmp):  # a killed writer's leftover, under the lock
                tmp.unlink()
            ds.to_netcdf(tmp, engine="h5netcdf", invalid_netcdf=True)
            sync_file(tmp)
            os.replace(tmp, path)
        except OSError as exc:
            raise UserError(
                f"cannot write {str(tmp)!r}: {os_cause(exc)}; nothing was kept"
            ) from None
        finally:
            if os.path.lexists(tmp):
                with contextlib.suppress(OSError):
                    tmp.unlink()
    return path


def open_fractions(path: str | Path):
    import xarray as xr

    return xr.load_dataset(path, engine="h5netcdf")


# --------------------------------------------------------------------------- plot
def plot_fractions(ds, along: str | None = None, *, outcomes=("stable",), ax=None, colors=None):
    """Fractions with their confidence bands against one parameter axis; returns the Axes.

    A second parameter axis gives one line (and band) per value of it."""
    import matplotlib.pyplot as plt

    # lazy: suitcase_jax.plot imports matplotlib (+0.15 s on 1.35 s, python -X importtime)
    from ..plot.colors import BOUNDARY_CYCLE

    dims = [d for d in ds["fraction"].dims if d != "outcome"]
    if along is None:
        if not dims:
            raise UserError("the fractions file has no parameter axis to plot against")
        along = dims[0]
    if along not in dims:
        raise UserError(
            f"axis {along!r} is not in the fractions file; axes: {', '.join(dims) or '(none)'}"
        )
    others = [d for d in dims if d != along]
    if len(others) > 1:
        raise UserError(
            f"plot_fractions draws one line per value of at most one other axis; "
            f"the file has {', '.join(others)} besides {along}"
        )
    for o in outcomes:
        if o not in list(ds["outcome"].values):
            raise UserError(f"unknown outcome {o!r}; known: {', '.join(OUTCOMES)}")
    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
    colors = list(colors or BOUNDARY_CYCLE)
    x = ds[along].values
    lines = []
    for o in outcomes:
        sub = ds.sel(outcome=o)
        if others:
            for val in ds[others[0]].values:
                lines.append((f"{o}, {others[0]} = {val:g}", sub.sel({others[0]: val})))
        else:
            lines.append((o, sub))
    hw = float(ds.attrs.get("halfwidth_target", np.nan))
    conf = float(ds.attrs.get("confidence", 0.95))
    for i, (label, sub) in enumerate(lines):
        c = colors[i % len(colors)]
        ax.fill_between(x, sub["lower"].values, sub["upper"].values, color=c, alpha=0.25, lw=0)
        ax.plot(x, sub["fraction"].values, "o-", ms=4, color=c, label=label)
    units = ds[along].attrs.get("units", "")
    ax.set_xlabel(f"{along} [{units}]" if units else along)
    ax.set_ylabel("fraction of sampled starts")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_title(
        f"{int(conf * 100)}% {ds.attrs.get('interval', 'wilson')} bands"
        + (f", target half-width {hw:g}" if math.isfinite(hw) else ""),
        fontsize=9,
    )
    ax.legend(fontsize="small")
    return ax


def format_table(ds) -> str:
    """One line per parameter point: n, stable fraction and its interval, converged."""
    dims = [d for d in ds["fraction"].dims if d != "outcome"]
    st = ds.sel(outcome=OUTCOMES[STABLE])
    lines = [f"{' '.join(f'{d:>8}' for d in dims)} {'n':>7} {'stable':>7}  interval"]
    flat = st.stack(pt=dims) if dims else st.expand_dims(pt=[0])
    for i in range(flat.sizes["pt"]):
        r = flat.isel(pt=i)
        vals = " ".join(f"{float(r[d]):8.4g}" for d in dims)
        conv = "" if int(r["converged"]) else "  (max_samples reached)"
        lines.append(
            f"{vals} {int(r['n_samples']):7d} {float(r['fraction']):7.4f}  "
            f"[{float(r['lower']):.4f}, {float(r['upper']):.4f}]{conv}"
        )
    return "\n".join(lines)


# --------------------------------------------------------------------------- config
def load_fractions_config(
    path: str | Path,
    overrides: list[str] | None = None,
    out: str | Path | None = None,
    **sampling_overrides: Any,
):
    """A sweep config with a `[sampling]` table: (SweepConfig, Sampling).

    ``--set`` overrides that start with ``sampling.`` go to the sampling table, the others to
    the sweep config.  An initial condition given only in [sampling] needs no [initial] entry.
    """
    raw = read_toml(path)
    table = raw.pop("sampling", {})
    if not isinstance(table, dict):
        raise UserError(f"config: [sampling] must be a table, got {table!r}")
    table = dict(table)
    rest = []
    for item in overrides or []:
        k, v = parse_assignment(item)
        if k.startswith("sampling."):
            parts = k.split(".")[1:]
            node = table
            for p in parts[:-1]:
                node = node.setdefault(p, {})
                if not isinstance(node, dict):
                    raise UserError(f"bad override key {k!r}: {p!r} is not a table")
            node[parts[-1]] = v
        else:
            rest.append(item)
    initial = raw.setdefault("initial", {})
    axes = raw.get("axes", {})
    if (
        isinstance(initial, dict)
        and "beta0" in table
        and "beta0" not in initial
        and not (isinstance(axes, dict) and "beta0" in axes)
    ):
        initial["beta0"] = 0.0  # sampled: the sweep config only needs a placeholder
    cfg = resolve_config(raw, rest, default_name=Path(path).stem, out=out)
    return cfg, parse_sampling(table, cfg, **sampling_overrides)
