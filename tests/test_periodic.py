"""The nonlinear model's periodic orbit under the bulge (agents/controllers/periodic.py) and the controllers that
track it (``reference="periodic"``): the orbit is a trajectory of the environment's own physics that holds the
altitude and closes on itself, it tends to the linear regulator's steady state as the bulge shrinks, the LQR
tracking it settles the altitude that the linear steady state leaves oscillating, and bad arguments are
refused. Skipped without casadi. Each solve compiles the model and runs IPOPT (about a minute here)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("casadi")

import tether_env  # noqa: F401
from agents.controllers.base import task_of
from agents.controllers.lqr import PERIODIC_BLEND_KM, LQRAgent
from agents.controllers.nmpc import NMPCAgent, planner_params
from agents.controllers.periodic import PeriodicOrbit, periodic_orbit, steady_oscillation_km
from agents.controllers.registry import AGENT_SPECS, AgentKind
from tether_env.analysis.disturbance import BulgeRegulator, bulge_regulator
from tether_env.analysis.linearize import linearize
from tether_env.envs.observation import COS_PSI, N_OBS, OBSERVATION_SCALE, PREVIOUS_LAMBDA, SIN_PSI
from tether_env.physics import core
from tether_env.physics.state import LAMBDA, N_STATE, PHI, THETA_P, THETA_T, R

pytestmark = pytest.mark.xdist_group("periodic")  # one process solves the orbit once for the module


def _task(**kwargs):
    return task_of(gym.make("AtmoTether-v0", thrust_law="held", **kwargs), "test")


@pytest.fixture(scope="module")
def orbit() -> PeriodicOrbit:
    return periodic_orbit(_task(), refresh=True)  # solved here, not loaded (the compiled model may be)


def test_the_orbit_is_a_trajectory_of_the_environments_physics(orbit: PeriodicOrbit):
    """Every node's interval, replayed by the numba kernel (the environment's RK4 at the orbit's step), lands on
    the next node, the last on the first one orbit later."""
    task = _task()
    p = planner_params(task)
    n = orbit.psi.size
    h = orbit.period_s / (n * task.substeps)
    successor = np.vstack([orbit.x[1:], orbit.x[:1]])
    successor[-1, PHI] += 2.0 * math.pi
    # Each state in the observation's units (10 km, 0.05 rad, ...), the longitude in rad.
    scale = np.append(OBSERVATION_SCALE, 1.0)
    worst = np.zeros(N_STATE)
    out = np.empty(N_STATE)
    u = np.array(task.equilibrium.u, dtype=float)
    for k in range(0, n, 7):  # every 7th interval: 1,900 of them
        u[LAMBDA] = orbit.lam[k]
        core.rk4(orbit.x[k].copy(), u, p, h, task.substeps, out)
        worst = np.maximum(worst, np.abs(out - successor[k]) / scale)
    assert worst.max() < 1e-9, worst


def test_the_orbit_holds_the_altitude_and_closes_in_one_bulge_cycle(orbit: PeriodicOrbit):
    task = _task()
    assert np.abs(orbit.x[:, R] - task.x_eq[R]).max() < 1.0  # m
    assert orbit.psi[0] == pytest.approx(0.0, abs=1e-9) and np.all(np.diff(orbit.psi) > 0)
    assert orbit.psi[-1] < 2.0 * math.pi
    period_eq = 2.0 * math.pi / task.equilibrium.orbital_rate
    assert orbit.period_s == pytest.approx(period_eq, rel=1e-3) and orbit.period_s != pytest.approx(period_eq, rel=1e-6)


def test_at_25_percent_the_orbit_is_not_the_linear_steady_state(orbit: PeriodicOrbit):
    """The linear steady state's lambda is a sinusoid of amplitude 0.185 about lambda_eq; the orbit's spans
    -0.38 to +0.19 (measured): the nonlinear model needs a mean shift and harmonics that the linear one lacks."""
    dlam = orbit.lam - orbit.lam_eq
    assert dlam.min() < -0.3 and dlam.max() < 0.25
    assert np.mean(dlam) < -0.05


def test_a_small_bulges_orbit_tends_to_the_linear_steady_state(orbit: PeriodicOrbit):
    """The difference from the linear regulator's steady state is of higher order in eps: at eps = 0.02 the
    tether angle, the attitude and lambda are within 20% of the linear amplitude, at least 5 times closer
    (relative) than at 0.25 (measured: 15%, 8% and 11%, against 113%, 93% and 135%; the tether's libration at
    sqrt(3) times the orbital rate lies near the bulge's second harmonic, which makes the second-order part
    large)."""

    def relative_differences(o: PeriodicOrbit, task) -> np.ndarray:
        dx, dlam = bulge_regulator(linearize(task.equilibrium)).steady_state(
            o.bulge_amplitude, np.sin(o.psi), np.cos(o.psi)
        )
        pairs = [(o.x[:, i] - o.x_eq[i], dx[:, i]) for i in (THETA_T, THETA_P)] + [(o.lam - o.lam_eq, dlam)]
        return np.array([np.abs(nl - lin).max() / np.abs(lin).max() for nl, lin in pairs])

    small_task = _task(bulge_amplitude=0.02)
    small = relative_differences(periodic_orbit(small_task, refresh=True), small_task)
    large = relative_differences(orbit, _task())
    assert np.all(small < 0.2), small
    assert np.all(small < large / 5.0), (small, large)


def test_a_second_call_loads_the_solved_orbit(orbit: PeriodicOrbit):
    again = periodic_orbit(_task())
    np.testing.assert_array_equal(again.x, orbit.x)
    np.testing.assert_array_equal(again.lam, orbit.lam)
    assert again.period_s == orbit.period_s


def test_steady_state_interpolates_the_nodes(orbit: PeriodicOrbit):
    """At the nodes the lookup returns the node's deviations; a phase and the same phase a turn later agree."""
    k = np.arange(0, orbit.psi.size, 997)
    psi = orbit.psi[k]
    dx, dlam = orbit.steady_state(orbit.bulge_amplitude, np.sin(psi), np.cos(psi))
    np.testing.assert_allclose(dlam, orbit.lam[k] - orbit.lam_eq, atol=1e-4)
    np.testing.assert_allclose(dx[:, THETA_T], orbit.x[k, THETA_T] - orbit.x_eq[THETA_T], atol=1e-4)
    turned = orbit.steady_state(orbit.bulge_amplitude, np.sin(psi + 2 * math.pi), np.cos(psi + 2 * math.pi))
    np.testing.assert_allclose(turned[1], dlam, atol=1e-12)


def test_the_lqr_tracking_the_orbit_holds_the_altitude_the_linear_steady_state_leaves_oscillating(orbit):
    """From the equilibrium itself, over the last of two orbits. Measured (three orbits,
    ``python -m agents.controllers.periodic``): 0.77 km half-range with the linear steady state, 0.02 km
    with the orbit."""
    env = gym.make("AtmoTether-v0", thrust_law="held")
    kwargs = {"thrust_law": "held"}
    linear = steady_oscillation_km(LQRAgent(env), kwargs, orbits=2.0)
    periodic = steady_oscillation_km(LQRAgent(env, reference="periodic"), kwargs, orbits=2.0)
    assert linear["held"] == periodic["held"] == 1.0
    assert linear["half_range_km"] > 0.5
    assert periodic["half_range_km"] < 0.2 < 0.3 * linear["half_range_km"]
    assert abs(periodic["mean_km"]) < 0.05


def test_registered_as_designed_lqrs_and_a_planner_tracking_the_orbit(orbit: PeriodicOrbit):
    env = gym.make("AtmoTether-v0", thrust_law="held")
    for name, kind in (
        ("lqr_periodic", AgentKind.DESIGNED),
        ("lqr_held_periodic", AgentKind.DESIGNED),
        ("nmpc_held_periodic", AgentKind.PLANNER),
        ("nmpc_filter", AgentKind.PLANNER),
        ("nmpc_filter_strength", AgentKind.PLANNER),
    ):
        spec = AGENT_SPECS[name]
        assert spec.kind is kind and not spec.shippable
    for agent in (AGENT_SPECS["lqr_periodic"].build(env), NMPCAgent(env, reference="periodic", jit=False)):
        assert agent.reference == "periodic" and isinstance(agent.regulator, PeriodicOrbit)
    for name in ("lqr_periodic", "lqr_held_periodic"):
        assert AGENT_SPECS[name].build(env).reference_blend_km == PERIODIC_BLEND_KM
    held, held_periodic = AGENT_SPECS["lqr_held"].build(env), AGENT_SPECS["lqr_held_periodic"].build(env)
    np.testing.assert_array_equal(held_periodic.design.K_slow, held.design.K_slow)  # only the reference differs
    assert held_periodic.reference == "periodic" and held.reference == "linear"
    # The filter follows lqr_held_periodic's law itself, every step of its horizon free.
    lqr_filter = AGENT_SPECS["nmpc_filter"].build(env)
    assert lqr_filter.cost == "lqr_filter" and lqr_filter.fallback == "lqr" and set(lqr_filter.blocks) == {1}
    np.testing.assert_array_equal(lqr_filter.lqr.design.K_slow, held_periodic.design.K_slow)
    assert lqr_filter.lqr.reference_blend_km == held_periodic.reference_blend_km == PERIODIC_BLEND_KM
    obs = np.zeros((5, N_OBS))
    obs[:, R] = np.linspace(-0.5, 0.5, 5)
    obs[:, SIN_PSI], obs[:, COS_PSI] = np.sin(np.arange(5.0)), np.cos(np.arange(5.0))
    np.testing.assert_array_equal(lqr_filter.lqr.command(obs), held_periodic.command(obs))
    assert lqr_filter.tension_ceiling_N is None
    assert AGENT_SPECS["nmpc_filter_strength"].build(env).tension_ceiling_N == pytest.approx(707.0, abs=0.5)


def test_the_blend_is_the_orbit_at_the_equilibrium_and_the_linear_steady_state_far_from_it(orbit: PeriodicOrbit):
    env = gym.make("AtmoTether-v0", thrust_law="held")
    linear, periodic = LQRAgent(env), LQRAgent(env, reference="periodic")
    blended = LQRAgent(env, reference="periodic", reference_blend_km=2.0)
    psi = np.linspace(0.0, 2.0 * math.pi, 9)
    obs = np.zeros((psi.size, N_OBS))
    obs[:, SIN_PSI], obs[:, COS_PSI], obs[:, PREVIOUS_LAMBDA] = np.sin(psi), np.cos(psi), 0.5
    np.testing.assert_allclose(blended.command(obs), periodic.command(obs), atol=1e-6)
    assert np.abs(periodic.command(obs) - linear.command(obs)).max() > 0.05  # the two references differ
    for dh_km in (2.0, -3.0):
        far = obs.copy()
        far[:, R] = 1e3 * dh_km / OBSERVATION_SCALE[R]
        np.testing.assert_allclose(blended.command(far), linear.command(far), atol=1e-6)
    halfway = obs.copy()
    halfway[:, R] = 1e3 / OBSERVATION_SCALE[R]  # 1 km: half of each reference
    for mixed, lin, per in zip(
        blended.steady_state(halfway), linear.steady_state(halfway), periodic.steady_state(halfway), strict=True
    ):
        np.testing.assert_allclose(mixed, 0.5 * (lin + per), rtol=1e-12, atol=1e-15)


def test_the_nmpc_blends_its_horizons_reference_by_the_measured_altitude_error(orbit: PeriodicOrbit):
    """All orbit at the equilibrium, all linear 3 km below it, as the LQR's blend; the fallback LQR blends too."""
    env = gym.make("AtmoTether-v0", thrust_law="held")
    agents = {
        "linear": NMPCAgent(env, jit=False),
        "orbit": NMPCAgent(env, reference="periodic", jit=False),
        "blended": NMPCAgent(env, reference="periodic", reference_blend_km=2.0, jit=False),
    }
    assert agents["blended"].lqr.reference_blend_km == 2.0 and agents["orbit"].lqr.reference_blend_km is None
    x0 = agents["blended"].x_eq.copy()
    x0[PHI] = 1.3
    for dh_m, same_as in ((0.0, "orbit"), (-3e3, "linear")):
        x = x0.copy()
        x[R] += dh_m
        for mine, theirs in zip(agents["blended"]._reference(x), agents[same_as]._reference(x), strict=True):
            np.testing.assert_allclose(mine, theirs, rtol=0.0, atol=1e-12)
    assert np.abs(agents["orbit"]._reference(x0)[1] - agents["linear"]._reference(x0)[1]).max() > 0.05
    with pytest.raises(ValueError, match=r"reference_blend_km = 2.0 needs reference = 'periodic'"):
        NMPCAgent(env, reference_blend_km=2.0, jit=False)


def test_without_a_bulge_the_periodic_reference_is_the_equilibrium():
    """No bulge (the paper's Fig. 10), or its feedforward off: the orbit is the equilibrium, the linear steady
    state (zero) is exact, and the agent tracks that."""
    for env, kwargs in (
        (gym.make("AtmoTether-v0", scenario="paper-fig10"), {}),
        (gym.make("AtmoTether-v0", thrust_law="held"), {"bulge_feedforward": False}),
    ):
        agent = LQRAgent(env, reference="periodic", **kwargs)
        assert isinstance(agent.regulator, BulgeRegulator)
        dx, dlam = agent.regulator.steady_state(agent.bulge_amplitude, np.array([0.3]), np.array([0.9]))
        assert not np.any(dx) and not np.any(dlam)


def test_bad_arguments_are_refused(orbit: PeriodicOrbit):
    env = gym.make("AtmoTether-v0", thrust_law="held")
    with pytest.raises(ValueError, match=r"reference = 'nonlinear' is not one of \('linear', 'periodic'\)"):
        LQRAgent(env, reference="nonlinear")
    with pytest.raises(ValueError, match=r"reference_blend_km = 2.0 needs reference = 'periodic'"):
        LQRAgent(env, reference_blend_km=2.0)
    with pytest.raises(ValueError, match=r"reference_blend_km = 0.0"):
        LQRAgent(env, reference="periodic", reference_blend_km=0.0)
    with pytest.raises(ValueError, match=r"reference = 'x' is not one of"):
        NMPCAgent(env, reference="x", jit=False)
    with pytest.raises(ValueError, match=r"bulge_amplitude = 0.3: this periodic orbit was solved for 0.25"):
        orbit.steady_state(0.3, np.zeros(1), np.ones(1))
    with pytest.raises(ValueError, match=r"lambda_weight = 0.0"):
        periodic_orbit(_task(), lambda_weight=0.0)
    with pytest.raises(ValueError, match="bulge_amplitude = 0"):
        periodic_orbit(_task(bulge_amplitude=0.0))
    with pytest.raises(ValueError, match=r"max_iterations = 0"):
        periodic_orbit(_task(), max_iterations=0)
    with pytest.raises(ValueError, match=r"orbits = 0.5"):
        steady_oscillation_km(LQRAgent(env), {"thrust_law": "held"}, orbits=0.5)
