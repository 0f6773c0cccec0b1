"""Property-based fuzz of sweep configs (issue 8): random TOML within and around the schema.

Whatever the config, `suitcase-jax run` either refuses it (exit 2, one ``error:`` line, nothing
written) or accepts it; it never shows a traceback.  Accepted configs are stopped where the
engine's run would start (a tripwire on its initial-state and step programs; the start-check
program runs, it is the last check of the config).  By then only the run's partial file may
exist: it is created after every check, and the final output never appears.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, event, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from suitcase_jax import batch  # noqa: E402
from suitcase_jax.cli import main  # noqa: E402
from suitcase_jax.model.params import FIELDS  # noqa: E402


class Reached(BaseException):
    pass


def _tripwire(*a, **k):
    raise Reached


# values: mostly plausible numbers, plus everything around them
numbers = st.one_of(
    st.floats(-2.0, 3.0),
    st.floats(1e-4, 0.6),
    st.integers(-3, 40),
    st.sampled_from([0, 1, -1, 1e-12, 1e12, 10**12, math.inf, -math.inf, math.nan]),
)
junk = st.one_of(
    st.text(max_size=5),
    st.booleans(),
    st.lists(st.integers(-2, 2), max_size=3),
    st.dictionaries(st.sampled_from(["a", "values"]), st.integers(0, 2), max_size=2),
)
value = st.one_of(numbers, numbers, numbers, junk)
param_names = st.sampled_from(list(FIELDS) + ["beta0", "omega0", "psi0", "chi0", "nope"])
axis_names = st.sampled_from(
    [
        "v",
        "beta0",
        "e",
        "f",
        "l",
        "h",
        "omega0",
        "psi0",
        "chi0",
        "flight",
        "k",
        "dt",
        "t_end",
        "nope",
    ]
)


def axis_spec():
    linspace = st.fixed_dictionaries(
        {
            "start": numbers,
            "stop": numbers,
            "num": st.one_of(st.integers(-1, 6), st.sampled_from([10**7 + 1, 10**11]), value),
        }
    )
    values = st.fixed_dictionaries(
        {
            "values": st.one_of(
                st.lists(numbers, min_size=0, max_size=4), st.lists(st.booleans(), max_size=3), junk
            )
        }
    )
    extra = st.dictionaries(
        st.sampled_from(["start", "stop", "num", "values", "step"]), value, max_size=3
    )
    return st.one_of(linspace, linspace, values, extra, value)


sections = st.fixed_dictionaries(
    {},
    optional={
        "sweep": st.dictionaries(
            st.sampled_from(["name", "mode", "tile_size", "max_points", "out", "bogus"]),
            st.one_of(value, st.sampled_from(["L", "R", "B", "N", "x"])),
            max_size=3,
        ),
        "params": st.dictionaries(param_names, value, max_size=3),
        "initial": st.dictionaries(
            st.sampled_from(["beta0", "omega0", "psi0", "chi0", "x"]), value, max_size=3
        ),
        "integration": st.dictionaries(
            st.sampled_from(["dt", "t_end", "batch_size", "chunk_steps", "x"]), value, max_size=3
        ),
        "axes": st.one_of(st.dictionaries(axis_names, axis_spec(), max_size=3), value),
        "extra": value,
    },
)


VALID = {
    "sweep": {"name": "fz", "tile_size": 4},
    "initial": {"omega0": 0.0},
    "integration": {"t_end": 1.0, "batch_size": 4},
    "axes": {"v": {"values": [0.5, 1.0]}, "beta0": {"start": -0.3, "stop": -0.1, "num": 2}},
}
DELETE = object()
KEYS = {
    "sweep": st.sampled_from(["name", "mode", "tile_size", "max_points", "out", "bogus"]),
    "params": param_names,
    "initial": st.sampled_from(["beta0", "omega0", "psi0", "chi0", "x"]),
    "integration": st.sampled_from(["dt", "t_end", "batch_size", "chunk_steps", "x"]),
    "axes": axis_names,
}
mutation = st.sampled_from(sorted(KEYS)).flatmap(
    lambda sec: st.tuples(
        st.just(sec),
        KEYS[sec],
        st.one_of(
            st.just(DELETE),
            axis_spec()
            if sec == "axes"
            else st.one_of(value, st.sampled_from(["L", "R", "B", "N"])),
        ),
    )
)


def mutate(changes) -> dict:
    """A valid config with a few keys set to random values or deleted."""
    import copy

    cfg = copy.deepcopy(VALID)
    for sec, key, v in changes:
        table = cfg.setdefault(sec, {})
        if v is DELETE:
            table.pop(key, None)
        else:
            table[key] = v
    return cfg


plausible = st.one_of(st.floats(0.05, 0.5), st.floats(-0.3, -0.05), st.integers(1, 5))
benign = st.sampled_from(["params", "initial", "integration"]).flatmap(
    lambda sec: st.tuples(
        st.just(sec),
        st.sampled_from(
            {
                "params": ["e", "f", "v", "zeta", "mu"],
                "initial": ["omega0", "psi0"],
                "integration": ["t_end"],
            }[sec]
        ),
        plausible,
    )
)
configs = st.one_of(
    st.lists(benign, max_size=3).map(mutate),
    st.lists(st.one_of(benign, mutation), max_size=3).map(mutate),
    st.lists(mutation, min_size=1, max_size=3).map(mutate),
    sections,
)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return (
            "nan"
            if math.isnan(v)
            else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
        )
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)  # JSON string escapes are TOML's
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def to_toml(cfg: dict) -> str:
    lines = []
    for sec, body in cfg.items():
        if sec == "axes" and isinstance(body, dict):
            for name, spec in body.items():
                if isinstance(spec, dict):
                    lines.append(f"[axes.{name}]")
                    lines += [f"{k} = {toml_value(v)}" for k, v in spec.items()]
                else:
                    lines.append(f"[axes]\n{name} = {toml_value(spec)}")
        elif isinstance(body, dict):
            lines.append(f"[{sec}]")
            lines += [f"{k} = {toml_value(v)}" for k, v in body.items()]
        else:
            lines.insert(0, f"{sec} = {toml_value(body)}")
    return "\n".join(lines) + "\n"


@settings(
    max_examples=200,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(cfg=configs, beta0=st.integers(0, 3))
def test_random_configs_never_traceback_never_partial_output(monkeypatch, cfg, beta0):
    monkeypatch.setattr(batch.programs, "init_program", _tripwire)
    monkeypatch.setattr(batch.programs, "mesh_program", _tripwire)
    if beta0 == 0:  # some examples get the one required value, to go deeper into validation
        cfg = {
            **cfg,
            "initial": {"beta0": -0.2, **(cfg.get("initial") or {})}
            if isinstance(cfg.get("initial", {}), dict)
            else cfg["initial"],
        }
    text = to_toml(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        cwd = os.getcwd()
        os.chdir(tmp)
        try:
            Path("c.toml").write_text(text)
            err = io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                try:
                    rc = main(["run", "c.toml", "--quiet", "--out", "o/r.h5"])
                except Reached:
                    rc = None  # a valid config: stopped where the engine starts
            written = sorted(p.name for p in Path(tmp).rglob("*") if p.name != "c.toml")
        finally:
            os.chdir(cwd)
    if rc is None:  # accepted: the partial file of the run in flight, never the output
        assert set(written) <= {"o", "r.h5.partial"}, (text, written)
    else:  # refused: nothing at all
        assert written == [], (text, written)
    event("accepted" if rc is None else "refused")
    if rc is not None:
        lines = err.getvalue().splitlines()
        assert rc == 2 and len(lines) == 1 and lines[0].startswith("error: "), (text, rc, lines)
