"""Bit-flip fuzzing of results files (issue 25): after any single flipped bit, `info` and `plot`
give the answer they give for the intact file, or one ``error:`` line -- never a traceback,
never a different answer.

The file is a small sweep (the fake engine of test_sweep_resume.py through the real writer),
made once for the module.  The default run flips a few hundred seeded bits of the complete
file (sealed: its user block holds the SHA-256 of the rest, checked before HDF5 parses it);
``-m slow`` flips thousands, and a few hundred of a partial file (no whole-file checksum:
HDF5's checksums, the layout digest and the range checks must catch what matters; a child
process reads it first, so that a crash of the library is a message).
"""

from __future__ import annotations

import os
import random
import textwrap
from collections import Counter
from pathlib import Path

import pytest
from helpers import as_run_tiles
from test_sweep_resume import CFG, fake_run_batch

from suitcase_jax import batch
from suitcase_jax.cli import main
from suitcase_jax.errors import InputError
from suitcase_jax.io import hdf5
from suitcase_jax.sweep import config as sweep_config


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """(complete file, partial file) of a small sweep, as bytes."""
    d = tmp_path_factory.mktemp("fuzz")
    (d / "cfg.toml").write_text(textwrap.dedent(CFG))
    mp = pytest.MonkeyPatch()
    calls = [0]

    def engine(*a, **k):
        calls[0] += 1
        if calls[0] == 3 and stop[0]:
            raise KeyboardInterrupt
        return fake_run_batch(*a, **k)

    stop = [False]
    cwd = os.getcwd()
    try:
        mp.setattr(batch, "run_tiles", as_run_tiles(engine))
        mp.setattr(sweep_config, "check_starts", lambda *a: None)
        os.chdir(d)
        assert main(["run", "cfg.toml", "--quiet"]) == 0
        complete = (d / "res.h5").read_bytes()
        stop[0], calls[0] = True, 0
        assert main(["run", "cfg.toml", "--quiet", "--out", "part.h5"]) == 130
        partial = (d / "part.h5.partial").read_bytes()
    finally:
        os.chdir(cwd)
        mp.undo()
    return complete, partial


def answers(path: Path, png: Path, capsys, plot: bool = True) -> tuple:
    """(info's answer, plot's answer) for `path`: ("ok", text or image bytes) or ("error",
    the line); a traceback propagates (and fails the test)."""
    out = []
    for argv in (["info", str(path)], ["plot", str(path), "-o", str(png), "--dpi", "30"])[
        : 2 if plot else 1
    ]:
        if png.exists():
            png.unlink()
        capsys.readouterr()
        rc = main(argv)
        cap = capsys.readouterr()
        if rc == 0:
            out.append(("ok", cap.out if argv[0] == "info" else png.read_bytes()))
        else:
            lines = cap.err.strip().splitlines()
            assert rc == 2 and len(lines) == 1 and lines[0].startswith("error: "), cap.err
            out.append(("error", lines[0]))
    return tuple(out)


def fuzz(data: bytes, n: int, seed: int, tmp_path: Path, capsys, plot_every: int = 1) -> Counter:
    path, png = tmp_path / "flip.h5", tmp_path / "flip.png"
    path.write_bytes(data)
    intact = answers(path, png, capsys)
    assert all(kind == "ok" for kind, _ in intact), intact
    rng = random.Random(seed)
    count: Counter = Counter()
    for i in range(n):
        bit = rng.randrange(len(data) * 8)
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        path.write_bytes(bytes(flipped))
        plot = i % plot_every == 0
        got = answers(path, png, capsys, plot)
        for cmd, want, (kind, value) in zip(("info", "plot"), intact, got):
            if kind == "error":
                count[f"{cmd}: clean error"] += 1
            elif value == want[1]:
                count[f"{cmd}: same answer"] += 1
            else:
                count["DIFFERENT"] += 1
                pytest.fail(f"bit {bit}: {cmd} gave a different answer without an error")
        count["flips"] += 1
    return count


def test_bit_flips_of_a_results_file(files, tmp_path, capsys):
    count = fuzz(files[0], 300, 25, tmp_path, capsys)
    print(dict(count))
    assert count["flips"] == 300 and count["DIFFERENT"] == 0
    assert count["info: clean error"] > 0 and count["plot: clean error"] > 0


@pytest.mark.slow
def test_many_bit_flips_of_a_results_file(files, tmp_path, capsys):
    count = fuzz(files[0], 3000, 2501, tmp_path, capsys)
    print(dict(count))
    assert count["flips"] == 3000 and count["DIFFERENT"] == 0


@pytest.mark.slow
def test_bit_flips_of_a_partial_file(files, tmp_path, capsys):
    count = fuzz(files[1], 300, 2502, tmp_path, capsys, plot_every=5)
    print(dict(count))
    assert count["flips"] == 300 and count["DIFFERENT"] == 0


def test_damage_in_the_user_block_reads_as_unsealed(files, tmp_path, capsys):
    """A flip in the checksum's own text (the user block): the file is refused; a user block
    that is no longer readable as one is no checksum: the rest of the file decides."""
    data = bytearray(files[0])
    assert data.startswith(hdf5.SEAL_MAGIC)
    p = tmp_path / "x.h5"
    data[len(hdf5.SEAL_MAGIC) + 10] ^= 1  # in the hex digest
    p.write_bytes(bytes(data))
    with pytest.raises(InputError, match="SHA-256"):
        hdf5.describe(p)
    data = bytearray(files[0])
    data[0] ^= 1  # the magic line: no longer sealed
    p.write_bytes(bytes(data))
    assert hdf5.check_whole_file(p) is False
    assert "status: complete" in hdf5.describe(p)
