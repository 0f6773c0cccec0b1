"""The stored compiled programs (suitcase_jax/_program_cache.py): one compilation for every
device, the same numbers compiled or loaded, no stale or damaged entry ever used."""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from suitcase_jax import _program_cache as P

SPECS = (jax.ShapeDtypeStruct((8,), jnp.float64),)


def _poly_fn():
    # a new jitted function per test: nothing shared through JAX's in-memory caches
    return jax.jit(lambda x: jnp.sin(x) * x + 0.5 * x * x - jnp.cos(3.0 * x))


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    monkeypatch.setattr(P, "cache_dir", lambda: str(tmp_path))
    monkeypatch.setattr(P, "_MEMO", {})
    return tmp_path


@pytest.fixture
def compiles(monkeypatch):
    """The devices each call of `compile_for` compiled for."""
    seen, real = [], P.compile_for

    def spy(fn, specs, device):
        seen.append(device)
        return real(fn, specs, device)

    monkeypatch.setattr(P, "compile_for", spy)
    return seen


def test_off_without_cache_dir(monkeypatch):
    monkeypatch.setattr(P, "cache_dir", lambda: None)
    assert P.cache_path("poly", SPECS) is None


def test_one_compilation_for_every_device_and_every_later_process(cache_dir, compiles):
    fn, x = _poly_fn(), jnp.linspace(-2.0, 3.0, 8)
    direct = np.asarray(fn(x))
    devices = jax.local_devices()[:2]
    cold = P.programs_on("poly", fn, SPECS, devices)
    assert compiles == devices[:1]                   # the first device compiled, alone
    assert P.cache_path("poly", SPECS).exists()
    P._MEMO.clear()                                  # a new process: read back from disk
    warm = P.programs_on("poly", _poly_fn(), SPECS, devices)
    assert compiles == devices[:1]                   # nothing compiled again
    for prog, device in zip(cold + warm, devices + devices):
        out = prog(jax.device_put(x, device))
        assert next(iter(out.devices())) == device
        np.testing.assert_array_equal(np.asarray(out), direct)


def test_key_follows_source_shapes_and_machine(cache_dir, monkeypatch):
    a = P.cache_path("poly", SPECS)
    assert P.cache_path("poly", (jax.ShapeDtypeStruct((16,), jnp.float64),)) != a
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
    (prog,) = P.programs_on("poly", fn, SPECS, jax.local_devices()[:1])
    assert len(compiles) == 1
    np.testing.assert_array_equal(np.asarray(prog(x)), np.asarray(fn(x)))
    assert path.read_bytes() != b"not a program"


def test_a_program_from_jax_s_own_cache_is_never_copied(cache_dir, compiles, monkeypatch):
    """XLA:CPU cannot serialise an executable JAX loaded from its persistent cache: when JAX's
    cache served the first device, every device compiles (or loads) its own, nothing stored."""
    real = P.compile_for

    def served(fn, specs, device):
        return real(fn, specs, device)[0], True      # as if JAX's persistent cache had it

    monkeypatch.setattr(P, "compile_for", served)
    devices = jax.local_devices()[:2]
    progs = P.programs_on("poly", _poly_fn(), SPECS, devices)
    assert len(progs) == len(devices)
    assert not P.cache_path("poly", SPECS).exists() and not P._MEMO
