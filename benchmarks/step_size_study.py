"""Step-size study (docs/numerics.md): RK4's order on a smooth stretch, outcome agreement
between dt and dt/4 on a set of cases over v, beta0, psi0, e, f with flight on and off, and
the basin's fine structure (loops and filaments of the Fig. 9 map) at dt, dt/2 and dt/4.

    python benchmarks/step_size_study.py [--dt 1e-3 5e-4] [--cases 40] [--t-end 10]
    python benchmarks/step_size_study.py --loops-only      # only the loop and filament cells

Prints markdown tables.  Deterministic (seeded case draw, fixed scan windows).

The loop cells (issue 26): an independent implementation (scipy, exact events) found loop
points of the Fig. 9 suitcase (Omega0 = 0, psi0 = 0) at v = 1.1016, 1.1533, 1.1659 and 1.8342.
A fine local scan (5 speeds 1 mm/s apart around each, |beta0| every 2.5e-4 rad) at the default
step found the loop cells in the windows of LOOP_WINDOWS; the study reruns each window at
dt/2 and dt/4 and reports, per speed, the first unstable |beta0|, the unstable filament above
it and the stable strip above that, and how many cells keep their outcome.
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

sj.configure()  # this script owns its process: float64, devices, XLA flags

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
        flight = i % 5 != 4  # 4 of 5 with flight, 1 of 5 the three-state variant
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
        params = sj.Params(**{k: np.array([c[0][k] for c in cs]) for k in keys}, dt=d, t_end=t_end)
        b = np.array([c[1] for c in cs])
        s = np.array([c[2] for c in cs])
        t0 = time.perf_counter()
        results[d] = run_batch(params, b, np.zeros_like(b), s, batch_size=64)
        results[d]["wall"] = time.perf_counter() - t0
    a, f = results[dt], results[dt / 4]
    same = a["outcome"] == f["outcome"]
    print(
        f"\n### Outcomes at dt = {dt:g} s against dt/4 = {dt / 4:g} s "
        f"({n_cases} cases, t_end = {t_end:g} s)\n"
    )
    print("| # | flight | v | beta0 | psi0 | e | f | outcome dt | outcome dt/4 | t dt | t dt/4 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for i, (c, b0, p0) in enumerate(cs):
        print(
            f"| {i} | {'on' if c['flight'] else 'off'} | {c['v']:.2f} | {b0:.3f} | "
            f"{p0:.2f} | {c['e']:.3f} | {c['f']:.3f} | {sj.OUTCOMES[a['outcome'][i]]} | "
            f"{sj.OUTCOMES[f['outcome'][i]]} | {a['t_outcome'][i]:.4f} | {f['t_outcome'][i]:.4f} |"
        )
    dtt = np.abs(a["t_outcome"] - f["t_outcome"])[same & np.isfinite(a["t_outcome"])]
    print(
        f"\nagreeing outcomes: {same.sum()} of {same.size}; "
        f"|t_outcome difference| where they agree: median {np.median(dtt):.2e} s, "
        f"max {np.max(dtt):.2e} s; wall {a['wall']:.1f} s (dt) and {f['wall']:.1f} s (dt/4)"
    )
    return same


# speed of an independent loop point -> |beta0| window of the local scan (found by a scan of
# |beta0| 0.05-0.36 at 2.5e-4 rad, dt = 1 ms, the engine with the continuous-time capture rule)
LOOP_WINDOWS = {
    1.1016: (0.314, 0.336),
    1.1533: (0.280, 0.300),
    1.1659: (0.277, 0.295),
    1.8342: (0.118, 0.134),
}
LOOP_DV = 1e-3  # m/s between the speeds of a local scan
LOOP_NV = 5  # speeds per local scan
LOOP_DB = 2.5e-4  # rad between the tilts of a local scan


def column_structure(b_abs, stable, unstable):
    """(first unstable |beta0|, filament thickness, stable strip thickness, loop?) of one
    speed's column: the filament is the run of unstable cells from the first one up, the
    strip the run of stable cells right above it (thicknesses in rad, cells x spacing); a
    loop is a stable cell above an unstable one."""
    o = np.argsort(b_abs)
    b, s, u = b_abs[o], stable[o], unstable[o]
    if not u.any():
        return math.inf, 0.0, 0.0, False
    i = int(np.argmax(u))
    j = i + int(np.argmax(~u[i:])) if (~u[i:]).any() else b.size
    k = j + int(np.argmax(~s[j:])) if j < b.size and (~s[j:]).any() else b.size
    step = b[1] - b[0]
    loop = bool(s[i:].any())
    return (
        float(b[i]),
        (j - i) * step,
        ((k - j) * step if loop and j < b.size and s[j] else 0.0),
        loop,
    )


def loop_study(dt, t_end):
    """The loop and filament cells of the Fig. 9 map at dt, dt/2, dt/4 (see the docstring)."""
    V, B, center = [], [], []
    for v0, (lo, hi) in LOOP_WINDOWS.items():
        betas = np.arange(lo, hi + 1e-12, LOOP_DB)
        for v in v0 + LOOP_DV * (np.arange(LOOP_NV) - LOOP_NV // 2):
            V.extend([round(v, 6)] * betas.size)
            B.extend(betas)
            center.extend([v0] * betas.size)
    V, B, center = np.array(V), np.array(B), np.array(center)
    res, walls = {}, {}
    for d in (dt, dt / 2, dt / 4):
        params = sj.Params(
            **{k: v for k, v in FIG9.items() if k != "flight"}, v=V, dt=d, t_end=t_end
        )
        t0 = time.perf_counter()
        res[d] = run_batch(params, -B, np.zeros_like(B), np.zeros_like(B), batch_size=1024)
        walls[d] = time.perf_counter() - t0
    stable_code, over, jack = (sj.OUTCOMES.index(n) for n in ("stable", "overturned", "jackknifed"))
    print(f"\n### Loops and filaments of the Fig. 9 map at dt = {dt:g}, {dt / 2:g}, {dt / 4:g} s\n")
    print(
        f"{LOOP_NV} speeds {LOOP_DV:g} m/s apart around each independent loop point, |beta0| "
        f"every {LOOP_DB:g} rad in the window shown, t_end = {t_end:g} s, Omega0 = psi0 = 0 "
        f"({V.size} trajectories per step; wall {', '.join(f'{walls[d]:.0f}' for d in walls)} s). "
        "Per speed and step: first unstable |beta0| (overturned or jackknifed), the unstable "
        "filament above it and the stable strip above that (rad), and the cells whose "
        "outcome equals the one at dt/4.\n"
    )
    print(
        "| v | window |beta0| | dt | first unstable | filament | stable strip | loop | "
        "cells = dt/4 |"
    )
    print("|---|---|---|---|---|---|---|---|")
    n_loop = {d: 0 for d in res}
    n_cols = 0
    for v in np.unique(V):
        sel = V == v
        c = float(center[sel][0])
        ref = res[dt / 4]["outcome"][sel]
        n_cols += 1
        for d in res:
            oc = res[d]["outcome"][sel]
            first, fil, strip, loop = column_structure(
                B[sel], oc == stable_code, (oc == over) | (oc == jack)
            )
            n_loop[d] += loop
            lo, hi = LOOP_WINDOWS[c]
            print(
                f"| {v:.4f} | {lo:.3f}-{hi:.3f} | {d:g} | {first:.5f} | {fil:.5f} | "
                f"{strip:.5f} | {'yes' if loop else 'no'} | {int((oc == ref).sum())}/"
                f"{oc.size} |"
            )
    ref = res[dt / 4]["outcome"]
    same = {d: int((res[d]["outcome"] == ref).sum()) for d in (dt, dt / 2)}
    print(
        f"\nspeeds with a loop: "
        f"{', '.join(f'{n_loop[d]} of {n_cols} at dt = {d:g}' for d in res)}; cells with the "
        f"outcome of dt/4: {', '.join(f'{same[d]} of {ref.size} at dt = {d:g}' for d in same)}"
    )
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--dt", type=float, nargs="+", default=[1e-3])
    ap.add_argument("--cases", type=int, default=40)
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--no-order", action="store_true")
    ap.add_argument("--no-loops", action="store_true", help="skip the loop and filament cells")
    ap.add_argument("--loops-only", action="store_true", help="only the loop and filament cells")
    args = ap.parse_args()
    print(
        f"machine: {platform.platform()}, {platform.processor() or platform.machine()}, "
        f"JAX {jax.__version__} on {jax.devices()[0].platform}, x64 "
        f"{jax.config.jax_enable_x64}, suitcase_jax {sj.__version__}"
    )
    if not args.loops_only:
        if not args.no_order:
            order_study()
        for dt in args.dt:
            agreement(dt, args.cases, args.t_end)
    if not args.no_loops:
        loop_study(1e-3, args.t_end)


if __name__ == "__main__":
    main()
