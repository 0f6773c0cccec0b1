"""Bad input, table-driven, across `simulate`, `run`, `info`, `plot` and the API (issue 8).

Every case must: give exit status 2 with exactly one line ``error: ...`` on stderr that names the
offending value (the API: an `InputError` whose one-line message names it), write nothing, and
leave every existing file untouched.  Each case is refused before anything is compiled: the
engine's program builders are replaced by a tripwire, so the table runs in seconds.
"""

from __future__ import annotations

import os
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest
from helpers import fake_results

import suitcase_jax as sj
from suitcase_jax import batch
from suitcase_jax.cli import main
from suitcase_jax.errors import InputError
from suitcase_jax.io import hdf5
from suitcase_jax.sweep import resolve_config, run_sweep

GOOD = """
[sweep]
name = "good"
out = "existing.h5"
tile_size = 4
[initial]
omega0 = 0.0
[integration]
t_end = 1.0
batch_size = 4
[axes.v]
values = [0.5, 1.0, 2.0]
[axes.beta0]
values = [-0.3, -0.2]
"""


class Compiled(BaseException):
    """The tripwire: a bad input got as far as the engine."""


def _tripwire(*a, **k):
    raise Compiled("reached the engine's compiled programs")


def _fake_results(n: int) -> dict:
    return fake_results(n, t_outcome=np.ones(n), final_state=np.ones(n, np.int8))


def write_results(path: Path) -> None:
    """A complete results file written without the engine (fake tile results)."""
    cfg = resolve_config(__import__("tomllib").loads(GOOD), out=path)
    f = hdf5.create(hdf5.partial_path(path), cfg, {})
    with f:
        for t in range(cfg.n_tiles):
            a, b = t * cfg.tile_size, min((t + 1) * cfg.tile_size, cfg.n_points)
            hdf5.write_tile(f, t, a, b, _fake_results(b - a))
    hdf5.rename_into_place(hdf5.partial_path(path), path, seal=True)  # as a run completes it


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A folder with a good config, a results file, an existing output, a regular file, a
    folder, a text file, an HDF5 file that is no sweep, and a half-created .partial."""
    monkeypatch.chdir(tmp_path)
    # where the engine package looks them up (suitcase_jax/batch/programs.py)
    monkeypatch.setattr(batch.programs, "init_program", _tripwire)
    monkeypatch.setattr(batch.programs, "record_program", _tripwire)
    monkeypatch.setattr(batch.programs, "mesh_program", _tripwire)
    monkeypatch.setattr(batch.history, "program", _tripwire)  # the observe programs
    Path("good.toml").write_text(textwrap.dedent(GOOD))
    write_results(tmp_path / "results.h5")
    Path("existing.h5").write_bytes(b"an earlier result")
    Path("afile").write_text("a regular file")
    Path("adir").mkdir()
    Path("notes.txt").write_text("not HDF5")
    with h5py.File("other.h5", "w") as f:
        f["x"] = np.arange(3)
    Path("half.h5.partial").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 40)  # killed at creation
    return tmp_path


def snapshot(root: Path) -> dict:
    import stat

    out = {}
    for p in sorted(root.rglob("*")):
        st = p.stat()
        regular = stat.S_ISREG(st.st_mode)  # a FIFO is listed, never read
        out[str(p.relative_to(root))] = (
            p.is_dir(),
            p.read_bytes() if regular else None,
            st.st_mtime_ns,
        )
    return out


def fifo(name: str) -> str:
    """A FIFO (named pipe): reading it would wait for a writer; it must be refused at once."""
    if not Path(name).exists():
        os.mkfifo(name)
    return name


DIGITS_5000 = "1" * 5000
DIGITS_400 = "9" * 400
DEEP_ARRAY = "[" * 3000 + "]" * 3000  # tomllib recurses: RecursionError
DEEP_TABLE = "{a = " * 40 + "1" + "}" * 40  # parsed, then refused by depth


def cfg_file(text: str, name: str = "bad.toml") -> str:
    Path(name).write_text(textwrap.dedent(text))
    return name


BASE_AXES = "[initial]\nbeta0 = -0.2\n[integration]\nt_end = 1.0\n"

# (id, argv (a list, or a function of the work folder returning one), words the message names)
CLI_CASES = [
    # ---- simulate
    ("sim-text-number", ["simulate", "--set", "v=abc"], ["v=", "abc"]),
    ("sim-nan-initial", ["simulate", "--set", "beta0=nan"], ["beta0", "nan"]),
    ("sim-unknown-name", ["simulate", "--set", "vee=1"], ["vee"]),
    ("sim-no-equals", ["simulate", "--set", "v"], ["'v'", "NAME=VALUE"]),
    ("sim-mode-X", ["simulate", "--set", "mode=X"], ["'X'"]),
    ("sim-mode-N", ["simulate", "--set", "mode=N"], ["'N'"]),
    ("sim-negative-speed", ["simulate", "--set", "v=-1"], ["v=-1"]),
    ("sim-h-above-l", ["simulate", "--set", "h=0.7"], ["h=0.7"]),
    ("sim-stiff-contact", ["simulate", "--set", "k=1e10"], ["k=1e+10", "m_eff=", "dt=0.001"]),
    ("sim-tiny-mass", ["simulate", "--set", "m=1e-6"], ["m_eff=", "dt=0.001"]),
    ("sim-huge-step", ["simulate", "--set", "dt=5"], ["dt=5"]),
    ("sim-overdamped", ["simulate", "--set", "c=1e8"], ["c=1e+08", "dt=0.001"]),
    ("sim-both-angles", ["simulate", "--set", "psi0=0.1", "--set", "chi0=0.1"], ["psi0", "chi0"]),
    ("sim-flight-number", ["simulate", "--set", "flight=2"], ["flight=2"]),
    ("sim-json-dir", ["simulate", "--json", "adir"], ["'adir'", "directory"]),
    ("sim-json-under-file", ["simulate", "--json", "afile/x.json"], ["'afile'", "a file"]),
    ("sim-json-empty", ["simulate", "--json", ""], ["''", "empty"]),
    ("sim-json-no-folder", ["simulate", "--json", "nowhere/x.json"], ["'nowhere'"]),
    ("sim-json-unwritable", ["simulate", "--json", "/proc/x.json"], ["'/proc'"]),
    ("sim-plot-type", ["simulate", "--plot", "fig.xyz"], ["'xyz'"]),
    ("sim-animate-type", ["simulate", "--animate", "run.avi"], ["'avi'", ".gif"]),
    ("sim-animate-fps", ["simulate", "--animate", "run.gif", "--fps", "0"], ["--fps 0"]),
    ("sim-snapshots-dir", ["simulate", "--snapshots", "adir"], ["'adir'", "directory"]),
    (
        "sim-cell-outside",
        ["simulate", "--from", "results.h5", "--cell", "v=5,beta0=-0.2", "--animate", "a.gif"],
        ["v=5", "0.5 .. 2 m/s"],
    ),
    ("sim-cell-no-from", ["simulate", "--cell", "v=1"], ["--from"]),
    ("sim-from-not-a-sweep", ["simulate", "--from", "other.h5", "--cell", "v=1"], ["'other.h5'"]),
    # ---- run
    ("run-missing-config", ["run", "nope.toml"], ["'nope.toml'"]),
    ("run-not-toml", ["run", "notes.txt"], ["'notes.txt'", "TOML"]),
    (
        "run-unknown-section",
        lambda: ["run", cfg_file(BASE_AXES + "[axs.v]\nvalues=[1]\n")],
        ["'axs'"],
    ),
    (
        "run-num-float",
        lambda: ["run", cfg_file(BASE_AXES + "[axes.v]\nstart=0.5\nstop=1\nnum=1e10\n")],
        ["axes.v.num", "10000000000.0", "integer"],
    ),
    (
        "run-num-huge",
        lambda: ["run", cfg_file(BASE_AXES + "[axes.v]\nstart=0.5\nstop=1\nnum=10000000000\n")],
        ["10000000000", "limit", "10000000"],
    ),
    (
        "run-grid-huge",
        lambda: [
            "run",
            cfg_file(
                BASE_AXES + "[axes.v]\nstart=0.5\nstop=1\nnum=1000000\n"
                "[axes.e]\nstart=0.1\nstop=0.3\nnum=1000000\n"
            ),
        ],
        ["1000000000000", "limit"],
    ),
    ("run-max-points", ["run", "good.toml", "--max-points", "5"], ["6 points", "5"]),
    ("run-max-points-zero", ["run", "good.toml", "--max-points", "0"], ["--max-points 0"]),
    (
        "run-duplicate-values",
        lambda: ["run", cfg_file(BASE_AXES + "[axes.v]\nvalues=[1.0, 2.0, 1.0]\n")],
        ["axes.v", "value 1 2 times"],
    ),
    (
        "run-duplicate-linspace",
        lambda: ["run", cfg_file(BASE_AXES + "[axes.v]\nstart=1\nstop=1\nnum=3\n")],
        ["axes.v", "3 times"],
    ),
    ("run-out-dir", ["run", "good.toml", "--out", "adir", "--force"], ["'adir'", "directory"]),
    ("run-out-empty", ["run", "good.toml", "--out", ""], ["''", "empty"]),
    ("run-out-under-file", ["run", "good.toml", "--out", "afile/r.h5"], ["'afile'", "a file"]),
    ("run-out-unwritable", ["run", "good.toml", "--out", "/proc/r.h5"], ["'/proc'"]),
    ("run-out-partial-name", ["run", "good.toml", "--out", "r.h5.partial"], ["'r.h5.partial'"]),
    ("run-exists", ["run", "good.toml"], ["'existing.h5'", "--force"]),
    (
        "run-resume-half-created",
        ["run", "good.toml", "--out", "half.h5", "--resume"],
        ["'half.h5.partial'", "--force"],
    ),
    ("run-resume-and-force", ["run", "good.toml", "--resume", "--force"], ["--resume", "--force"]),
    (
        "run-bad-grid-point",
        lambda: [
            "run",
            cfg_file(BASE_AXES + "[params]\nh = 0.553\n[axes.l]\nvalues = [0.6, 0.5]\n"),
        ],
        ["h=0.553", "axes.l = 0.5"],
    ),
    (
        "run-tile-size-zero",
        ["run", "good.toml", "--set", "sweep.tile_size=0"],
        ["sweep.tile_size", "0"],
    ),
    ("run-mode-N", ["run", "good.toml", "--set", "sweep.mode='N'"], ["'N'"]),
    (
        "run-stiff-contact",
        ["run", "good.toml", "--out", "new.h5", "--set", "k=1e10"],
        ["k=1e+10", "m_eff="],
    ),
    ("run-huge-step", ["run", "good.toml", "--out", "new.h5", "--set", "dt=1.0"], ["dt=1"]),
    ("run-unknown-override", ["run", "good.toml", "--set", "vee=1"], ["'vee'"]),
    ("run-text-param", ["run", "good.toml", "--set", "params.m='heavy'"], ["params.m", "heavy"]),
    # ---- issue 25: inputs that ended in tracebacks
    (
        "run-int-5000-digits",
        lambda: [
            "run",
            cfg_file(BASE_AXES + f"[params]\nm = {DIGITS_5000}\n[axes.v]\nvalues = [1.0]\n"),
        ],
        ["'bad.toml'", "4300 digits"],
    ),
    (
        "run-set-int-5000-digits",
        ["run", "good.toml", "--set", f"v={DIGITS_5000}"],
        ["v=", "4300 digits"],
    ),
    (
        "run-int-too-big-for-float",
        lambda: [
            "run",
            cfg_file(BASE_AXES + f"[params]\nm = {DIGITS_400}\n[axes.v]\nvalues = [1.0]\n"),
        ],
        ["params.m", "400 digits", "float64"],
    ),
    (
        "run-set-int-too-big-for-float",
        ["run", "good.toml", "--set", f"m={DIGITS_400}"],
        ["params.m", "400 digits", "float64"],
    ),
    (
        "sim-int-too-big-for-float",
        ["simulate", "--set", f"v={DIGITS_400}"],
        ["v=", "400 digits", "float64"],
    ),
    (
        "run-deep-toml",
        lambda: ["run", cfg_file(BASE_AXES + f"[params]\nm = {DEEP_ARRAY}\n")],
        ["'bad.toml'", "nested too deeply"],
    ),
    (
        "run-deep-toml-table",
        lambda: ["run", cfg_file(BASE_AXES + f"[params]\nm = {DEEP_TABLE}\n")],
        ["'bad.toml'", "nested too deeply"],
    ),
    ("run-set-deep", ["run", "good.toml", "--set", f"m={DEEP_ARRAY}"], ["m=", "nested too deeply"]),
    (
        "run-tile-size-1e30",
        ["run", "good.toml", "--set", "sweep.tile_size=" + "1" + "0" * 30],
        ["sweep.tile_size", "31 digits", "limit of 1048576"],
    ),
    (
        "run-tile-size-1e30-float",
        ["run", "good.toml", "--set", "sweep.tile_size=1e30"],
        ["sweep.tile_size", "1e+30", "integer"],
    ),
    (
        "run-batch-size-1e30",
        ["run", "good.toml", "--set", "integration.batch_size=" + "1" + "0" * 30],
        ["integration.batch_size", "limit of 65536"],
    ),
    (
        "run-batch-size-1e8",
        ["run", "good.toml", "--set", "integration.batch_size=100000000"],
        ["integration.batch_size = 100000000", "limit of 65536"],
    ),
    (
        "run-chunk-steps-1e30",
        ["run", "good.toml", "--set", "integration.chunk_steps=" + "1" + "0" * 30],
        ["integration.chunk_steps", "limit of 1048576"],
    ),
    (
        "run-name-nul",
        lambda: ["run", cfg_file(GOOD.replace('name = "good"', 'name = "a\\u0000b"'))],
        ["sweep.name", "control characters"],
    ),
    (
        "run-out-nul",
        lambda: ["run", cfg_file(GOOD.replace('out = "existing.h5"', 'out = "x\\u0000y.h5"'))],
        ["output path", "NUL"],
    ),
    ("run-config-fifo", lambda: ["run", fifo("pipe.toml")], ["'pipe.toml'", "FIFO"]),
    (
        "run-max-points-huge",
        ["run", "good.toml", "--max-points", "1" + "0" * 13],
        ["max_points 10000000000000", "1000000000000"],
    ),
    (
        "run-dashboard-without-workers",
        ["run", "good.toml", "--dashboard"],
        ["--dashboard", "--workers"],
    ),
    # ---- info
    ("info-missing", ["info", "nope.h5"], ["'nope.h5'"]),
    ("info-not-hdf5", ["info", "notes.txt"], ["'notes.txt'"]),
    ("info-not-a-sweep", ["info", "other.h5"], ["'other.h5'"]),
    ("info-half-created", ["info", "half.h5.partial"], ["'half.h5.partial'"]),
    ("info-fifo", lambda: ["info", fifo("pipe.h5")], ["'pipe.h5'", "FIFO"]),
    ("info-dir", ["info", "adir"], ["'adir'", "directory"]),
    # ---- plot
    ("plot-missing", ["plot", "nope.h5", "-o", "f.png"], ["'nope.h5'"]),
    ("plot-not-a-sweep", ["plot", "notes.txt", "-o", "f.png"], ["'notes.txt'"]),
    ("plot-out-dir", ["plot", "results.h5", "-o", "adir"], ["'adir'", "directory"]),
    ("plot-out-under-file", ["plot", "results.h5", "-o", "afile/f.png"], ["'afile'"]),
    ("plot-out-type", ["plot", "results.h5", "-o", "f.xyz"], ["'xyz'"]),
    ("plot-bad-axis", ["plot", "results.h5", "--x", "nope", "-o", "f.png"], ["'nope'"]),
    (
        "plot-value-not-on-axis",
        ["plot", "results.h5", "--x", "v", "--y", "beta0", "--sel", "e=0.2", "-o", "f.png"],
        ["'e'"],
    ),
    ("plot-dpi", ["plot", "results.h5", "--dpi", "0", "-o", "f.png"], ["--dpi 0"]),
    ("plot-bad-var", ["plot", "results.h5", "--var", "nope", "-o", "f.png"], ["'nope'"]),
    ("plot-fifo", lambda: ["plot", fifo("pipe.h5"), "-o", "f.png"], ["'pipe.h5'", "FIFO"]),
]


@pytest.mark.parametrize("argv,words", [c[1:] for c in CLI_CASES], ids=[c[0] for c in CLI_CASES])
def test_cli_bad_input(work, capsys, argv, words):
    if callable(argv):
        argv = argv()
    before = snapshot(work)
    capsys.readouterr()
    rc = main(list(argv) + (["--quiet"] if argv[0] == "run" else []))
    cap = capsys.readouterr()
    assert rc == 2, (rc, cap.err)
    lines = cap.err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), cap.err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert snapshot(work) == before  # nothing written, nothing touched


API_CASES = [
    ("params-text", lambda: sj.Params(v="abc"), ["v='abc'"]),
    ("params-array-index", lambda: sj.Params(m=np.array([1.0, -2.0, 3.0])), ["m=-2", "element 1"]),
    (
        "params-dt-resolution",
        lambda: sj.Params(k=np.array([2e4, 1e10])),
        ["dt=0.001", "element 1", "k=1e+10", "m_eff="],
    ),
    ("params-unknown-replace", lambda: sj.Params().replace(vee=1), ["'vee'"]),
    (
        "run-batch-nan-index",
        lambda: sj.run_batch(sj.Params(), np.array([-0.2, np.nan]), 0.0, 0.0),
        ["beta0=nan", "index 1"],
    ),
    ("run-batch-mode", lambda: sj.run_batch(sj.Params(), -0.2, 0.0, 0.0, mode="N"), ["'N'"]),
    ("simulate-mode", lambda: sj.simulate(sj.Params(), mode="X"), ["'X'"]),
    ("simulate-array", lambda: sj.simulate(sj.Params(v=np.array([1.0, 2.0]))), ["v"]),
    ("resolve-config", lambda: resolve_config({"axes": {"v": {"values": []}}}), ["axes.v"]),
    (
        "run-sweep-out-dir",
        lambda: run_sweep(
            resolve_config(__import__("tomllib").loads(GOOD), out="adir"), progress=False
        ),
        ["'adir'", "directory"],
    ),
    # ---- issue 25
    (
        "run-batch-batch-size-1e8",
        lambda: sj.run_batch(sj.Params(), -0.2, 0.0, 0.0, batch_size=10**8),
        ["batch_size=100000000", "limit of 65536"],
    ),
    (
        "run-batch-batch-size-inf",
        lambda: sj.run_batch(sj.Params(), -0.2, 0.0, 0.0, batch_size=float("inf")),
        ["batch_size=inf"],
    ),
    (
        "run-batch-chunk-steps-1e30",
        lambda: sj.run_batch(sj.Params(), -0.2, 0.0, 0.0, chunk_steps=10**30),
        ["chunk_steps=", "1048576"],
    ),
    ("params-int-too-big-for-float", lambda: sj.Params(v=10**400), ["v=", "float64"]),
    (
        "resolve-config-out-nul",
        lambda: resolve_config(__import__("tomllib").loads(GOOD), out="x\0y.h5"),
        ["NUL"],
    ),
    (
        "resolve-config-deep",
        lambda: resolve_config(
            {"params": __import__("functools").reduce(lambda d, _: {"a": d}, range(5000), {})}
        ),
        ["nested too deeply"],
    ),
    (
        "check-output-nul",
        lambda: __import__("suitcase_jax.io.paths", fromlist=["x"]).check_output_path("a\0b.h5"),
        ["NUL"],
    ),
]


@pytest.mark.parametrize("call,words", [c[1:] for c in API_CASES], ids=[c[0] for c in API_CASES])
def test_api_bad_input(work, call, words):
    before = snapshot(work)
    with pytest.raises(InputError) as info:
        call()
    msg = str(info.value)
    assert "\n" not in msg.strip(), msg
    for w in words:
        assert w in msg, (w, msg)
    assert snapshot(work) == before


def test_table_size():
    """Issue 8 asks for at least 30 kinds over the four sub-commands and the API."""
    kinds = {c[0] for c in CLI_CASES} | {c[0] for c in API_CASES}
    assert len(kinds) >= 30
    assert {c[0].split("-")[0] for c in CLI_CASES} == {"sim", "run", "info", "plot"}


def test_bug_is_a_traceback_not_an_input_error(work, monkeypatch, capsys):
    """Anything that is not an input error keeps its traceback (exit 1 from the entry point):
    `main` lets it through instead of turning it into a one-line `error:`."""
    from suitcase_jax.cli import info

    def broken(path):
        raise ValueError("an internal bug")

    monkeypatch.setattr(hdf5, "describe", broken)
    with pytest.raises(ValueError, match="internal bug"):
        main(["info", "results.h5"])
    assert "error:" not in capsys.readouterr().err
    assert info  # the sub-command module


def test_ctrl_c_and_broken_pipe(work, monkeypatch, capsys):
    """Ctrl-C outside the sweep loop: one line, 130.  A closed stdout: quiet, 141."""

    def interrupted(path):
        raise KeyboardInterrupt

    monkeypatch.setattr(hdf5, "describe", interrupted)
    assert main(["info", "results.h5"]) == 130
    err = capsys.readouterr().err
    assert err.strip() == "interrupted"

    def pipe(path):
        raise BrokenPipeError

    monkeypatch.setattr(hdf5, "describe", pipe)
    assert main(["info", "results.h5"]) == 141
    assert capsys.readouterr().err == ""


def test_closed_stdout_is_a_quiet_exit(work):
    """`suitcase-jax info F | head` with the reader gone: no traceback, status 141."""
    import subprocess
    import sys

    env = {**os.environ, "SUITCASE_JAX_NO_CACHE": "1"}
    p = subprocess.Popen(
        [sys.executable, "-m", "suitcase_jax.cli", "info", "results.h5"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        cwd=work,
        env=env,
    )
    p.stdout.close()  # before the child has written anything (it is still importing)
    err = p.stderr.read()
    assert p.wait() == 141 and err == b"", err.decode()
