"""Fault injection (issue 25, slow): a kill at each write boundary of a small sweep, then
``--resume``, must give the uninterrupted file.

Every call that changes the results file is a boundary: HDF5 dataset and attribute writes,
dataset and dimension-scale creation, flushes and the close, the space reserve, the digest
and the seal, the trim, the fsync and the rename.  At the k-th boundary the process "dies":
the file is copied as it is on disk at that moment (what a SIGKILL leaves) and the run is
abandoned; the copy is put back as the partial file, a stale lock file beside it, and
``--resume`` runs.  It must complete the file identical in content to an uninterrupted run.
A kill while the partial file is made (``OUT.partial.creating``, renamed once complete) leaves
no partial file: ``--resume`` starts over, and removes the leftover.  A refusal (one line,
naming --force, then ``--force``) is counted, and must not happen.
"""

from __future__ import annotations

import os
import shutil
import textwrap
from collections import Counter
from pathlib import Path

import h5py
import pytest
from helpers import as_run_tiles
from test_sweep_resume import CFG, fake_run_batch, file_content

from suitcase_jax import batch
from suitcase_jax.cli import main
from suitcase_jax.io import hdf5
from suitcase_jax.io.lock import lock_path
from suitcase_jax.sweep import config as sweep_config

TWO_TILES = CFG.replace("tile_size = 4", "tile_size = 8")  # 15 points: 2 tiles


class _Killed(BaseException):
    """Stands for SIGKILL."""


BOUNDARIES = [
    (h5py.Dataset, "__setitem__"),
    (h5py.AttributeManager, "__setitem__"),
    (h5py.AttributeManager, "__delitem__"),
    (h5py.Group, "create_dataset"),
    (h5py.Dataset, "make_scale"),
    (h5py.File, "flush"),
    (h5py.File, "close"),
]
MODULE_BOUNDARIES = [
    (hdf5, "seal"),
    (hdf5, "seal_file"),
    (hdf5, "trim_to_eoa"),
    (hdf5, "sync_file"),
    (os, "replace"),
    (os, "rename"),
    (os, "posix_fallocate"),
]


def _dims_boundary():
    from h5py._hl.dims import DimensionProxy

    return [(DimensionProxy, "attach_scale")]


class Injector:
    """Counts the boundaries of a run; kills it at boundary `kill_at` (1-based)."""

    def __init__(self, part: Path, snap: Path):
        self.part, self.snap = part, snap
        self.count = 0
        self.kill_at = None
        self.active = False
        self.killed_before = None

    def install(self, mp: pytest.MonkeyPatch) -> None:
        for owner, name in BOUNDARIES + MODULE_BOUNDARIES + _dims_boundary():
            real = getattr(owner, name)
            mp.setattr(owner, name, self._wrap(real, f"{getattr(owner, '__name__', owner)}.{name}"))

    def _wrap(self, real, label):
        def spy(*a, **k):
            if self.active:
                self.count += 1
                if self.count == self.kill_at:
                    self.active = False
                    if self.part.exists():
                        shutil.copyfile(self.part, self.snap)  # the file as on disk now
                    self.killed_before = label
                    raise _Killed
            return real(*a, **k)

        return spy


@pytest.mark.slow
def test_kill_at_every_write_boundary(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(batch, "run_tiles", as_run_tiles(fake_run_batch))
    monkeypatch.setattr(sweep_config, "check_starts", lambda *a: None)
    ref_dir = tmp_path / "ref"
    ref_dir.mkdir()
    (ref_dir / "cfg.toml").write_text(textwrap.dedent(TWO_TILES))
    monkeypatch.chdir(ref_dir)
    assert main(["run", "cfg.toml", "--quiet"]) == 0
    reference = file_content(ref_dir / "res.h5")

    d = tmp_path / "run"
    d.mkdir()
    (d / "cfg.toml").write_text(textwrap.dedent(TWO_TILES))
    monkeypatch.chdir(d)
    part, snap, out = d / "res.h5.partial", d / "snapshot", d / "res.h5"
    inj = Injector(part, snap)
    inj.install(monkeypatch)
    inj.active = True  # count the boundaries of one run
    assert main(["run", "cfg.toml", "--quiet"]) == 0
    inj.active = False
    n_boundaries = inj.count
    assert n_boundaries > 50
    out.unlink()

    tally: Counter = Counter()
    kinds: Counter = Counter()
    for k in range(1, n_boundaries + 1):
        for p in (part, snap, out):
            if p.exists():
                p.unlink()
        inj.count, inj.kill_at, inj.active, inj.killed_before = 0, k, True, None
        with pytest.raises(_Killed):
            main(["run", "cfg.toml", "--quiet"])
        kinds[inj.killed_before] += 1
        had_partial = snap.exists()
        if part.exists():
            part.unlink()
        if snap.exists():
            os.replace(snap, part)  # what the disk held at the kill
        lock_path(out).write_text("12345\n")  # a dead run's lock file, unlocked
        capsys.readouterr()
        if out.exists():  # killed after the rename: done
            tally["complete before the kill"] += 1
            assert file_content(out) == reference, k
            continue
        rc = main(["run", "cfg.toml", "--quiet", "--resume"])
        err = capsys.readouterr().err
        if rc == 2:
            lines = err.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("error: ") and "--force" in lines[0], (
                k,
                inj.killed_before,
                err,
            )
            tally["refused in one line, then --force"] += 1
            assert main(["run", "cfg.toml", "--quiet", "--force"]) == 0, k
        else:
            assert rc == 0, (k, inj.killed_before, err)
            tally["resumed" if had_partial else "no partial left: started over"] += 1
        assert file_content(out) == reference, (k, inj.killed_before)
        assert hdf5.check_whole_file(out) is True
        assert sorted(x.name for x in d.iterdir()) == ["cfg.toml", "res.h5"], k
    print(f"\n{n_boundaries} kill points: {dict(tally)}; boundaries by kind: {dict(kinds)}")
    assert sum(tally.values()) == n_boundaries
    assert tally["refused in one line, then --force"] == 0
    assert tally["resumed"] > 50
