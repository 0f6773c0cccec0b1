"""XLA:CPU compiles the engine's inner loops as whole functions, but not the chunk's rounds.

On jaxlib 0.10 the engine raises XLA:CPU's `xla_cpu_small_while_loop_byte_threshold`
(suitcase_jax/integrate/xla_cpu.py, `FLAGS`) so that every while loop is compiled as one
function ("hoisted", called through a call tagged `xla_cpu_small_call`), except a loop that
holds a sort: the chunk's loop over rounds holds one (`xla_cpu.not_hoisted`), since the whole
chunk as one function took ~75 s to compile.  These tests read the compiled chunk program, and
check that hoisting changes no number.  Where the table does not apply the flag (another
jaxlib, or the process's settings off) they are skipped, and say why.
"""

import os
import re
import subprocess
import sys

import jaxlib
import numpy as np
import pytest

import suitcase_jax as sj
from suitcase_jax import batch, runtime
from suitcase_jax.integrate import xla_cpu
from suitcase_jax.integrate.lanes import const_width, lane_width

FIG9 = dict(l=0.58, h=0.553, b=0.16, e=0.135, f=0.06, m=7.2, dt=1e-3)
FLAG = "xla_cpu_small_while_loop_byte_threshold"

HOIST = [f for f in xla_cpu.engine_flags(jaxlib.__version__) if FLAG in f.flag]
needs_defaults = pytest.mark.skipif(
    not HOIST or FLAG not in runtime.settings()["engine_xla_flags"],
    reason=f"the hoisting flag is not applied here (jaxlib {jaxlib.__version__}, or the "
    "engine's XLA flags are off in this process)",
)


def _computations(text):
    return dict(re.findall(r"\n(?:ENTRY )?%([\w.\-]+) [^\n]*\{\n(.*?)\n\}", text, re.S))


def _chunk_text(n_lanes=128):
    """The compiled chunk program the engine runs (one device)."""
    import jax

    prog, _ = batch.mesh_program(
        n_lanes,
        lane_width(),
        const_width(),
        batch.BLOCK,
        batch.SLOW_BLOCK,
        batch.INNER,
        (jax.devices()[0],),
    )
    return prog.as_text()


def test_the_threshold_is_in_the_table_for_jaxlib_0_10():
    flags = [f for f in xla_cpu.engine_flags("0.10.2") if FLAG in f.flag]
    assert len(flags) == 1
    options = dict(o.partition("=")[::2] for o in flags[0].flag.split("=", 1)[1].split(","))
    assert int(options[FLAG]) == xla_cpu.HOIST_BYTES >= 10**12


@needs_defaults
def test_the_rounds_stay_a_loop_and_everything_inside_is_hoisted():
    text = _chunk_text()
    comps = _computations(text)
    entry = re.search(r"\nENTRY %([\w.\-]+)", text).group(1)
    # the loop over rounds is a while loop of the entry computation itself, not a hoisted call
    rounds = re.findall(r"while\([^\n]*body=%([\w.\-]+)", comps[entry])
    assert len(rounds) == 1, rounds
    assert "xla_cpu_small_call" not in comps[entry]
    body = comps[rounds[0]]
    assert "sort(" in body
    # inside a round: the blocks of each class and the complete steps, each one hoisted call,
    # and no while loop left in pieces
    assert body.count("xla_cpu_small_call") >= 3
    assert not re.search(r"= \S+ while\(", body)


@pytest.mark.slow
@needs_defaults
def test_hoisting_changes_no_number(tmp_path):
    """The same lanes in a process with the pass off (threshold 0) give the same rows, bit for
    bit (every field, NaN for NaN)."""
    out = tmp_path / "rows.npy"
    script = f"""
import numpy as np, suitcase_jax as sj
from suitcase_jax import batch
sj.configure(xla="none")
p = sj.Params(v=np.linspace(0.8, 2.5, 24), t_end=3.0, **{FIG9!r})
c, r = batch.prepare_rows(p, "L", np.linspace(-0.4, -0.1, 24), 0.0, chi0=0.0, batch_size=64)
np.save({str(out)!r}, batch.run_rows(c, r, batch_size=64))
"""
    others = [o for o in xla_cpu.BACKEND_OPTIONS if not o.startswith(FLAG)]  # the rest as here
    rest = [f.flag for f in xla_cpu.engine_flags(jaxlib.__version__) if FLAG not in f.flag]
    env = dict(
        os.environ,
        XLA_FLAGS=" ".join(
            rest + ["--xla_backend_extra_options=" + ",".join([f"{FLAG}=0", *others])]
        ),
    )
    subprocess.run([sys.executable, "-c", script], env=env, check=True)
    p = sj.Params(v=np.linspace(0.8, 2.5, 24), t_end=3.0, **FIG9)
    c, r = batch.prepare_rows(p, "L", np.linspace(-0.4, -0.1, 24), 0.0, chi0=0.0, batch_size=64)
    here = batch.run_rows(c, r, batch_size=64)
    there = np.load(out)
    assert np.array_equal(here, there, equal_nan=True)
    assert len(np.unique(batch.results_from_rows(here)["outcome"])) >= 2  # events happened
