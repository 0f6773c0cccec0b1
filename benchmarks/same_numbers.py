"""Bit identity of the engine across a refactor: every result field of three fixed workloads.

    python benchmarks/same_numbers.py --save BEFORE.npz        # on the parent checkout
    python benchmarks/same_numbers.py --against BEFORE.npz     # on the changed checkout

(run a parent checkout with its source first on the path, e.g. a git worktree and
``PYTHONPATH=/path/to/worktree``).  The workloads:

- the 64 x 64 Fig. 9 map (v 0.5-3 m/s x beta0 -0.45..-0.05 rad, t_end 10 s, dt 1 ms), every
  field of `run_batch`'s result (outcome, t_outcome, counters, maxima, time in state, ...);
- a 96-lane batch whose lanes differ in every swept input at once (beta0, Omega0, psi0, v, e, f,
  zeta, h) in the four-state model and in the three-state variant (flight=False), started in L,
  R and B;
- `simulate` of three trajectories (a capture-and-stable one, an overturning one, a rocking one
  of the three-state variant), every scalar of its result, every history array and the event
  log.

`--against` compares field by field with `np.array_equal(..., equal_nan=True)` (bit for bit for
finite values) and prints the first differences; exit status 1 if anything differs.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

FIG9 = dict(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2, dt=1e-3, zeta=0.5)


def workloads():
    import suitcase_jax as sj

    out: dict[str, np.ndarray] = {}
    n = 64
    V, B = np.meshgrid(np.linspace(0.5, 3.0, n), np.linspace(-0.45, -0.05, n), indexing="ij")
    p = sj.Params(**FIG9, t_end=10.0).replace(v=V.ravel())
    res = sj.run_batch(p, B.ravel(), 0.0, chi0=0.0, batch_size=1024)
    out.update({f"map/{k}": np.asarray(v) for k, v in res.items()})

    rng = np.random.default_rng(28)
    m = 96
    for flight in (True, False):
        for mode in ("L", "R", "B"):
            q = sj.Params(**FIG9, t_end=4.0, flight=flight).replace(
                v=rng.uniform(0.6, 2.8, m),
                e=rng.uniform(0.10, 0.16, m),
                f=rng.uniform(0.03, 0.09, m),
                zeta=rng.uniform(0.2, 0.8, m),
                h=rng.uniform(0.50, 0.56, m),
            )
            beta = {"L": -1.0, "R": 1.0, "B": 0.0}[mode] * rng.uniform(0.02, 0.4, m)
            omega = rng.uniform(-2.0, 2.0, m)
            psi = rng.uniform(-0.3, 0.3, m)
            r = sj.run_batch(q, beta, omega, psi, mode=mode, batch_size=32)
            out.update({f"batch/{flight}/{mode}/{k}": np.asarray(v) for k, v in r.items()})

    cases = [
        ("capture", dict(v=1.81151, beta0=-0.12667)),
        ("over", dict(v=2.5, beta0=-0.4)),
        ("three", dict(v=1.2, beta0=-0.3, flight=False)),
    ]
    for name, kw in cases:
        beta0 = kw.pop("beta0")
        s = sj.simulate(sj.Params(**FIG9, t_end=6.0, **kw), "L", beta0, 0.0, chi0=0.0)
        summ = s.summary()
        for k, v in summ.items():
            if k in ("events", "params", "initial"):
                v = json.dumps(v, sort_keys=True, default=float)
                out[f"sim/{name}/{k}"] = np.frombuffer(v.encode(), dtype=np.uint8)
            elif isinstance(v, dict):
                for kk, vv in v.items():
                    out[f"sim/{name}/{k}/{kk}"] = np.asarray(vv)
            elif v is None:
                out[f"sim/{name}/{k}"] = np.asarray(np.nan)
            else:
                out[f"sim/{name}/{k}"] = np.asarray(v)
        for k, v in (s.history or {}).items():
            out[f"sim/{name}/history/{k}"] = np.asarray(v)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--save", help="write the results to this .npz")
    g.add_argument("--against", help="compare with the results in this .npz")
    a = ap.parse_args(argv)
    import suitcase_jax as sj

    sj.configure()
    print(f"suitcase_jax {sj.__version__} from {sj.__file__}")
    out = workloads()
    if a.save:
        np.savez_compressed(a.save, **out)
        print(f"saved {len(out)} arrays to {a.save}")
        return 0
    ref = dict(np.load(a.against))
    bad = []
    for k in sorted(set(ref) | set(out)):
        if k not in ref or k not in out:
            bad.append(f"{k}: only in {'new' if k in out else 'reference'}")
        elif ref[k].shape != out[k].shape or not np.array_equal(
            ref[k], out[k], equal_nan=ref[k].dtype.kind == "f"
        ):
            diff = "shape" if ref[k].shape != out[k].shape else int(np.sum(ref[k] != out[k]))
            bad.append(f"{k}: differs ({diff})")
    n_map = out["map/outcome"].size
    print(
        f"compared {len(out)} arrays (64x64 map: {n_map} cells; 6 x 96-lane batches; "
        f"3 simulate runs): {'ALL BIT-IDENTICAL' if not bad else f'{len(bad)} differ'}"
    )
    for line in bad[:30]:
        print("  " + line)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
