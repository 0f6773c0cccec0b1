"""The real engine as a classifier: coordinate rows -> outcome codes, one `run_batch` per call.

`EngineClassifier(cfg, names)` turns rows of values of the parameters/initial conditions
`names` (any Params field, beta0, omega0, psi0 or chi0) into outcome codes, the other values
taken from the sweep config `cfg` (its fixed parameters and initial conditions).  Each call is
one `run_batch` over all rows, with per-lane parameters: all brackets of a bisection round in
one batch.  It counts the trajectories it ran and the time they took.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .. import batch
from ..errors import UserError
from ..model.params import FIELDS, ParamError, Params
from ..sweep.config import INITIAL_NAMES, SweepConfig


class EngineClassifier:
    def __init__(
        self,
        cfg: SweepConfig,
        names: Sequence[str],
        *,
        devices=None,
        batch_size: int | None = None,
        chunk_steps: int | None = None,
        fixed: Mapping[str, Any] | None = None,
    ):
        bad = [n for n in names if n not in FIELDS and n not in INITIAL_NAMES]
        if bad:
            raise UserError(
                f"unknown coordinate {bad[0]!r}: use a Params field or one of "
                f"{', '.join(INITIAL_NAMES)}"
            )
        self.cfg = cfg
        self.names = tuple(names)
        self.devices = devices
        self.batch_size = cfg.batch_size if batch_size is None else int(batch_size)
        self.chunk_steps = cfg.chunk_steps if chunk_steps is None else int(chunk_steps)
        self.fields = dict(cfg.fixed)
        self.initial = dict(cfg.initial)
        for k, v in dict(fixed or {}).items():
            (self.initial if k in INITIAL_NAMES else self.fields)[k] = v
        angle = cfg.angle_given
        if "chi0" in self.names or "chi0" in self.initial:
            angle = "chi0"
        self.angle = angle
        self.n_trajectories = 0
        self.n_calls = 0
        self.wall_s = 0.0

    def inputs(self, points: np.ndarray):
        """(params, beta0, omega0, angle0) of the rows of `points` (m, len(names))."""
        points = np.asarray(points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != len(self.names):
            raise UserError(
                f"points of shape {points.shape}: expected (m, {len(self.names)}) "
                f"columns {', '.join(self.names)}"
            )
        m = points.shape[0]
        fields = dict(self.fields)
        col = {n: points[:, i] for i, n in enumerate(self.names)}
        for n, vals in col.items():
            if n in FIELDS:
                fields[n] = vals.astype(bool) if n == "flight" else vals
        params = Params(**fields)

        def ic(name):
            if name in col:
                return col[name]
            if name not in self.initial:
                raise UserError(
                    f"initial condition {name} is neither a coordinate nor fixed in the config"
                )
            return np.full(m, float(self.initial[name]))

        return params, ic("beta0"), ic("omega0"), ic(self.angle)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        if points.size == 0:
            return np.empty(0, dtype=np.int64)
        t0 = time.perf_counter()
        try:
            params, b, o, s = self.inputs(points)
            res = batch.run_batch(
                params,
                b,
                o,
                mode=self.cfg.mode,
                batch_size=self.batch_size,
                chunk_steps=self.chunk_steps,
                devices=self.devices,
                **{self.angle: s},
            )
        except ParamError as exc:
            raise UserError(" ".join(str(exc).split())) from None
        self.wall_s += time.perf_counter() - t0
        self.n_trajectories += points.shape[0]
        self.n_calls += 1
        return np.asarray(res["outcome"], dtype=np.int64)
