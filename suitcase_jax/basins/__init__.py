"""Basin studies beyond the grid map: outcome fractions with confidence intervals
(`fractions`) and edge tracking on the basin boundary (`edge`)."""
from __future__ import annotations

from .fractions import (Sampling, clopper_pearson, load_fractions_config, parse_sampling,
                        plot_fractions, run_fractions, wilson)

__all__ = ["Sampling", "clopper_pearson", "load_fractions_config", "parse_sampling",
           "plot_fractions", "run_fractions", "wilson"]

from .edge import (EdgeError, EdgeTrack, PolarSaddleSystem, SuitcaseSystem, bisect,  # noqa: E402
                   bisect_start, edge_track)

__all__ += ["EdgeError", "EdgeTrack", "PolarSaddleSystem", "SuitcaseSystem", "bisect",
            "bisect_start", "edge_track"]
