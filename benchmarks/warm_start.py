"""Start-up cost of the CLI: the same small sweep cold (empty caches), warm, and warm without
the stored programs (`suitcase_jax/programs.py`: exported programs; without them every
process traces the engine again and JAX's persistent cache serves the compilation: the
baseline).

    python benchmarks/warm_start.py [--config sweeps/quick.toml] [--repeat 2]

Each run is a fresh `python -m suitcase_jax.cli run CONFIG --force -q` process with its own
temporary JAX_COMPILATION_CACHE_DIR; prints wall and CPU seconds per run and the ratios, with
the machine.  Compare rows of one table only (the box's load moves absolute times).
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run(config: str, cache: str, out: str, **env_extra) -> tuple[float, float]:
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": cache, **env_extra}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "suitcase_jax.cli", "run", config, "--force", "-q", "--out", out],
        check=True,
        env=env,
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
    )
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="sweeps/quick.toml")
    ap.add_argument("--repeat", type=int, default=2, help="warm runs of each kind")
    a = ap.parse_args(argv)
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; "
        f"python {platform.python_version()}"
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        cache, out = os.path.join(tmp, "cache"), os.path.join(tmp, "out.h5")
        rows.append(("cold (empty caches)", *run(a.config, cache, out)))
        for _ in range(a.repeat):
            rows.append(("warm", *run(a.config, cache, out)))
        for _ in range(a.repeat):
            rows.append(
                (
                    "warm, no stored programs (traces again)",
                    *run(a.config, cache, out, SUITCASE_JAX_NO_PROGRAM_CACHE="1"),
                )
            )
    print(f"\n{a.config}, one process per run\n")
    print("| run | wall s | CPU s |\n|---|---|---|")
    for name, wall, cpu in rows:
        print(f"| {name} | {wall:.1f} | {cpu:.1f} |")
    warm = min(r[2] for r in rows if r[0] == "warm")
    base = min(r[2] for r in rows if r[0].startswith("warm, no"))
    print(
        f"\nwarm CPU: {warm:.1f} s with stored programs, {base:.1f} s without "
        f"({base / warm:.2f}x); cold {rows[0][2]:.1f} s"
    )


if __name__ == "__main__":
    main()
