"""Importing the package changes nothing; `suitcase_jax.configure()` applies the engine's
settings and says what it applied; the XLA flag table writes only flags the running XLA knows;
the library refuses to run without float64 (suitcase_jax/runtime.py, integrate/xla_cpu.py).

The process-state checks run in fresh subprocesses: this test process has been configured by
tests/conftest.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import jaxlib
import pytest

from suitcase_jax import runtime
from suitcase_jax.integrate import xla_cpu

MODULES = sorted(
    p.relative_to(runtime.__file__.rsplit("/", 2)[0])
    .with_suffix("")
    .as_posix()
    .replace("/", ".")
    .removesuffix(".__init__")
    for p in __import__("pathlib").Path(runtime.__file__).parent.rglob("*.py")
    if p.name != "__main__.py"
)  # (running the CLI is not importing it)


def _fresh(code: str, **env) -> dict:
    """Run `code` in a fresh interpreter (the user's environment without XLA_FLAGS or device
    choices unless given); it prints one JSON line, returned."""
    base = {
        k: v
        for k, v in os.environ.items()
        if k not in ("XLA_FLAGS", "JAX_NUM_CPU_DEVICES", "JAX_ENABLE_X64", "JAX_PLATFORMS")
    }
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        env={**base, **env},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


STATE = """
import json, os, jax
from jax._src import xla_bridge
def state():
    return dict(x64=bool(jax.config.jax_enable_x64), xla_flags=os.environ.get("XLA_FLAGS"),
                cpu_devices=jax.config.jax_num_cpu_devices,
                started=bool(xla_bridge.backends_are_initialized()))
"""


def test_importing_every_module_changes_nothing():
    state = _fresh(
        STATE
        + f"""
import importlib
before = state()
for name in {MODULES!r}:
    importlib.import_module(name)
print(json.dumps(dict(before=before, after=state())))
"""
    )
    assert (
        state["before"]
        == state["after"]
        == dict(x64=False, xla_flags=None, cpu_devices=-1, started=False)
    )


def test_configure_applies_and_says_what_it_applied():
    state = _fresh(
        STATE
        + """
import suitcase_jax as sj
applied = sj.configure()
again = sj.configure()
import jax.numpy as jnp
jnp.ones(2).sum().block_until_ready()
print(json.dumps(dict(applied=applied, again=again, state=state(), devices=len(jax.devices()),
                      settings=sj.settings())))
"""
    )
    applied, st = state["applied"], state["state"]
    expected = [f.flag for f in xla_cpu.engine_flags(jaxlib.__version__, "cpu")]
    assert applied["jax_enable_x64"] and st["x64"]
    assert applied["engine_xla_flags"] == expected
    assert (st["xla_flags"] or "") == " ".join(expected)
    assert applied["cpu_devices"] == runtime.cpu_cores() == state["devices"]
    assert state["again"]["engine_xla_flags"] == expected  # written once
    assert state["settings"]["xla_flags"] == " ".join(expected)
    assert state["settings"]["configured"]


def test_user_choices_win():
    mine = "--xla_cpu_max_isa=AVX2 --xla_dump_hlo_as_text"
    state = _fresh(
        STATE
        + """
import suitcase_jax as sj
print(json.dumps(dict(applied=sj.configure(), state=state())))
""",
        XLA_FLAGS=mine,
        JAX_NUM_CPU_DEVICES="3",
    )
    assert state["state"]["xla_flags"].startswith(mine)
    assert state["state"]["xla_flags"].count("xla_cpu_max_isa") == 1
    assert state["applied"]["cpu_devices"] is None
    assert "--xla_cpu_max_isa=AVX" not in state["applied"]["engine_xla_flags"]


def test_a_child_of_a_configured_process_reports_the_inherited_engine_flags():
    """A subprocess (a test worker, a Dask worker) inherits XLA_FLAGS from its configured
    parent: its own configure() writes nothing again and still reports those flags as the
    engine's."""
    table = " ".join(f.flag for f in xla_cpu.engine_flags(jaxlib.__version__))
    state = _fresh(
        STATE
        + """
import suitcase_jax as sj
print(json.dumps(dict(applied=sj.configure(), state=state())))
""",
        XLA_FLAGS=table,
    )
    assert (state["state"]["xla_flags"] or "") == table
    assert " ".join(state["applied"]["engine_xla_flags"]) == table


def test_too_late_is_reported_as_not_applied():
    """The backend already started: nothing is written, and what applied is unknown (results
    files and program keys must not claim flags that never applied)."""
    state = _fresh(
        STATE
        + """
import jax.numpy as jnp
jnp.ones(2).block_until_ready()
import suitcase_jax as sj
print(json.dumps(dict(applied=sj.configure(), state=state(), settings=sj.settings())))
"""
    )
    assert state["applied"]["backend_was_started"]
    assert state["applied"]["engine_xla_flags"] == []
    assert state["state"]["xla_flags"] is None
    assert state["settings"]["xla_flags"] == runtime.UNKNOWN


def test_no_cpu_flag_for_another_platform():
    assert xla_cpu.engine_flags(jaxlib.__version__, "cuda") == ()
    env = {"XLA_FLAGS": ""}
    assert xla_cpu.write_flags(env, jaxlib.__version__, "cuda") == () and env["XLA_FLAGS"] == ""
    state = _fresh(
        STATE
        + """
import suitcase_jax as sj
from suitcase_jax.integrate import xla_cpu
import jax
jax.config.update("jax_platforms", "cuda")
print(json.dumps(dict(platform=xla_cpu.planned_platform(jax))))
"""
    )
    assert state["platform"] == "cuda"


@pytest.mark.parametrize("version", ["0.4.30", "0.10.2", "0.11.2", "0.12.1", "0.13.0"])
def test_flags_only_for_the_versions_they_were_measured_on(version):
    for f in xla_cpu.engine_flags(version):
        assert xla_cpu._version(f.since) <= xla_cpu._version(version) < xla_cpu._version(f.until)
        assert f.measured and f.pinned_by and f.why
    env: dict[str, str] = {}
    written = xla_cpu.write_flags(env, version)
    assert list(written) == [f.flag for f in xla_cpu.engine_flags(version)]
    before = env.get("XLA_FLAGS")
    assert xla_cpu.write_flags(env, version) == written  # in effect, not written twice
    assert env.get("XLA_FLAGS") == before


def test_table_flags_are_known_to_the_running_xla():
    """Every flag the table writes for this jaxlib parses in this XLA (an unknown flag in
    XLA_FLAGS aborts the process at backend start)."""
    flags = [f.flag for f in xla_cpu.engine_flags(jaxlib.__version__)]
    if not flags:
        pytest.skip(f"the table writes no flag for jaxlib {jaxlib.__version__}")
    for flag in flags:
        out = _fresh(
            """
import json, jax.numpy as jnp
print(json.dumps(float(jnp.arange(4.0).sum())))
""",
            XLA_FLAGS=flag,
        )
        assert out == 6.0, flag


def test_an_unknown_flag_would_be_caught_by_that_check():
    """The check above can fail: a flag no XLA knows aborts the fresh process."""
    base = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run(
        [sys.executable, "-c", "import jax.numpy as jnp; jnp.ones(1).sum()"],
        env={**base, "XLA_FLAGS": "--xla_suitcase_no_such_flag=1"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode != 0 and "xla_suitcase_no_such_flag" in out.stderr


@pytest.mark.parametrize(
    "entry",
    [
        "sj.simulate(v=1.0)",
        "sj.run_batch(sj.Params(v=1.0), beta0=-0.2, omega0=0.0)",
        "from suitcase_jax.sweep import load_config, run_sweep; "
        "run_sweep(load_config('sweeps/quick.toml', out=os.path.join(tmp, 'q.h5')))",
    ],
)
def test_entry_points_without_float64_name_configure(entry):
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = _fresh(f"""
import json, os, tempfile
os.chdir({root!r})
tmp = tempfile.mkdtemp()
import suitcase_jax as sj
try:
    {entry}
    print(json.dumps(dict(error=None)))
except sj.ConfigError as exc:
    print(json.dumps(dict(error=str(exc), files=os.listdir(tmp))))
""")
    assert out["error"] and "suitcase_jax.configure()" in out["error"]
    assert out.get("files") == []  # nothing written


@pytest.mark.parametrize(
    "bad", [{"xla": "fast"}, {"cpu_devices": 0}, {"cpu_devices": "many"}, {"cpu_devices": True}]
)
def test_configure_refuses_bad_values(bad):
    with pytest.raises(runtime.ConfigError, match=repr(list(bad.values())[0])):
        runtime.configure(**bad)
