"""Reliability (issue 25): one writer per output, resumes that never mix builds, damaged files
refused in one line, disk errors in one line with nothing junk left.

The engine is the fake one of test_sweep_resume.py (its outputs are known functions of the
inputs); a second process is `fake_cli.py` (the command line with that engine).
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import as_run_tiles
from test_sweep_resume import CFG, N_TILES, fake_run_batch, file_content

from suitcase_jax import batch
from suitcase_jax.cli import main
from suitcase_jax.errors import UserError
from suitcase_jax.io import hdf5
from suitcase_jax.io.lock import lock_path, output_lock
from suitcase_jax.sweep import config as sweep_config
from suitcase_jax.sweep import load_config, run_sweep

HERE = Path(__file__).resolve().parent
FAKE_CLI = HERE / "fake_cli.py"


class Engine:
    """The fake engine, counting its calls; `hook(call)` runs before each tile."""

    def __init__(self):
        self.calls = 0
        self.hook = None

    def __call__(self, *a, **k):
        self.calls += 1
        if self.hook is not None:
            self.hook(self.calls)
        return fake_run_batch(*a, **k)


@pytest.fixture
def engine(monkeypatch):
    eng = Engine()
    monkeypatch.setattr(batch, "run_batch", eng)
    monkeypatch.setattr(batch, "run_tiles", as_run_tiles(eng))
    monkeypatch.setattr(sweep_config, "check_starts", lambda *a: None)
    return eng


def setup_dir(path: Path, text: str = CFG) -> Path:
    path.mkdir(parents=True)
    (path / "cfg.toml").write_text(textwrap.dedent(text))
    return path


def run_in(path: Path, *args: str) -> int:
    cwd = os.getcwd()
    os.chdir(path)
    try:
        return main(["run", "cfg.toml", "--quiet", *args])
    finally:
        os.chdir(cwd)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The uninterrupted run of CFG with the fake engine."""
    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(batch, "run_tiles", as_run_tiles(fake_run_batch))
        mp.setattr(sweep_config, "check_starts", lambda *a: None)
        d = setup_dir(tmp_path_factory.mktemp("rel") / "ref")
        assert run_in(d) == 0
    finally:
        mp.undo()
    return d / "res.h5"


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def child_env(**extra) -> dict:
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(HERE.parent), os.environ.get("PYTHONPATH", "")]),
        SUITCASE_JAX_NO_CACHE="1",
    )
    env.update({k: str(v) for k, v in extra.items()})
    return env


def fake_cli(cwd: Path, *args: str, **env) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(FAKE_CLI), "run", "cfg.toml", "--quiet", *args],
        cwd=cwd,
        env=child_env(**env),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


# --------------------------------------------------------------------------- one writer
def wait_for(path: Path, procs, timeout: float = 180) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        for p in procs:
            assert p.poll() is None or p.returncode == 2, p.communicate()
        assert time.monotonic() < deadline, f"{path} not made in {timeout} s"
        time.sleep(0.05)


def concurrent_runs(
    d: Path, reference: Path, starts: list[list[str]], later: list[list[str]]
) -> None:
    """Start `starts` (flag lists) at once; when one holds the output (at its second tile,
    where it waits for a go), start `later`; every run but the holder must be refused in one
    line, the live partial untouched, and the holder's final file the uninterrupted one."""
    mark, release = d / "second-tile-started", d / "go-on"
    procs = [fake_cli(d, *flags, FAKE_MARK=mark, FAKE_RELEASE=release) for flags in starts]
    wait_for(mark, procs)
    part = d / "res.h5.partial"
    st = part.stat()
    procs += [fake_cli(d, *flags) for flags in later]
    holder_pid = int(lock_path(d / "res.h5").read_text())
    refused = []
    for p in procs:
        if p.pid != holder_pid:
            assert p.wait(180) == 2
            refused.append(one_error_line(p.communicate()[1]))
    assert len(refused) == len(procs) - 1
    holder = next(p for p in procs if p.pid == holder_pid)
    for line in refused:
        assert "'res.h5'" in line and "being written by another run" in line, line
        assert f"process {holder_pid}" in line
    assert part.stat().st_ino == st.st_ino  # not removed, not replaced
    assert holder.poll() is None
    release.touch()
    assert holder.wait(180) == 0, holder.communicate()
    assert file_content(d / "res.h5") == file_content(reference)
    assert not lock_path(d / "res.h5").exists()


def test_two_runs_on_one_output(tmp_path, reference):
    """Two runs on one output started together: exactly one runs, the other is refused in one
    line (exit 2); a --force run started while another writes the output: refused, the live
    partial untouched.  The final files are the uninterrupted run's.  The run that holds the
    lock waits (at its second tile) until the others have been refused: the order is certain."""
    concurrent_runs(setup_dir(tmp_path / "together"), reference, [[], []], [])
    concurrent_runs(setup_dir(tmp_path / "staggered"), reference, [[]], [["--force"]])


@pytest.mark.slow
def test_runs_with_every_flag_refused_while_one_writes(tmp_path, reference):
    concurrent_runs(
        setup_dir(tmp_path / "flags"), reference, [["--force"]], [[], ["--force"], ["--resume"]]
    )


def test_lock_refuses_in_process_and_is_released(tmp_path, engine, monkeypatch, capsys):
    """Another thread holding the output: run, boundary and fractions refused at once; the
    lock file goes with the run that held it."""
    d = setup_dir(tmp_path / "l")
    monkeypatch.chdir(d)
    held, release = threading.Event(), threading.Event()

    def holder(path):
        with output_lock(path):
            held.set()
            release.wait(30)

    for out, argv in (
        (d / "res.h5", ["run", "cfg.toml", "--quiet", "--force"]),
        (d / "b.nc", ["boundary", "cfg.toml", "--out", "b.nc", "--quiet", "--no-plot"]),
        (d / "fr.nc", ["fractions", "cfg.toml", "--out", "fr.nc", "--quiet"]),
    ):
        held.clear()
        release.clear()
        th = threading.Thread(target=holder, args=(out,))
        th.start()
        assert held.wait(10)
        capsys.readouterr()
        assert main(argv) == 2
        assert "being written by another run" in one_error_line(capsys.readouterr().err)
        release.set()
        th.join(10)
        assert not lock_path(out).exists()
    assert engine.calls == 0
    assert main(["run", "cfg.toml", "--quiet"]) == 0 and engine.calls == N_TILES
    assert not lock_path(d / "res.h5").exists()


def test_rename_checks_the_file_this_run_wrote(tmp_path, engine, monkeypatch, capsys):
    """The partial replaced by another file during the run: not renamed into place."""
    d = setup_dir(tmp_path / "r")
    monkeypatch.chdir(d)

    def swap(call):
        if call == 2:
            os.replace("res.h5.partial", "elsewhere")
            Path("res.h5.partial").write_bytes(b"someone else's file")

    engine.hook = swap
    assert main(["run", "cfg.toml", "--quiet"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "no longer the file this run wrote" in line
    assert not Path("res.h5").exists()
    assert Path("res.h5.partial").read_bytes() == b"someone else's file"


# --------------------------------------------------------------------------- resume checks
def interrupted_partial(d: Path, engine, at: int = 3, capsys=None) -> Path:
    def stop(call):
        if call == at:
            raise KeyboardInterrupt

    engine.hook, engine.calls = stop, 0
    assert run_in(d) == 130
    if capsys is not None:
        capsys.readouterr()
    engine.hook, engine.calls = None, 0
    return d / "res.h5.partial"


def rewrite(path: Path, edit) -> None:
    """Change a partial file with h5py (as another build or tool would) and record its layout
    digest again, so that only the change itself is left to be noticed."""
    with h5py.File(path, "r+") as f:
        edit(f)
        hdf5.seal(f)


def test_resume_refuses_another_build(tmp_path, engine, monkeypatch, capsys):
    d = setup_dir(tmp_path / "b")
    part = interrupted_partial(d, engine, capsys=capsys)
    before = part.read_bytes()
    ident = hdf5.build_identity()
    for key, value in (
        ("xla_flags", "--xla_some_other_setting=1"),
        ("suitcase_jax_version", "0.0.9"),
        ("jax_enable_x64", "False"),
        ("suitcase_jax_source", "0" * 64),
    ):
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(hdf5, "build_identity", lambda prov=None, k=key, v=value: {**ident, k: v})
            capsys.readouterr()
            assert run_in(d, "--resume") == 2
        line = one_error_line(capsys.readouterr().err)
        assert "written by another build" in line and key in line, line
        shown = value[:12] if key == "suitcase_jax_source" else value
        assert shown in line and "(this run)" in line and "(file)" in line
    assert engine.calls == 0 and part.read_bytes() == before
    assert run_in(d, "--resume") == 0 and engine.calls == N_TILES - 2


def test_resume_refuses_older_schema_and_format(tmp_path, engine, capsys):
    """A partial lacking a variable, or of file format 1: refused before anything runs."""
    d = setup_dir(tmp_path / "s")
    part = interrupted_partial(d, engine, capsys=capsys)
    saved = part.read_bytes()

    def drop(f):
        del f["liftoffs"]

    rewrite(part, drop)
    assert run_in(d, "--resume") == 2
    line = one_error_line(capsys.readouterr().err)
    assert "liftoffs" in line and "--force" in line
    assert engine.calls == 0
    part.write_bytes(saved)

    def old_format(f):
        f.attrs["file_format"] = "suitcase_jax.sweep/1"

    rewrite(part, old_format)
    assert run_in(d, "--resume") == 2
    line = one_error_line(capsys.readouterr().err)
    assert "older suitcase_jax" in line and "sweep/1" in line
    assert engine.calls == 0


# --------------------------------------------------------------------------- damage
@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda f: f["done"].__setitem__(1, 7), ["done[1] = 7"]),
        (
            lambda f: (
                f.__delitem__("done"),
                f.create_dataset("done", data=np.array([1.0, 0.5, 0, 0])),
            ),
            ["done"],
        ),
        (lambda f: f["outcome"].__setitem__((0, 0), 77), ["outcome code 77"]),
        (lambda f: f["outcome"].__setitem__((0, 1), -5), ["outcome code -5"]),
        (
            lambda f: f.attrs.__setitem__(
                "config", f.attrs["config"].replace('"t_end":1.0', '"t_end":2.0')
            ),
            ["config_sha256"],
        ),
    ],
    ids=["done-7", "done-float", "outcome-77", "outcome-minus-5", "config-edited"],
)
def test_damaged_file_refused(tmp_path, engine, capsys, edit, words):
    """info, plot and --resume on a logically damaged file (digest recomputed, so only the
    range and hash checks can see it): one line, exit 2."""
    d = setup_dir(tmp_path / "dmg")
    part = interrupted_partial(d, engine, capsys=capsys)
    rewrite(part, edit)
    before = part.read_bytes()
    plot = ["plot", str(part), "-o", str(d / "x.png")]
    for argv in (
        ["info", str(part)],
        *([plot] if words[0].startswith(("done[", "outcome code 7")) else []),
    ):
        capsys.readouterr()
        assert main(argv) == 2, argv
        line = one_error_line(capsys.readouterr().err)
        assert "damaged" in line and str(part) in line
        for w in words:
            assert w in line, (w, line)
    capsys.readouterr()
    assert run_in(d, "--resume") == 2
    line = one_error_line(capsys.readouterr().err)
    assert "damaged" in line or "hash" in line
    assert engine.calls == 0 and part.read_bytes() == before and not (d / "x.png").exists()


def test_a_fifo_is_refused_at_once(tmp_path, capsys):
    fifo = tmp_path / "pipe.h5"
    os.mkfifo(fifo)
    cfg_fifo = tmp_path / "pipe.toml"
    os.mkfifo(cfg_fifo)
    results = {}

    def call():
        for argv in (
            ["info", str(fifo)],
            ["plot", str(fifo), "-o", str(tmp_path / "p.png")],
            ["run", str(cfg_fifo)],
        ):
            results[argv[0]] = main(argv)

    th = threading.Thread(target=call, daemon=True)
    th.start()
    th.join(30)
    if th.is_alive():  # unblock the reader before failing
        for p in (fifo, cfg_fifo):
            fd = os.open(p, os.O_WRONLY | os.O_NONBLOCK)
            os.close(fd)
        pytest.fail("a FIFO was opened (and waited on) instead of refused")
    assert results == {"info": 2, "plot": 2, "run": 2}
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and all("FIFO" in x and x.startswith("error: ") for x in lines), lines


def test_sealed_file_verified_before_hdf5_reads_it(tmp_path, engine, monkeypatch, capsys):
    """A complete file carries the SHA-256 of its contents in its user block: one changed
    byte anywhere is one error line, and HDF5 never parses the file."""
    d = setup_dir(tmp_path / "seal")
    monkeypatch.chdir(d)
    assert main(["run", "cfg.toml", "--quiet"]) == 0
    assert hdf5.check_whole_file("res.h5") is True
    data = bytearray(Path("res.h5").read_bytes())
    data[len(data) // 2] ^= 0x10
    Path("bad.h5").write_bytes(bytes(data))
    opened = []
    real = h5py.File
    monkeypatch.setattr(h5py, "File", lambda *a, **k: (opened.append(a), real(*a, **k))[1])
    capsys.readouterr()
    assert main(["info", "bad.h5"]) == 2
    assert "do not match their recorded SHA-256" in one_error_line(capsys.readouterr().err)
    assert opened == []


# --------------------------------------------------------------------------- disk errors
BIG = CFG.replace("tile_size = 4", "tile_size = 4096").replace(
    "start = -0.05\nstop = -0.35\nnum = 5", "start = -0.05\nstop = -0.35\nnum = 4000"
)
N_BIG = 3  # 12000 points in tiles of 4096; chunks of 4000 points: the file grows tile by tile


def test_file_size_limit(tmp_path, engine, capsys):
    """A real EFBIG (RLIMIT_FSIZE in a child, SIGXFSZ ignored).  The file's room is reserved
    before anything is computed, so the limit is met there: a new run leaves nothing; a
    resumed partial file (its reserve gone) is kept unchanged, and --resume without the limit
    completes it into the file an unlimited run writes."""
    ref = setup_dir(tmp_path / "ref", BIG)
    assert run_in(ref) == 0
    d = setup_dir(tmp_path / "new", BIG)
    p = fake_cli(d, FAKE_FSIZE=4096)
    assert p.wait(120) == 2
    line = one_error_line(p.communicate()[1])
    assert "res.h5.partial" in line and "File too large (EFBIG)" in line
    assert "nothing was kept" in line
    assert sorted(x.name for x in d.iterdir()) == ["cfg.toml"]  # nothing junk

    d = setup_dir(tmp_path / "resume", BIG)
    part = interrupted_partial(d, engine, at=2, capsys=capsys)  # 1 of 3 tiles done
    hdf5.trim_to_eoa(part)  # as if written where nothing could be reserved
    before = part.read_bytes()
    p = fake_cli(d, "--resume", FAKE_FSIZE=len(before) + 1000)
    assert p.wait(120) == 2
    line = one_error_line(p.communicate()[1])
    assert "File too large (EFBIG)" in line and "1 of 3 tiles done are kept" in line
    assert "--resume" in line
    assert part.read_bytes() == before
    assert run_in(d, "--resume") == 0
    assert file_content(d / "res.h5") == file_content(ref / "res.h5")


def test_disk_full_and_vanished_folder(tmp_path, engine, monkeypatch, capsys):
    """ENOSPC (injected: a real full disk needs a small file system) at create and after a
    tile, the folder removed mid-run, a rename refused (EACCES): one line each, naming the
    path and the cause; a partial kept only when it holds finished tiles."""
    d = setup_dir(tmp_path / "full")
    monkeypatch.chdir(d)
    create, write = hdf5.create, hdf5.write_tile
    full = OSError(
        errno.ENOSPC,
        "Can't write data (file write failed: errno = 28, error "
        "message = 'No space left on device')",
    )

    def failing_create(path, *a, **k):
        Path(path).write_bytes(b"\x89HDF half")  # the junk a failed create leaves
        raise full

    monkeypatch.setattr(hdf5, "create", failing_create)
    assert main(["run", "cfg.toml", "--quiet"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "res.h5.partial" in line and "No space left on device (ENOSPC)" in line
    assert sorted(x.name for x in d.iterdir()) == ["cfg.toml"]
    monkeypatch.setattr(hdf5, "create", create)

    def failing_write(f, t, *a):
        if t == 2:
            raise full
        return write(f, t, *a)

    monkeypatch.setattr(hdf5, "write_tile", failing_write)
    assert main(["run", "cfg.toml", "--quiet"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "ENOSPC" in line and "2 of 4 tiles" in line and "--resume" in line
    monkeypatch.setattr(hdf5, "write_tile", write)
    engine.calls = 0
    assert main(["run", "cfg.toml", "--quiet", "--resume"]) == 0 and engine.calls == 2

    real_replace = os.replace

    def refused(a, b):
        if str(a).endswith(".partial"):
            raise PermissionError(errno.EACCES, "Permission denied")
        return real_replace(a, b)

    monkeypatch.setattr(os, "replace", refused)
    assert main(["run", "cfg.toml", "--quiet", "--force"]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "cannot rename" in line and "Permission denied (EACCES)" in line
    assert Path("res.h5.partial").exists()
    monkeypatch.setattr(os, "replace", real_replace)
    engine.calls = 0
    assert main(["run", "cfg.toml", "--quiet", "--resume"]) == 0 and engine.calls == 0
    assert not Path("res.h5.partial").exists()

    sub = setup_dir(tmp_path / "gone" / "out")
    import shutil

    def vanish(call):
        if call == 2:
            shutil.rmtree(sub)

    engine.hook = vanish
    cfg = load_config(tmp_path / "full" / "cfg.toml", out=sub / "res.h5")
    with pytest.raises(UserError) as info:
        run_sweep(cfg, progress=False, log=lambda s: None)
    msg = str(info.value)
    assert "\n" not in msg and str(sub) in msg and "removed during the run" in msg
    assert not sub.exists()


# --------------------------------------------------------------------------- run_batch pieces
def test_run_batch_streams_pieces(monkeypatch):
    """Lanes in pieces give the same numbers as one piece, and a refused start in a later
    piece is named (index of all the lanes) before anything is integrated."""
    import suitcase_jax as sj

    n = 40
    params = sj.Params(v=np.linspace(0.5, 2.5, n), t_end=0.05)
    b0 = np.linspace(-0.05, -0.3, n)
    whole = sj.run_batch(params, b0, 0.0, 0.0, batch_size=8)
    monkeypatch.setattr(batch, "PIECE_LANES", 16)
    runs = []
    stream = batch.run_stream
    monkeypatch.setattr(batch, "run_stream", lambda *a, **k: (runs.append(1), stream(*a, **k))[1])
    prepared = []  # the initial-state program: once per piece
    prepare = batch.prepare_rows
    monkeypatch.setattr(
        batch, "prepare_rows", lambda *a, **k: (prepared.append(k["check"]), prepare(*a, **k))[1]
    )
    pieces = sj.run_batch(params, b0, 0.0, 0.0, batch_size=8)
    assert runs == [1]
    assert prepared == [False, False, False], prepared  # 40 lanes in pieces of 16, checked once
    for k in whole:
        np.testing.assert_array_equal(whole[k], pieces[k], err_msg=k)
    bad = b0.copy()
    bad[33] = 0.3  # state L: the right wheel below the ground
    runs.clear()
    with pytest.raises(sj.ParamError, match="trajectory 33 of 40"):
        sj.run_batch(params, bad, 0.0, 0.0, batch_size=8)
    assert runs == []


def test_build_identity_is_recorded(tmp_path, engine, monkeypatch):
    d = setup_dir(tmp_path / "id")
    monkeypatch.chdir(d)
    assert main(["run", "cfg.toml", "--quiet"]) == 0
    with h5py.File("res.h5", "r") as f:
        ident = json.loads(f.attrs["build_identity"])
        assert f["outcome"].fletcher32 and f["done"].fletcher32
        assert f.attrs["file_format"] == hdf5.FILE_FORMAT
    assert ident == hdf5.build_identity()
    assert set(ident) >= {
        "suitcase_jax_version",
        "suitcase_jax_source",
        "jax_version",
        "jaxlib_version",
        "xla_flags",
        "jax_enable_x64",
        "variables",
    }
