"""Step-size checks that take minutes (run with `python -m pytest -m slow`).

The full study with its tables is `benchmarks/step_size_study.py` (docs/numerics.md).
"""

import numpy as np
import pytest

import suitcase_jax as sj
from suitcase_jax.batch import run_batch

pytestmark = pytest.mark.slow


def _cases(n=16, seed=3):
    rng = np.random.default_rng(seed)
    v = rng.uniform(0.4, 3.0, n)
    e = rng.uniform(0.08, 0.3, n)
    f = rng.uniform(0.03, 0.12, n)
    beta0 = -rng.uniform(0.03, 0.4, n)
    psi0 = rng.choice([0.0, 0.05, -0.1], n)
    return v, e, f, beta0, psi0


@pytest.mark.parametrize("flight", [True, False])
def test_outcomes_agree_between_dt_and_a_quarter_of_it(flight):
    v, e, f, beta0, psi0 = _cases()
    geom = dict(l=0.58, h=0.553, b=0.16, m=7.2) if flight else dict(l=1.0, h=0.6, b=0.3, m=10.0)
    if not flight:
        e, beta0 = e + 0.3, 2 * beta0
    out = {}
    for dt in (1e-3, 2.5e-4):
        params = sj.Params(**geom, e=e, f=f, v=v, flight=flight, dt=dt, t_end=8.0)
        out[dt] = run_batch(params, beta0, np.zeros_like(v), psi0, batch_size=16)
    same = out[1e-3]["outcome"] == out[2.5e-4]["outcome"]
    assert same.mean() >= 0.9, (out[1e-3]["outcome"], out[2.5e-4]["outcome"])


def test_rk4_fourth_order_on_a_one_wheel_stretch():
    T = 0.12
    ref = sj.simulate(sj.Params(dt=T / 1920, t_end=T), beta0=-0.2, psi0=0.1).history
    errs = []
    for dt in (4e-3, 2e-3, 1e-3):
        h = sj.simulate(sj.Params(dt=dt, t_end=T), beta0=-0.2, psi0=0.1).history
        assert h["state"][-1] == 1 and abs(h["t"][-1] - T) < 1e-12
        errs.append(max(abs(h[k][-1] - ref[k][-1]) for k in ("beta", "omega", "psi")))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all((orders > 3.6) & (orders < 4.4)), (errs, orders)
