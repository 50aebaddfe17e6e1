"""Whole-orbit closed-loop runs (early stops and their reasons, the phase sweep) and the quasi-static trim."""

import time

import numpy as np
import pytest

from tether_env.analysis.equilibrium import EquilibriumError
from tether_env.analysis.lqr import (
    MAX_ALTITUDE_ERROR_M,
    ClosedLoopRun,
    altitude_metrics,
    simulate_nonlinear,
)
from tether_env.envs import kernels
from tether_env.envs.atmotether import AtmoTetherConfig
from tether_env.physics import core
from tether_env.physics.model import pack_params, state_derivative, tension
from tether_env.physics.state import PHI, PHI_DOT, THETA_P, THETA_T, R
from tether_env.physics.termination import TERMINATION_REASONS
from tether_env.reproduction import orbit

HALF_PI = 0.5 * np.pi


@pytest.fixture(scope="module")
def design(nominal):
    return orbit.paper_design(nominal.model)


@pytest.fixture(scope="module")
def failing(design):
    """Held thrust, 25% bulge, apex pi/2, +10 km: the paper's LQR loses the tether in the second orbit."""
    start = time.perf_counter()
    run = orbit.orbit_run(design, HALF_PI, 10e3, "held")
    return run, time.perf_counter() - start


def test_reasons_and_bound_are_the_environments():
    assert set(TERMINATION_REASONS) == set(kernels.REASONS) - {""}
    assert AtmoTetherConfig().max_altitude_error_km * 1e3 == MAX_ALTITUDE_ERROR_M


def test_a_lost_run_stops_at_the_slack_tether_and_says_so(failing, design):
    run, wall = failing
    assert run.termination == "slack_tether"
    assert wall < 10.0  # it used to grind for minutes and return NaN
    assert 9000.0 < run.termination_time_s < 10500.0  # in the second orbit (period 6609 s)
    last = run.run
    assert last.t[-1] == pytest.approx(run.termination_time_s)
    assert np.all(np.isfinite(last.x))
    eq = design.linear_model.equilibrium
    plant = orbit.orbit_plant(eq.model, "held", HALF_PI)
    u = [last.lam[-1], eq.u[1], eq.u[2]]
    assert abs(tension(plant, last.x[-1], u)) < 1.0  # stopped where the tension crosses zero, N
    assert tension(plant, last.x[-200], [last.lam[-200], eq.u[1], eq.u[2]]) > 0.0
    assert np.isnan(run.residual_oscillation_km)
    assert run.max_error_after_recovery_km > 1.0 and not run.holds()
    metrics = altitude_metrics(last, orbit.orbital_period_s(eq))
    assert metrics["termination"] == "slack_tether" and np.isnan(metrics["residual_altitude_oscillation_km"])


def test_the_altitude_bound_stops_a_run_during_the_integration(design):
    eq = design.linear_model.equilibrium
    plant = orbit.orbit_plant(eq.model, "held", HALF_PI)
    run = simulate_nonlinear(design, eq.x, 2 * orbit.orbital_period_s(eq), plant=plant, max_altitude_error_m=2e3)
    assert run.termination == "altitude_error"
    assert 1500.0 < run.t[-1] < 9530.0  # before the slack tether of the 40 km bound's run
    assert abs(run.altitude_error_m[-1]) == pytest.approx(2e3, rel=1e-3)


@pytest.mark.parametrize(
    ("change", "reason"),
    [((R, 41e3), "altitude_error"), ((THETA_P, -1.9), "flipped_probe"), ((THETA_T, np.nan), "non_finite")],
)
def test_a_start_outside_the_bounds_stops_at_once(design, change, reason):
    x0 = design.linear_model.equilibrium.x.copy()
    x0[change[0]] += change[1]
    run = simulate_nonlinear(design, x0, 1000.0)
    assert run.termination == reason and run.terminated
    assert run.t.tolist() == [0.0]


def test_bad_run_arguments_are_named(design):
    x0 = design.linear_model.equilibrium.x
    with pytest.raises(ValueError, match="duration_s"):
        simulate_nonlinear(design, x0, -1.0)
    with pytest.raises(ValueError, match="max_altitude_error_m"):
        simulate_nonlinear(design, x0, 10.0, max_altitude_error_m=0.0)
    with pytest.raises(ValueError, match="thrust_law"):
        orbit.orbit_run(design, 0.0, 0.0, "pulsed")
    with pytest.raises(ValueError, match="orbits"):
        orbit.orbit_run(design, 0.0, 0.0, orbits=0.0)
    with pytest.raises(ValueError, match="n = 0"):
        orbit.evenly_spaced_phases(0)


def test_phase_sweep_subset_holds_and_fails_by_phase(design, failing):
    runs = orbit.phase_sweep(design, [0.0, 1.5 * np.pi], offsets_m=(10e3,), thrust_law="held")
    assert [r.apex_phase_rad for r in runs] == [0.0, 1.5 * np.pi]
    for r in runs:  # the paper's Fig. 11 phase (0) and the opposite side both hold
        assert r.termination == "" and r.holds(), r.as_dict()
        assert r.max_error_after_recovery_km < 0.8
        assert 0.1 < r.residual_oscillation_km < 1.0
        assert r.wall_time_s < 5.0
    lost = failing[0]
    summary = orbit.sweep_summary([*runs, lost])
    assert summary["runs"] == 3 and summary["hold"] == 2 and summary["reasons"] == {"slack_tether": 1}
    assert summary["failing_phases_rad"] == [HALF_PI]
    assert summary["worst"]["apex_phase_rad"] == HALF_PI and summary["worst"]["termination"] == "slack_tether"
    tracked = orbit.orbit_run(design, HALF_PI, 10e3, "bulge_tracking")  # the same case, the thrust following
    assert tracked.termination == "" and tracked.max_error_after_recovery_km < 0.5


def test_diagnostics_energy_rate_is_the_thrust_power_in_vacuum(design):
    """Without the atmosphere the only non-conservative force is the thrust: the energy rate from the
    invariants must equal the thrust power computed from the orbiter's velocity."""
    eq = design.linear_model.equilibrium
    plant = eq.model.replace(atmosphere=False)
    rng = np.random.default_rng(1)
    x = np.tile(eq.x, (5, 1))
    x[:, R] += rng.normal(0.0, 1e3, 5)
    x[:, THETA_T] += rng.normal(0.0, 0.1, 5)
    x[:, PHI] = rng.uniform(0.0, 2 * np.pi, 5)
    run = ClosedLoopRun(t=np.arange(5.0), x=x, lam=np.full(5, eq.lam), altitude_error_m=x[:, R] - eq.x[R])
    d = orbit.run_diagnostics(run, design, plant)
    assert np.all(np.abs(d.thrust_power_W) > 1e5)
    np.testing.assert_allclose(d.energy_rate_W, d.thrust_power_W, rtol=1e-6)
    assert np.all(d.tension_N > 0.0)
    with_air = orbit.run_diagnostics(run, design, eq.model)
    assert np.all(with_air.aero_power_W < 0.0)  # the atmosphere takes energy out


def test_bulge_tracking_without_a_bulge_is_the_held_plant(nominal):
    rng = np.random.default_rng(2)
    for _ in range(5):
        x = nominal.x.copy()
        x[:7] += rng.normal(0.0, 1.0, 7) * np.array([1e3, 0.1, 0.1, 1.0, 1e-5, 1e-4, 1e-2])
        x[PHI] = rng.uniform(-10.0, 10.0)
        u = [rng.uniform(-1, 1), nominal.u[1], nominal.u[2]]
        for phase in (0.0, 2.0):
            held = nominal.model.replace(bulge_amplitude=0.0, bulge_apex_longitude_rad=phase)
            tracking = held.replace(thrust_law="bulge_tracking")
            np.testing.assert_allclose(state_derivative(tracking, x, u), state_derivative(held, x, u), rtol=1e-14)
        bulged = nominal.model.replace(bulge_amplitude=0.25)  # with a bulge the two laws differ
        assert not np.allclose(
            state_derivative(bulged.replace(thrust_law="bulge_tracking"), x, u)[PHI_DOT],
            state_derivative(bulged, x, u)[PHI_DOT],
            rtol=1e-6,
            atol=0.0,
        )


def _accelerations(trim, thrust_law):
    f = trim.density_factor
    eq = trim.equilibrium
    plant = eq.model.replace(
        thrust_law=thrust_law, bulge_amplitude=abs(f - 1.0), bulge_apex_longitude_rad=0.0 if f >= 1 else np.pi
    )
    qdd = np.empty(4)
    core.accelerations(trim.x, trim.u, pack_params(plant), qdd)
    w2 = eq.orbital_rate**2
    return qdd / np.array([eq.x[R] * w2, w2, w2, 5.0])


@pytest.mark.parametrize("thrust_law", ["held", "bulge_tracking"])
def test_trim_at_f1_is_the_equilibrium_and_moves_continuously(nominal, thrust_law):
    at1 = orbit.quasi_static_trim(nominal, 1.0, thrust_law)
    assert at1.theta_t == pytest.approx(nominal.x[THETA_T], abs=1e-12)
    assert at1.theta_p == pytest.approx(nominal.x[THETA_P], abs=1e-12)
    assert at1.phidot == pytest.approx(nominal.orbital_rate, rel=1e-12)
    assert at1.lam == pytest.approx(nominal.lam, abs=1e-12)

    def z(t):
        return np.array([t.theta_t, t.theta_p, t.phidot / nominal.orbital_rate, t.lam])

    for h in (1e-3, -1e-3):
        one, two = (
            orbit.quasi_static_trim(nominal, 1 + h, thrust_law),
            orbit.quasi_static_trim(nominal, 1 + 2 * h, thrust_law),
        )
        d1, d2 = z(one) - z(at1), z(two) - z(at1)
        assert 0.0 < np.max(np.abs(d1)) < 0.01  # it moves, a little
        np.testing.assert_allclose(d2, 2 * d1, rtol=0.05, atol=1e-7)  # and linearly: continuous and smooth
        assert np.max(np.abs(_accelerations(two, thrust_law))) < 1e-9  # checked against the plant itself


def test_held_thrust_trim_ends_at_a_fold(nominal):
    fold = orbit.trim_fold(nominal, "held")
    assert 1.07 < fold.density_factor < 1.08
    assert 0.1 < fold.lam < 0.2 and fold.theta_t > nominal.x[THETA_T] + 0.15  # the tether swung back
    assert np.max(np.abs(_accelerations(fold, "held"))) < 1e-9
    with pytest.raises(EquilibriumError, match=r"f = 1\.1 .*ends at f = 1\.076.*a fold"):
        orbit.quasi_static_trim(nominal, 1.1)
    below = orbit.min_trim_residual(nominal, 1.05, n_starts=12)
    beyond = orbit.min_trim_residual(nominal, 1.1, n_starts=12)
    assert below["min_residual"] < 1e-9 and len(below["roots"]) == 2  # the two branches before the fold
    assert beyond["min_residual"] > 1e-4 and beyond["roots"] == []
    sweep = orbit.trim_sweep(nominal, [0.6, 1.05, 1.07, 1.08, 1.4])
    assert [s is not None for s in sweep] == [True, True, True, False, False]
    assert 0.7 < sweep[0].lam < 0.85 and sweep[0].theta_t < nominal.x[THETA_T] - 0.1


def test_bulge_tracking_trim_exists_but_is_not_the_equilibrium(nominal):
    assert orbit.trim_fold(nominal, "bulge_tracking") is None
    sweep = orbit.trim_sweep(nominal, [0.6, 1.25, 1.4], "bulge_tracking")
    assert all(s is not None for s in sweep)
    high = sweep[1]
    assert high.theta_t - nominal.x[THETA_T] > 0.05  # gravity does not scale with f: the tether moves
    assert 0.45 < high.lam < 0.6
    with pytest.raises(ValueError, match="density_factor"):
        orbit.quasi_static_trim(nominal, 2.5)
