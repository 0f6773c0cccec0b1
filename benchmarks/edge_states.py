"""Edge states of the Fig. 9 suitcase at several speeds (issue 10): what the basin boundary holds.

    python benchmarks/edge_states.py                       # the speeds and brackets below
    python benchmarks/edge_states.py --case 2.0:-0.0987:-0.1002 --t-total 10
    python benchmarks/edge_states.py --quick               # one short, coarse track

For each case "v:beta_from:beta_to[:k]", a line of --scan initial tilts from beta_from to beta_to
is classified and the k-th change between a stable and a non-stable neighbour (default 0, the
first) is the start bracket; then the same analysis as notebook 07: bisection of the start to
1e-15, edge tracking (`basins.edge.edge_track`, eps 1e-11, delta 1e-3) for
--t-total seconds of edge trajectory, then

- periodicity on the section "left wheel's contact element released" (`periodicity`);
- the unstable multiplier from the separation of the last pair (`pair_growth`,
  `pair_multiplier`) and from the section during tracking (`section_multiplier`);
- roll and heading ranges, the states and the events over one period (`describe_orbit`).

Prints one line per case and a table; writes results/bench/edge_v{v}.png (the track's roll,
heading and state strip) and .npz (the track) for each case.  Wall time per case is printed.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# v:beta_from:beta_to[:k], ranges around the boundary of the 256 x 256 Fig. 9 map
# (sweeps/fig9_256.toml, the v4 defaults): single boundaries at 1.0, 2.0 and 2.5 m/s, and at
# 1.835 m/s a column with three crossings (a loop of the boundary): its second change.
CASES = ["1.0:-0.30:-0.45", "2.0:-0.05:-0.15", "2.5:-0.01:-0.08", "1.835:-0.110:-0.135:1"]


def scan_bracket(system, v, b_from, b_to, k, n):
    """(beta stable, beta falling, the line's labels) of the k-th label change on the line."""
    betas = np.linspace(b_from, b_to, n)
    labels = np.asarray(system.classify(system.start(betas, 0.0, 0.0)))
    changes = np.flatnonzero(labels[1:] != labels[:-1])
    if k >= changes.size:
        raise SystemExit(
            f"v = {v}: {changes.size} change(s) of outcome on beta0 in "
            f"[{b_from}, {b_to}] ({n} points, labels {labels.tolist()}); "
            f"no change number {k}"
        )
    j = changes[k]
    pair = (betas[j], betas[j + 1]) if labels[j] == 0 else (betas[j + 1], betas[j])
    return pair[0], pair[1], labels


def run_case(
    v: float,
    b_from: float,
    b_to: float,
    k: int,
    t_total: float,
    out: Path,
    quick: bool = False,
    scan: int = 32,
) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import suitcase_jax as sj

    getattr(
        sj, "configure", lambda: None
    )()  # this process owns its JAX (older checkouts: at import)
    from suitcase_jax.basins import edge as E

    t0 = time.perf_counter()
    params = sj.Params(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2, v=v, dt=1e-3, t_end=10.0)
    system = E.SuitcaseSystem(params, "L", classify_time=15.0)
    opts = (
        dict(eps=1e-6, delta=1e-3, horizon=1.5, t_total=t_total)
        if quick
        else dict(eps=1e-11, delta=1e-3, horizon=10.0, t_total=t_total)
    )
    b_stable, b_fall, labels = scan_bracket(system, v, b_from, b_to, k, scan)
    a, b, (ba, bb, _, _) = E.bisect_start(system, b_stable, b_fall, 1e-7 if quick else 1e-15)
    beta_star = 0.5 * (ba + bb)
    track = E.edge_track(system, a, b, **opts)
    E.save_track(out / f"edge_v{v}.npz", track, system, beta_star=beta_star)
    hist, events = E.history_of(system, track.states)
    per = E.periodicity(hist["t"], events, event="release", wheel="L", tail=0.6)
    row = {
        "v": v,
        "bracket": (float(b_stable), float(b_fall)),
        "line_changes": int(np.sum(labels[1:] != labels[:-1])),
        "beta_star": beta_star,
        "edge_s": float(track.t[-1]),
        "segments": len(track.segments),
        "trajectories": track.classified,
        "period": per["period"],
        "spread": per["spread"],
        "per_period": per["m"],
        "periods_seen": per["n"],
    }
    periodic = per["n"] >= 2 and per["spread"] < 1e-2
    row["periodic"] = bool(periodic)
    if periodic:
        seg = track.segments[-1]
        _, t_pair, d_pair = E.pair_growth(
            system, seg.states[0], seg.states_b[0], 1.0 if quick else 4.0
        )
        mu, _ = E.pair_multiplier(t_pair, d_pair, per["period"])
        mu_s, _ = E.section_multiplier(system, track, wheel=0, per_period=per["m"])
        orbit = E.describe_orbit(hist, events, float(per["times"][-per["m"] - 1]), per["period"])
        row.update(
            mu_pair=float(mu),
            mu_section=float(mu_s),
            roll_deg=[float(np.degrees(x)) for x in orbit["roll_range"]],
            heading_deg=[float(np.degrees(x)) for x in orbit["heading_range"]],
            states=orbit["states"],
            events=orbit["events"],
        )
    fig = plt.figure(figsize=(9, 6), layout="constrained")
    E.plot_edge(
        track,
        hist,
        fig=fig,
        title=f"edge trajectory, v = {v} m/s",
        period=per["period"] if periodic else None,
    )
    fig.savefig(out / f"edge_v{v}.png", dpi=100)
    plt.close(fig)
    row["wall_s"] = time.perf_counter() - t0
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", nargs="+", default=CASES, help="v:beta_from:beta_to[:k]")
    ap.add_argument("--scan", type=int, default=32, help="tilts on each case's line")
    ap.add_argument("--t-total", type=float, default=10.0, help="edge seconds per case")
    ap.add_argument("--quick", action="store_true", help="the first case, coarse and short")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cases = args.case[:1] if args.quick else args.case
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}")
    rows = []
    for case in cases:
        try:
            parts = case.split(":")
            v, b_from, b_to = (float(x) for x in parts[:3])
            k = int(parts[3]) if len(parts) == 4 else 0
            if len(parts) not in (3, 4) or k < 0:
                raise ValueError
        except ValueError:
            ap.error(f"invalid --case {case!r}: use v:beta_from:beta_to[:k]")
        from suitcase_jax.basins.edge import EdgeError

        t0 = time.perf_counter()
        try:
            row = run_case(
                v, b_from, b_to, k, 0.5 if args.quick else args.t_total, out, args.quick, args.scan
            )
        except EdgeError as exc:  # reported, not hidden: the tracking failed at this speed
            tracked = float(exc.track.t[-1]) if exc.track is not None else 0.0
            row = {
                "v": v,
                "failed": str(exc),
                "edge_s": tracked,
                "segments": len(exc.track.segments) if exc.track is not None else 0,
                "wall_s": time.perf_counter() - t0,
            }
        print({k: (round(x, 6) if isinstance(x, float) else x) for k, x in row.items()}, flush=True)
        rows.append(row)
    print(
        "| v | beta0* | edge s | periodic | period s (spread) | per period | multiplier "
        "(pair / section) | roll deg | heading deg | wall s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "failed" in r:
            print(
                f"| {r['v']} | - | {r['edge_s']:.2f} | tracking failed after "
                f"{r['segments']} segment(s): {r['failed']} | | | | | | {r['wall_s']:.0f} |"
            )
            continue
        mu = f"{r['mu_pair']:.2f} / {r['mu_section']:.2f}" if r["periodic"] else "-"
        roll = f"{r['roll_deg'][0]:.2f} .. {r['roll_deg'][1]:.2f}" if r["periodic"] else "-"
        head = f"{r['heading_deg'][0]:.2f} .. {r['heading_deg'][1]:.2f}" if r["periodic"] else "-"
        per = "-" if math.isnan(r["period"]) else f"{r['period']:.5f} ({r['spread']:.1e})"
        print(
            f"| {r['v']} | {r['beta_star']:.6f} | {r['edge_s']:.2f} | {r['periodic']} | "
            f"{per} | {r['per_period']} | {mu} | {roll} | {head} | {r['wall_s']:.0f} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
