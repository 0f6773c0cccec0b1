"""Parameter validation: every refusal names the field and the offending value."""
import math

import jax
import numpy as np
import pytest

from suitcase_jax import Params, ParamError
from suitcase_jax.model.derived import derive
from suitcase_jax.model.params import FIELD_NAMES


@pytest.mark.parametrize("field,value,words", [
    ("h", 0.6, "h=0.6"),            # h >= l (l = 0.58)
    ("l", -1.0, "l=-1"),
    ("b", 0.0, "b=0"),
    ("m", -5.0, "m=-5"),
    ("k", 0.0, "k=0"),
    ("c", -1.0, "c=-1"),
    ("zeta", -0.1, "zeta=-0.1"),
    ("dt", 0.0, "dt=0"),
    ("dt", 30.0, "dt=30"),           # dt > t_end
    ("J_axle", -0.1, "J_axle=-0.1"),
    ("J_length", 0.0, "J_length=0"),
    ("v", math.inf, "v=inf"),
    ("alpha_over", 2.0, "alpha_over=2"),
])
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
    # MODEL.md §3 quotes m_eff 16.6 kg (Fig. 3) and 23.9 kg (Fig. 9)
    fig3 = derive(Params())
    fig9 = derive(Params(e=0.135, f=0.06, m=7.2))
    assert float(fig3.m_eff) == pytest.approx(16.6, abs=0.05)
    assert float(fig9.m_eff) == pytest.approx(23.9, abs=0.05)
    # c = 2 zeta sqrt(k m_eff) unless given; MODEL.md v4 default zeta = 0.2
    assert float(fig3.c) == pytest.approx(2 * 0.2 * math.sqrt(2e4 * float(fig3.m_eff)))
    assert float(derive(Params(zeta=0.5)).c) == pytest.approx(
        2 * 0.5 * math.sqrt(2e4 * float(fig3.m_eff)))
    assert float(derive(Params(c=100.0)).c) == 100.0
    # the wheel load of the Fig. 3 suitcase: slightly more than m g (MODEL.md §1: 50.4 N)
    from suitcase_jax.model.states import b_forces
    N = b_forces(Params(), fig3, 0.0)[0]
    assert float(N[0] + N[1]) == pytest.approx(50.4, abs=0.05)
