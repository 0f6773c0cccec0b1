"""The stored compiled programs (suitcase_jax/_program_cache.py): compiled once, loaded by
later processes with the same numbers on the same devices, no stale or damaged entry ever used,
never a copy of what JAX's own cache loaded."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from suitcase_jax import _program_cache as P

SPECS = P.on_default_device((jax.ShapeDtypeStruct((8,), jnp.float64),))


def _poly_fn():
    # a new function per test: nothing shared through JAX's in-memory caches
    return lambda x: jnp.sin(x) * x + 0.5 * x * x - jnp.cos(3.0 * x)


def _mesh_specs(devices):
    mesh = jax.sharding.Mesh(np.array(devices), ("i",))
    at = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("i"))
    return (jax.ShapeDtypeStruct((8 * len(devices),), jnp.float64, sharding=at),), at


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(P, "cache_dir", lambda: str(tmp_path))
    monkeypatch.setattr(P, "_MEMO", {})
    return tmp_path


@pytest.fixture
def compiles(monkeypatch):
    """The names of the programs each call of `compile_for` compiled."""
    seen, real = [], P.compile_for

    def spy(fn, specs):
        seen.append(fn.__name__)
        return real(fn, specs)

    monkeypatch.setattr(P, "compile_for", spy)
    return seen


def test_off_without_cache_dir(monkeypatch):
    monkeypatch.setattr(P, "cache_dir", lambda: None)
    assert P.cache_path("poly", SPECS) is None


def test_compiled_once_for_its_devices_and_loaded_by_every_later_process(cache_dir,
                                                                         compiles):
    devices = jax.local_devices()[:2]
    specs, at = _mesh_specs(devices)
    x = jnp.linspace(-2.0, 3.0, specs[0].shape[0])
    direct = np.asarray(jax.jit(_poly_fn())(x))
    cold = P.program("poly", _poly_fn(), specs)
    assert len(compiles) == 1
    assert P.cache_path("poly", specs).exists()
    P._MEMO.clear()                                  # a new process: read back from disk
    warm = P.program("poly", _poly_fn(), specs)
    assert len(compiles) == 1                        # nothing compiled again
    for prog in (cold, warm):
        out = prog(jax.device_put(x, at))
        assert {s.device for s in out.addressable_shards} == set(devices)
        np.testing.assert_array_equal(np.asarray(out), direct)


def test_key_follows_source_shapes_and_machine(cache_dir, monkeypatch):
    a = P.cache_path("poly", SPECS)
    longer = P.on_default_device((jax.ShapeDtypeStruct((16,), jnp.float64),))
    assert P.cache_path("poly", longer) != a
    if len(jax.local_devices()) > 1:                 # the same shape on other devices
        assert P.cache_path("poly", _mesh_specs(jax.local_devices()[:2])[0]) != a
    monkeypatch.setattr(P, "source_digest", lambda: "edited engine")
    b = P.cache_path("poly", SPECS)
    assert b != a                                    # an edited package never loads the old entry
    monkeypatch.setattr(P, "machine", lambda: "another CPU")
    assert P.cache_path("poly", SPECS) not in (a, b)


def test_damaged_entry_is_compiled_again_and_replaced(cache_dir, compiles):
    path = P.cache_path("poly", SPECS)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not a program")
    fn, x = _poly_fn(), jnp.arange(8.0)
    prog = P.program("poly", fn, SPECS)
    assert len(compiles) == 1
    np.testing.assert_array_equal(np.asarray(prog(x)), np.asarray(jax.jit(fn)(x)))
    assert path.read_bytes() != b"not a program"


def test_a_program_from_jax_s_own_cache_is_compiled_afresh_and_stored(cache_dir, compiles,
                                                                        monkeypatch):
    """XLA:CPU cannot serialise an executable JAX loaded from its persistent cache: where JAX's
    cache served it, the program is compiled again under a fresh name, and that is stored."""
    real, served = P.compile_for, []

    def first_from_jax_cache(fn, specs):
        compiled, _ = real(fn, specs)
        served.append(not served)
        return compiled, served[-1]                  # as if JAX's cache had the first one

    monkeypatch.setattr(P, "compile_for", first_from_jax_cache)
    x = jnp.arange(8.0)
    prog = P.program("poly", _poly_fn(), SPECS)
    assert served == [True, False]
    first, second = compiles                         # compiled again, under a fresh name
    assert second.startswith(first + "_") and len(P._MEMO) == 1
    assert P.cache_path("poly", SPECS).exists()
    np.testing.assert_array_equal(np.asarray(prog(x)), np.asarray(jax.jit(_poly_fn())(x)))


def test_programs_are_named_after_their_key(cache_dir, compiles):
    """A changed key (e.g. an edited package with the same HLO) changes the program's name,
    so JAX's persistent cache cannot serve it an executable compiled before."""
    P.program("poly", _poly_fn(), SPECS)
    assert compiles[0].startswith("poly_") and compiles[0][5:] == \
        P._key("poly", SPECS).split("-", 1)[1]


def test_with_the_store_off_a_program_from_jax_s_cache_is_used_as_it_is(monkeypatch, compiles):
    """Nothing to store: JAX's persistent cache serving the program is the warm start (the
    baseline of benchmarks/warm_start.py), not a reason to compile again."""
    monkeypatch.setattr(P, "cache_dir", lambda: None)
    monkeypatch.setattr(P, "_MEMO", {})
    real = P.compile_for
    monkeypatch.setattr(P, "compile_for", lambda fn, specs: (real(fn, specs)[0], True))
    x = jnp.arange(8.0)
    prog = P.program("poly", _poly_fn(), SPECS)
    assert len(compiles) == 1 and not P._MEMO
    np.testing.assert_array_equal(np.asarray(prog(x)), np.asarray(jax.jit(_poly_fn())(x)))
