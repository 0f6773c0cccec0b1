"""The engine's programs build for a GPU: each lowers for CUDA with `jax.export` on this
machine (no GPU needed), with none of the CPU-only tricks in it (integrate/xla_cpu.py).

Lowering is the platform-independent part of building a program (tracing, the StableHLO
module); what XLA's CUDA compiler then does is checked by benchmarks/gpu_check.py on a machine
with a GPU.
"""

from __future__ import annotations

import functools

import jax
import pytest

from suitcase_jax import batch
from suitcase_jax.integrate import xla_cpu
from suitcase_jax.integrate.lanes import const_width, lane_width
from suitcase_jax.integrate.schedule import record_lane


def _export(fn, specs, platform):
    leaves, tree = jax.tree_util.tree_flatten(specs)

    def flat(*args):
        return fn(*jax.tree_util.tree_unflatten(tree, args))

    with xla_cpu.for_platform(platform):
        return jax.export.export(jax.jit(flat), platforms=[platform])(*leaves)


def _programs():
    chunk, specs, _ = batch._chunk_spec(
        (64, lane_width(), const_width(), batch.BLOCK, batch.SLOW_BLOCK, batch.INNER)
    )
    return {
        "init": (batch.init_function(1, "psi0"), batch.init_specs(64)),
        "chunk": (chunk, specs),
        "record": (functools.partial(record_lane, n_steps=16), batch.record_specs()),
    }


@pytest.mark.parametrize("name", ["init", "chunk", "record"])
def test_engine_programs_lower_for_cuda_without_cpu_tricks(name):
    fn, specs = _programs()[name]
    exp = _export(fn, specs, "cuda")
    assert exp.platforms == ("cuda",)
    text = exp.mlir_module()
    assert "stablehlo" in text
    if name == "chunk":
        # the hoisting sort is a CPU-only trick (xla_cpu.not_hoisted): not in a GPU program,
        # in the CPU program (so the check can fail)
        assert "stablehlo.sort" not in text
        assert "stablehlo.sort" in _export(fn, specs, "cpu").mlir_module()


def test_no_cpu_limit_on_operand_size_for_a_gpu():
    with xla_cpu.for_platform("cuda"):
        assert xla_cpu.small_bytes() is None
    with xla_cpu.for_platform("cpu"):
        assert xla_cpu.small_bytes() == xla_cpu.SMALL_BYTES
