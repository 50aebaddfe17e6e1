"""Invariants of the equations of motion: conservation laws, libration, Newton's third law, drag integrals."""

import numba
import numpy as np
import pytest
from scipy.integrate import quad

from tether_env.physics import core
from tether_env.physics.model import (
    RK4_SUBSTEP_S,
    invariants,
    pack_params,
    simulate_ivp,
    simulate_rk4,
    tension,
)
from tether_env.physics.params import TetherModel
from tether_env.physics.state import PHI_DOT, THETA_P_DOT, THETA_T

from .conftest import circular_vacuum_state, vacuum_equilibrium_state


def _vacuum_case(l_t: float = 30e3, lam: float = 0.4):
    model = TetherModel().replace(atmosphere=False, l_t=l_t)
    x0 = circular_vacuum_state(model, theta_t=0.02)
    x0[2] = 0.05  # pitch, so the tension acts at an arm
    x0[THETA_P_DOT] = 1e-3
    return model, x0, np.array([lam, 0.0, 0.0])


def _relative_drift(model, x0, x1, lam):
    e0, h0 = invariants(model, x0, lam)
    e1, h1 = invariants(model, x1, lam)
    return abs(e1 - e0) / abs(e0), abs(h1 - h0) / abs(h0)


def test_energy_and_momentum_adaptive():
    model, x0, u = _vacuum_case()
    period = 2 * np.pi / x0[PHI_DOT]
    sol = simulate_ivp(model, x0, u, period, rtol=1e-12)
    de, dh = _relative_drift(model, x0, sol.y[:, -1], u[0])
    assert de < 1e-8 and dh < 1e-8


def test_energy_and_momentum_rk4_at_environment_step():
    model, x0, u = _vacuum_case()
    period = 2 * np.pi / x0[PHI_DOT]
    _, xs = simulate_rk4(model, x0, u, period, dt=RK4_SUBSTEP_S, record_every=1000)
    de, dh = _relative_drift(model, x0, xs[-1], u[0])
    assert de < 1e-6 and dh < 1e-6


def test_invariants_change_when_thrust_acts():
    """The conservation test can fail: a tangential thrust pumps angular momentum in."""
    model, x0, _ = _vacuum_case()
    sol = simulate_ivp(model, x0, [0.4, 0.0, 5.0], 600.0, rtol=1e-12)
    _, dh = _relative_drift(model, x0, sol.y[:, -1], 0.4)
    assert dh > 1e-6


def _libration_ratio(l_t: float) -> float:
    model = TetherModel().replace(atmosphere=False, l_t=l_t)
    x0 = vacuum_equilibrium_state(model, theta_t=1e-3)
    duration = 6 * 2 * np.pi / (np.sqrt(3) * x0[PHI_DOT])
    t = np.linspace(0.0, duration, 30001)
    sol = simulate_ivp(model, x0, [0.0, 0.0, 0.0], duration, t_eval=t, rtol=1e-11)
    theta = sol.y[THETA_T] - sol.y[THETA_T].mean()
    up = np.flatnonzero((theta[:-1] < 0) & (theta[1:] >= 0))
    crossings = t[up] - theta[up] * (t[up + 1] - t[up]) / (theta[up + 1] - theta[up])
    omega_lib = 2 * np.pi * (len(crossings) - 1) / (crossings[-1] - crossings[0])
    return omega_lib / (np.sqrt(3) * sol.y[PHI_DOT].mean())


def test_libration_is_sqrt3_times_orbital_rate_on_a_short_tether():
    assert _libration_ratio(30e3) == pytest.approx(1.0, abs=0.02)


def test_libration_finite_length_effect_at_300km():
    # docs/model.md: 1.029 for 300 km, a finite-length effect of the long tether.
    assert _libration_ratio(300e3) == pytest.approx(1.03, abs=0.01)


def test_tension_satisfies_newton_on_the_tether_body(nominal):
    """The tension recovered from the probe's Eq. 9 balances the tether-and-orbiter body's Eq. 8."""
    model = nominal.model.replace(bulge_amplitude=0.25)
    p = pack_params(model)
    x = nominal.x.copy()
    x[[3, 5, 6]] = [3.0, 2e-4, 0.05]  # moving, so inertia and drag terms all matter
    u = np.array([0.3, nominal.u[1], nominal.u[2]])
    qdd = np.empty(core.N_DOF)
    tx, ty = core.accelerations(x, u, p, qdd)
    pos, vel = np.empty((6, 2)), np.empty((6, 2))
    V, arest = np.empty((6, 2, 4)), np.empty((6, 2))
    core.kinematics(x, u[0], p, pos, vel, V, arest)
    mass = core.point_masses(p)
    fx, fy, _ = core.tether_drag(x, pos, vel, p)
    lhs = np.zeros(2)
    rhs = np.array([fx + u[1] - tx, fy + u[2] - ty])
    for k in (core.PT_G1, core.PT_G2, core.PT_O):
        lhs += mass[k] * (V[k] @ qdd + arest[k])
        rhs += -model.mars.mu * mass[k] * pos[k] / np.linalg.norm(pos[k]) ** 3
    assert np.allclose(lhs, rhs, rtol=1e-9, atol=1e-9 * np.abs(lhs).max())


def test_tension_is_positive_at_the_equilibrium(nominal):
    t = tension(nominal.model, nominal.x, nominal.u)
    assert 100.0 < t < 5000.0


def test_complex_and_real_evaluations_agree(nominal):
    p = pack_params(nominal.model)
    out_r = np.empty(8)
    out_c = np.empty(8, complex)
    x = nominal.x + np.array([100.0, 0.01, 0.02, 1.0, 1e-6, 1e-5, 0.01, 0.3])
    core.derivatives(x, nominal.u, p, out_r)
    core.derivatives(x.astype(complex), nominal.u.astype(complex), p, out_c)
    # Compiled, the two agree to the bit; run as Python (NUMBA_DISABLE_JIT, the mutation job) numpy's complex
    # arithmetic rounds differently in the last bits.
    np.testing.assert_allclose(out_c.real, out_r, rtol=1e-13 if numba.config.DISABLE_JIT else 0.0, atol=0.0)
    assert np.all(out_c.imag == 0.0)


@pytest.mark.parametrize("kappa", [-3.0, -0.5, 1e-8, 0.3, 0.999999, 1.000001, 7.0, 40.0, 300.0])
def test_exponential_moments_against_quadrature(kappa):
    got = core.exponential_moments(kappa)
    for n in range(3):
        want = quad(lambda s, n=n: s**n * np.exp(-kappa * s), 0.0, 1.0, epsabs=0, epsrel=1e-13)[0]
        assert got[n] == pytest.approx(want, rel=1e-12)


def test_exact_tether_drag_matches_adaptive_quadrature(nominal):
    """The composite Gauss rule of the exact tether drag against scipy's adaptive quadrature of the same
    normal-drag integrand, written out independently here."""
    model = nominal.model.replace(tether_drag="exact")
    m, s = model.mars, model.system
    p = pack_params(model)
    x = nominal.x.copy()
    x[[3, 5]] = [2.0, 3e-4]
    pos, vel = np.empty((6, 2)), np.empty((6, 2))
    V, arest = np.empty((6, 2, 4)), np.empty((6, 2))
    core.kinematics(x, nominal.lam, p, pos, vel, V, arest)
    b1 = np.array([np.cos(x[THETA_T]), np.sin(x[THETA_T])])
    w_t = x[PHI_DOT] + x[5]

    def load(xi: float) -> np.ndarray:
        r = pos[core.PT_A] + xi * b1
        v = vel[core.PT_A] + w_t * xi * np.array([-b1[1], b1[0]]) - m.Omega_P * np.array([-r[1], r[0]])
        vn = v - (v @ b1) * b1
        rho = m.rho0 * np.exp(-(np.linalg.norm(r) - m.r_ref) / m.H)
        return -0.5 * s.C_Dt * s.d * rho * np.linalg.norm(vn) * vn

    want = [
        quad(lambda xi, i=i: load(xi)[i], 0.0, s.l_t, points=[m.H, 10 * m.H], limit=400, epsrel=1e-12)[0]
        for i in range(2)
    ]
    moment = quad(
        lambda xi: xi * (b1[0] * load(xi)[1] - b1[1] * load(xi)[0]),
        0.0,
        s.l_t,
        points=[m.H, 10 * m.H],
        limit=400,
        epsrel=1e-12,
    )[0]
    fx, fy, mz = core.tether_drag(x, pos, vel, p)
    assert [fx, fy] == pytest.approx(want, rel=1e-8)
    assert mz == pytest.approx(moment, rel=1e-8)


def test_paper_tether_drag_is_along_track(nominal):
    p = pack_params(nominal.model)
    pos, vel = np.empty((6, 2)), np.empty((6, 2))
    V, arest = np.empty((6, 2, 4)), np.empty((6, 2))
    core.kinematics(nominal.x, nominal.lam, p, pos, vel, V, arest)
    fx, fy, _ = core.tether_drag(nominal.x, pos, vel, p)
    assert fy < 0 and abs(fx) < 1e-2 * abs(fy)
