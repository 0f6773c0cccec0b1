"""The XLA settings the package applies at import (suitcase_jax/_xla.py): the user's own
choices win, and an opt-out leaves everything alone."""
from suitcase_jax import _xla


class FakeConfig:
    def __init__(self, value=-1, started=False):
        self.jax_num_cpu_devices = value
        self.started = started
        self.updates = []

    def update(self, name, value):
        if self.started:
            raise RuntimeError("backends already initialised")
        self.updates.append((name, value))


class FakeJax:
    def __init__(self, **kw):
        self.config = FakeConfig(**kw)


def test_engine_flags_added_once_and_user_flags_kept():
    env = {"XLA_FLAGS": "--xla_dump_to=/tmp/x"}
    _xla.configure_xla(env)
    _xla.configure_xla(env)
    for flag in _xla.ENGINE_FLAGS:
        assert env["XLA_FLAGS"].count(flag.split("=")[0]) == 1
    assert env["XLA_FLAGS"].startswith("--xla_dump_to=/tmp/x")
    own = {"XLA_FLAGS": "--xla_cpu_max_isa=AVX2"}
    _xla.configure_xla(own)
    assert "--xla_cpu_max_isa=AVX2" in own["XLA_FLAGS"]
    assert own["XLA_FLAGS"].count("--xla_cpu_max_isa") == 1
    off = {"SUITCASE_JAX_XLA_DEFAULTS": "0"}
    _xla.configure_xla(off)
    assert "XLA_FLAGS" not in off


def test_one_cpu_device_per_core_unless_the_user_chose():
    jax = FakeJax()
    _xla.configure_devices(jax, {})
    assert jax.config.updates == [("jax_num_cpu_devices", _xla.cpu_cores())]
    for env in ({"JAX_NUM_CPU_DEVICES": "3"}, {"SUITCASE_JAX_XLA_DEFAULTS": "0"},
                {"XLA_FLAGS": "--xla_force_host_platform_device_count=4"}):
        jax = FakeJax()
        _xla.configure_devices(jax, env)
        assert jax.config.updates == [], env
    jax = FakeJax(value=3)                   # already set in this process
    _xla.configure_devices(jax, {})
    assert jax.config.updates == []
    jax = FakeJax(started=True)              # too late: keep what the process has, no error
    _xla.configure_devices(jax, {})
    assert jax.config.updates == []
