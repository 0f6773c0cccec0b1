"""Step-size study (docs/numerics.md): RK4's order on a smooth stretch, and outcome agreement
between dt and dt/4 on a set of cases over v, beta0, psi0, e, f with flight on and off.

    python benchmarks/step_size_study.py [--dt 1e-3 5e-4] [--cases 40] [--t-end 10]

Prints markdown tables.  Deterministic (seeded case draw).
"""
from __future__ import annotations

import argparse
import math
import platform
import time

import jax
import numpy as np

import suitcase_jax as sj
from suitcase_jax.batch import run_batch

sj.configure()   # this script owns its process: float64, devices, XLA flags

FIG9 = dict(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2, flight=True)
FIG4 = dict(l=1.0, h=0.6, b=0.3, m=10.0, e=0.5, flight=False)


def order_study():
    """State L from beta0 = -0.2 (Fig. 3 suitcase) up to t = 0.12 s, before any contact."""
    T = 0.12
    dts = [4e-3, 2e-3, 1e-3, 5e-4]
    ref = sj.simulate(sj.Params(dt=T / 1920, t_end=T), beta0=-0.2, psi0=0.1).history
    rows = []
    errs = []
    for dt in dts:
        h = sj.simulate(sj.Params(dt=dt, t_end=T), beta0=-0.2, psi0=0.1).history
        assert abs(h["t"][-1] - T) < 1e-12 and h["state"][-1] == 1
        err = max(abs(h[k][-1] - ref[k][-1]) for k in ("beta", "omega", "psi"))
        errs.append(err)
        rows.append((dt, err))
    print("\n### RK4 order (state L, smooth stretch t in [0, 0.12] s)\n")
    print("| dt [s] | max error of (beta, Omega, psi) at t = 0.12 s | observed order |")
    print("|---|---|---|")
    for i, (dt, err) in enumerate(rows):
        order = "" if i == 0 else f"{math.log2(errs[i - 1] / err):.2f}"
        print(f"| {dt:g} | {err:.3e} | {order} |")


def cases(n, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        flight = i % 5 != 4          # 4 of 5 with flight, 1 of 5 the three-state variant
        base = dict(FIG9) if flight else dict(FIG4)
        base["e"] = float(rng.uniform(0.08, 0.3) if flight else rng.uniform(0.3, 0.6))
        base["f"] = float(rng.uniform(0.03, 0.12))
        base["v"] = float(rng.uniform(0.4, 3.0))
        beta0 = -float(rng.uniform(0.03, 0.35 if flight else 0.8))
        psi0 = float(rng.choice([0.0, 0.05, 0.1, -0.1]))
        out.append((base, beta0, psi0))
    return out


def agreement(dt, n_cases, t_end):
    cs = cases(n_cases)
    results = {}
    for d in (dt, dt / 4):
        keys = sorted({k for c in cs for k in c[0]})
        params = sj.Params(**{k: np.array([c[0][k] for c in cs]) for k in keys},
                           dt=d, t_end=t_end)
        b = np.array([c[1] for c in cs])
        s = np.array([c[2] for c in cs])
        t0 = time.perf_counter()
        results[d] = run_batch(params, b, np.zeros_like(b), s, batch_size=64)
        results[d]["wall"] = time.perf_counter() - t0
    a, f = results[dt], results[dt / 4]
    same = a["outcome"] == f["outcome"]
    print(f"\n### Outcomes at dt = {dt:g} s against dt/4 = {dt / 4:g} s "
          f"({n_cases} cases, t_end = {t_end:g} s)\n")
    print("| # | flight | v | beta0 | psi0 | e | f | outcome dt | outcome dt/4 | t dt | t dt/4 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for i, (c, b0, p0) in enumerate(cs):
        print(f"| {i} | {'on' if c['flight'] else 'off'} | {c['v']:.2f} | {b0:.3f} | "
              f"{p0:.2f} | {c['e']:.3f} | {c['f']:.3f} | {sj.OUTCOMES[a['outcome'][i]]} | "
              f"{sj.OUTCOMES[f['outcome'][i]]} | {a['t_outcome'][i]:.4f} | {f['t_outcome'][i]:.4f} |")
    dtt = np.abs(a["t_outcome"] - f["t_outcome"])[same & np.isfinite(a["t_outcome"])]
    print(f"\nagreeing outcomes: {same.sum()} of {same.size}; "
          f"|t_outcome difference| where they agree: median {np.median(dtt):.2e} s, "
          f"max {np.max(dtt):.2e} s; wall {a['wall']:.1f} s (dt) and {f['wall']:.1f} s (dt/4)")
    return same


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--dt", type=float, nargs="+", default=[1e-3])
    ap.add_argument("--cases", type=int, default=40)
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--no-order", action="store_true")
    args = ap.parse_args()
    print(f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
          f"JAX {jax.__version__} on {jax.devices()[0].platform}, x64 "
          f"{jax.config.jax_enable_x64}, suitcase_jax {sj.__version__}")
    if not args.no_order:
        order_study()
    for dt in args.dt:
        agreement(dt, args.cases, args.t_end)


if __name__ == "__main__":
    main()
