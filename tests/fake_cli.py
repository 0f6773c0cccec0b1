"""The command line with the fake engine of test_sweep_resume.py, for tests that need a second
process (the output lock, file-size limits): ``python tests/fake_cli.py run cfg.toml ...``.

FAKE_TILE_DELAY (seconds) slows each tile down; FAKE_MARK names a file created when the second
tile starts (the first one is written by then), and FAKE_RELEASE one that the run then waits
for (up to 5 minutes) before it goes on; FAKE_FSIZE limits the size of files this process
writes (RLIMIT_FSIZE, with SIGXFSZ ignored so that a write fails with EFBIG) once the config is
read (when `run_sweep` starts): the limit hits the results file, not the interpreter's start-up.
"""

from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from helpers import as_run_tiles
from test_sweep_resume import fake_run_batch

from suitcase_jax import batch
from suitcase_jax.cli import main
from suitcase_jax.sweep import config as sweep_config
from suitcase_jax.sweep import runner

DELAY = float(os.environ.get("FAKE_TILE_DELAY", "0"))
MARK = os.environ.get("FAKE_MARK")
RELEASE = os.environ.get("FAKE_RELEASE")
CALLS = [0]


def slow(*a, **k):
    CALLS[0] += 1
    if MARK and CALLS[0] == 2:
        open(MARK, "w").close()
        deadline = time.monotonic() + 300
        while RELEASE and not os.path.exists(RELEASE) and time.monotonic() < deadline:
            time.sleep(0.05)
    time.sleep(DELAY)
    return fake_run_batch(*a, **k)


def no_start_check(*a):  # the fake engine accepts every start; no compiled program needed
    return None


def limit_file_size() -> None:
    import resource
    import signal

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    n = int(os.environ["FAKE_FSIZE"])
    resource.setrlimit(resource.RLIMIT_FSIZE, (n, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))


if __name__ == "__main__":
    batch.run_batch = slow
    batch.run_tiles = as_run_tiles(slow)
    sweep_config.check_starts = no_start_check
    if os.environ.get("FAKE_FSIZE"):
        run_sweep = runner.run_sweep

        def limited(*a, **k):
            limit_file_size()
            return run_sweep(*a, **k)

        runner.run_sweep = limited
    sys.exit(main(sys.argv[1:]))
