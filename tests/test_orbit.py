"""Whole orbits: the thrust law, the bulge feedforward, the orbit suite and the LQR over a whole orbit."""

import math

import gymnasium as gym
import numpy as np
import pytest

from agents.controllers.lqr import LQRAgent
from agents.workbench.evaluation import PHASE_BINS, EpisodeResult, aggregate, phase_bins, run_episode
from agents.workbench.suites import EpisodeSpec, suite_episodes
from tether_env.analysis.disturbance import bulge_input, bulge_regulator
from tether_env.analysis.equilibrium import equilibrium_at
from tether_env.analysis.linearize import linear_rhs, linearize
from tether_env.analysis.timing import orbital_period_s
from tether_env.envs.atmotether import RECOVERY_S
from tether_env.physics import core
from tether_env.physics.model import invariants, pack_params, simulate_rk4
from tether_env.physics.params import ModelOptions, TetherModel
from tether_env.physics.state import PHI, THRUST_Y, R


def _energy_rate(model: TetherModel, eq, duration_s: float = 2.0) -> float:
    """dE/dt (W) of the nonlinear model started at the equilibrium state, over a short RK4 run."""
    t, x = simulate_rk4(model, eq.x, eq.u, duration_s, dt=0.01)
    e0, _ = invariants(model, x[0], eq.lam)
    e1, _ = invariants(model, x[-1], eq.lam)
    return (e1 - e0) / t[-1]


@pytest.mark.parametrize("law", ["held", "bulge_tracking"])
def test_energy_balance_at_the_equilibrium(law):
    # In the circular equilibrium the thrust's power cancels the drag's: the energy does not change.
    model = TetherModel().replace(thrust_law=law)
    eq = equilibrium_at(model, 0.5)
    drag_power = eq.u[THRUST_Y] * eq.x[R] * eq.orbital_rate  # order of magnitude of either power, W
    assert abs(_energy_rate(model, eq)) < 1e-6 * drag_power


def test_bulge_tracking_keeps_the_along_track_balance_where_held_thrust_loses_it():
    # At the bulge apex (density x 1.25) the held thrust no longer balances the drag: the system loses
    # energy at about a quarter of the drag power. The bulge-tracking thrust scales with the drag and
    # keeps the balance, up to the power of the radial thrust it does not scale (13% of the held loss).
    base = TetherModel().replace(bulge_amplitude=0.25, bulge_apex_longitude_rad=0.0)
    eq = equilibrium_at(base, 0.5)
    drag_power = eq.u[THRUST_Y] * eq.x[R] * eq.orbital_rate
    held = _energy_rate(base, eq)
    tracking = _energy_rate(base.replace(thrust_law="bulge_tracking"), eq)
    assert -0.3 * drag_power < held < -0.15 * drag_power
    assert abs(tracking) < 0.2 * abs(held)


def test_thrust_law_follows_the_bulge_factor_and_is_the_paper_s_without_a_bulge():
    model = TetherModel().replace(thrust_law="bulge_tracking", bulge_amplitude=0.3, bulge_apex_longitude_rad=1.0)
    eq = equilibrium_at(model, 0.5)
    p = pack_params(model)
    for phi in np.linspace(0.0, 2.0 * np.pi, 7):
        x = eq.x.copy()
        x[PHI] = phi
        t_x, t_y = core.thrust(x, eq.u, p)
        assert t_x == eq.u[1] and t_y == pytest.approx(eq.u[2] * (1.0 + 0.3 * math.cos(phi - 1.0)), rel=1e-15)
    held = pack_params(model.replace(thrust_law="held", bulge_amplitude=0.0))
    tracking = pack_params(model.replace(bulge_amplitude=0.0))
    out_held, out_tracking = np.empty(8), np.empty(8)
    core.derivatives(eq.x, eq.u, held, out_held)
    core.derivatives(eq.x, eq.u, tracking, out_tracking)
    np.testing.assert_array_equal(out_held, out_tracking)


def test_bad_thrust_law_is_named():
    laws = r"\('held', 'bulge_tracking', 'station_keeping'\)"
    with pytest.raises(ValueError, match=r"thrust_law = 'drag' is not one of " + laws):
        ModelOptions(thrust_law="drag")
    with pytest.raises(ValueError, match="thrust_law = 'drag'"):
        gym.make("AtmoTether-v0", thrust_law="drag")


def test_env_thrust_defaults_and_whole_orbit_episode():
    env = gym.make("AtmoTether-v0")
    task = env.unwrapped.task
    assert task.model.options.thrust_law == "bulge_tracking"
    assert task.episode_duration_s == pytest.approx(RECOVERY_S + orbital_period_s(task.equilibrium))
    assert 6500.0 < orbital_period_s(task.equilibrium) < 6700.0
    paper = gym.make("AtmoTether-v0", scenario="paper-fig11").unwrapped.task
    assert paper.model.options.thrust_law == "held"  # the paper's controlled case
    chosen = gym.make("AtmoTether-v0", scenario="paper-fig11", thrust_law="bulge_tracking").unwrapped.task
    assert chosen.model.options.thrust_law == "bulge_tracking"


def test_bulge_input_is_the_exact_linear_effect_of_the_bulge():
    eq = equilibrium_at(TetherModel().replace(thrust_law="bulge_tracking"), 0.5)
    E = bulge_input(eq)
    p = pack_params(eq.model)
    for eps, phase in ((0.01, 0.0), (0.2, 2.0)):
        q = p.copy()
        q[core.P_BULGE_EPS] = eps
        q[core.P_BULGE_PHI] = -phase  # linear_rhs evaluates at phi = 0, so psi = phase
        change = linear_rhs(eq.x[:7].copy(), eq.u, q) - linear_rhs(eq.x[:7].copy(), eq.u, p)
        np.testing.assert_allclose(change, E * eps * math.cos(phase), rtol=1e-7, atol=1e-12 * np.abs(E).max())


def test_bulge_regulator_holds_the_altitude_of_the_linear_model():
    lm = linearize(equilibrium_at(TetherModel(), 0.5))
    reg = bulge_regulator(lm)
    assert np.all(reg.Pi[R] == 0.0)
    # Along x = Pi w, lambda = Gamma w the linear model with the bulge stays on the periodic steady state.
    E, w0 = bulge_input(lm.equilibrium), reg.frequency
    S = np.array([[0.0, -w0], [w0, 0.0]])
    residual = reg.Pi @ S - lm.A @ reg.Pi - np.outer(lm.B[:, 0], reg.Gamma) - np.outer(E, [1.0, 0.0])
    assert np.max(np.abs(residual)) < 1e-9 * np.max(np.abs(E))


def _last_orbit_residual_km(env, agent, seed: int, apex: float) -> float:
    options = {"bulge_apex_longitude_rad": apex, "altitude_offset_km": 0.0}
    result = run_episode(env, agent, EpisodeSpec("orbit", 0, {}, seed, options, record=True))
    assert not result.terminated and result.steps == env.unwrapped.max_steps
    per_orbit = round(env.unwrapped.task.orbit_period_s / env.unwrapped.control_period_s)
    return 0.5 * float(np.ptp(result.series["altitude_error_km"][-per_orbit:]))


def test_bulge_feedforward_rejects_the_bulge():
    # Same episode, with and without the feedforward of the bulge's periodic steady state. The start is
    # the equilibrium, off the periodic steady state; the slowest closed-loop mode (a time constant of
    # about 3500 s) takes an orbit to bring it there, so the residual is measured over the third orbit.
    # (On the linear model the feedforward leaves 1 m of the 160 m that feedback alone leaves.)
    # Three orbits: longer than the registered max_episode_steps, so no TimeLimit (the env ends it itself).
    env = gym.make("AtmoTether-v0", bulge_amplitude=0.1, episode_duration_s=3 * 6610.0, max_episode_steps=-1)
    with_ff = _last_orbit_residual_km(env, LQRAgent(env), seed=3, apex=1.0)
    without = _last_orbit_residual_km(env, LQRAgent(env, bulge_feedforward=False), seed=3, apex=1.0)
    assert with_ff < 0.25 * without


def test_lqr_holds_paper_fig11_within_1_km_over_a_whole_orbit():
    env = gym.make("AtmoTether-v0", scenario="paper-fig11")
    assert env.unwrapped.task.episode_duration_s >= RECOVERY_S + orbital_period_s(env.unwrapped.equilibrium)
    result = run_episode(env, LQRAgent(env), suite_episodes("paper", 0)[1])
    assert not result.terminated and result.success
    assert result.residual_altitude_oscillation_km < 1.0
    assert result.steps == env.unwrapped.max_steps


def test_orbit_suite_is_stratified_paired_and_includes_paper_fig11():
    specs = suite_episodes("orbit", seed=0, n_episodes=40)
    random, named = specs[:40], specs[40:]
    assert [s.scenario for s in named] == ["paper-fig11"]
    phases = np.array([s.options["bulge_apex_longitude_rad"] for s in random])
    bins = np.floor(phases / (2.0 * np.pi / 40)).astype(int)
    assert sorted(bins.tolist()) == list(range(40))  # one phase in each bin
    assert specs == suite_episodes("orbit", seed=0, n_episodes=40)  # the same episodes for every agent
    other = suite_episodes("orbit", seed=1, n_episodes=40)
    assert [s.seed for s in other[:40]] != [s.seed for s in random]
    assert len({s.seed for s in random}) == 40


def test_orbit_aggregate_reports_phase_bins_worst_bin_and_fig11():
    def episode(i, phase, success, ret, scenario=""):
        return EpisodeResult(
            suite="orbit", episode=i, seed=i, scenario=scenario, bulge_apex_longitude_rad=phase, steps=10,
            success=success, episode_return=ret, terminated=not success,
            termination="" if success else "slack_tether", settling_time_s=100.0, rms_altitude_error_km=1.0,
            max_altitude_error_km=2.0, initial_altitude_error_km=1.0, lambda_squared_integral=1.0,
            saturation_fraction=0.0, residual_altitude_oscillation_km=0.5 if success else math.nan,
        )  # fmt: skip

    width = 2.0 * np.pi / PHASE_BINS
    episodes = [episode(k, (k + 0.5) * width, k != 3, 10.0 - (k == 3)) for k in range(PHASE_BINS)]
    episodes.append(episode(PHASE_BINS, math.nan, True, 7.0, scenario="paper-fig11"))
    result = aggregate(episodes)
    assert result["n_episodes"] == PHASE_BINS  # the scenario is reported apart
    assert result["worst_phase_bin"]["phase_rad"] == pytest.approx([3 * width, 4 * width])
    assert result["paper-fig11"]["return"] == 7.0
    assert result["residual_altitude_oscillation_km"] == 0.5
    assert [b["n_episodes"] for b in phase_bins(episodes[:-1])] == [1] * PHASE_BINS


def test_feasibility_search_never_does_worse_than_the_reference():
    from agents.workbench.feasibility import objective, optimise_correction

    options = {"bulge_apex_longitude_rad": 1.0, "altitude_offset_km": 5.0}
    env_kwargs = {"thrust_law": "held", "episode_duration_s": 60.0}
    result = optimise_correction(seed=0, options=options, env_kwargs=env_kwargs, n_knots=3, max_evaluations=12)
    assert result.evaluations >= 3 and result.correction.shape == (3,)
    assert np.all(np.abs(result.correction) <= 0.5)
    assert result.objectives[1] <= result.objectives[0]  # Powell starts from no correction
    steps = result.reference.time_s.size
    assert result.objectives[0] == pytest.approx(objective(result.reference, steps, 40.0))
    summary = result.summary()
    assert summary["optimised_end_s"] == pytest.approx(60.0) and summary["evaluations"] == result.evaluations


def test_lqr_held_holds_held_thrust_orbits_that_the_reference_loses():
    """``lqr_held`` is the reference design with one weight changed, the tether angle's (300 -> 1000): on two
    held-thrust suite episodes that the reference loses to a slack tether (5 at 2,382 s, 8 at 1,940 s;
    docs/orbit.md) it keeps the tether taut and settles, where the reference does not."""
    from agents.controllers.lqr import DEFAULT_Q_SLOW, HELD_THRUST_Q_SLOW
    from agents.controllers.registry import AGENT_SPECS, AgentKind
    from agents.workbench.runner import build_agent, run_labelled

    changed = [i for i, (a, b) in enumerate(zip(DEFAULT_Q_SLOW, HELD_THRUST_Q_SLOW, strict=True)) if a != b]
    assert changed == [1] and HELD_THRUST_Q_SLOW[1] > DEFAULT_Q_SLOW[1]
    assert AGENT_SPECS["lqr_held"].kind is AgentKind.DESIGNED and not AGENT_SPECS["lqr_held"].shippable
    specs = [s for s in suite_episodes("orbit_held", 0) if s.index in (5, 8)]
    kwargs = dict(specs[0].env_kwargs)
    reference = run_labelled(build_agent("lqr", kwargs), "lqr", specs)
    held = run_labelled(build_agent("lqr_held", kwargs), "lqr_held", specs)
    assert [(r.success, r.termination) for r in reference] == [(False, "slack_tether")] * 2
    assert [r.success for r in held] == [True, True]
