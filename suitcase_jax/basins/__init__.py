"""Basins of attraction beyond the grid: refined boundaries, minimal fatal perturbations,
design charts (docs/basins.md).

* `refine` — vectorised bisection of every stable/non-stable bracket of a coarse map, all
  brackets of all columns in one engine batch per round (engine-agnostic: a classifier is any
  function of coordinate rows returning outcome codes);
* `engine` — `EngineClassifier`, the real engine (`batch.run_batch`) as such a classifier;
* `perturbation` — the minimal fatal perturbation in a scaled norm on (beta0, Omega0[, psi0]);
* `design` — the critical speed v*(e, f, ...) by bisection in v, and the basin fraction.
"""
from __future__ import annotations

from .refine import (Brackets, ColumnBrackets, RefinedBoundary, column_brackets, is_stable,
                     refine_brackets, refine_map)

__all__ = ["Brackets", "ColumnBrackets", "RefinedBoundary", "column_brackets", "is_stable",
           "refine_brackets", "refine_map"]
