"""The engine's programs kept as `jax.export` artifacts (suitcase_jax/programs.py): exported
once, deserialised by later processes without tracing, with the same numbers on the same
devices; never a stale, damaged, foreign or planted entry used, nothing ever unpickled."""

from __future__ import annotations

import os
import pickle
import stat

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from suitcase_jax import programs as P
from suitcase_jax import runtime

SPECS = P.on_default_device((jax.ShapeDtypeStruct((8,), jnp.float64),))
X = np.linspace(-1.0, 2.0, 8)


def _poly(x):
    return jnp.sin(x) * x + 0.5 * x * x - jnp.cos(3.0 * x)


@pytest.fixture
def store(tmp_path, monkeypatch):
    monkeypatch.setattr(P, "cache_dir", lambda: str(tmp_path))
    monkeypatch.setattr(P, "_MEMO", {})
    return tmp_path


@pytest.fixture
def exports(monkeypatch):
    """The programs each call traced and exported."""
    seen, real = [], P.export

    def spy(fn, in_tree, leaves):
        seen.append(fn)
        return real(fn, in_tree, leaves)

    monkeypatch.setattr(P, "export", spy)
    return seen


def _fresh_process(monkeypatch):
    monkeypatch.setattr(P, "_MEMO", {})


def test_no_store_without_cache_dir(monkeypatch, exports):
    monkeypatch.setattr(P, "cache_dir", lambda: None)
    monkeypatch.setattr(P, "_MEMO", {})
    assert P.cache_path("poly", SPECS) is None
    prog = P.program("poly", _poly, SPECS)
    np.testing.assert_array_equal(np.asarray(prog(X)), np.asarray(jax.jit(_poly)(X)))
    assert P.program("poly", _poly, SPECS) is prog and len(exports) == 1  # kept in memory


def test_exported_once_then_loaded_without_tracing(store, exports, monkeypatch):
    first = np.asarray(P.program("poly", _poly, SPECS)(X))
    path = P.cache_path("poly", SPECS)
    assert path.exists() and len(exports) == 1
    # data only: a flatbuffer that JAX's deserialiser reads, not a pickle
    assert jax.export.deserialize(bytearray(path.read_bytes())).fun_name
    _fresh_process(monkeypatch)
    again = np.asarray(P.program("poly", _poly, SPECS)(X))
    assert len(exports) == 1  # nothing traced
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, np.asarray(jax.jit(_poly)(X)))


def test_folder_and_entries_are_private(store):
    P.program("poly", _poly, SPECS)
    path = P.cache_path("poly", SPECS)
    assert stat.S_IMODE(path.parent.stat().st_mode) == 0o700
    assert stat.S_IMODE(path.stat().st_mode) == 0o600


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty"])
def test_damaged_entry_is_exported_again(store, exports, monkeypatch, damage):
    P.program("poly", _poly, SPECS)
    path = P.cache_path("poly", SPECS)
    blob = path.read_bytes()
    path.write_bytes(
        {"truncated": blob[: len(blob) // 3], "garbage": os.urandom(4096), "empty": b""}[damage]
    )
    _fresh_process(monkeypatch)
    out = np.asarray(P.program("poly", _poly, SPECS)(X))
    assert len(exports) == 2
    np.testing.assert_array_equal(out, np.asarray(jax.jit(_poly)(X)))
    assert path.read_bytes() != b""  # rewritten whole


def test_an_untrusted_entry_is_never_read(store, exports, monkeypatch):
    """Group- or world-writable entries (someone else could have written them) are ignored."""
    P.program("poly", _poly, SPECS)
    path = P.cache_path("poly", SPECS)
    os.chmod(path, 0o666)
    _fresh_process(monkeypatch)
    P.program("poly", _poly, SPECS)
    assert len(exports) == 2


class _Planted:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):  # what unpickling this would run
        return (open, (self.marker, "w"))


def test_a_planted_pickle_runs_nothing(store, exports, monkeypatch, tmp_path):
    P.program("poly", _poly, SPECS)
    path = P.cache_path("poly", SPECS)
    marker = tmp_path / "pwned"
    path.write_bytes(pickle.dumps(_Planted(str(marker))))
    os.chmod(path, 0o600)
    _fresh_process(monkeypatch)
    out = np.asarray(P.program("poly", _poly, SPECS)(X))
    assert not marker.exists()
    assert len(exports) == 2  # refused as damaged, exported again
    np.testing.assert_array_equal(out, np.asarray(jax.jit(_poly)(X)))


def test_key_follows_the_applied_settings_and_the_shapes(monkeypatch):
    base = P._key("poly", SPECS)
    assert P._key("poly", P.on_default_device((jax.ShapeDtypeStruct((16,), jnp.float64),))) != base
    real = runtime.settings()
    monkeypatch.setattr(P, "settings", lambda: {**real, "xla_flags": "--xla_cpu_max_isa=SSE4_2"})
    assert P._key("poly", SPECS) != base


def test_nothing_stored_when_the_applied_settings_are_unknown(store, monkeypatch):
    """configure() ran after the backend started: what applied is unknown, so no program is
    stored under a key that would claim it."""
    real = runtime.settings()
    monkeypatch.setattr(P, "settings", lambda: {**real, "xla_flags": runtime.UNKNOWN})
    assert P.cache_path("poly", SPECS) is None
    P.program("poly", _poly, SPECS)
    assert not any(store.rglob("*.jaxexport"))


def test_a_mesh_program_is_exported_and_loaded_for_its_devices(store, exports, monkeypatch):
    if len(jax.local_devices()) < 2:
        pytest.skip("one JAX device in this process")
    devs = np.array(jax.local_devices()[:2])
    mesh = jax.sharding.Mesh(devs, ("i",))
    at = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("i"))
    specs = (jax.ShapeDtypeStruct((16,), jnp.float64, sharding=at),)
    x = np.linspace(0.0, 1.0, 16)
    first = P.program("mesh", _poly, specs)(jax.device_put(x, at))
    _fresh_process(monkeypatch)
    again = P.program("mesh", _poly, specs)(jax.device_put(x, at))
    assert len(exports) == 1
    assert {s.device for s in again.addressable_shards} == set(devs.flat)
    np.testing.assert_array_equal(np.asarray(first), np.asarray(again))
    np.testing.assert_array_equal(np.asarray(again), np.asarray(jax.jit(_poly)(x)))
