"""Properties of the equations of motion over random states and parameters (Hypothesis).

Each holds at every state, not only at the few the other tests pick:

* in vacuum with no thrust the energy and the angular momentum about the planet centre are conserved: their
  rates along the right-hand side, taken by complex step through the kinematics (an independent description of
  the same bodies), vanish to rounding;
* the right-hand side and the tension are finite on every state the environment can reach;
* the complex-step Jacobian agrees with central differences (the code is analytic where it should be, so the
  linearisation is right), and the complex evaluation's real part is the real evaluation;
* the thrust laws: bulge tracking is the held law with the along-track thrust scaled by the bulge factor;
* the batched integrator is the single one, row by row.

The examples are few (``max_examples``) so that the default run stays fast; ``--hypothesis-seed`` reruns one
(and ``--hypothesis-show-statistics`` shows what ran).
"""

import tempfile
from pathlib import Path

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, assume, given, settings
from hypothesis import strategies as st
from hypothesis.configuration import set_hypothesis_home_dir
from scipy.integrate import quad

from tether_env.physics import core
from tether_env.physics.model import pack_params
from tether_env.physics.params import TetherModel
from tether_env.physics.state import (
    N_STATE,
    PHI,
    PHI_DOT,
    R_DOT,
    THETA_P,
    THETA_P_DOT,
    THETA_T,
    THETA_T_DOT,
    THRUST_Y,
    R,
)

from .conftest import circular_vacuum_state

#: Whether the kernels run as Python (NUMBA_DISABLE_JIT=1: the mutation job, scripts/mutation.sh). There the
#: examples are fixed (derandomized), so that every mutant meets the examples the clean run passed, and a
#: failure is not shrunk (a killed mutant needs no minimal example, and shrinking as Python takes minutes).
AS_PYTHON = bool(numba.config.DISABLE_JIT)
_PHASES = (Phase.explicit, Phase.reuse, Phase.generate) if AS_PYTHON else tuple(Phase)
#: Compiled, complex and real evaluations agree to the bit; run as Python numpy's complex arithmetic rounds
#: differently in the last bits (and an acceleration left by cancellation keeps fewer of them).
_BITWISE_RTOL = 1e-11 if AS_PYTHON else 0.0
# Hypothesis' caches outside the checkout (it would otherwise write ./.hypothesis).
set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "atmotether-hypothesis")
#: Few examples, no deadline (the first call compiles), no example database written into the checkout.
FAST = settings(
    max_examples=30,
    deadline=None,
    database=None,
    derandomize=AS_PYTHON,
    phases=_PHASES,
    suppress_health_check=[HealthCheck.too_slow],
)
COMPLEX_STEP = 1e-20


def _finite(low: float, high: float) -> st.SearchStrategy[float]:
    return st.floats(low, high, allow_nan=False, allow_infinity=False)


# ---------------------------------------------------------------------------------------------- vacuum


@st.composite
def vacuum_cases(draw: st.DrawFn) -> tuple[TetherModel, np.ndarray, float]:
    """A model without atmosphere (random tether, probe and orbiter), a state near its circular orbit with
    every rate and angle perturbed, and an attachment point."""
    model = TetherModel().replace(
        atmosphere=False,
        l_t=draw(_finite(10e3, 300e3)),
        m_o=draw(_finite(200.0, 5000.0)),
        m_p=draw(_finite(100.0, 2000.0)),
        I_p=draw(_finite(50.0, 2000.0)),
        r_cp=draw(_finite(0.5, 10.0)),
        eta=draw(_finite(0.1e-3, 1e-3)),
    )
    x = circular_vacuum_state(model)
    x[THETA_T] = draw(_finite(-0.5, 0.5))
    x[THETA_P] = draw(_finite(-np.pi, np.pi))
    x[R_DOT] = draw(_finite(-10.0, 10.0))
    x[PHI_DOT] *= 1.0 + draw(_finite(-0.01, 0.01))
    x[THETA_T_DOT] = draw(_finite(-1e-3, 1e-3))
    x[THETA_P_DOT] = draw(_finite(-1.0, 1.0))
    x[PHI] = draw(_finite(0.0, 2 * np.pi))
    return model, x, draw(_finite(-1.0, 1.0))


def _invariants(x: np.ndarray, lam: float, p: np.ndarray) -> tuple[complex, complex, float, float]:
    """Energy and angular momentum about the planet centre from the point kinematics, for a real or complex
    state; with the scales of their rates (sums of the magnitudes of the terms: power, W, and torque, N m)."""
    dtype = x.dtype
    pos = np.empty((core.N_POINTS, 2), dtype)
    vel = np.empty((core.N_POINTS, 2), dtype)
    V = np.empty((core.N_POINTS, 2, core.N_DOF), dtype)
    arest = np.empty((core.N_POINTS, 2), dtype)
    core.kinematics(x, lam, p, pos, vel, V, arest)
    mass = core.point_masses(p)
    mu, I_p = p[core.P_MU], p[core.P_I_P]
    w_p = x[PHI_DOT] + x[THETA_P_DOT]
    energy = 0.5 * I_p * w_p * w_p
    momentum = I_p * w_p
    power = torque = 0.0
    for i in range(core.N_POINTS):
        if mass[i] > 0.0:
            r = np.sqrt(pos[i, 0] ** 2 + pos[i, 1] ** 2)
            energy = energy + 0.5 * mass[i] * (vel[i, 0] ** 2 + vel[i, 1] ** 2) - mu * mass[i] / r
            momentum = momentum + mass[i] * (pos[i, 0] * vel[i, 1] - pos[i, 1] * vel[i, 0])
            speed, radius = abs(np.hypot(*vel[i].real)), abs(r.real)
            power += mass[i] * speed * mu / radius**2
            torque += mass[i] * radius * speed * abs(x[PHI_DOT].real)
    return energy, momentum, power, torque


@FAST
@given(vacuum_cases())
def test_vacuum_energy_and_momentum_rates_vanish(case):
    model, x, lam = case
    p = pack_params(model)
    u = np.array([lam, 0.0, 0.0])
    xdot = np.empty(N_STATE)
    core.derivatives(x, u, p, xdot)
    energy, momentum, power, torque = _invariants(x + 1j * COMPLEX_STEP * xdot, lam, p)
    # Rounding leaves about 4e-16 of the scales (measured over 300 examples).
    assert abs(energy.imag / COMPLEX_STEP) < 1e-13 * power
    assert abs(momentum.imag / COMPLEX_STEP) < 1e-13 * torque
    # The same invariants as the core's own (real) evaluation.
    e, h = core.invariants(x, lam, p)
    assert e == pytest.approx(energy.real, rel=1e-14) and h == pytest.approx(momentum.real, rel=1e-14)


@FAST
@given(vacuum_cases(), _finite(-50.0, 50.0), _finite(1.0, 50.0))
def test_tangential_thrust_pumps_momentum_in(case, t_x, t_y):
    """The invariance check can fail: with thrust the momentum rate is the thrust's torque about the centre."""
    model, x, lam = case
    p = pack_params(model)
    xdot = np.empty(N_STATE)
    core.derivatives(x, np.array([lam, t_x, t_y]), p, xdot)
    _, momentum, _, torque = _invariants(x + 1j * COMPLEX_STEP * xdot, lam, p)
    pos, _ = _positions(x, lam, p)
    orbiter = pos[core.PT_O]
    expected = orbiter[0] * t_y - orbiter[1] * t_x  # r_O x T
    assert momentum.imag / COMPLEX_STEP == pytest.approx(expected, rel=1e-6, abs=1e-11 * torque)


def _kinematics(x: np.ndarray, lam: float, p: np.ndarray) -> tuple[np.ndarray, ...]:
    """``pos, vel, V, arest`` of :func:`core.kinematics` for a real or complex state."""
    dtype = x.dtype
    pos = np.empty((core.N_POINTS, 2), dtype)
    vel = np.empty((core.N_POINTS, 2), dtype)
    V = np.empty((core.N_POINTS, 2, core.N_DOF), dtype)
    arest = np.empty((core.N_POINTS, 2), dtype)
    core.kinematics(x, lam, p, pos, vel, V, arest)
    return pos, vel, V, arest


def _positions(x: np.ndarray, lam: float, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pos, vel, _, _ = _kinematics(x, lam, p)
    return pos, vel


def _z_cross(v: np.ndarray) -> np.ndarray:
    """``z x v`` for rows (..., 2) of in-plane vectors."""
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


@FAST
@given(vacuum_cases(), st.tuples(_finite(-1.0, 1.0), _finite(-1e-7, 1e-7), _finite(-1e-5, 1e-5), _finite(-1.0, 1.0)))
def test_kinematics_is_the_geometry_and_its_time_derivatives(case, qdd):
    """Positions from the geometry of the sketch in tether_env.physics.state, written out here; velocities the
    time derivative of the positions (complex step along the rates) plus the LVLH frame's turn ``phidot z x``;
    ``vel = V qdot``; and the inertial acceleration ``arest + V qddot`` the derivative of the velocities, for
    any ``qddot``."""
    model, x, lam = case
    s = model.system
    p = pack_params(model)
    pos, vel, V, arest = _kinematics(x, lam, p)
    e_cp = np.array([np.sin(x[THETA_P]), -np.cos(x[THETA_P])])
    b1 = np.array([np.cos(x[THETA_T]), np.sin(x[THETA_T])])
    probe = np.array([x[R], 0.0])
    attach = probe + lam * s.r_cp * e_cp
    node = 0.5 / np.sqrt(3.0)
    expected = [probe, probe + s.r_cp * e_cp, attach]
    expected += [attach + f * s.l_t * b1 for f in (0.5 - node, 0.5 + node, 1.0)]
    np.testing.assert_allclose(pos, expected, rtol=1e-15, atol=1e-8)
    assert core.point_masses(p).tolist() == [s.m_p, 0.0, 0.0, 0.5 * s.eta * s.l_t, 0.5 * s.eta * s.l_t, s.m_o]

    qdot = x[[R_DOT, PHI_DOT, THETA_T_DOT, THETA_P_DOT]]
    np.testing.assert_allclose(V @ qdot, vel, rtol=1e-13, atol=1e-10)
    rates = np.zeros(N_STATE)  # d/dt of the state with the accelerations qdd
    rates[[R, THETA_T, THETA_P, PHI]] = x[[R_DOT, THETA_T_DOT, THETA_P_DOT, PHI_DOT]]
    rates[[R_DOT, PHI_DOT, THETA_T_DOT, THETA_P_DOT]] = qdd
    pos_c, vel_c, _, _ = _kinematics(x + 1j * COMPLEX_STEP * rates, lam, p)
    turn = x[PHI_DOT]
    np.testing.assert_allclose(pos_c.imag / COMPLEX_STEP + turn * _z_cross(pos), vel, rtol=1e-12, atol=1e-9)
    acceleration = vel_c.imag / COMPLEX_STEP + turn * _z_cross(vel)
    np.testing.assert_allclose(arest + V @ np.array(qdd), acceleration, rtol=1e-11, atol=1e-10)


# ---------------------------------------------------------------------------------------------- atmosphere


@st.composite
def flight_cases(draw: st.DrawFn, nominal) -> tuple[TetherModel, np.ndarray, np.ndarray]:
    """The default plant with random options (bulge, thrust law, drag model, density) and probe (its c.p., pitch
    inertia, sphere and plate: the defaults' 1, 1, 4 and 50 would hide a coefficient swapped), at a state
    the environment can reach (within 40 km of the equilibrium, the probe not flipped), with a random input."""
    model = nominal.model.replace(
        bulge_amplitude=draw(_finite(0.0, 0.9)),
        bulge_apex_longitude_rad=draw(_finite(0.0, 2 * np.pi)),
        thrust_law=draw(st.sampled_from(["held", "bulge_tracking"])),
        tether_drag=draw(st.sampled_from(["paper", "exact"])),
        density_scale=draw(_finite(0.5, 1.5)),
        r_cp=nominal.model.system.r_cp * draw(_finite(0.5, 1.5)),
        I_p=nominal.model.system.I_p * draw(_finite(0.5, 1.5)),
        C_Ds=draw(_finite(0.5, 2.0)),
        A_s=draw(_finite(0.5, 2.0)),
        C_Dp=draw(_finite(2.0, 8.0)),
        A_p=draw(_finite(25.0, 100.0)),
    )
    x = nominal.x.copy()
    x[R] += draw(_finite(-40e3, 40e3))
    x[THETA_T] += draw(_finite(-0.3, 0.3))
    x[THETA_P] = draw(_finite(-0.5 * np.pi, 0.5 * np.pi))
    x[R_DOT] = draw(_finite(-50.0, 50.0))
    x[PHI_DOT] *= 1.0 + draw(_finite(-1e-3, 1e-3))
    x[THETA_T_DOT] = draw(_finite(-1e-3, 1e-3))
    x[THETA_P_DOT] = draw(_finite(-2.0, 2.0))
    x[PHI] = draw(_finite(0.0, 2 * np.pi))
    scale = draw(_finite(0.0, 2.0))
    u = np.array([draw(_finite(-1.0, 1.0)), scale * nominal.u[1], scale * nominal.u[2]])
    return model, x, u


def _plate_normal_flow(model: TetherModel, x: np.ndarray) -> float:
    """The flow's component along the plate normal, m/s (zero: the plate edge-on)."""
    air_x, air_y = x[R_DOT], x[R] * (x[PHI_DOT] - model.mars.Omega_P)
    return air_x * np.cos(x[THETA_P]) + air_y * np.sin(x[THETA_P])


def test_rhs_is_finite_where_the_environment_flies(nominal):
    @FAST
    @given(flight_cases(nominal))
    def check(case):
        model, x, u = case
        out = np.empty(N_STATE)
        tension = core.derivatives(x, u, pack_params(model), out)
        assert np.all(np.isfinite(out)) and np.isfinite(tension)
        assert out[R] == x[R_DOT] and out[PHI] == x[PHI_DOT]  # the kinematic rows

    check()


#: Central-difference steps per state, 1e-5 of these scales: the observation's, and 1 rad for phi (which enters
#: only through the bulge, cos(phi - phi_b)).
_FD_SCALE = np.array([10e3, 0.05, 0.3, 50.0, 4e-6, 1e-4, 0.5, 1.0])


def test_complex_step_jacobian_matches_central_differences(nominal):
    @settings(FAST, max_examples=15)
    @given(flight_cases(nominal))
    def check(case):
        model, x, u = case
        # Edge-on, the plate's Newtonian force vn |vn| is only once differentiable: central differences
        # straddling it are O(h) off (the complex step is exact there).
        assume(abs(_plate_normal_flow(model, x)) > 1.0)
        p = pack_params(model)
        out = np.empty(N_STATE)
        f0 = np.empty(N_STATE)
        core.derivatives(x, u, p, f0)
        for j in range(N_STATE):
            xc = x.astype(complex)
            xc[j] += 1j * COMPLEX_STEP
            fc = np.empty(N_STATE, complex)
            core.derivatives(xc, u.astype(complex), p, fc)
            # The complex evaluation's real part is the real one (to the bit, compiled; see _BITWISE).
            np.testing.assert_allclose(fc.real, f0, rtol=_BITWISE_RTOL, atol=0.0)
            exact = fc.imag / COMPLEX_STEP
            h = 1e-5 * _FD_SCALE[j]
            xp, xm = x.copy(), x.copy()
            xp[j] += h
            xm[j] -= h
            fp = np.empty(N_STATE)
            core.derivatives(xp, u, p, fp)
            core.derivatives(xm, u, p, out)
            central = (fp - out) / (2 * h)
            # In the scaled units (each state over its scale) the column's entries are comparable. The central
            # differences' rounding, eps |f| / h, bounds what they resolve where the derivative is small (the
            # phi column of a faint bulge): 1e3 times that much is allowed on top.
            to_scaled = _FD_SCALE[j] / _FD_SCALE
            error = np.abs(central - exact) * to_scaled
            size = np.abs(exact) * to_scaled
            rounding = 1e3 * np.finfo(float).eps * np.abs(f0) / h * to_scaled
            assert np.all(error <= 1e-5 * size.max() + 1e-4 * size + rounding + 1e-20), (j, central, exact)

    check()


def test_density_and_dynamic_pressure_are_the_documented_formulas(nominal):
    """rho0 exp(-(r - r_ref) / H) (1 + eps cos(phi - phi_b)) and 1/2 rho |v - Omega_P z x r|^2, from the model's
    own fields (not the packed vector)."""

    @FAST
    @given(flight_cases(nominal))
    def check(case):
        model, x, _ = case
        m, o = model.mars, model.options
        p = pack_params(model)
        rho = m.rho0 * o.density_scale * np.exp(-(x[R] - m.r_ref) / m.H)
        rho *= 1.0 + o.bulge_amplitude * np.cos(x[PHI] - o.bulge_apex_longitude_rad)
        air = np.array([x[R_DOT], x[R] * (x[PHI_DOT] - m.Omega_P)])
        assert core.density(x[R], x[PHI], p) == pytest.approx(rho, rel=1e-13)
        assert core.dynamic_pressure(x, p) == pytest.approx(0.5 * rho * air @ air, rel=1e-13)
        assert core.probe_air_velocity(x, p) == pytest.approx(tuple(air), rel=1e-15)

    check()


def test_paper_tether_drag_is_eq_2_to_4_integrated_here(nominal):
    """The paper's approximation: the load ``-1/2 C_Dt d rho(xi) |v_c x b1| (phidot - Omega_P) z x r(xi)``, with
    the density decaying from the attachment point as ``exp(-xi cos(theta_t) / H)`` and the magnitude factor
    from the rod's centre (relative to the air), integrated along the tether by adaptive quadrature."""

    @settings(FAST, max_examples=15)
    @given(flight_cases(nominal))
    def check(case):
        model, x, u = case
        model = model.replace(tether_drag="paper")
        m, s, o = model.mars, model.system, model.options
        p = pack_params(model)
        pos, vel = _positions(x, u[0], p)
        a, v_a = pos[core.PT_A], vel[core.PT_A]
        b1 = np.array([np.cos(x[THETA_T]), np.sin(x[THETA_T])])
        bulge = 1.0 + o.bulge_amplitude * np.cos(x[PHI] - o.bulge_apex_longitude_rad)
        rho_a = m.rho0 * o.density_scale * bulge * np.exp(-(np.linalg.norm(a) - m.r_ref) / m.H)
        centre = a + 0.5 * s.l_t * b1
        v_c = v_a + (x[PHI_DOT] + x[THETA_T_DOT]) * _z_cross(0.5 * s.l_t * b1) - m.Omega_P * _z_cross(centre)
        magnitude = abs(v_c[0] * b1[1] - v_c[1] * b1[0])
        k = -0.5 * s.C_Dt * s.d * rho_a * magnitude * (x[PHI_DOT] - m.Omega_P)

        def load(xi: float) -> np.ndarray:
            return k * np.exp(-xi * b1[0] / m.H) * _z_cross(a + xi * b1)

        quad_args = {"points": [m.H, 10 * m.H], "limit": 200, "epsrel": 1e-12}
        force = [quad(lambda xi, i=i: load(xi)[i], 0.0, s.l_t, **quad_args)[0] for i in range(2)]
        moment = quad(lambda xi: xi * (b1[0] * load(xi)[1] - b1[1] * load(xi)[0]), 0.0, s.l_t, **quad_args)[0]
        fx, fy, mz = core.tether_drag(x, pos, vel, p)
        scale = np.hypot(*force)
        assert [fx, fy] == pytest.approx(force, rel=1e-11, abs=1e-12 * scale)
        assert mz == pytest.approx(moment, rel=1e-11, abs=1e-12 * scale * s.l_t)

    check()


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The z component of ``a x b`` for in-plane vectors (rows (..., 2))."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def test_the_whole_system_obeys_newton_and_euler_with_the_air_on(nominal):
    """With the accelerations of the right-hand side, the whole system's momentum and angular momentum about
    the planet centre change at the external forces and their moments (gravity on every mass point, sphere
    drag at the probe's c.m., the plate's Newtonian force at the c.p., the tether drag and its moment, the
    thrust at the orbiter), and the probe turns at the moments about its c.m. of the plate force and of the
    tether's pull at the attachment point. The aerodynamic forces are written out here from the readings of
    docs/model.md."""

    @FAST
    @given(flight_cases(nominal))
    def check(case):
        model, x, u = case
        m, s, o = model.mars, model.system, model.options
        p = pack_params(model)
        qdd = np.empty(core.N_DOF)
        pull = np.array(core.accelerations(x, u, p, qdd))  # the tether's force on the probe, at A
        pos, vel, V, arest = _kinematics(x, u[0], p)
        mass = core.point_masses(p)
        accel = arest + V @ qdd

        bulge = 1.0 + o.bulge_amplitude * np.cos(x[PHI] - o.bulge_apex_longitude_rad)
        rho = m.rho0 * o.density_scale * bulge * np.exp(-(x[R] - m.r_ref) / m.H)
        air = np.array([x[R_DOT], x[R] * (x[PHI_DOT] - m.Omega_P)])
        sphere = -0.5 * s.C_Ds * s.A_s * rho * np.linalg.norm(air) * air
        normal = np.array([np.cos(x[THETA_P]), np.sin(x[THETA_P])])
        vn = air @ normal
        plate = -0.5 * s.C_Dp * s.A_p * rho * vn * abs(vn) * normal
        fx, fy, tether_moment = core.tether_drag(x, pos, vel, p)
        tether = np.array([fx, fy])
        factor = bulge if o.thrust_law == "bulge_tracking" else 1.0
        thrust = np.array([u[1], u[2] * factor])
        gravity = -m.mu * mass[:, None] * pos / np.linalg.norm(pos, axis=1)[:, None] ** 3

        forces = sphere + plate + tether + thrust + gravity.sum(axis=0)
        inertia = (mass[:, None] * accel).sum(axis=0)
        scale = np.sum(mass * np.linalg.norm(accel, axis=1))
        np.testing.assert_allclose(inertia, forces, rtol=0.0, atol=1e-11 * scale)

        probe, cp, attach, orbiter = (pos[k] for k in (core.PT_P, core.PT_C, core.PT_A, core.PT_O))
        spin = s.I_p * (qdd[1] + qdd[3])  # I_p d(phidot + thetadot_p)/dt
        moments = _cross(probe, sphere) + _cross(cp, plate) + _cross(attach, tether) + _cross(orbiter, thrust)
        moments += tether_moment
        turning = np.sum(mass * _cross(pos, accel)) + spin
        moment_scale = np.sum(mass * np.linalg.norm(pos, axis=1) * np.linalg.norm(accel, axis=1))
        assert turning == pytest.approx(moments, rel=0.0, abs=1e-12 * moment_scale)

        probe_moments = _cross(cp - probe, plate) + _cross(attach - probe, pull)
        probe_scale = np.linalg.norm(cp - probe) * (np.linalg.norm(plate) + np.linalg.norm(pull)) + abs(spin)
        # (the 4x4 solve spans m11 ~ 1e16 kg m^2 down to I_p ~ 400: it leaves about 1e-9 of the spin here)
        assert spin == pytest.approx(probe_moments, rel=1e-7, abs=1e-10 * probe_scale)

    check()


def test_the_tension_is_the_tether_s_pull_along_the_tether(nominal):
    @FAST
    @given(flight_cases(nominal))
    def check(case):
        model, x, u = case
        p = pack_params(model)
        pull = np.array(core.accelerations(x, u, p, np.empty(core.N_DOF)))
        b1 = np.array([np.cos(x[THETA_T]), np.sin(x[THETA_T])])
        tension = core.derivatives(x, u, p, np.empty(N_STATE))
        assert tension == pytest.approx(pull @ b1, rel=1e-13, abs=1e-12 * np.linalg.norm(pull))

    check()


@pytest.mark.parametrize("value", [-3.0, -0.5, -1e-3, 0.0, 1e-3, 0.25, 0.999, 1.0, 7.5])
def test_sabs_is_the_absolute_value_extended_analytically(value):
    """|x| for real x; for x + i h (h tiny) its analytic continuation sign(x) (x + i h), which keeps the
    complex step exact."""
    assert core._sabs(value) == abs(value)
    if value != 0.0:
        z = core._sabs(complex(value, 1e-20))
        assert z == complex(abs(value), np.sign(value) * 1e-20)


def test_bulge_tracking_is_the_held_law_with_the_along_track_thrust_scaled(nominal):
    @FAST
    @given(flight_cases(nominal))
    def check(case):
        model, x, u = case
        tracking = pack_params(model.replace(thrust_law="bulge_tracking"))
        held = pack_params(model.replace(thrust_law="held"))
        scaled = u.copy()
        scaled[THRUST_Y] *= core.bulge_factor(x[PHI], tracking)
        a, b = np.empty(N_STATE), np.empty(N_STATE)
        assert core.derivatives(x, u, tracking, a) == core.derivatives(x, scaled, held, b)
        np.testing.assert_array_equal(a, b)
        assert core.thrust(x, u, tracking) == (u[1], scaled[THRUST_Y])
        assert core.thrust(x, u, held) == (u[1], u[THRUST_Y])

    check()


def test_batched_rk4_is_the_single_one_row_by_row(nominal):
    @settings(FAST, max_examples=10)
    @given(st.lists(flight_cases(nominal), min_size=1, max_size=4), st.integers(1, 5))
    def check(cases, n_steps):
        packed = [pack_params(m) for m, _, _ in cases]
        P = np.zeros((len(cases), max(q.size for q in packed)))
        for i, q in enumerate(packed):
            P[i, : q.size] = q
        X = np.array([x for _, x, _ in cases])
        U = np.array([u for _, _, u in cases])
        tension = np.empty(len(cases))
        singles = [np.empty(N_STATE) for _ in cases]
        # A random state may leave the finite numbers within a few steps, in both paths alike (compiled, quietly;
        # as Python, under NUMBA_DISABLE_JIT, numpy would warn).
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            expected = [core.rk4(X[i], U[i], packed[i], 0.05, n_steps, singles[i]) for i in range(len(cases))]
            core.rk4_batch(X, U, P, 0.05, n_steps, tension, np.empty((len(cases), 5, N_STATE)))
        for i in range(len(cases)):
            np.testing.assert_array_equal(X[i], singles[i])
            assert tension[i] == expected[i] or (np.isnan(tension[i]) and np.isnan(expected[i]))

    check()
