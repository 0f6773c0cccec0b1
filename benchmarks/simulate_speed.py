"""Speed of `simulate` (one trajectory, recorded step by step) on the Fig. 9 suitcase.

    python benchmarks/simulate_speed.py [--reps 3] [--baseline-src DIR]

Two long trajectories (t_end = 20 s, the v4 defaults), both starts on a basin boundary found by
benchmarks/edge_states.py, so they rock for seconds before they are decided:

- v = 1.5 m/s from beta0 = -0.18651367064734 (the edge start: stable after 7.42 s, mostly in
  the one-wheel states);
- v = 1.0 m/s from beta0 = -0.383074 (near the periodic rocking orbit in state N, on the contact
  springs: flight steps, the costlier class).

For each: the first call (compilation included, in a fresh process), the best of `--reps` warm
calls, the steps taken, and the wall time per simulated second; "20 s" is 20 x that, the time
a 20 s trajectory of the same kind takes.  With `--baseline-src` (a checkout of an older
engine, e.g. a git worktree) the same runs in a subprocess with that source first on the path,
one engine after the other in this session.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
FIG9 = dict(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2, dt=1e-3, t_end=20.0)
CASES = [(1.5, -0.18651367064734), (1.0, -0.383074)]


def measure(reps: int) -> list[dict]:
    """In this process: each case's first call, then `reps` warm calls."""
    import suitcase_jax as sj

    getattr(
        sj, "configure", lambda: None
    )()  # this process owns its JAX (older checkouts: at import)

    out = []
    for v, b0 in CASES:
        p = sj.Params(**FIG9, v=v)
        t0 = time.perf_counter()
        r = sj.simulate(p, "L", b0, 0.0, psi0=0.0)
        first = time.perf_counter() - t0
        warm = []
        for _ in range(reps):
            t0 = time.perf_counter()
            r = sj.simulate(p, "L", b0, 0.0, psi0=0.0)
            warm.append(time.perf_counter() - t0)
        t_sim = float(r.history["t"][-1])
        out.append(
            dict(
                v=v,
                beta0=b0,
                outcome=r.outcome,
                t_sim=t_sim,
                steps=int(r.history["t"].size - 1),
                first=first,
                warm=min(warm),
                per_s=min(warm) / t_sim,
            )
        )
    return out


def measure_subprocess(src: Path, reps: int) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=str(src))
    code = (
        f"import sys, json; sys.path.insert(0, {str(src)!r}); "
        f"sys.path.insert(1, {str(HERE / 'benchmarks')!r}); import simulate_speed as s; "
        f"print('RESULT', json.dumps(s.measure({reps})))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=str(src),
    )
    line = [ln for ln in out.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    return json.loads(line[7:])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3, help="warm calls per case (best is kept)")
    ap.add_argument("--baseline-src", type=Path, help="a checkout of the engine to compare with")
    a = ap.parse_args(argv)
    import jax

    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores; JAX {jax.__version__}; "
        f"{time.strftime('%Y-%m-%d %H:%M')}"
    )
    rows = [("this engine", measure_subprocess(HERE, a.reps))]
    if a.baseline_src:
        rows.append(
            (
                f"baseline {a.baseline_src.name}",
                measure_subprocess(a.baseline_src.resolve(), a.reps),
            )
        )
    print(
        "| engine | v | outcome | simulated s | steps | first call s | warm s | "
        "s per simulated s | 20 s trajectory s |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name, res in rows:
        for r in res:
            print(
                f"| {name} | {r['v']} | {r['outcome']} | {r['t_sim']:.2f} | {r['steps']} | "
                f"{r['first']:.1f} | {r['warm']:.3f} | {r['per_s']:.3f} | "
                f"{20 * r['per_s']:.2f} |"
            )
    if len(rows) == 2:
        for r0, r1 in zip(rows[0][1], rows[1][1]):
            print(f"v = {r0['v']}: baseline / this engine = {r1['warm'] / r0['warm']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
