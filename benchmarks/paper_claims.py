"""Where the model reproduces the paper: eight qualitative claims, measured, as a Markdown table.

    python benchmarks/paper_claims.py                  # -> docs/paper_claims.md (a few minutes)
    python benchmarks/paper_claims.py --big            # finer grids (about 4x the work)
    python benchmarks/paper_claims.py --zetas 0.2 --out /tmp/claims.md   # one column only

Every claim is measured with the model's current defaults (docs/model.md, v4: contact damping
zeta = 0.2, psi0 the paper's L-state coordinate), then again for each zeta of --zetas (the
default column is the run with Params().zeta; nothing else changes).  Nothing is tuned here:
the thresholds below are fixed before looking at the numbers, and a claim that fails is
reported as failing with the number behind it.

Claims (the paper's words, our test):

C1  Fig. 3 is stable, both wheels down at the end: the Fig. 3 case ends `stable`.
C2  Fig. 3 text: the right wheel impacts "meanwhile the left wheel is already on the ground":
    after the right wheel's first impact the left wheel stays on the ground (rolling) for at
    least LAG_MIN (50 ms, about one contact period).
C3  Fig. 7: a ~12 mm lift of a wheel is followed by several impacts, then the motion settles:
    the Fig. 9 suitcase started in state R with its left wheel 12 mm up, at rest, v = 1 m/s:
    at least 3 impacts and outcome `stable`.
C4  Fig. 8: unstable runs exist in which the rocking amplitude grows before overturning: among
    the overturned runs of the C5 map (those with the most lift-offs), one whose roll extremes
    of alternating sign grow over the last three half-swings (the last being the overturn).
C5  Fig. 9: the attractive region shrinks with speed (Fig. 9 suitcase): the first non-stable
    |beta0| per speed has a negative least-squares slope in v, and is lower at the fastest
    speeds than at the slowest (means of the upper and lower thirds).
C6  Sec. 4: the attractive region grows with b and l and shrinks with e, f and h: stable
    fraction of a (v, beta0) grid of the Fig. 9 suitcase against the same grid with one
    parameter increased; all five trends strict (a tie fails).
C7  Fig. 4 geometry, three-state variant: the boundary depends on v (the smallest repelling
    |beta0| spans at least two grid steps over v for some f) and the repelling region grows
    with f (its share of the decided cells rises strictly over f = 0.1, 0.2, 0.3).  In the
    paper's three-state model a run is either attracted (`stable`) or repelled (it overturns);
    here repelled = `overturned` or `jackknifed`, and the cells with outcomes the paper's
    figure cannot have (`flight_excluded`, `chatter`, `undecided`) are left out and counted.
C8  Fig. 4 text, a "loop": at some (f, v) a larger beta0 is stable while a smaller one
    overturns or jackknifes.

The runs share one batch size, so the engine compiles each shape once (plus once for the
recorded runs of C1-C4).  Output: docs/paper_claims.md, with the command, the engine's commit,
the grid sizes and the time it took.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import math
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

FIG3 = dict(l=0.58, h=0.553, b=0.16, e=0.3, f=0.1, m=5.0, v=1.0)
FIG9 = dict(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2)
FIG4 = dict(l=1.0, h=0.6, b=0.3, m=10.0, e=0.5, flight=False)
FIG4_F = (0.1, 0.2, 0.3)
T_END = 10.0
BATCH = 64          # one batch size for every run_batch call (compiled shapes 64, 16, 8)
LAG_MIN = 0.05      # s, C2
LIFT_C3 = 0.012     # m, C3
IMPACTS_C3 = 3      # "several"
# C6: one parameter increased at a time (h stays below l)
C6_STEPS = {"b": 1.2, "l": 1.05, "e": 1.3, "f": 1.3, "h": 1.02}
C6_SIGN = {"b": +1, "l": +1, "e": -1, "f": -1, "h": -1}   # sign of d(stable fraction)
ZETAS = (0.1, 0.15, 0.2, 0.3, 0.5)

SIZES = {  # default: the whole table in a few minutes on 2 cores; --big: finer grids
    "default": dict(c5_v=6, c5_b=8, c6_v=(0.6, 1.5), c6_b=8, c7_v=6, c7_b=8, c4_sims=3),
    "big": dict(c5_v=12, c5_b=20, c6_v=(0.5, 1.0, 1.5, 2.0), c6_b=20, c7_v=12, c7_b=20,
                c4_sims=5),
}


# ----------------------------------------------------------------------------- helpers
def _lanes(rows: list[dict]) -> dict:
    """Stack per-lane parameter dicts into arrays (every key in every row)."""
    keys = sorted({k for r in rows for k in r})
    out = {}
    for k in keys:
        vals = [r[k] for r in rows]
        out[k] = np.asarray(vals, dtype=bool if k == "flight" else float)
    return out


def first_unstable(beta_abs: np.ndarray, stable: np.ndarray) -> float:
    """Smallest |beta0| of a line that does not end stable (inf if all stable)."""
    order = np.argsort(beta_abs)
    bad = ~stable[order]
    return float(beta_abs[order][np.argmax(bad)]) if bad.any() else math.inf


def roll_swings(alpha: np.ndarray, tol: float = math.radians(0.2)) -> list[float]:
    """|roll| extremes of the maximal runs of one sign (|alpha| < tol ignored), in order."""
    out: list[float] = []
    sign = 0
    for a in alpha[np.isfinite(alpha)]:
        s = 0 if abs(a) < tol else (1 if a > 0 else -1)
        if s == 0:
            continue
        if s != sign:
            out.append(abs(a))
            sign = s
        else:
            out[-1] = max(out[-1], abs(a))
    return out


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "-C", str(ROOT), "describe", "--always", "--dirty"],
                              capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


# ----------------------------------------------------------------------------- one zeta
def measure(zeta: float, size: dict, log=print) -> dict:
    """All eight claims at one contact damping ratio: {claim: (passed, text)} plus timings."""
    import suitcase_jax as sj
    from suitcase_jax.model.statics import beta_lift, beta_tip

    OUT = {n: i for i, n in enumerate(sj.OUTCOMES)}
    t0 = time.perf_counter()
    res: dict[str, tuple[bool, str]] = {}

    # ---- C1, C2: the Fig. 3 case with its event log
    r3 = sj.simulate(sj.Params(**FIG3, zeta=zeta, t_end=T_END), mode="L", beta0=-0.2,
                     omega0=0.0, psi0=0.1)
    imp = r3.impacts_L + r3.impacts_R
    t3 = "-" if math.isnan(r3.t_outcome) else f"{r3.t_outcome:.2f} s"
    res["C1"] = (r3.outcome == "stable",
                 f"{r3.outcome} at {t3}; impacts L {r3.impacts_L} R {r3.impacts_R}, "
                 f"lift-offs {r3.liftoffs}, captures {r3.captures}")
    ev = r3.events or []
    t_imp = next((e["t"] for e in ev if e["event"] == "touchdown" and e["wheel"] == "R"
                  and e["impact"]), None)
    if t_imp is None:
        res["C2"] = (False, "the right wheel never impacts")
    else:
        t_lo = next((e["t"] for e in ev if e["event"] == "liftoff" and e["wheel"] == "L"
                     and e["t"] >= t_imp - 1e-12), None)
        lag = math.inf if t_lo is None else t_lo - t_imp
        text = ("the left wheel stays down" if t_lo is None else
                f"left wheel lifts {lag * 1e3:.1f} ms after the right wheel's impact "
                f"(at {t_imp:.3f} s)")
        res["C2"] = (lag >= LAG_MIN, text)
    log(f"  zeta={zeta:g}: C1/C2 done ({time.perf_counter() - t0:.0f} s)")

    # ---- C3: Fig. 9 suitcase, left wheel 12 mm up (state R), at rest
    b12 = -beta_lift(LIFT_C3, FIG9["l"], FIG9["h"], FIG9["b"], FIG9["e"], FIG9["f"])
    r7 = sj.simulate(sj.Params(**FIG9, v=1.0, zeta=zeta, t_end=T_END), mode="R", beta0=b12,
                     omega0=0.0, psi0=0.0)
    n7 = r7.impacts_L + r7.impacts_R
    z0 = float(r7.history["z_L"][0]) * 1e3
    res["C3"] = (n7 >= IMPACTS_C3 and r7.outcome == "stable",
                 f"beta0 = {b12:.3f} rad (z_L(0) = {z0:.1f} mm): {n7} impacts, {r7.outcome}")
    log(f"  zeta={zeta:g}: C3 done ({time.perf_counter() - t0:.0f} s)")

    # ---- one batch: the C5 map, the C6 grids and the C7/C8 maps
    rows, tags = [], []
    v5 = np.linspace(0.3, 3.0, size["c5_v"])
    b5 = np.linspace(-0.01, -0.4, size["c5_b"])
    for v in v5:
        for b in b5:
            rows.append({**FIG9, "v": v, "flight": True, "beta0": b})
            tags.append(("C5", v, b))
    b6 = np.linspace(-0.01, -0.4, size["c6_b"])
    for name in (None,) + tuple(C6_STEPS):
        geo = dict(FIG9)
        if name:
            geo[name] = geo[name] * C6_STEPS[name]
        for v in size["c6_v"]:
            for b in b6:
                rows.append({**geo, "v": v, "flight": True, "beta0": b})
                tags.append(("C6", name, b))
    v7 = np.linspace(0.3, 10.0, size["c7_v"])
    b7 = np.linspace(-0.02, -0.9, size["c7_b"])
    for f in FIG4_F:
        for v in v7:
            for b in b7:
                rows.append({**FIG4, "f": f, "v": v, "beta0": b})
                tags.append(("C7", f, v, b))
    lanes = _lanes(rows)
    beta0 = lanes.pop("beta0")
    params = sj.Params(**lanes, zeta=zeta, t_end=T_END)
    tb = time.perf_counter()
    out = sj.run_batch(params, beta0, np.zeros_like(beta0), psi0=np.zeros_like(beta0),
                       batch_size=BATCH)
    n_batch = beta0.size
    log(f"  zeta={zeta:g}: {n_batch} trajectories in {time.perf_counter() - tb:.0f} s")
    oc = out["outcome"]
    stable = oc == OUT["stable"]
    unstable = (oc == OUT["overturned"]) | (oc == OUT["jackknifed"])
    kind = np.array([t[0] for t in tags])

    # C5
    i5 = np.flatnonzero(kind == "C5")
    rows5 = i5.reshape(v5.size, b5.size)   # one row of beta0 per speed
    edge = np.array([first_unstable(np.abs(beta0[r]), stable[r]) for r in rows5])
    cap = np.where(np.isfinite(edge), edge, np.abs(b5).max() + abs(b5[1] - b5[0]))
    slope = float(np.polyfit(v5, cap, 1)[0])
    third = max(1, v5.size // 3)
    lo, hi = float(cap[:third].mean()), float(cap[-third:].mean())
    res["C5"] = (slope < 0 and hi < lo,
                 f"first non-stable |beta0| {np.round(cap, 3).tolist()} rad at v = "
                 f"{np.round(v5, 2).tolist()} m/s (slope {slope:+.3f} rad per m/s; "
                 f"values beyond the grid shown as {np.abs(b5).max() + abs(b5[1] - b5[0]):.3f})")

    # C4: growing rocking before overturning, from the C5 map's overturned runs
    cand = i5[oc[i5] == OUT["overturned"]]
    cand = cand[np.argsort(-out["liftoffs"][cand], kind="stable")][:size["c4_sims"]]
    best, grown = None, False
    for i in cand:
        tag = tags[i]
        r = sj.simulate(sj.Params(**FIG9, v=float(tag[1]), zeta=zeta, t_end=T_END), mode="L",
                        beta0=float(tag[2]), omega0=0.0, psi0=0.0)
        sw = roll_swings(r.history["alpha"])
        ok = len(sw) >= 3 and sw[-3] < sw[-2] < sw[-1]
        if best is None or ok or len(sw) > len(best[2]):
            best = (float(tag[1]), float(tag[2]), sw)
        if ok:
            grown = True
            break
    if best is None:
        res["C4"] = (False, "no overturned run in the C5 map")
    else:
        sw_deg = [round(math.degrees(a), 1) for a in best[2]]
        res["C4"] = (grown, f"v = {best[0]:.2f}, beta0 = {best[1]:.3f}: roll extremes "
                            f"{sw_deg} deg ({len(cand)} overturned runs examined)")

    # C6
    i6 = np.flatnonzero(kind == "C6")
    frac = {}
    for name in (None,) + tuple(C6_STEPS):
        sel = [i for i in i6 if tags[i][1] == name]
        frac[name] = float(stable[sel].mean())
    trends = {n: np.sign(frac[n] - frac[None]) for n in C6_STEPS}
    ok6 = all(trends[n] == C6_SIGN[n] for n in C6_STEPS)
    res["C6"] = (ok6, f"stable fraction base {frac[None]:.3f}; "
                 + ", ".join(f"{n} x{C6_STEPS[n]:g}: {frac[n]:.3f}"
                             + ("" if trends[n] == C6_SIGN[n] else
                                (" (tie)" if trends[n] == 0 else " (wrong way)"))
                             for n in C6_STEPS))

    # C7, C8
    i7 = np.flatnonzero(kind == "C7")
    tips = [beta_tip(FIG4["l"], FIG4["h"], FIG4["b"], FIG4["e"], f) for f in FIG4_F]
    fr7, spans, loops, counts = [], [], 0, {}
    step = abs(b7[1] - b7[0])
    for f in FIG4_F:
        sel_f = np.array([i for i in i7 if tags[i][1] == f])
        decided = stable[sel_f] | unstable[sel_f]
        fr7.append(float(unstable[sel_f].sum() / max(1, decided.sum())))
        edges = []
        for v in v7:
            sel = np.array([i for i in sel_f if tags[i][2] == v])
            ba, st, un = np.abs(beta0[sel]), stable[sel], unstable[sel]
            e = first_unstable(ba, ~un)   # the smallest repelling |beta0|
            edges.append(e if np.isfinite(e) else ba.max() + step)
            if un.any() and st.any() and ba[st].max() > ba[un].min():
                loops += 1
        spans.append(max(edges) - min(edges))
        for c in np.unique(oc[sel_f]):
            counts[sj.OUTCOMES[c]] = counts.get(sj.OUTCOMES[c], 0) + int((oc[sel_f] == c).sum())
    dep_v = max(spans) >= 2 * step - 1e-12
    grows = all(b > a for a, b in zip(fr7, fr7[1:]))
    res["C7"] = (dep_v and grows,
                 f"smallest repelling |beta0| spans {', '.join(f'{s:.2f}' for s in spans)} rad "
                 f"over v for f = {', '.join(f'{f:g}' for f in FIG4_F)} (grid step {step:.3f}; "
                 f"beta_tip {', '.join(f'{abs(t):.2f}' for t in tips)}); repelling share of "
                 f"decided cells {', '.join(f'{x:.2f}' for x in fr7)}; outcomes {counts}")
    res["C8"] = (loops >= 1, f"{loops} of {len(FIG4_F) * v7.size} (f, v) rows with a stable "
                             "|beta0| above an unstable one")
    return {"claims": res, "seconds": time.perf_counter() - t0, "n_batch": n_batch}


# ----------------------------------------------------------------------------- report
WHERE = {
    "C1": "Fig. 3: stable, both wheels down at the end",
    "C2": "Fig. 3 text: the right wheel impacts while the left is on the ground",
    "C3": "Fig. 7: ~12 mm lift, several impacts, then it settles",
    "C4": "Fig. 8: rocking amplitude grows before overturning",
    "C5": "Fig. 9: attractive region shrinks with speed",
    "C6": "Sec. 4: region grows with b, l; shrinks with e, f, h",
    "C7": "Fig. 4 (three-state): boundary depends on v; repelling region grows with f",
    "C8": "Fig. 4 text: a loop (larger beta0 stable, smaller not)",
}
# why a claim fails, when it does (written from the measurements behind docs/model.md §3 (v4))
WHY = {
    "C2": "In this model the left wheel unloads as soon as the right wheel touches down (the lag "
          "is in the table; 0-8 ms for any damping and with a Hunt-Crossley element too, "
          "docs/model.md §3 (v4)): once R's contact element carries load, the rolling wheel L's "
          "normal force falls to zero for geometric reasons, not only through the "
          "Kelvin-Voigt damper's force jump. No damping value changes that; a compliant "
          "rolling wheel or another impact model might.",
    "C3": "The window is narrow (docs/model.md §3): with more damping the dropped wheel does not "
          "bounce several times, with less the Fig. 9 suitcase does not settle.",
    "C4": "No overturned run among those examined rocks with growing amplitude: with strong "
          "damping the suitcase overturns in its first swing or not at all.",
    "C5": "With this damping the attractive region of the Fig. 9 suitcase does not shrink "
          "with speed on this grid.",
    "C6": "A parameter's trend is tied or reversed on this grid (see the numbers); the "
          "stable fraction moves by one or two cells at a time, so ties are possible with the "
          "default grid (try --big).",
    "C7": "Either the boundary is flat in v (it then sits at the static tipping angle beta_tip: "
          "statics alone decides) or the repelling region does not grow with f on this grid; "
          "see the numbers.",
    "C8": "No (f, v) row of the grid has a stable start above an unstable one; the loop, if "
          "present, is narrower than the grid.",
}


def render(results: dict[float, dict], default_zeta: float, size_name: str, size: dict,
           seconds: float, command: str) -> str:
    claims = list(WHERE)
    d = results[default_zeta]["claims"]
    n_pass = sum(d[c][0] for c in claims)
    lines = [
        "# The paper's claims, measured",
        "",
        f"Generated by `{command}` ({_dt.datetime.now(_dt.timezone.utc):%Y-%m-%d %H:%M} UTC, "
        f"engine commit `{_git_commit()}`, grid size `{size_name}`: {size}; "
        f"{seconds:.0f} s in all). Do not edit by hand: rerun the command. What each claim "
        "tests and its fixed thresholds: the docstring of `benchmarks/paper_claims.py`.",
        "",
        f"## With the defaults (docs/model.md v4: zeta = {default_zeta:g}, psi0 the paper's L-state "
        "coordinate)",
        "",
        f"{n_pass} of {len(claims)} claims pass.",
        "",
        "| claim | where in the paper | result | measured |",
        "|---|---|---|---|",
    ]
    for c in claims:
        ok, text = d[c]
        lines.append(f"| {c} | {WHERE[c]} | {'pass' if ok else '**fail**'} | {text} |")
    fails = [c for c in claims if not d[c][0]]
    if fails:
        lines += ["", "Why the failing claims fail:", ""]
        for c in fails:
            lines.append(f"- **{c}**: {WHY[c]}")
    zs = sorted(results)
    lines += ["", "## Robustness: the same claims for other contact damping ratios", "",
              "Everything else as above; only zeta changes. Numbers behind each cell: the "
              "sections below.", "",
              "| claim | " + " | ".join(f"zeta = {z:g}" for z in zs) + " |",
              "|---|" + "---|" * len(zs)]
    for c in claims:
        lines.append(f"| {c} | " + " | ".join(
            "pass" if results[z]["claims"][c][0] else "fail" for z in zs) + " |")
    lines.append("| passed | " + " | ".join(
        f"{sum(results[z]['claims'][c][0] for c in claims)}/{len(claims)}" for z in zs) + " |")
    for z in zs:
        lines += ["", f"### zeta = {z:g} ({results[z]['seconds']:.0f} s, "
                      f"{results[z]['n_batch']} batch trajectories + recorded runs)", "",
                  "| claim | result | measured |", "|---|---|---|"]
        for c in claims:
            ok, text = results[z]["claims"][c]
            lines.append(f"| {c} | {'pass' if ok else 'fail'} | {text} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--big", action="store_true", help="finer grids (about 4x the work)")
    ap.add_argument("--zetas", default=",".join(f"{z:g}" for z in ZETAS),
                    help="comma-separated damping ratios of the robustness table")
    ap.add_argument("--out", default=str(ROOT / "docs" / "paper_claims.md"))
    args = ap.parse_args(argv)
    import suitcase_jax as sj
    from suitcase_jax.cli import configure_process

    configure_process()   # the engine's settings; a rerun starts without compiling (~1 min on 2 cores)
    try:
        zetas = sorted({float(z) for z in args.zetas.split(",") if z.strip()})
    except ValueError:
        print(f"error: --zetas={args.zetas!r} must be comma-separated numbers", file=sys.stderr)
        return 2
    default = float(sj.Params().zeta)
    if default not in zetas:
        zetas = sorted(zetas + [default])
    size_name = "big" if args.big else "default"
    size = SIZES[size_name]
    t0 = time.perf_counter()
    results = {}
    for z in [default] + [z for z in zetas if z != default]:
        print(f"zeta = {z:g} ...", flush=True)
        results[z] = measure(z, size)
        ok = sum(v[0] for v in results[z]["claims"].values())
        print(f"zeta = {z:g}: {ok}/8 pass ({results[z]['seconds']:.0f} s)", flush=True)
    cmd = "python benchmarks/paper_claims.py" + (" --big" if args.big else "") + (
        "" if args.zetas == ",".join(f"{z:g}" for z in ZETAS) else f" --zetas {args.zetas}")
    text = render(results, default, size_name, size, time.perf_counter() - t0, cmd)
    Path(args.out).write_text(text, encoding="utf-8")
    print(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
