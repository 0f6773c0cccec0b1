"""Helpers shared by the test modules."""
from __future__ import annotations


def as_run_tiles(run_batch):
    """A fake of `batch.run_tiles` (the sweep runner's engine) from a fake of `run_batch`: each
    tile's inputs go to `run_batch` in turn, and its results are yielded as the tile's."""
    def run_tiles(tiles, mode="L", *, angle_given="psi0", batch_size=1024, chunk_steps=256,
                  progress=None, stats=None, devices=None):
        for key, params, beta0, omega0, angle0 in tiles:
            yield key, run_batch(params, beta0, omega0, angle0, mode=mode,
                                 batch_size=batch_size, chunk_steps=chunk_steps,
                                 progress=progress)
    return run_tiles
