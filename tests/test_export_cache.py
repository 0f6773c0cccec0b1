"""The exported-program cache (suitcase_jax/_export_cache.py): same numbers on both routes,
no stale or damaged entry ever used."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from suitcase_jax import _export_cache as E

SPECS = (jax.ShapeDtypeStruct((8,), jnp.float64),)


@jax.jit
def _poly(x):
    return jnp.sin(x) * x + 0.5 * x * x - jnp.cos(3.0 * x)


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(E, "cache_dir", lambda: str(tmp_path))
    monkeypatch.setattr(E, "_LOADED", {})
    return tmp_path


def test_off_without_cache_dir(monkeypatch):
    monkeypatch.setattr(E, "cache_dir", lambda: None)
    assert E.cache_path("poly", SPECS) is None
    assert E.exported("poly", _poly, SPECS) is None


def test_routes_agree_bit_for_bit(cache_dir):
    x = jnp.linspace(-2.0, 3.0, 8)
    direct = np.asarray(_poly(x))
    cold = E.compile_on("poly", _poly, SPECS, jax.devices()[0])
    path = E.cache_path("poly", SPECS)
    assert path.exists()
    E._LOADED.clear()                     # a new process: read back from disk
    warm = E.compile_on("poly", _poly, SPECS, jax.devices()[0])
    np.testing.assert_array_equal(np.asarray(cold(x)), direct)
    np.testing.assert_array_equal(np.asarray(warm(x)), direct)


def test_key_follows_source_and_shapes(cache_dir, monkeypatch):
    a = E.cache_path("poly", SPECS)
    assert E.cache_path("poly", (jax.ShapeDtypeStruct((16,), jnp.float64),)) != a
    monkeypatch.setattr(E, "source_digest", lambda: "edited engine")
    assert E.cache_path("poly", SPECS) != a       # an edited package never loads the old entry


def test_damaged_entry_is_replaced(cache_dir):
    path = E.cache_path("poly", SPECS)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a program")
    exp = E.exported("poly", _poly, SPECS)
    x = jnp.arange(8.0)
    np.testing.assert_array_equal(np.asarray(exp.call(x)), np.asarray(_poly(x)))
    assert path.read_bytes() != b"not a program"
