"""Sweeps on a Dask cluster (`sweep.distributed`, ``run --workers N | --scheduler ADDRESS``):
the same file as the in-process run, also when a worker or the client is killed mid-sweep.

Real engine, a tiny map at the suite's batch shape (batch_size 8, compiled once per test
session and loaded by the workers from the persistent compilation cache): 32 trajectories in
8 tiles of 4, t_end 2 s.  One LocalCluster of 2 worker processes serves the module.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import psutil
import pytest
from helpers import FIG9_PARAMS
from test_sweep_resume import file_content

from suitcase_jax.cli import main
from suitcase_jax.io import hdf5
from suitcase_jax.sweep import distributed as dist
from suitcase_jax.sweep import load_config, run_sweep

CFG = f"""
[sweep]
name = "dk"
mode = "L"
out = "dk.h5"
tile_size = 4
{FIG9_PARAMS}[initial]
omega0 = 0.0
psi0 = 0.0
[integration]
dt = 1e-3
t_end = 2.0
batch_size = 8
[axes.v]
start = 0.3
stop = 3.0
num = 4
[axes.beta0]
start = -0.02
stop = -0.4
num = 8
"""
N_TILES = 8


def setup_dir(path: Path) -> Path:
    path.mkdir()
    (path / "cfg.toml").write_text(textwrap.dedent(CFG))
    return path


def sweep_in(path: Path, **kw):
    """run_sweep of the config in `path` (its relative `out`, so the recorded configs match)."""
    cwd = os.getcwd()
    os.chdir(path)
    try:
        return run_sweep(load_config("cfg.toml"), progress=False, log=lambda s: None, **kw)
    finally:
        os.chdir(cwd)


def assert_same_file(a: Path, b: Path) -> None:
    x, y = file_content(a), file_content(b)
    assert x.keys() == y.keys()
    for k in x:
        assert x[k] == y[k], k


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The in-process run (all local devices)."""
    d = setup_dir(tmp_path_factory.mktemp("dask") / "ref")
    res = sweep_in(d)
    assert res.status == "complete" and res.tiles_done == N_TILES
    return d / "dk.h5"


@pytest.fixture(scope="module")
def cluster():
    c = dist.local_cluster(2)
    try:
        yield c
    finally:
        c.close()


def test_cluster_run_identical(reference, cluster, tmp_path, monkeypatch):
    written = []
    write_tile = hdf5.write_tile
    monkeypatch.setattr(
        hdf5, "write_tile", lambda f, t, *a: (written.append(t), write_tile(f, t, *a))
    )
    stats = {}
    import dask

    before = dask.config.get("scheduler", None)
    res = sweep_in(
        setup_dir(tmp_path / "c"), scheduler=cluster.scheduler_address, devices=1, stats=stats
    )
    # the library's client is never the process's default Dask scheduler (xarray asked a
    # closed default client for its scheduler when writing a file afterwards)
    assert dask.config.get("scheduler", None) == before
    assert res.status == "complete" and res.n_computed == 32
    assert sorted(written) == list(range(N_TILES)) and stats["tiles"] == N_TILES
    assert os.getpid() not in stats["pids"]  # computed by the workers
    assert_same_file(reference, tmp_path / "c" / "dk.h5")


def test_worker_killed_mid_tile(reference, cluster, tmp_path, monkeypatch):
    """SIGKILL a worker while it runs a tile: the tile is computed again elsewhere, written
    once, and the file is the in-process one."""
    distributed = dist.import_distributed()
    written = []
    write_tile = hdf5.write_tile
    monkeypatch.setattr(
        hdf5, "write_tile", lambda f, t, *a: (written.append(t), write_tile(f, t, *a))
    )
    killed = {}

    def killer():
        with distributed.Client(cluster.scheduler_address, timeout=30) as c:
            pids = c.run(os.getpid)
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not killed:
                for addr, keys in c.processing().items():
                    tiles = [k for k in keys if str(k).startswith("suitcase-dk-tile-")]
                    if tiles:
                        time.sleep(0.2)  # into the tile's integration
                        os.kill(pids[addr], signal.SIGKILL)
                        killed[addr] = tiles[0]
                        break
                time.sleep(0.05)

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    res = sweep_in(setup_dir(tmp_path / "k"), scheduler=cluster.scheduler_address, devices=1)
    th.join(5)
    assert killed, "no worker was killed (the sweep ended first?)"
    assert res.status == "complete"
    assert sorted(written) == list(range(N_TILES))  # each tile written once
    assert_same_file(reference, tmp_path / "k" / "dk.h5")


def test_client_killed_then_resume(reference, cluster, tmp_path, capsys):
    """SIGKILL the client (`run --workers 2`, a subprocess) after its first tile: its workers
    go with it, the partial file keeps the tiles done, and --resume (here on the module's
    cluster) completes the in-process file."""
    d = setup_dir(tmp_path / "s")
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join(
            [str(Path(__file__).resolve().parents[1]), os.environ.get("PYTHONPATH", "")]
        ),
    )
    proc = subprocess.Popen(
        [sys.executable, "-m", "suitcase_jax.cli", "run", "cfg.toml", "--workers", "2"],
        cwd=d,
        env=env,
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
    )
    seen, text = threading.Event(), []

    def read():
        while chunk := proc.stderr.read1(4096):
            text.append(chunk.decode(errors="replace"))
            if re.search(r"tiles [1-9]\d*/", "".join(text)[-400:]):
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    children = []
    try:
        deadline = time.monotonic() + 600
        while not seen.wait(0.05):
            if not children:
                children = psutil.Process(proc.pid).children(recursive=True)
            assert proc.poll() is None, "".join(text)[-2000:]
            assert time.monotonic() < deadline, "no tile done in 600 s: " + "".join(text)[-2000:]
        children = psutil.Process(proc.pid).children(recursive=True) or children
        proc.send_signal(signal.SIGKILL)
        assert proc.wait(30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    # the workers notice that their parent is gone and exit
    gone, alive = psutil.wait_procs(children, timeout=30)
    for p in alive:
        p.kill()
    assert not alive, f"worker processes outlived the client: {alive}"

    part = d / "dk.h5.partial"
    assert part.exists() and not (d / "dk.h5").exists()
    with h5py.File(part, "r") as f:
        done = int(np.sum(f["done"][...]))
    assert 1 <= done < N_TILES
    cwd = os.getcwd()
    os.chdir(d)
    try:
        assert (
            main(
                ["run", "cfg.toml", "--resume", "--quiet", "--scheduler", cluster.scheduler_address]
            )
            == 0
        )
    finally:
        os.chdir(cwd)
    assert_same_file(reference, d / "dk.h5")


def test_local_cluster_opens_no_http_server(cluster):
    """The local cluster listens on 127.0.0.1 only and serves no HTTP (stock distributed opens
    8787 on the scheduler and a port on each worker, unauthenticated, even without a
    dashboard)."""
    distributed = dist.import_distributed()
    assert cluster.scheduler.http_server is None and "dashboard" not in cluster.scheduler.services
    assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
    with distributed.Client(cluster.scheduler_address, timeout=30) as c:
        servers = c.run(lambda dask_worker: (dask_worker.http_server is None, dask_worker.address))
        pids = list(c.run(os.getpid).values())
    assert servers and all(
        none and addr.startswith("tcp://127.0.0.1:") for none, addr in servers.values()
    ), servers
    listening = []
    for pid in [os.getpid(), *pids]:
        for conn in psutil.Process(pid).net_connections(kind="inet"):
            if conn.status == psutil.CONN_LISTEN:
                listening.append((pid, conn.laddr.ip, conn.laddr.port))
    assert listening and all(ip == "127.0.0.1" for _, ip, _ in listening), listening
    assert 8787 not in {port for _, _, port in listening}, listening


# --------------------------------------------------------------------------- options
@pytest.mark.parametrize(
    "args, msg",
    [
        (["--workers", "0"], "--workers '0': must be a positive integer"),
        (["--workers", "two"], "--workers 'two': must be a positive integer"),
        (["--workers", "1.5"], "--workers '1.5': must be a positive integer"),
        (["--scheduler", " "], "--scheduler"),
        (["--workers", "2", "--devices", "x"], "--devices 'x'"),
    ],
)
def test_bad_options(tmp_path, monkeypatch, capsys, args, msg):
    monkeypatch.chdir(setup_dir(tmp_path / "o"))
    assert main(["run", "cfg.toml", "--quiet", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and msg in err and err.count("\n") == 1
    assert not list(Path().glob("dk.h5*"))


def test_workers_and_scheduler_exclude_each_other(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(setup_dir(tmp_path / "o"))
    assert main(["run", "cfg.toml", "--workers", "2", "--scheduler", "tcp://x:1"]) == 2
    assert "not allowed with argument" in capsys.readouterr().err
    with pytest.raises(Exception, match="exclude each other"):
        run_sweep(load_config("cfg.toml"), workers=2, scheduler="tcp://x:1")


def test_missing_dask_names_the_extra(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(setup_dir(tmp_path / "o"))
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails
    assert main(["run", "cfg.toml", "--quiet", "--workers", "2"]) == 2
    err = capsys.readouterr().err
    assert "suitcase_jax[dask]" in err and err.count("\n") == 1
    assert not list(Path().glob("dk.h5*"))
