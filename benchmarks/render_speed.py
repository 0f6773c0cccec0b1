"""How long drawing the motion takes beside simulating it (issue 27).

A long rocking run of the Fig. 9 suitcase (v = 1.5 m/s, beta0 = -0.2: nine impacts, overturns
at 2.30 s after 3.5 m) is simulated (twice: the second, warm, call is the baseline), then its
animation is rendered as a 5 s GIF at 25 fps (126 frames, played at T/5 s per second) with each
camera, and the snapshot strip and the paths figure are drawn.  Prints seconds and ratios to the
warm simulate call of the same process.

    python benchmarks/render_speed.py [--out DIR] [--dpi 80]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import matplotlib

matplotlib.use("Agg")

import suitcase_jax as sj

getattr(sj, "configure", lambda **k: None)()

from suitcase_jax.plot import motion as M  # noqa: E402

FIG9 = dict(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="folder for the GIFs (default: a temporary one)")
    ap.add_argument("--dpi", type=float, default=80.0)
    ap.add_argument("--seconds", type=float, default=5.0, help="length of the animation")
    ap.add_argument("--fps", type=float, default=25.0)
    args = ap.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="render_speed_")
    os.makedirs(out, exist_ok=True)
    kw = dict(params=sj.Params(v=1.5, t_end=5.0, **FIG9), mode="L", beta0=-0.2, psi0=0.0)
    t0 = time.perf_counter()
    sj.simulate(**kw)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = sj.simulate(**kw)
    warm = time.perf_counter() - t0
    T = float(res.history["t"][-1])
    print(
        f"run: {res.outcome} at {res.t_outcome:.3f} s, {res.history['t'].size} samples, "
        f"travel {res.history['r_A'][-1, 0]:.2f} m; simulate first {first:.2f} s, "
        f"warm {warm:.3f} s"
    )
    speed = T / args.seconds
    for camera in ("fixed", "follow"):
        t0 = time.perf_counter()
        anim = M.animate(res, fps=args.fps, speed=speed, camera=camera, dpi=args.dpi)
        t_make = time.perf_counter() - t0
        path = os.path.join(out, f"render_{camera}.gif")
        t0 = time.perf_counter()
        anim.save(path)
        t_save = time.perf_counter() - t0
        matplotlib.pyplot.close(anim.fig)
        print(
            f"{args.seconds:g} s GIF at {args.fps:g} fps, camera {camera}: {anim.n_frames} "
            f"frames, set-up {t_make:.2f} s + render and write {t_save:.2f} s "
            f"({1e3 * t_save / anim.n_frames:.1f} ms per frame) = "
            f"{(t_make + t_save) / warm:.1f}x the warm simulate call; "
            f"{os.path.getsize(path) / 1e6:.2f} MB -> {path}"
        )
    for name, fn in (("snapshots", M.plot_snapshots), ("paths", M.plot_paths)):
        t0 = time.perf_counter()
        fig = fn(res)
        fig.savefig(os.path.join(out, f"render_{name}.png"), dpi=110)
        matplotlib.pyplot.close(fig)
        print(f"{name}: {time.perf_counter() - t0:.2f} s")


if __name__ == "__main__":
    main()
