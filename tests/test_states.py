"""Each motion state's accelerations and forces against independent routes (docs/model.md §7).

Routes used here, written independently of the package's derivation:
- a Cartesian KKT system in omega-space (constraint accelerations of z_P = 0 and no-slip, with
  the multipliers as the ground forces) for states B, L, R;
- the Euler–Lagrange equations of the flight state in Z-Y-X angles, by automatic
  differentiation of the Lagrangian (no Newton–Euler at all);
- the Routh–Voss (Lagrange–d'Alembert) equation of the beta coordinate of state L, whose
  constraint force does no virtual work.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from suitcase_jax import Params
from suitcase_jax.integrate.rk4 import rk4
from suitcase_jax.model.derived import derive
from suitcase_jax.model.geometry import EX, EY, EZ, heading, zyx_to_matrix
from suitcase_jax.model.states import (
    LEFT,
    RIGHT,
    b_exact,
    b_forces,
    one_wheel_omega,
    one_wheel_pose,
    rhs_B,
    rhs_L,
    rhs_N,
    rhs_R,
)
from suitcase_jax.model.transitions import (
    one_wheel_start,
    one_wheel_start_heading,
    to_B,
    to_N,
    to_one_wheel,
)

P = Params()  # the Fig. 3 suitcase
P9 = Params(e=0.135, f=0.06, m=7.2)  # the Fig. 9 suitcase
NOFLAGS = jnp.zeros(2, dtype=bool)


def kkt(p, der, Q, omega, wheels, M_ext):
    """omega_dot and multipliers (N_w..., Lambda) from the constrained Newton–Euler KKT system."""
    I_A = Q @ der.I_A @ Q.T
    rho_C = Q @ der.rho_C
    rhs0 = p.m * jnp.cross(rho_C, jnp.array([0, 0, -p.g])) + M_ext - jnp.cross(omega, I_A @ omega)
    y = Q @ EY
    rows, acc = [], []
    for r0 in wheels:
        r = Q @ r0
        rows.append(jnp.cross(r, EZ))  # z_ddot = (r x e_z) . omega_dot + ...
        acc.append(-EZ @ jnp.cross(omega, jnp.cross(omega, r)))
    r = Q @ wheels[0]
    vel = p.v * EX + jnp.cross(omega, r)
    rows.append(jnp.cross(r, y))  # d/dt[(v_A + omega x r) . y] = 0
    acc.append(-(jnp.cross(omega, jnp.cross(omega, r)) @ y) - vel @ jnp.cross(omega, y))
    C = jnp.stack(rows)  # (k, 3)
    k = C.shape[0]
    K = jnp.block([[I_A, -C.T], [C, jnp.zeros((k, k))]])
    sol = jnp.linalg.solve(K, jnp.concatenate([rhs0, jnp.stack(acc)]))
    return sol[:3], sol[3:]


@pytest.mark.parametrize("params", [P, P9])
@pytest.mark.parametrize("side", [LEFT, RIGHT])
@pytest.mark.parametrize(
    "beta,psi,Omega", [(-0.2, 0.1, 0.0), (0.15, -0.3, 1.7), (-0.05, 0.4, -2.5)]
)
def test_one_wheel_state_against_kkt(params, side, beta, psi, Omega):
    der = derive(params)
    beta = beta if side == LEFT else -beta
    x = jnp.array([beta, psi, 0.0, Omega, 0.0, 0.0])
    ev = (rhs_L if side == LEFT else rhs_R)(params, der, x, NOFLAGS)
    rho = der.rho_L if side == LEFT else der.rho_R
    omd, lam = kkt(params, der, ev.Q, ev.omega, [rho], jnp.zeros(3))
    # the package's omega_dot: finite differences of omega(beta, psi, Omega) along the flow
    h = 1e-6
    b_dot, p_dot, O_dot = ev.dx[0], ev.dx[1], ev.dx[3]

    def w(t):
        return one_wheel_omega(
            params, der, side, beta + t * b_dot, psi + t * p_dot, Omega + t * O_dot
        )[0]

    omd_pkg = (w(h) - w(-h)) / (2 * h)
    np.testing.assert_allclose(omd_pkg, omd, rtol=1e-6, atol=1e-6)
    assert float(ev.N[side]) == pytest.approx(float(lam[0]), rel=1e-9, abs=1e-9)
    assert float(ev.Lam) == pytest.approx(float(lam[1]), rel=1e-9, abs=1e-9)
    assert float(ev.N[1 - side]) == 0.0


@pytest.mark.parametrize("psi", [0.0, 0.3, -0.8])
def test_state_B_against_kkt(psi):
    der = derive(P)
    x = jnp.zeros(6).at[1].set(psi)
    ev = rhs_B(P, der, x, NOFLAGS)
    omd, lam = kkt(P, der, ev.Q, ev.omega, [der.rho_L, der.rho_R], jnp.zeros(3))
    # in B omega = psi_dot e_z; psi_ddot from the exact rate law
    psidd = -(P.v / float(der.d)) * np.cos(psi) * float(ev.dx[1])
    np.testing.assert_allclose(omd, [0, 0, psidd], atol=1e-10)
    np.testing.assert_allclose(ev.N, lam[:2], rtol=1e-10)
    assert float(ev.Lam) == pytest.approx(float(lam[2]), rel=1e-10, abs=1e-10)


def test_flight_state_against_euler_lagrange():
    """N-state accelerations against autodiff Euler–Lagrange equations in Z-Y-X angles."""
    p, der = P9, derive(P9)

    def omega_of(q, qd):  # world angular velocity from Z-Y-X rates, by differentiating Q
        dQ = jax.jvp(zyx_to_matrix, (q,), (qd,))[1]
        W = dQ @ zyx_to_matrix(q).T
        return jnp.array([W[2, 1], W[0, 2], W[1, 0]])

    def lagrangian(q, qd):
        Q = zyx_to_matrix(q)
        w = omega_of(q, qd)
        return 0.5 * w @ (Q @ der.I_A @ Q.T) @ w - p.m * p.g * (Q @ der.rho_C)[2]

    q = jnp.array([0.2, -0.1, 0.3])
    qd = jnp.array([0.5, -1.0, 2.0])
    Mq = jax.hessian(lagrangian, argnums=1)(q, qd)
    mixed = jax.jacfwd(jax.grad(lagrangian, argnums=1), argnums=0)(q, qd)
    dLdq = jax.grad(lagrangian, argnums=0)(q, qd)
    qdd = jnp.linalg.solve(Mq, dLdq - mixed @ qd)
    # package: omega_dot from rhs_N, converted to angle accelerations by differentiating rates
    x = jnp.concatenate([q, omega_of(q, qd)])
    ev = rhs_N(p, der, x, NOFLAGS)
    np.testing.assert_allclose(ev.dx[:3], qd, rtol=1e-10)
    h = 1e-6

    def rates(t):
        return rhs_N(p, der, x + t * ev.dx, NOFLAGS).dx[:3]

    qdd_pkg = (rates(h) - rates(-h)) / (2 * h)
    np.testing.assert_allclose(qdd_pkg, qdd, rtol=1e-6, atol=1e-6)


def test_one_wheel_beta_against_routh_voss():
    """beta_ddot of state L from the Lagrangian in (beta, psi) with the no-slip multiplier
    acting on psi only (the rolling wheel's force does no virtual work for delta beta)."""
    p, der = P, derive(P)

    def lagrangian(q, qd):
        Q = one_wheel_pose(der, LEFT, q[0], q[1])
        dQ = jax.jvp(lambda qq: one_wheel_pose(der, LEFT, qq[0], qq[1]), (q,), (qd,))[1]
        W = dQ @ Q.T
        w = jnp.array([W[2, 1], W[0, 2], W[1, 0]])
        return 0.5 * w @ (Q @ der.I_A @ Q.T) @ w - p.m * p.g * (Q @ der.rho_C)[2]

    beta, psi, Omega = -0.17, 0.2, 0.9
    x = jnp.array([beta, psi, 0.0, Omega, 0.0, 0.0])
    ev = rhs_L(p, der, x, NOFLAGS)
    q, qd = jnp.array([beta, psi]), jnp.array([Omega, ev.dx[1]])
    # psi_ddot = d/dt G(beta, psi) by finite differences of the package's rate law
    h = 1e-6

    def G(t):
        return rhs_L(p, der, x + t * ev.dx, NOFLAGS).dx[1]

    psidd = (G(h) - G(-h)) / (2 * h)
    Mq = jax.hessian(lagrangian, argnums=1)(q, qd)
    mixed = jax.jacfwd(jax.grad(lagrangian, argnums=1), argnums=0)(q, qd)
    dLdq = jax.grad(lagrangian, argnums=0)(q, qd)
    rhs = dLdq - mixed @ qd
    beta_dd = (rhs[0] - Mq[0, 1] * psidd) / Mq[0, 0]
    assert float(ev.dx[3]) == pytest.approx(float(beta_dd), rel=1e-6)


def test_mirror_symmetry_of_the_rhs():
    der = derive(P)
    xL = jnp.array([-0.2, 0.1, 0, 0.7, 0, 0])
    xR = jnp.array([0.2, -0.1, 0, -0.7, 0, 0])
    eL, eR = rhs_L(P, der, xL, NOFLAGS), rhs_R(P, der, xR, NOFLAGS)
    np.testing.assert_allclose(eL.dx, -eR.dx, atol=1e-12)
    np.testing.assert_allclose(eL.N[::-1], eR.N, rtol=1e-12)
    assert float(heading(eL.Q)) == pytest.approx(-float(heading(eR.Q)), abs=1e-12)


@pytest.mark.parametrize("side", [LEFT, RIGHT])
def test_coordinate_maps_round_trip(side):
    der = derive(P)
    beta = -0.23 if side == LEFT else 0.23
    x = jnp.array([beta, 0.31, 0, 1.3, 0, 0])
    Q = one_wheel_pose(der, side, x[0], x[1])
    om, _ = one_wheel_omega(P, der, side, x[0], x[1], x[3])
    # one-wheel -> N -> pose: orientation and angular velocity preserved exactly
    xN = to_N(Q, om)
    evN = rhs_N(P, der, xN, NOFLAGS)
    np.testing.assert_allclose(evN.Q, Q, atol=1e-14)
    np.testing.assert_allclose(evN.omega, om, atol=1e-14)
    # N -> one-wheel (capture map) of an admissible pose and velocity gives it back
    x_back = to_one_wheel(P, der, side, evN.Q, evN.omega)
    np.testing.assert_allclose(np.asarray(x_back)[[0, 1, 3]], np.asarray(x)[[0, 1, 3]], atol=1e-10)
    # B: heading kept
    xb = to_B(P, der, Q, om)
    assert float(xb[1]) == pytest.approx(float(heading(Q)), abs=1e-14)


def test_capture_projection_is_the_energy_projection():
    """The captured Omega minimises the kinetic energy of the velocity change (I_A metric)."""
    der = derive(P)
    Q = one_wheel_pose(der, LEFT, -0.1, 0.05)
    om0, _ = one_wheel_omega(P, der, LEFT, -0.1, 0.05, 0.4)
    om = om0 + jnp.array([0.3, -0.2, 0.5])  # inadmissible velocity
    x = to_one_wheel(P, der, LEFT, Q, om)
    I_A = Q @ der.I_A @ Q.T

    def cost(Om):
        w, _ = one_wheel_omega(P, der, LEFT, x[0], x[1], Om)
        return (w - om) @ I_A @ (w - om)

    best = float(cost(x[3]))
    for d in (1e-3, -1e-3):
        assert float(cost(x[3] + d)) > best


def test_heading_input_is_the_heading():
    der = derive(P)
    for side, beta in ((LEFT, -0.2), (RIGHT, 0.2)):
        x = one_wheel_start_heading(P, der, side, beta, 0.0, 0.1)
        assert float(heading(one_wheel_pose(der, side, x[0], x[1]))) == pytest.approx(0.1)
        # chi0 = 0: axle perpendicular to the towing direction, psi_dot(0) = 0
        x0 = one_wheel_start_heading(P, der, side, beta, 0.0, 0.0)
        _, psid = one_wheel_omega(P, der, side, x0[0], x0[1], 0.0)
        assert abs(float(psid)) < 1e-14
        # and the coordinate psi differs from the heading (docs/model.md §4: about 0.9 beta)
        assert abs(float(x[1]) - 0.1) > 0.5 * abs(beta)


def test_psi0_input_is_the_coordinate():
    """docs/model.md §4 (v4): psi0 is the L/R coordinate, Q = Rz(psi0) Rot(a, beta0)."""
    der = derive(P)
    for side, beta in ((LEFT, -0.2), (RIGHT, 0.2)):
        x = one_wheel_start(P, der, side, beta, 0.3, 0.1)
        assert (float(x[0]), float(x[1]), float(x[3])) == pytest.approx((beta, 0.1, 0.3), abs=1e-15)
        # psi0 = 0 is not a zero heading: the tilt about the steep axis A-L is partly a yaw,
        # and the no-slip constraint gives a yaw rate from the start
        x0 = one_wheel_start(P, der, side, beta, 0.0, 0.0)
        assert abs(float(heading(one_wheel_pose(der, side, x0[0], x0[1])))) > 0.5 * abs(beta)
        _, psid = one_wheel_omega(P, der, side, x0[0], x0[1], 0.0)
        assert abs(float(psid)) > 0.1 * float(P.v) * abs(beta)


def test_state_B_exact_solution_and_rk4_order():
    der = derive(P)
    psi0, T = 0.6, 0.5
    errs = []
    for dt in (0.02, 0.01, 0.005):
        x = jnp.zeros(6).at[1].set(psi0)
        step = jax.jit(lambda x: rk4(P, der, 0, NOFLAGS, x, dt)[0])  # noqa: B023 - used here
        for _ in range(int(round(T / dt))):
            x = step(x)
        errs.append(abs(float(x[1]) - float(b_exact(P, der, psi0, T))))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.7) and np.all(orders < 4.3), (errs, orders)


def test_state_B_normal_forces_are_functions_of_heading_only():
    der = derive(P)
    a = b_forces(P, der, 0.2)[0]
    b = b_forces(P, der, -0.2)[0]
    # mirror: N_L(chi) = N_R(-chi)
    np.testing.assert_allclose(a[:2], b[1::-1], rtol=1e-12)
