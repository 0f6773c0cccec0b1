"""XLA:CPU settings the engine is measured with (applied before JAX starts its backend).

XLA:CPU's newer fusion emitters (the default since jaxlib 0.5) recompute the shared terms of a
large elementwise fusion once per use: the flight state's right-hand side ran 15x slower with
them (15.7 vs 1.0 us per lane, benchmarks/step_cost.py), and the engine's chunk took minutes to
compile.  The classic emitters are selected unless the user has chosen: set
``SUITCASE_JAX_XLA_DEFAULTS=0`` to leave XLA_FLAGS alone, or put your own
``--xla_cpu_use_fusion_emitters`` in XLA_FLAGS.  The flags only take effect if JAX has not yet
started its backend in this process (they are recorded in every results file).
"""
from __future__ import annotations

from typing import MutableMapping

ENGINE_FLAGS = ("--xla_cpu_use_fusion_emitters=false",)


def configure_xla(environ: MutableMapping[str, str]) -> None:
    if environ.get("SUITCASE_JAX_XLA_DEFAULTS", "1") == "0":
        return
    flags = environ.get("XLA_FLAGS", "")
    extra = [f for f in ENGINE_FLAGS if f.split("=")[0] not in flags]
    if extra:
        environ["XLA_FLAGS"] = " ".join([flags, *extra]).strip()
