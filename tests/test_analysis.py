"""Equilibria, linearisation, modes, controllability, LQR and calibration against the paper."""

import numpy as np
import pytest

from tether_env.analysis.calibration import PAPER_PLATE_EIGENVALUE, calibrate_probe
from tether_env.analysis.equilibrium import equilibrium_at, trace_branch, trace_length
from tether_env.analysis.linearize import linear_rhs, linearize
from tether_env.analysis.lqr import altitude_metrics, design_lqr, simulate_linear, simulate_nonlinear, zoh
from tether_env.analysis.modes import controllability, modal_analysis, pbh_margin
from tether_env.physics import core
from tether_env.physics.model import pack_params, point_positions, simulate_ivp
from tether_env.physics.params import TetherModel
from tether_env.physics.state import LAMBDA, PHI_DOT, R

PAPER_SLOW = {
    "radial": 2.51e-3 + 0j,
    "orbital_rate_coupling": -1.36e-3 + 5.61e-3j,
    "libration": -2.50e-4 + 1.57e-3j,
}
PAPER_K = np.array([8.4e-4, -8.30, -4.36, 0.13, 1.1e5, 2.6e3, -3.3e2])


@pytest.fixture(scope="module")
def linear(nominal):
    return linearize(nominal)


@pytest.fixture(scope="module")
def lqr(linear):
    return design_lqr(linear)


def test_equilibrium_residual_is_at_rounding_level(nominal):
    qdd = np.empty(4)
    core.accelerations(nominal.x, nominal.u, pack_params(nominal.model), qdd)
    w2 = nominal.orbital_rate**2
    assert np.max(np.abs(qdd[[0]] / (nominal.x[R] * w2))) < 1e-12
    assert np.max(np.abs(qdd[1:3] / w2)) < 1e-12  # orbit and tether, in units of the orbital rate squared
    plate_stiffness = abs(linearize(nominal).A[6, 2])
    assert abs(qdd[3]) / plate_stiffness < 1e-12
    pos, mass = point_positions(nominal.model, nominal.x, nominal.lam)
    s, mars = nominal.model.system, nominal.model.mars
    assert np.hypot(*pos[core.PT_O]) - (mars.R_planet + s.h_o) == pytest.approx(0.0, abs=1e-6)
    r_cm = np.hypot(*(mass @ pos)) / mass.sum()
    assert nominal.orbital_rate**2 * r_cm**3 / mars.mu == pytest.approx(1.0, rel=1e-13)


def test_nominal_equilibrium_against_paper(nominal):
    assert nominal.u[1] == pytest.approx(212.0, rel=0.10)
    assert nominal.u[2] == pytest.approx(374.0, rel=0.10)
    assert nominal.altitude_m / 1e3 == pytest.approx(75.0, abs=8.0)
    assert nominal.orbital_rate == pytest.approx(9.5e-4, rel=0.01)


def test_eigenvalues_against_paper(linear):
    modes = modal_analysis(linear.A)
    assert sorted(modes.labels) == sorted(
        ["plate", "plate", "libration", "libration", "orbital_rate_coupling", "orbital_rate_coupling", "radial"]
    )
    plate = modes.representative("plate")
    assert plate.real == pytest.approx(PAPER_PLATE_EIGENVALUE.real, rel=0.01)
    assert plate.imag == pytest.approx(PAPER_PLATE_EIGENVALUE.imag, rel=0.01)
    for mode, paper in PAPER_SLOW.items():
        ours = modes.representative(mode)
        assert ours.real == pytest.approx(paper.real, rel=0.15), mode
        assert ours.imag == pytest.approx(paper.imag, rel=0.15, abs=1e-12), mode


def test_jacobian_against_central_differences(nominal, linear):
    p = pack_params(nominal.model)
    x0, u0 = nominal.x[:7], nominal.u
    steps = 1e-6 * linear.S
    for j in range(7):
        dx = np.zeros(7)
        dx[j] = steps[j]
        fd = (linear_rhs(x0 + dx, u0, p) - linear_rhs(x0 - dx, u0, p)) / (2 * steps[j])
        # compare in normalised units, where the rows are of comparable size
        scale = np.abs(linear.A_n).max(axis=1) + 1e-300
        err = np.abs(fd - linear.A[:, j]) * linear.S[j] / linear.S / scale
        assert err.max() < 1e-6, j
    for j, h in enumerate([1e-6, 1e-3, 1e-3]):
        du = np.zeros(3)
        du[j] = h
        fd = (linear_rhs(x0, u0 + du, p) - linear_rhs(x0, u0 - du, p)) / (2 * h)
        assert np.allclose(fd, linear.B[:, j], rtol=1e-6, atol=1e-9 * np.abs(linear.B[:, j]).max()), j


def test_normalised_matrices_have_the_papers_kinematic_rows(linear, nominal):
    w = nominal.orbital_rate
    for r, c in ((0, 3), (1, 5), (2, 6)):
        assert linear.A_n[r, c] == pytest.approx(w, rel=1e-12)
    assert linear.A_n[6, 2] == pytest.approx(-5.2e3, rel=0.05)  # the plate stiffness of Eq. 14
    assert linear.A_n[6, 0] == pytest.approx(1.5e5, rel=0.05)


def test_linear_and_nonlinear_agree_at_first_fig4(nominal, linear):
    x0 = nominal.x.copy()
    x0[R] += 1e3
    t = np.linspace(0.0, 1200.0, 241)
    sol = simulate_ivp(nominal.model, x0, nominal.u, t[-1], t_eval=t, rtol=1e-10)
    lin = simulate_linear(linear, x0, t[-1], None, len(t))
    nl_err = sol.y[R] - nominal.x[R]
    early = t <= 300.0
    assert np.max(np.abs(nl_err[early] - lin.altitude_error_m[early])) < 0.05e3
    assert nl_err[-1] > 2e3 and lin.altitude_error_m[-1] > 2e3  # the radial mode grows


def test_controllability_nominal_and_its_failure_mode(linear):
    result = controllability(linear)
    assert all(v["controllable"] for v in result.values())
    assert pbh_margin(np.diag([-1.0, -2.0]), np.array([[1.0], [0.0]])) < 1e-15


def test_lambda_alone_loses_the_orbit_at_lambda_zero():
    """Edge-on, the Newtonian plate has zero lift slope: lambda can only spin the probe."""
    eq = equilibrium_at(TetherModel(), 0.0)
    result = controllability(linearize(eq))
    assert not result["lambda"]["controllable"]
    assert result["thrust_along"]["controllable"]


def test_altitude_transition_is_a_fold_at_300km():
    branch = trace_branch(trace_length(TetherModel())[-1])
    assert branch.fold is not None and 0.9 < branch.fold.lam < 1.0
    assert branch.return_fold.lam < branch.fold.lam
    assert branch.return_fold.altitude_m > branch.fold.altitude_m + 20e3
    high, which = branch.at(1.0)
    assert which == "high" and high.altitude_m > 90e3


def test_lqr_gains_match_the_papers_pattern(lqr):
    # Our lambda has the opposite sign of the paper's input, so our K is the paper's times -1.
    assert np.array_equal(np.sign(-lqr.K), np.sign(PAPER_K))
    ratio = np.abs(lqr.K / PAPER_K)
    assert np.all((ratio > 1 / 3) & (ratio < 3))
    assert abs(lqr.K[0]) == pytest.approx(9e-4, rel=0.1)
    assert abs(lqr.K[6]) == pytest.approx(330.0, rel=0.05)
    assert np.min(lqr.closed_loop_eigenvalues.real) == pytest.approx(-390.0, rel=0.1)
    assert np.all(lqr.closed_loop_eigenvalues.real < 0)


def test_papers_lqr_is_unstable_when_sampled_at_a_tenth_of_a_second(lqr, linear):
    phi, gamma = zoh(linear.A, linear.B[:, [LAMBDA]], 0.1)
    assert np.max(np.abs(np.linalg.eigvals(phi - gamma @ lqr.K[None, :]))) > 1.0


@pytest.mark.parametrize(("bulge", "max_residual_km"), [(0.0, 0.1), (0.25, 1.0)])
def test_closed_loop_fig10_fig11(nominal, lqr, bulge, max_residual_km):
    period = 2 * np.pi / nominal.x[PHI_DOT]
    x0 = nominal.x.copy()
    x0[R] += 10e3
    run = simulate_nonlinear(lqr, x0, 3 * period, plant=nominal.model.replace(bulge_amplitude=bulge))
    metrics = altitude_metrics(run, period)
    assert run.termination == "" and metrics["termination"] == ""  # ran to the end
    assert metrics["settling_time_s"] < 1000.0
    assert metrics["residual_altitude_oscillation_km"] < max_residual_km
    assert np.all(np.abs(run.lam) <= 1.0) and np.any(np.abs(run.lam) == 1.0)  # the actuator saturates


def test_calibration_reproduces_the_shipped_defaults():
    cal = calibrate_probe()
    assert cal.plate_eigenvalue == pytest.approx(PAPER_PLATE_EIGENVALUE, rel=1e-8)
    defaults = TetherModel().system
    assert cal.r_cp == pytest.approx(defaults.r_cp, rel=1e-3)
    assert cal.I_p == pytest.approx(defaults.I_p, rel=1e-3)
