"""Parameter validation: every refusal names the field and the offending value."""

import math

import jax
import numpy as np
import pytest

from suitcase_jax import ParamError, Params
from suitcase_jax.model.derived import derive
from suitcase_jax.model.params import FIELD_NAMES


@pytest.mark.parametrize(
    "field,value,words",
    [
        ("h", 0.6, "h=0.6"),  # h >= l (l = 0.58)
        ("l", -1.0, "l=-1"),
        ("b", 0.0, "b=0"),
        ("m", -5.0, "m=-5"),
        ("k", 0.0, "k=0"),
        ("c", -1.0, "c=-1"),
        ("zeta", -0.1, "zeta=-0.1"),
        ("dt", 0.0, "dt=0"),
        ("dt", 30.0, "dt=30"),  # dt > t_end
        ("J_axle", -0.1, "J_axle=-0.1"),
        ("J_length", 0.0, "J_length=0"),
        ("v", math.inf, "v=inf"),
        ("alpha_over", 2.0, "alpha_over=2"),
    ],
)
def test_refusals_name_field_and_value(field, value, words):
    with pytest.raises(ParamError, match=words.replace(".", r"\.")):
        Params(**{field: value})


def test_triangle_inequality_of_inertia():
    with pytest.raises(ParamError, match="J_normal"):
        Params(J_axle=0.01, J_length=0.01, J_normal=1.0)


def test_batched_field_reports_first_bad_element():
    with pytest.raises(ParamError, match="m=-2"):
        Params(m=np.array([1.0, -2.0, 3.0]))


def test_unknown_field_in_replace():
    with pytest.raises(ParamError, match="unknown parameter 'vv'"):
        Params().replace(vv=1.0)


def test_pytree_roundtrip_and_vmap_over_any_field():
    p = Params()
    leaves, tree = jax.tree_util.tree_flatten(p)
    assert len(leaves) == len(FIELD_NAMES)
    assert jax.tree_util.tree_unflatten(tree, leaves) == p
    # derive is vmappable over a batched field (here e): d does not depend on e, rho_C does
    batch = p.replace(e=np.array([0.1, 0.2, 0.3]))
    axes = jax.tree_util.tree_unflatten(tree, [0 if n == "e" else None for n in FIELD_NAMES])
    der = jax.vmap(derive, in_axes=(axes,))(batch)
    assert np.allclose(np.diff(np.asarray(der.d)), 0)
    assert np.all(np.diff(np.asarray(der.rho_C)[:, 0]) > 0)


def test_defaults_and_derived_match_model_md():
    # docs/model.md §3 quotes m_eff 16.6 kg (Fig. 3) and 23.9 kg (Fig. 9)
    fig3 = derive(Params())
    fig9 = derive(Params(e=0.135, f=0.06, m=7.2))
    assert float(fig3.m_eff) == pytest.approx(16.6, abs=0.05)
    assert float(fig9.m_eff) == pytest.approx(23.9, abs=0.05)
    # c = 2 zeta sqrt(k m_eff) unless given; default zeta = 0.2 (docs/model.md §3, v4)
    assert float(fig3.c) == pytest.approx(2 * 0.2 * math.sqrt(2e4 * float(fig3.m_eff)))
    assert float(derive(Params(zeta=0.5)).c) == pytest.approx(
        2 * 0.5 * math.sqrt(2e4 * float(fig3.m_eff))
    )
    assert float(derive(Params(c=100.0)).c) == 100.0
    # the wheel load of the Fig. 3 suitcase: slightly more than m g (docs/model.md §1: 50.4 N)
    from suitcase_jax.model.states import b_forces

    N = b_forces(Params(), fig3, 0.0)[0]
    assert float(N[0] + N[1]) == pytest.approx(50.4, abs=0.05)


def test_contact_rate_m_eff_is_derives():
    """The NumPy m_eff of the resolution check is `derive`'s m_eff (same formula, components)."""
    from suitcase_jax.model.derived import contact_rate

    rng = np.random.default_rng(3)
    for _ in range(6):
        p = Params(
            l=rng.uniform(0.6, 1.2),
            h=rng.uniform(0.2, 0.55),
            b=rng.uniform(0.1, 0.3),
            e=rng.uniform(0.1, 0.5),
            f=rng.uniform(0.0, 0.2),
            m=rng.uniform(2, 10),
            k=rng.uniform(1e4, 1e5),
        )
        m_eff, omega, rate = contact_rate(
            *(
                getattr(p, n)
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
        assert float(m_eff) == pytest.approx(float(derive(p).m_eff), rel=1e-12)
        assert (
            float(rate) == pytest.approx(float(omega)) == pytest.approx(np.sqrt(p.k / float(m_eff)))
        )


@pytest.mark.parametrize(
    "kw", [dict(k=1e10), dict(m=1e-6), dict(dt=1.0), dict(dt=5.0), dict(k=1e15), dict(c=1e8)]
)
def test_step_must_resolve_the_contact(kw):
    """dt * sqrt(k/m_eff) (or the overdamped rate) above 1 is refused, naming k, m_eff, dt."""
    with pytest.raises(ParamError) as info:
        Params(**kw)
    msg = str(info.value)
    assert "dt=" in msg and "k=" in msg and "m_eff=" in msg and "resolve" in msg
    if "c" in kw:
        assert "c=1e+08" in msg
    if "dt" not in kw:
        Params(**kw, dt=1e-8, t_end=1e-6)  # a fine enough step passes


def test_errors_on_arrays_give_the_index_and_text_names_the_field():
    with pytest.raises(ParamError, match=r"m=-2 \(element 1 of an array of shape \(3,\)\)"):
        Params(m=np.array([1.0, -2.0, 3.0]))
    with pytest.raises(ParamError, match=r"dt=0.001 \(element 1 .*k=1e\+10"):
        Params(k=np.array([2e4, 1e10]))
    with pytest.raises(ParamError, match=r"v='abc'"):
        Params(v="abc")


def test_unchecked_builds_the_same_params_without_validation():
    import dataclasses

    good = dict(v=np.array([0.5, 1.0]), e=0.2, c=None)
    a, b = Params(**good), Params.unchecked(**good)
    for f in dataclasses.fields(Params):
        np.testing.assert_array_equal(
            np.asarray(getattr(a, f.name)), np.asarray(getattr(b, f.name))
        )
    assert Params.unchecked(v=-1.0).v == -1.0  # no check: for values checked before
    with pytest.raises(ParamError, match="vee"):
        Params.unchecked(vee=1.0)
