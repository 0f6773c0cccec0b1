"""Where the model reproduces the paper: its qualitative claims, measured, as a Markdown table.

    python benchmarks/paper_claims.py                  # -> docs/paper_claims.md (<= 15 min)
    python benchmarks/paper_claims.py --quick --zetas 0.2 --out /tmp/claims.md  # the tests' run
    python benchmarks/paper_claims.py --zetas 0.2 --out /tmp/claims.md   # no robustness columns

Every claim is measured with the model's current defaults (docs/model.md, v4: contact damping
zeta = 0.2, psi0 the paper's L-state coordinate, dt = 1 ms) on maps of 256 x 256 (the map
claims C5-C8) or on refined boundaries of the same resolution (C6), then again for each zeta of
--zetas on 64 x 64 maps (the robustness table; nothing else changes).  Nothing is tuned here:
the thresholds below are fixed before looking at the numbers, and a claim that fails is
reported as failing with the number behind it.  Each claim also says how its result moves with
the step: the same measurement, or the cells it rests on, at dt/2.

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
C6  Sec. 4: the attractive region grows with b and l and shrinks with e, f and h: the mean over
    the speeds of the first non-stable |beta0| (the attractive region below the boundary),
    against the same with one parameter increased; all five trends strict (a tie fails).  The
    boundary of each geometry is refined by bisection from a coarse column (C6_COARSE tilts) to
    the map's resolution; the base geometry's is checked against the C5 map.
C7  Fig. 4 geometry, three-state variant: the boundary depends on v (the smallest repelling
    |beta0| spans at least two grid steps over v for some f) and the repelling region grows
    with f (its share of the decided cells rises strictly over f = 0.1, 0.2, 0.3).  In the
    paper's three-state model a run is either attracted (`stable`) or repelled (it overturns);
    here repelled = `overturned` or `jackknifed`, and the cells with outcomes the paper's
    figure cannot have (`flight_excluded`, `chatter`, `undecided`) are left out and counted.
C8a Fig. 4 text, a "loop": at some (f, v) of the three-state Fig. 4 maps a larger |beta0| is
    stable while a smaller one is repelled (overturned or jackknifed).
C8b the same in the full model's Fig. 9 map (the paper: "similar behaviour was also observed
    in our experiments", the Fig. 9 suitcase).
    For C8a/C8b a column (one speed, and f) with a loop counts only if its loop is also there
    when the whole column is computed again at dt/2.  Reported: the loop columns, their v and
    |beta0| ranges (the first repelled cell), the thickness of the repelled filament above it
    and of the stable strip above that.

The maps' runs share one batch size, so the engine compiles one shape (plus the recorded runs
of C1-C4).  Output: docs/paper_claims.md, with the command, the engine's commit, the sizes, the
time it took and the engine's trajectories per second in that run (the box may be shared).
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
DT = 1e-3  # the default step (Params().dt); every claim is checked at DT / 2
LAG_MIN = 0.05  # s, C2
LIFT_C3 = 0.012  # m, C3
IMPACTS_C3 = 3  # "several"
# C6: one parameter increased at a time (h stays below l)
C6_STEPS = {"b": 1.2, "l": 1.05, "e": 1.3, "f": 1.3, "h": 1.02}
C6_SIGN = {"b": +1, "l": +1, "e": -1, "f": -1, "h": -1}  # sign of d(attractive region)
ZETAS = (0.1, 0.15, 0.2, 0.3, 0.5)
CLAIMS = ("C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8a", "C8b")

# the maps: (speeds, tilts) over the windows below; C6: speeds, coarse tilts per column (then
# bisection to the map's tilt spacing); batch: lanes per device of every run_batch call
SIZES = {
    "default": dict(
        map9=(256, 256), map4=(256, 256), c6_v=256, c6_coarse=16, c4_sims=3, batch=1024
    ),
    "robust": dict(map9=(64, 64), map4=(64, 64), c6_v=64, c6_coarse=8, c4_sims=3, batch=1024),
    # the test suite's run: tiny maps, the Fig. 9 map a window around a loop of the Fig. 9 map
    # (an independent implementation found one at v = 1.1533, |beta0| ~ 0.285)
    "quick": dict(map9=(4, 16), map4=(3, 6), c6_v=4, c6_coarse=4, c4_sims=1, batch=8),
}
# (v range m/s, |beta0| range rad) of the maps; beta0 itself is negative (state L)
WINDOWS = {"fig9": ((0.3, 3.0), (0.01, 0.40)), "fig4": ((0.3, 10.0), (0.02, 0.90))}
QUICK_WINDOWS = {"fig9": ((1.150, 1.156), (0.2805, 0.2985)), "fig4": ((0.3, 10.0), (0.02, 0.90))}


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


def loop_structure(beta_abs: np.ndarray, stable: np.ndarray, repelled: np.ndarray):
    """(loop?, first repelled |beta0|, filament, strip) of one column: a loop is a stable cell
    above a repelled one; the filament is the run of repelled cells from the first one up, the
    strip the run of stable cells right above it (thicknesses: cells x spacing, rad)."""
    o = np.argsort(beta_abs)
    b, s, u = beta_abs[o], stable[o], repelled[o]
    if not u.any():
        return False, math.inf, 0.0, 0.0
    i = int(np.argmax(u))
    loop = bool(s[i:].any())
    step = float(b[1] - b[0]) if b.size > 1 else 0.0
    j = i + int(np.argmax(~u[i:])) if (~u[i:]).any() else b.size
    k = j + int(np.argmax(~s[j:])) if j < b.size and (~s[j:]).any() else b.size
    strip = (k - j) * step if j < b.size and s[j] else 0.0
    return loop, float(b[i]), (j - i) * step, strip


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
        return subprocess.run(
            ["git", "-C", str(ROOT), "describe", "--always", "--dirty"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _rng(x) -> str:
    x = np.asarray(x, dtype=float)
    if x.size == 0:
        return "-"
    lo, hi = float(np.min(x)), float(np.max(x))
    return f"{lo:.4g}" if math.isclose(lo, hi) else f"{lo:.4g}-{hi:.4g}"


class Engine:
    """run_batch with one batch size, its trajectories and wall time counted (the run's
    trajectories/s, stated in the report: the box may be shared)."""

    def __init__(self, batch: int):
        self.batch, self.n, self.seconds = batch, 0, 0.0

    def run(self, rows: list[dict], zeta: float, dt: float = DT) -> dict:
        import suitcase_jax as sj

        lanes = _lanes(rows)
        beta0 = lanes.pop("beta0")
        params = sj.Params(**lanes, zeta=zeta, dt=dt, t_end=T_END)
        t0 = time.perf_counter()
        out = sj.run_batch(
            params, beta0, np.zeros_like(beta0), psi0=np.zeros_like(beta0), batch_size=self.batch
        )
        self.seconds += time.perf_counter() - t0
        self.n += beta0.size
        return out


def _codes():
    import suitcase_jax as sj

    return {n: i for i, n in enumerate(sj.OUTCOMES)}


def _claim(ok, geometry, resolution, dt_check, text):
    return dict(ok=bool(ok), geometry=geometry, resolution=resolution, dt_check=dt_check, text=text)


# ----------------------------------------------------------------------------- the loops (C8)
def loops(
    engine: Engine,
    zeta: float,
    columns: list[tuple[dict, float]],
    b_abs: np.ndarray,
    codes: np.ndarray,
    geometry: str,
    resolution: str,
    where: str,
):
    """C8 on a map given as columns ((params, v), one per column) x tilts `b_abs`, outcome
    codes (columns, tilts): the loop columns at DT, each computed again whole at DT / 2."""
    OUT = _codes()
    st = codes == OUT["stable"]
    rep = (codes == OUT["overturned"]) | (codes == OUT["jackknifed"])
    found = [i for i in range(len(columns)) if loop_structure(b_abs, st[i], rep[i])[0]]
    rows = [{**columns[i][0], "v": columns[i][1], "beta0": -b} for i in found for b in b_abs]
    half = (
        engine.run(rows, zeta, DT / 2)["outcome"].reshape(len(found), b_abs.size)
        if found
        else np.zeros((0, b_abs.size), int)
    )
    keep, vs, firsts, fils, strips, same = [], [], [], [], [], 0
    for k, i in enumerate(found):
        h = half[k]
        ok = loop_structure(
            b_abs, h == OUT["stable"], (h == OUT["overturned"]) | (h == OUT["jackknifed"])
        )[0]
        same += int((h == codes[i]).sum())
        if ok:
            _, first, fil, strip = loop_structure(b_abs, st[i], rep[i])
            keep.append(i)
            vs.append(columns[i][1])
            firsts.append(first)
            fils.append(fil)
            strips.append(strip)
    n_cells = len(found) * b_abs.size
    dt_check = (
        f"{len(found)} loop column(s) at dt = {DT:g} s computed again at {DT / 2:g} s: "
        f"{len(keep)} keep a loop; {same} of {n_cells} cells keep their outcome"
        if found
        else "no loop column to check"
    )
    if keep:
        mrad = lambda x: _rng(1e3 * np.asarray(x))  # noqa: E731
        text = (
            f"{len(keep)} of the {len(columns)} columns {where} have a loop at dt and at "
            f"dt/2 ({len(found)} at dt): v {_rng(vs)} m/s, first repelled |beta0| "
            f"{_rng(firsts)} rad; the repelled filament above it {mrad(fils)} mrad thick, "
            f"the stable strip above that {mrad(strips)} mrad (the tilt spacing: "
            f"{1e3 * float(b_abs[1] - b_abs[0]):.2g} mrad); columns at v = "
            f"{', '.join(f'{v:.4g}' for v in vs[:12])}{' ...' if len(vs) > 12 else ''}"
        )
    else:
        text = (
            f"none of the {len(columns)} columns {where} has a stable |beta0| above a "
            "repelled one" + (f" at both steps ({len(found)} at dt only)" if found else "")
        )
    return _claim(bool(keep), geometry, resolution, dt_check, text)


# ----------------------------------------------------------------------------- C6 boundaries
def refined_first_unstable(
    engine: Engine,
    zeta: float,
    geos: list[dict],
    speeds: np.ndarray,
    b_lo: float,
    b_hi: float,
    n_coarse: int,
    tol: float,
):
    """First non-stable |beta0| of every (geometry, speed), refined by bisection: the coarse
    column's first non-stable tilt and the one below it bracket it, and every bracket is halved
    (one engine batch per round) until it is at most `tol` wide.  Returns (edges (geometries,
    speeds): the upper end of each final bracket, b_lo where the first coarse tilt is already
    non-stable, inf where the whole column is stable; the final brackets (lo, hi) of the
    refined ones; the trajectories computed)."""
    OUT = _codes()
    coarse = np.linspace(b_lo, b_hi, n_coarse)
    pts = [(g, v) for g in range(len(geos)) for v in range(speeds.size)]
    rows = [{**geos[g], "v": speeds[v], "beta0": -b} for g, v in pts for b in coarse]
    st = (engine.run(rows, zeta)["outcome"] == OUT["stable"]).reshape(len(pts), n_coarse)
    n = len(rows)
    edge = np.full(len(pts), math.inf)
    lo, hi = np.full(len(pts), np.nan), np.full(len(pts), np.nan)
    for k in range(len(pts)):
        if not st[k].all():
            i = int(np.argmax(~st[k]))
            if i == 0:
                edge[k] = coarse[0]
            else:
                lo[k], hi[k] = coarse[i - 1], coarse[i]
    active = np.isfinite(lo)
    while active.any() and np.nanmax(hi[active] - lo[active]) > tol:
        idx = np.flatnonzero(active & (hi - lo > tol))
        mid = 0.5 * (lo[idx] + hi[idx])
        rows = [{**geos[pts[k][0]], "v": speeds[pts[k][1]], "beta0": -m} for k, m in zip(idx, mid)]
        ok = engine.run(rows, zeta)["outcome"] == OUT["stable"]
        n += len(rows)
        lo[idx] = np.where(ok, mid, lo[idx])
        hi[idx] = np.where(ok, hi[idx], mid)
    edge = np.where(active, hi, edge)
    return edge.reshape(len(geos), speeds.size), (lo, hi), n


# ----------------------------------------------------------------------------- one zeta
def measure(zeta: float, size: dict, windows: dict, log=print) -> dict:
    """All claims at one contact damping ratio: {claim: _claim(...)} plus counts and timings."""
    import suitcase_jax as sj
    from suitcase_jax.model.statics import beta_lift, beta_tip

    OUT = _codes()
    t0 = time.perf_counter()
    eng = Engine(size["batch"])
    res: dict[str, dict] = {}
    one = "one trajectory"

    def sim(p, dt=DT, **kw):
        return sj.simulate(p.replace(dt=dt), **kw)

    # ---- C1, C2: the Fig. 3 case with its event log, at dt and dt/2
    p3 = sj.Params(**FIG3, zeta=zeta, t_end=T_END)
    kw3 = dict(mode="L", beta0=-0.2, omega0=0.0, psi0=0.1)
    r3, r3h = sim(p3, **kw3), sim(p3, DT / 2, **kw3)

    def c1(r):
        t = "-" if math.isnan(r.t_outcome) else f"{r.t_outcome:.3f} s"
        return f"{r.outcome} at {t}"

    def lag_of(r):
        ev = r.events or []
        t_imp = next(
            (e["t"] for e in ev if e["event"] == "touchdown" and e["wheel"] == "R" and e["impact"]),
            None,
        )
        if t_imp is None:
            return None, None
        t_lo = next(
            (
                e["t"]
                for e in ev
                if e["event"] == "liftoff" and e["wheel"] == "L" and e["t"] >= t_imp - 1e-12
            ),
            None,
        )
        return t_imp, (math.inf if t_lo is None else t_lo - t_imp)

    res["C1"] = _claim(
        r3.outcome == "stable",
        "Fig. 3 suitcase",
        one,
        f"dt/2: {c1(r3h)}",
        f"{c1(r3)}; impacts L {r3.impacts_L} R {r3.impacts_R}, lift-offs "
        f"{r3.liftoffs}, captures {r3.captures}",
    )
    t_imp, lag = lag_of(r3)
    _, lag_h = lag_of(r3h)
    fmt = lambda x: "-" if x is None else ("never" if math.isinf(x) else f"{x * 1e3:.1f} ms")  # noqa: E731
    if t_imp is None:
        res["C2"] = _claim(
            False,
            "Fig. 3 suitcase",
            one,
            f"dt/2: lag {fmt(lag_h)}",
            "the right wheel never impacts",
        )
    else:
        res["C2"] = _claim(
            lag >= LAG_MIN,
            "Fig. 3 suitcase",
            one,
            f"dt/2: lag {fmt(lag_h)}",
            f"left wheel lifts {fmt(lag)} after the right wheel's impact (at {t_imp:.3f} s)",
        )
    log(f"  zeta={zeta:g}: C1/C2 done ({time.perf_counter() - t0:.0f} s)")

    # ---- C3: Fig. 9 suitcase, left wheel 12 mm up (state R), at rest
    b12 = -beta_lift(LIFT_C3, FIG9["l"], FIG9["h"], FIG9["b"], FIG9["e"], FIG9["f"])
    p7 = sj.Params(**FIG9, v=1.0, zeta=zeta, t_end=T_END)
    kw7 = dict(mode="R", beta0=b12, omega0=0.0, psi0=0.0)
    r7, r7h = sim(p7, **kw7), sim(p7, DT / 2, **kw7)
    n7, n7h = r7.impacts_L + r7.impacts_R, r7h.impacts_L + r7h.impacts_R
    z0 = float(r7.history["z_L"][0]) * 1e3
    res["C3"] = _claim(
        n7 >= IMPACTS_C3 and r7.outcome == "stable",
        "Fig. 9 suitcase, v = 1",
        one,
        f"dt/2: {n7h} impacts, {r7h.outcome}",
        f"beta0 = {b12:.3f} rad (z_L(0) = {z0:.1f} mm): {n7} impacts, {r7.outcome}",
    )
    log(f"  zeta={zeta:g}: C3 done ({time.perf_counter() - t0:.0f} s)")

    # ---- the Fig. 9 map (C4, C5, C8b)
    (v_lo, v_hi), (b_lo, b_hi) = windows["fig9"]
    nv, nb = size["map9"]
    v9, b9 = np.linspace(v_lo, v_hi, nv), np.linspace(b_lo, b_hi, nb)
    geo9 = {**FIG9, "flight": True}
    rows = [{**geo9, "v": v, "beta0": -b} for v in v9 for b in b9]
    tb = time.perf_counter()
    out9 = eng.run(rows, zeta)
    log(f"  zeta={zeta:g}: Fig. 9 map {nv} x {nb} in {time.perf_counter() - tb:.0f} s")
    oc9 = out9["outcome"].reshape(nv, nb)
    st9 = oc9 == OUT["stable"]
    res9 = f"{nv} x {nb} map (v {v_lo:g}-{v_hi:g}, |beta0| {b_lo:g}-{b_hi:g})"
    step9 = float(b9[1] - b9[0])

    # C5, with the boundary cells (the first non-stable tilt and the one below) at dt/2
    edge = np.array([first_unstable(b9, st9[i]) for i in range(nv)])
    beyond = b_hi + step9
    cap = np.where(np.isfinite(edge), edge, beyond)
    slope = float(np.polyfit(v9, cap, 1)[0])
    third = max(1, nv // 3)
    lo3, hi3 = float(cap[:third].mean()), float(cap[-third:].mean())
    cells = [
        (i, j)
        for i in range(nv)
        if np.isfinite(edge[i])
        for j in {int(np.argmax(~st9[i])) - 1, int(np.argmax(~st9[i]))}
        if j >= 0
    ]
    half = eng.run([{**geo9, "v": v9[i], "beta0": -b9[j]} for i, j in cells], zeta, DT / 2)
    kept = int(np.sum((half["outcome"] == OUT["stable"]) == np.array([st9[c] for c in cells])))
    shown = np.round(cap[np.linspace(0, nv - 1, min(nv, 8)).astype(int)], 3).tolist()
    res["C5"] = _claim(
        slope < 0 and hi3 < lo3,
        "Fig. 9 suitcase (full model)",
        res9,
        f"the {len(cells)} cells at and below each column's first non-stable "
        f"tilt at dt/2: {kept} keep stable/non-stable",
        f"first non-stable |beta0| falls with v: slope {slope:+.3f} rad per m/s, "
        f"mean {lo3:.3f} rad over the slowest third, {hi3:.3f} over the fastest "
        f"(at 8 of the speeds: {shown}; beyond the window shown as "
        f"{beyond:.3f})",
    )

    # C4: growing rocking before overturning, from the map's overturned runs
    flat = np.arange(nv * nb)
    cand = flat[out9["outcome"] == OUT["overturned"]]
    cand = cand[np.argsort(-out9["liftoffs"][cand], kind="stable")][: size["c4_sims"]]
    best, grown = None, False
    for k in cand:
        v, b = float(v9[k // nb]), float(-b9[k % nb])
        r = sim(
            sj.Params(**FIG9, v=v, zeta=zeta, t_end=T_END), mode="L", beta0=b, omega0=0.0, psi0=0.0
        )
        sw = roll_swings(r.history["alpha"])
        ok = len(sw) >= 3 and sw[-3] < sw[-2] < sw[-1]
        if best is None or ok or len(sw) > len(best[2]):
            best = (v, b, sw)
        if ok:
            grown = True
            break
    if best is None:
        res["C4"] = _claim(
            False, "Fig. 9 suitcase", "runs of the C5 map", "-", "no overturned run in the C5 map"
        )
    else:
        rh = sim(
            sj.Params(**FIG9, v=best[0], zeta=zeta, t_end=T_END),
            DT / 2,
            mode="L",
            beta0=best[1],
            omega0=0.0,
            psi0=0.0,
        )
        swh = roll_swings(rh.history["alpha"])
        okh = rh.outcome == "overturned" and len(swh) >= 3 and swh[-3] < swh[-2] < swh[-1]
        deg = [round(math.degrees(a), 1) for a in best[2]]
        res["C4"] = _claim(
            grown,
            "Fig. 9 suitcase",
            f"{len(cand)} overturned runs of the C5 map (most lift-offs)",
            f"the run shown at dt/2: {rh.outcome}, "
            f"{'growing' if okh else 'not growing'} "
            f"({[round(math.degrees(a), 1) for a in swh[-3:]]} deg last)",
            f"v = {best[0]:.3f}, beta0 = {best[1]:.4f}: roll extremes {deg} deg",
        )
    log(f"  zeta={zeta:g}: C4/C5 done ({time.perf_counter() - t0:.0f} s)")

    # C8b: loops of the Fig. 9 map
    res["C8b"] = loops(
        eng,
        zeta,
        [(geo9, v) for v in v9],
        b9,
        oc9,
        "Fig. 9 suitcase (full model)",
        res9,
        "of the Fig. 9 map",
    )
    log(f"  zeta={zeta:g}: C8b done ({time.perf_counter() - t0:.0f} s)")

    # ---- C6: refined boundaries of the six geometries over the map's speeds
    names = (None,) + tuple(C6_STEPS)
    geos = [{**geo9, **({n: FIG9[n] * C6_STEPS[n]} if n else {})} for n in names]
    v6 = np.linspace(v_lo, v_hi, size["c6_v"])
    e6, (lo6, hi6), n6 = refined_first_unstable(
        eng, zeta, geos, v6, b_lo, b_hi, size["c6_coarse"], step9
    )
    area = {
        n: float(np.where(np.isfinite(e6[g]), e6[g], beyond).mean()) for g, n in enumerate(names)
    }
    trends = {n: np.sign(area[n] - area[None]) for n in C6_STEPS}
    ok6 = all(trends[n] == C6_SIGN[n] for n in C6_STEPS)
    # dt/2: both ends of every final bracket
    idx = np.flatnonzero(np.isfinite(lo6))
    ends = [(k, b) for k in idx for b in (lo6[k], hi6[k])]
    hrows = [{**geos[k // v6.size], "v": v6[k % v6.size], "beta0": -b} for k, b in ends]
    kept6 = (
        int(
            np.sum(
                (eng.run(hrows, zeta, DT / 2)["outcome"] == OUT["stable"])
                == np.array([i % 2 == 0 for i in range(len(ends))])
            )
        )
        if ends
        else 0
    )
    # the base geometry's refined boundary against the map's first non-stable tilt
    same_v = v6.shape == v9.shape and np.allclose(v6, v9)
    check = ""
    if same_v:
        d = (np.where(np.isfinite(e6[0]), e6[0], beyond) - cap) / step9
        near = np.abs(d) <= 1.0 + 1e-9
        check = (
            f"; base boundary against the C5 map: {int(near.sum())} of {nv} speeds within "
            f"one cell, {int(np.sum(~near & (d > 0)))} where the map has a non-stable "
            f"cell below the refined edge, {int(np.sum(~near & (d < 0)))} above it"
        )
    res["C6"] = _claim(
        ok6,
        "Fig. 9 suitcase (full model), one parameter increased",
        f"refined boundaries: {v6.size} speeds, {size['c6_coarse']} coarse tilts "
        f"bisected to {step9:.2g} rad ({n6} trajectories)",
        f"the {len(ends)} final bracket ends at dt/2: {kept6} keep stable/non-stable",
        f"mean first non-stable |beta0|: base {area[None]:.4f} rad; "
        + ", ".join(
            f"{n} x{C6_STEPS[n]:g}: {area[n]:.4f}"
            + ("" if trends[n] == C6_SIGN[n] else (" (tie)" if trends[n] == 0 else " (wrong way)"))
            for n in C6_STEPS
        )
        + check,
    )
    log(f"  zeta={zeta:g}: C6 done ({time.perf_counter() - t0:.0f} s)")

    # ---- the Fig. 4 maps (C7, C8a)
    (v_lo4, v_hi4), (b_lo4, b_hi4) = windows["fig4"]
    nv4, nb4 = size["map4"]
    v4, b4 = np.linspace(v_lo4, v_hi4, nv4), np.linspace(b_lo4, b_hi4, nb4)
    rows = [{**FIG4, "f": f, "v": v, "beta0": -b} for f in FIG4_F for v in v4 for b in b4]
    tb = time.perf_counter()
    out4 = eng.run(rows, zeta)
    log(f"  zeta={zeta:g}: Fig. 4 maps 3 x {nv4} x {nb4} in {time.perf_counter() - tb:.0f} s")
    oc4 = out4["outcome"].reshape(len(FIG4_F), nv4, nb4)
    st4 = oc4 == OUT["stable"]
    rep4 = (oc4 == OUT["overturned"]) | (oc4 == OUT["jackknifed"])
    res4 = (
        f"3 maps (f = 0.1, 0.2, 0.3) of {nv4} x {nb4} (v {v_lo4:g}-{v_hi4:g}, |beta0| "
        f"{b_lo4:g}-{b_hi4:g})"
    )
    step4 = float(b4[1] - b4[0])
    tips = [beta_tip(FIG4["l"], FIG4["h"], FIG4["b"], FIG4["e"], f) for f in FIG4_F]
    fr7, spans, counts, cells = [], [], {}, []
    for a in range(len(FIG4_F)):
        decided = st4[a] | rep4[a]
        fr7.append(float(rep4[a].sum() / max(1, decided.sum())))
        edges = []
        for i in range(nv4):
            e = first_unstable(b4, ~rep4[a, i])  # the smallest repelling |beta0|
            edges.append(e if np.isfinite(e) else b_hi4 + step4)
            if np.isfinite(e):
                j = int(np.argmax(rep4[a, i]))
                cells += [(a, i, jj) for jj in {j - 1, j} if jj >= 0]
        spans.append(max(edges) - min(edges))
        for c in np.unique(oc4[a]):
            counts[sj.OUTCOMES[c]] = counts.get(sj.OUTCOMES[c], 0) + int((oc4[a] == c).sum())
    dep_v = max(spans) >= 2 * step4 - 1e-12
    grows = all(y > x for x, y in zip(fr7, fr7[1:]))
    half = (
        eng.run(
            [{**FIG4, "f": FIG4_F[a], "v": v4[i], "beta0": -b4[j]} for a, i, j in cells],
            zeta,
            DT / 2,
        )
        if cells
        else None
    )
    rep_h = (
        np.isin(half["outcome"], [OUT["overturned"], OUT["jackknifed"]])
        if cells
        else np.zeros(0, bool)
    )
    kept7 = int(np.sum(rep_h == np.array([rep4[c] for c in cells]))) if cells else 0
    res["C7"] = _claim(
        dep_v and grows,
        "Fig. 4 geometry, three-state variant",
        res4,
        f"the {len(cells)} cells at and below each column's first repelled tilt "
        f"at dt/2: {kept7} keep repelled/not",
        f"smallest repelling |beta0| spans {', '.join(f'{s:.3f}' for s in spans)} "
        f"rad over v for f = {', '.join(f'{f:g}' for f in FIG4_F)} (grid step "
        f"{step4:.4f}; beta_tip {', '.join(f'{abs(t):.2f}' for t in tips)}); "
        f"repelling share of decided cells "
        f"{', '.join(f'{x:.3f}' for x in fr7)}; outcomes {counts}",
    )
    cols4 = [({**FIG4, "f": f}, v) for f in FIG4_F for v in v4]
    res["C8a"] = loops(
        eng,
        zeta,
        cols4,
        b4,
        oc4.reshape(len(FIG4_F) * nv4, nb4),
        "Fig. 4 geometry, three-state variant",
        res4,
        "(f, v) of the three Fig. 4 maps",
    )
    seconds = time.perf_counter() - t0
    return {"claims": res, "seconds": seconds, "n_batch": eng.n, "engine_s": eng.seconds}


# ----------------------------------------------------------------------------- report
WHERE = {
    "C1": "Fig. 3: stable, both wheels down at the end",
    "C2": "Fig. 3 text: the right wheel impacts while the left is on the ground",
    "C3": "Fig. 7: ~12 mm lift, several impacts, then it settles",
    "C4": "Fig. 8: rocking amplitude grows before overturning",
    "C5": "Fig. 9: attractive region shrinks with speed",
    "C6": "Sec. 4: region grows with b, l; shrinks with e, f, h",
    "C7": "Fig. 4 (three-state): boundary depends on v; repelling region grows with f",
    "C8a": "Fig. 4 text: a loop (larger beta0 stable, smaller not), three-state model",
    "C8b": 'Fig. 4 text: "similar behaviour" in the experiments: a loop in the Fig. 9 map',
}
# why a claim fails, when it does (written from the measurements behind docs/model.md §3 (v4))
WHY = {
    "C1": "The Fig. 3 case does not settle with this damping (see the numbers).",
    "C2": "In this model the left wheel unloads as soon as the right wheel touches down (the lag "
    "is in the table; 0-8 ms for any damping and with a Hunt-Crossley element too, "
    "docs/model.md §3 (v4)): once R's contact element carries load, the rolling wheel L's "
    "normal force falls to zero for geometric reasons, not only through the "
    "Kelvin-Voigt damper's force jump. No damping value changes that; a compliant "
    "rolling wheel or another impact model might.",
    "C3": "The window is narrow (docs/model.md §3): with more damping the dropped wheel does not "
    "bounce several times, with less the Fig. 9 suitcase does not settle.",
    "C4": "None of the overturned runs examined has its last three half-swings growing (the "
    "roll extremes of the one shown are in the table: where it rocks for a while, the "
    "swings to the two sides differ in size, so the amplitude grows but not from each "
    "half-swing to the next; with strong damping it overturns in its first swings).",
    "C5": "With this damping the attractive region of the Fig. 9 suitcase does not shrink "
    "with speed on this map.",
    "C6": "A parameter's trend is tied or reversed (see the numbers).",
    "C7": "Either the boundary is flat in v (it then sits at the static tipping angle beta_tip: "
    "statics alone decides) or the repelling region does not grow with f; see the "
    "numbers.",
    "C8a": "No (f, v) column of the three Fig. 4 maps has a stable start above a repelled one "
    "that is still there at dt/2, at this resolution.",
    "C8b": "No column of the Fig. 9 map has a stable start above a repelled one that is still "
    "there at dt/2.",
}


def _header(command, size_name, size, seconds, n, engine_s):
    rate = n / engine_s if engine_s > 0 else float("nan")
    return (
        f"Generated by `{command}` ({_dt.datetime.now(_dt.UTC):%Y-%m-%d %H:%M} "
        f"UTC, engine commit `{_git_commit()}`, sizes `{size_name}`: {size}; "
        f"{seconds:.0f} s in all, {n} batch trajectories in {engine_s:.0f} s of engine "
        f"time: {rate:.0f} trajectories/s in this run, compilation included). Do not edit "
        "by hand: rerun the command. What each claim tests and its fixed thresholds: the "
        "docstring of `benchmarks/paper_claims.py`."
    )


def render(
    main: dict,
    default_zeta: float,
    size_name: str,
    size: dict,
    robust: dict,
    robust_size: dict,
    seconds: float,
    command: str,
) -> str:
    d = main["claims"]
    n_pass = sum(d[c]["ok"] for c in CLAIMS)
    n_all = main["n_batch"] + sum(r["n_batch"] for r in robust.values())
    eng_all = main["engine_s"] + sum(r["engine_s"] for r in robust.values())
    lines = [
        "# The paper's claims, measured",
        "",
        _header(command, size_name, size, seconds, n_all, eng_all),
        "",
        f"## With the defaults (docs/model.md v4: zeta = {default_zeta:g}, psi0 the paper's "
        f"L-state coordinate, dt = {DT:g} s)",
        "",
        f"{n_pass} of {len(CLAIMS)} claims pass ({main['n_batch']} batch trajectories in "
        f"{main['engine_s']:.0f} s of engine time, "
        f"{main['n_batch'] / max(main['engine_s'], 1e-9):.0f} trajectories/s; "
        f"{main['seconds']:.0f} s with the recorded runs).",
        "",
        "| claim | where in the paper | geometry | resolution | dt check | result | measured |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in CLAIMS:
        r = d[c]
        lines.append(
            f"| {c} | {WHERE[c]} | {r['geometry']} | {r['resolution']} | "
            f"{r['dt_check']} | {'pass' if r['ok'] else '**fail**'} | {r['text']} |"
        )
    fails = [c for c in CLAIMS if not d[c]["ok"]]
    if fails:
        lines += ["", "Why the failing claims fail:", ""]
        lines += [f"- **{c}**: {WHY[c]}" for c in fails]
    if robust:
        zs = sorted(robust)
        lines += [
            "",
            "## Robustness: the same claims for other contact damping ratios",
            "",
            f"Everything else as above, on smaller maps (sizes `robust`: {robust_size}); "
            "only zeta changes. Numbers behind each cell: the sections below.",
            "",
            "| claim | " + " | ".join(f"zeta = {z:g}" for z in zs) + " |",
            "|---|" + "---|" * len(zs),
        ]
        for c in CLAIMS:
            lines.append(
                f"| {c} | "
                + " | ".join("pass" if robust[z]["claims"][c]["ok"] else "fail" for z in zs)
                + " |"
            )
        lines.append(
            "| passed | "
            + " | ".join(
                f"{sum(robust[z]['claims'][c]['ok'] for c in CLAIMS)}/{len(CLAIMS)}" for z in zs
            )
            + " |"
        )
        for z in zs:
            r = robust[z]
            lines += [
                "",
                f"### zeta = {z:g} ({r['seconds']:.0f} s, {r['n_batch']} batch "
                f"trajectories + recorded runs)",
                "",
                "| claim | resolution | dt check | result | measured |",
                "|---|---|---|---|---|",
            ]
            for c in CLAIMS:
                x = r["claims"][c]
                lines.append(
                    f"| {c} | {x['resolution']} | {x['dt_check']} | "
                    f"{'pass' if x['ok'] else 'fail'} | {x['text']} |"
                )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="tiny maps (the test suite's run; the claims are not meaningful)",
    )
    ap.add_argument(
        "--zetas",
        default=",".join(f"{z:g}" for z in ZETAS),
        help="comma-separated damping ratios of the robustness table (only the "
        "default one: no robustness table)",
    )
    ap.add_argument("--out", default=str(ROOT / "docs" / "paper_claims.md"))
    args = ap.parse_args(argv)
    import suitcase_jax as sj
    from suitcase_jax.cli import configure_process

    # the engine's settings; a rerun starts without compiling (~1 min on 2 cores)
    configure_process()
    try:
        zetas = sorted({float(z) for z in args.zetas.split(",") if z.strip()})
        if not zetas or any(not (z >= 0 and math.isfinite(z)) for z in zetas):
            raise ValueError
    except ValueError:
        print(
            f"error: --zetas={args.zetas!r} must be comma-separated non-negative numbers",
            file=sys.stderr,
        )
        return 2
    default = float(sj.Params().zeta)
    size_name = "quick" if args.quick else "default"
    size = SIZES[size_name]
    windows = QUICK_WINDOWS if args.quick else WINDOWS
    robust_size = SIZES["quick" if args.quick else "robust"]
    t0 = time.perf_counter()
    print(f"zeta = {default:g} ({size_name}) ...", flush=True)
    main_res = measure(default, size, windows)
    ok = sum(v["ok"] for v in main_res["claims"].values())
    print(f"zeta = {default:g}: {ok}/{len(CLAIMS)} pass ({main_res['seconds']:.0f} s)", flush=True)
    robust = {}
    if zetas != [default]:
        for z in sorted(set(zetas) | {default}):
            print(f"zeta = {z:g} (robust) ...", flush=True)
            robust[z] = measure(z, robust_size, windows)
            ok = sum(v["ok"] for v in robust[z]["claims"].values())
            print(
                f"zeta = {z:g}: {ok}/{len(CLAIMS)} pass ({robust[z]['seconds']:.0f} s)", flush=True
            )
    cmd = (
        "python benchmarks/paper_claims.py"
        + (" --quick" if args.quick else "")
        + ("" if args.zetas == ",".join(f"{z:g}" for z in ZETAS) else f" --zetas {args.zetas}")
    )
    text = render(
        main_res, default, size_name, size, robust, robust_size, time.perf_counter() - t0, cmd
    )
    Path(args.out).write_text(text, encoding="utf-8")
    print(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
