"""Model parameters (docs/model.md §1–§6) as a validated, batchable JAX pytree.

`Params` holds every physical, contact, capture, outcome and integration setting.  It is a
frozen dataclass registered as a pytree: every field is a leaf, so any of them can be given as
an array and batched with `jax.vmap` (the sweep engine does exactly that).  Validation runs on
construction for concrete values (Python or NumPy numbers/arrays) and names the offending field
and value; leaves that are JAX tracers (inside `jit`/`vmap`) are not validated again.

Optional fields (`c`, `J_axle`, `J_length`, `J_normal`) use NaN for "derive the default"
(damping from the ratio ζ, inertia from the box formula), so that a batch may mix given and
derived values.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import numpy as np

from ..errors import ParamError  # defined with the other input errors; re-exported here
from .derived import DT_RATE_MAX, box_inertia, contact_rate, derive

# Field name -> (default, unit, description).  The order is the pytree leaf order.
FIELDS: dict[str, tuple[Any, str, str]] = {
    # geometry (m) and mass (kg); defaults: the paper's Fig. 3 suitcase
    "l": (0.58, "m", "length from the axle midpoint to the towing point A"),
    "h": (0.553, "m", "height of the towing point A above the ground"),
    "b": (0.16, "m", "half track: distance of each wheel from the axle midpoint"),
    "e": (0.3, "m", "centre of mass: distance from the axle along the suitcase length"),
    "f": (0.1, "m", "centre of mass: offset normal to the A-L-R plane, away from the ground"),
    "m": (5.0, "kg", "mass"),
    "J_axle": (math.nan, "kg m2", "moment of inertia about C, axle axis (NaN: box formula)"),
    "J_length": (math.nan, "kg m2", "moment of inertia about C, length axis (NaN: box formula)"),
    "J_normal": (math.nan, "kg m2", "moment of inertia about C, normal axis (NaN: box formula)"),
    "v": (1.0, "m/s", "towing speed"),
    "g": (9.81, "m/s2", "gravitational acceleration"),
    # contact element
    "k": (2.0e4, "N/m", "contact spring stiffness"),
    "zeta": (0.2, "1", "contact damping ratio (used when c is NaN; docs/model.md §3)"),
    "c": (math.nan, "N s/m", "contact damping coefficient (NaN: from zeta)"),
    "mu": (0.8, "1", "side friction coefficient of a free wheel in compliant contact"),
    "v_slip": (0.1, "m/s", "regularisation speed of the side friction"),
    # capture
    "v_capture": (0.01, "m/s", "vertical speed below which a resting wheel may be captured"),
    "z_capture": (1.0e-3, "m", "initial-condition tolerance of a wheel's height"),
    "t_dwell": (0.05, "s", "time a wheel must rest on its spring before capture"),
    # outcomes
    "psi_stable": (1.0e-3, "rad", "fallback heading below which state B counts as stable"),
    "alpha_over": (math.pi / 4, "rad", "roll angle counted as overturning"),
    "psi_max": (math.pi / 2, "rad", "heading counted as jackknifing"),
    # integration
    "t_end": (20.0, "s", "simulated time limit"),
    "dt": (1.0e-3, "s", "fixed RK4 step"),
    "flight": (True, "1", "include the no-wheel state N (False: the paper's three-state variant)"),
}

FIELD_NAMES: tuple[str, ...] = tuple(FIELDS)
OPTIONAL_NAN = ("J_axle", "J_length", "J_normal", "c")


def _is_concrete(x: Any) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _first_index(bad: np.ndarray) -> tuple[int, ...] | None:
    """Index of the first True of `bad` (None for a 0-d array)."""
    bad = np.asarray(bad)
    return None if bad.ndim == 0 else tuple(int(i[0]) for i in np.nonzero(bad))


def _at(index: tuple[int, ...] | None, shape: tuple[int, ...]) -> str:
    if index is None:
        return ""
    where = index[0] if len(index) == 1 else index
    return f" (element {where} of an array of shape {shape})"


def _first_bad(name: str, value: Any, bad: np.ndarray, rule: str) -> None:
    if np.any(bad):
        arr = np.asarray(value, dtype=float)
        bad = np.broadcast_to(bad, np.broadcast_shapes(np.shape(bad), arr.shape))
        i = _first_index(bad)
        shown = np.broadcast_to(arr, bad.shape)[i] if i is not None else arr
        raise ParamError(f"invalid parameter {name}={float(shown):g}{_at(i, bad.shape)}: {rule}")


def _as_float(name: str, value: Any) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except OverflowError:
        shown = (
            f"<an integer of {len(str(abs(value)))} digits>"
            if isinstance(value, int)
            else repr(value)[:80]
        )
        raise ParamError(f"invalid parameter {name}={shown}: too large for a float64") from None
    except (TypeError, ValueError):
        raise ParamError(
            f"invalid parameter {name}={value!r}: must be a number (or an array of numbers)"
        ) from None


@dataclasses.dataclass(frozen=True)
class Params:
    """All parameters of the model (docs/model.md §1–§7) with their defaults; `FIELDS` gives
    units and meaning."""

    l: Any = FIELDS["l"][0]
    h: Any = FIELDS["h"][0]
    b: Any = FIELDS["b"][0]
    e: Any = FIELDS["e"][0]
    f: Any = FIELDS["f"][0]
    m: Any = FIELDS["m"][0]
    J_axle: Any = FIELDS["J_axle"][0]
    J_length: Any = FIELDS["J_length"][0]
    J_normal: Any = FIELDS["J_normal"][0]
    v: Any = FIELDS["v"][0]
    g: Any = FIELDS["g"][0]
    k: Any = FIELDS["k"][0]
    zeta: Any = FIELDS["zeta"][0]
    c: Any = FIELDS["c"][0]
    mu: Any = FIELDS["mu"][0]
    v_slip: Any = FIELDS["v_slip"][0]
    v_capture: Any = FIELDS["v_capture"][0]
    z_capture: Any = FIELDS["z_capture"][0]
    t_dwell: Any = FIELDS["t_dwell"][0]
    psi_stable: Any = FIELDS["psi_stable"][0]
    alpha_over: Any = FIELDS["alpha_over"][0]
    psi_max: Any = FIELDS["psi_max"][0]
    t_end: Any = FIELDS["t_end"][0]
    dt: Any = FIELDS["dt"][0]
    flight: Any = FIELDS["flight"][0]

    def __post_init__(self) -> None:
        for name in FIELD_NAMES:
            val = getattr(self, name)
            if val is None and name in OPTIONAL_NAN:
                object.__setattr__(self, name, math.nan)
        if all(_is_concrete(getattr(self, n)) for n in FIELD_NAMES):
            validate(self)

    @classmethod
    def unchecked(cls, **fields: Any) -> Params:
        """A `Params` built without validation, for values validated already (the grid points
        of a resolved sweep config, each checked once when the config was resolved).  Unknown
        names are still refused; None for an optional field still means NaN."""
        unknown = sorted(set(fields) - set(FIELD_NAMES))
        if unknown:
            raise ParamError(f"unknown parameter {unknown[0]!r}; known: {', '.join(FIELD_NAMES)}")
        obj = object.__new__(cls)
        for n in FIELD_NAMES:
            v = fields.get(n, FIELDS[n][0])
            object.__setattr__(obj, n, math.nan if v is None and n in OPTIONAL_NAN else v)
        return obj

    def replace(self, **changes: Any) -> Params:
        unknown = sorted(set(changes) - set(FIELD_NAMES))
        if unknown:
            raise ParamError(f"unknown parameter {unknown[0]!r}; known: {', '.join(FIELD_NAMES)}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain-Python view (floats/bools, or lists for batched fields)."""
        out: dict[str, Any] = {}
        for n in FIELD_NAMES:
            a = np.asarray(getattr(self, n))
            out[n] = a.tolist() if a.ndim else a.item()
        return out

    def resolved(self) -> dict[str, float]:
        """The derived defaults made explicit (c from zeta, inertia from the box formula)."""
        d = derive(self)
        return {
            **self.to_dict(),
            "c": np.asarray(d.c).tolist(),
            "J_axle": np.asarray(d.J[0]).tolist(),
            "J_length": np.asarray(d.J[1]).tolist(),
            "J_normal": np.asarray(d.J[2]).tolist(),
        }


def _flatten(p: Params):
    return tuple(getattr(p, n) for n in FIELD_NAMES), None


def _unflatten(_aux, leaves) -> Params:
    obj = object.__new__(Params)
    for n, v in zip(FIELD_NAMES, leaves):
        object.__setattr__(obj, n, v)
    return obj


jax.tree_util.register_pytree_node(Params, _flatten, _unflatten)


def validate(p: Params) -> None:
    """Raise `ParamError` naming the first offending field/value (arrays checked elementwise)."""
    a = {n: _as_float(n, getattr(p, n)) for n in FIELD_NAMES}
    for n, x in a.items():
        if n in OPTIONAL_NAN:
            continue
        _first_bad(n, x, ~np.isfinite(x), "must be a finite number")
    for n in (
        "l",
        "h",
        "b",
        "m",
        "k",
        "g",
        "v_slip",
        "v_capture",
        "z_capture",
        "t_dwell",
        "psi_stable",
        "alpha_over",
        "psi_max",
        "t_end",
        "dt",
    ):
        _first_bad(n, a[n], a[n] <= 0, "must be positive")
    for n in ("v", "zeta", "mu"):
        _first_bad(n, a[n], a[n] < 0, "must not be negative")
    _first_bad("c", a["c"], a["c"] < 0, "damping must not be negative")
    _first_bad("c", a["c"], np.isinf(a["c"]), "must be finite (or NaN to use zeta)")
    l, h = np.broadcast_arrays(a["l"], a["h"])
    _first_bad("h", h, h >= l, "the towing height must be below the length l (need 0 < h < l)")
    _first_bad("alpha_over", a["alpha_over"], a["alpha_over"] >= math.pi / 2, "must be below pi/2")
    dt, t_end = np.broadcast_arrays(a["dt"], a["t_end"])
    _first_bad("dt", dt, dt > t_end, "the step must not exceed t_end")
    for n in ("J_axle", "J_length", "J_normal"):
        _first_bad(n, a[n], a[n] <= 0, "inertia must be positive definite (moments > 0)")
        _first_bad(n, a[n], np.isinf(a[n]), "must be finite (or NaN for the box formula)")
    # triangle inequality of principal moments about C (physical inertia tensor)
    J = [
        np.where(np.isnan(a[n]), box, a[n])
        for n, box in zip(
            ("J_axle", "J_length", "J_normal"), box_inertia(a["l"], a["b"], a["f"], a["m"])
        )
    ]
    for i, n in enumerate(("J_axle", "J_length", "J_normal")):
        others = J[(i + 1) % 3] + J[(i + 2) % 3]
        _first_bad(
            n,
            J[i],
            J[i] > others * (1 + 1e-12),
            "principal moments must satisfy the triangle inequality",
        )
    _check_resolution(a)


def _check_resolution(a: dict[str, np.ndarray]) -> None:
    """The step must resolve the contact oscillation: dt * rate <= DT_RATE_MAX (derived.py).

    A step that cannot gives labels to an unresolved integration (a wheel centimetres in the
    ground under 10^9 N, reported as jackknifed), so it is refused, naming k, m_eff and dt.
    """
    m_eff, omega, rate = contact_rate(
        *(
            a[n]
            for n in (
                "l",
                "h",
                "b",
                "e",
                "f",
                "m",
                "J_axle",
                "J_length",
                "J_normal",
                "k",
                "zeta",
                "c",
            )
        )
    )
    dt = a["dt"]
    prod = dt * rate
    bad = ~(prod <= DT_RATE_MAX)  # NaN (a degenerate geometry) counts as unresolved too
    if not np.any(bad):
        return
    shape = np.broadcast_shapes(*(np.shape(x) for x in (prod, dt, m_eff, a["k"], a["c"])))
    bad = np.broadcast_to(bad, shape)
    i = _first_index(bad)
    pick = lambda x: float(np.broadcast_to(x, shape)[i] if i is not None else x)  # noqa: E731
    k, me, om, r, d = pick(a["k"]), pick(m_eff), pick(omega), pick(rate), pick(dt)
    what = (
        (
            f"dt * omega = {d * r:.3g} > {DT_RATE_MAX:g} with omega = sqrt(k/m_eff) = "
            f"{om:.4g} rad/s (k={k:g} N/m, m_eff={me:.4g} kg)"
        )
        if r <= om * (1 + 1e-12)
        else (
            f"dt * rate = {d * r:.3g} > {DT_RATE_MAX:g} with the overdamped contact's fastest rate "
            f"{r:.4g} 1/s (c={pick(a['c']):g} N s/m, k={k:g} N/m, m_eff={me:.4g} kg, omega = "
            f"sqrt(k/m_eff) = {om:.4g} rad/s)"
        )
    )
    raise ParamError(
        f"invalid parameter dt={d:g}{_at(i, shape)}: the step does not resolve the "
        f"contact oscillation: {what}; use dt <= {DT_RATE_MAX / r:.3g} s or a "
        "softer contact"
    )
