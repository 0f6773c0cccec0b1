"""Helpers shared by the test modules (conftest.py holds the shared fixtures)."""

from __future__ import annotations

import textwrap
from pathlib import Path

# the paper's Fig. 9 suitcase (Sec. 6; sweeps/quick.toml)
FIG9 = dict(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2)
# ... as the [params] table of a sweep config
FIG9_PARAMS = "[params]\n" + "".join(f"{k} = {v}\n" for k, v in FIG9.items())


def write_config(tmp_path: Path, text: str, name: str = "cfg.toml") -> Path:
    """Write the (indented) TOML ``text`` to ``tmp_path / name``."""
    p = Path(tmp_path) / name
    p.write_text(textwrap.dedent(text))
    return p


def as_run_tiles(run_batch):
    """A fake of `batch.run_tiles` (the sweep runner's engine) from a fake of `run_batch`: each
    tile's inputs go to `run_batch` in turn, and its results are yielded as the tile's."""

    def run_tiles(
        tiles,
        mode="L",
        *,
        angle_given="psi0",
        batch_size=1024,
        chunk_steps=256,
        progress=None,
        stats=None,
        devices=None,
        checked=False,
    ):
        for key, params, beta0, omega0, angle0 in tiles:
            yield (
                key,
                run_batch(
                    params,
                    beta0,
                    omega0,
                    angle0,
                    mode=mode,
                    batch_size=batch_size,
                    chunk_steps=chunk_steps,
                    progress=progress,
                ),
            )

    return run_tiles


def fake_results(n: int, **given):
    """Engine results of ``n`` trajectories with every key the schema declares
    (`schema.RESULT_KEYS`): those ``given`` as passed, the others zeros of the declared dtype
    (stacked keys such as ``time_in_state`` as (n, k)).  Fakes state only what they test, and a
    new result variable needs no change to them."""
    import numpy as np

    from suitcase_jax import schema

    out = {}
    for key in schema.RESULT_KEYS:
        parts = [v for v in schema.RESULTS if v.result_key == key]
        if key in given:
            out[key] = given[key]
        elif parts[0].result is None:
            out[key] = np.zeros(n, parts[0].dtype)
        else:
            out[key] = np.zeros((n, len(parts)), parts[0].dtype)
    unknown = set(given) - set(out)
    if unknown:
        raise KeyError(f"not declared in suitcase_jax/schema.py: {sorted(unknown)}")
    return out
