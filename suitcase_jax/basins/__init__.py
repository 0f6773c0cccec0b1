"""Basins of attraction beyond the grid (docs/basins.md): refined boundaries, minimal fatal
perturbations, design charts, outcome fractions with confidence intervals, edge tracking,
fractal measures of boundaries.

* `quadtree` — adaptive two-dimensional refinement of a boundary (finds loops and filaments
  between the coarse points; engine-agnostic);
* `refine` — vectorised bisection of every stable/non-stable bracket of a coarse map, all
  brackets of all columns in one engine batch per round (engine-agnostic: a classifier is any
  function of coordinate rows returning outcome codes);
* `engine` — `EngineClassifier`, the real engine (`batch.run_batch`) as such a classifier;
* `perturbation` — the minimal fatal perturbation in a scaled norm on (beta0, Omega0[, psi0]);
* `design` — the critical speed v*(e, f, ...) by bisection in v, and the basin fraction;
* `fractions` — Monte-Carlo outcome fractions with Wilson / Clopper-Pearson intervals;
* `edge` — edge tracking by bisection: a long trajectory on the basin boundary;
* `fractal` — basin entropy, boundary basin entropy and the uncertainty exponent of a map.
"""

from __future__ import annotations

from .refine import (
    Brackets,
    ColumnBrackets,
    RefinedBoundary,
    column_brackets,
    is_stable,
    refine_brackets,
    refine_map,
)

__all__ = [
    "Brackets",
    "ColumnBrackets",
    "RefinedBoundary",
    "column_brackets",
    "is_stable",
    "refine_brackets",
    "refine_map",
]

from .quadtree import QuadtreeResult, refine_quadtree

__all__ += ["QuadtreeResult", "refine_quadtree"]

from .fractal import basin_entropy, uncertainty_exponent  # noqa: E402

__all__ += ["basin_entropy", "uncertainty_exponent"]


from .fractions import (  # noqa: E402
    Sampling,
    clopper_pearson,
    load_fractions_config,
    parse_sampling,
    plot_fractions,
    run_fractions,
    wilson,
)

__all__ += [
    "Sampling",
    "clopper_pearson",
    "load_fractions_config",
    "parse_sampling",
    "plot_fractions",
    "run_fractions",
    "wilson",
]

from .edge import (  # noqa: E402
    EdgeError,
    EdgeTrack,
    PolarSaddleSystem,
    SuitcaseSystem,
    bisect,
    bisect_start,
    edge_track,
)

__all__ += [
    "EdgeError",
    "EdgeTrack",
    "PolarSaddleSystem",
    "SuitcaseSystem",
    "bisect",
    "bisect_start",
    "edge_track",
]
