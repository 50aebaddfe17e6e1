"""The nonlinear MPC agent (agents/controllers/nmpc.py): it builds, holds the equilibrium, respects its limits,
recovers an offset at least about as well as the LQR, falls back and counts it when a solve fails, and refuses
bad arguments. Skipped without casadi. The agent here runs CasADi's virtual machine (``jit=False``, no
compiler needed) on a 10-interval horizon so that the file stays under a minute."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("casadi")

import tether_env  # noqa: F401
from agents.controllers.lqr import LQRAgent
from agents.controllers.nmpc import NMPCAgent
from agents.controllers.registry import AGENT_SPECS, AgentKind
from tether_env.envs.observation import COS_PSI, N_OBS, PREVIOUS_LAMBDA, SIN_PSI, state_deviation

#: A short horizon for the tests: 6 free steps and two blocks of 2 (5 s).
BLOCKS = (1, 1, 1, 1, 1, 1, 2, 2)
#: The filter's on the same 5 s, every step free (as its registered agent's, ``nmpc.FILTER_BLOCKS``).
FILTER_BLOCKS = (1,) * sum(BLOCKS)


@pytest.fixture(scope="module")
def env() -> gym.Env:
    return gym.make("AtmoTether-v0", episode_duration_s=600.0)


@pytest.fixture(scope="module")
def agent(env: gym.Env) -> NMPCAgent:
    return NMPCAgent(env, blocks=BLOCKS, jit=False)


def _equilibrium_obs(lam: float) -> np.ndarray:
    obs = np.zeros(N_OBS, dtype=np.float32)
    obs[COS_PSI] = 1.0
    obs[PREVIOUS_LAMBDA] = lam
    return obs


def test_registered_as_a_planner_not_shippable():
    for name in ("nmpc", "nmpc_held"):
        spec = AGENT_SPECS[name]
        assert spec.kind is AgentKind.PLANNER and not spec.shippable


def test_nmpc_held_weights_the_tether_angle_as_lqr_held_does():
    """The NMPC's altitude weight is 10 times the LQR's, so the held-thrust variant keeps lqr_held's ratio of
    the tether angle's weight to the altitude's, and changes nothing else."""
    from agents.controllers.lqr import HELD_THRUST_Q_SLOW
    from agents.controllers.nmpc import DEFAULT_Q, HELD_THRUST_Q

    assert HELD_THRUST_Q[1] / HELD_THRUST_Q[0] == pytest.approx(HELD_THRUST_Q_SLOW[1] / HELD_THRUST_Q_SLOW[0])
    assert HELD_THRUST_Q[0] == DEFAULT_Q[0] and HELD_THRUST_Q[2:] == DEFAULT_Q[2:]
    assert HELD_THRUST_Q[1] > DEFAULT_Q[1]


def test_builds_from_an_env(agent: NMPCAgent):
    assert agent.n_intervals == sum(BLOCKS) and agent.n_u == len(BLOCKS)
    assert agent.horizon_s == pytest.approx(0.5 * sum(BLOCKS))
    assert agent.max_step == pytest.approx(0.05)
    # The terminal cost is the discrete LQR's: its closed loop is stable and P is symmetric positive definite.
    assert np.all(np.abs(agent.terminal_eigenvalues) < 1.0)
    assert np.all(np.linalg.eigvalsh(agent.P) > 0.0)


def test_commands_lambda_eq_at_the_equilibrium():
    env = gym.make("AtmoTether-v0", bulge_amplitude=0.0, episode_duration_s=60.0)
    agent = NMPCAgent(env, blocks=BLOCKS, jit=False)
    lam_eq = agent.lam_eq
    obs = _equilibrium_obs(lam_eq)
    for k in range(5):
        action, _ = agent.predict(obs, episode_start=np.array([k == 0]))
        assert action.shape == (1,) and action.dtype == np.float32
        assert abs(float(action[0]) - lam_eq) < 1e-4
    assert agent.stats["failures"] == 0


def test_respects_bounds_and_slew_on_random_observations(agent: NMPCAgent):
    rng = np.random.default_rng(1)
    obs = np.zeros((12, N_OBS), dtype=np.float32)
    obs[:, :7] = rng.uniform(-1.0, 1.0, size=(12, 7))
    psi = rng.uniform(0.0, 2.0 * np.pi, size=12)
    obs[:, SIN_PSI], obs[:, COS_PSI] = np.sin(psi), np.cos(psi)
    obs[:, PREVIOUS_LAMBDA] = rng.uniform(-1.0, 1.0, size=12)
    obs[:3, PREVIOUS_LAMBDA] = [-1.0, 1.0, 0.98]  # at and near the bounds
    actions, state = agent.predict(obs, episode_start=np.ones(12, dtype=bool))
    assert state is None and actions.shape == (12, 1) and actions.dtype == np.float32
    lam = actions[:, 0].astype(np.float64)
    assert np.all(np.abs(lam) <= 1.0)
    assert np.all(np.abs(lam - obs[:, PREVIOUS_LAMBDA]) <= agent.max_step + 1e-6)
    # A padding row (sin and cos of psi both 0, as the evaluation pads finished episodes) is not solved.
    solves = agent.stats["solves"]
    pad, _ = agent.predict(np.zeros(N_OBS, dtype=np.float32))
    assert float(pad[0]) == pytest.approx(agent.lam_eq) and agent.stats["solves"] == solves


def _episode(env: gym.Env, agent, seed: int, offset_km: float) -> tuple[str, np.ndarray, float]:
    obs, info = env.reset(seed=seed, options={"altitude_offset_km": offset_km})
    errors, total, start = [info["altitude_error_km"]], 0.0, True
    while True:
        action, _ = agent.predict(obs, episode_start=np.array([start]))
        start = False
        obs, reward, terminated, truncated, info = env.step(action)
        errors.append(info["altitude_error_km"])
        total += reward
        if terminated or truncated:
            return info["termination"], np.asarray(errors), total


def test_recovers_a_5_km_offset_as_well_as_the_lqr(env: gym.Env, agent: NMPCAgent):
    agent.reset_stats()
    reason, errors, total = _episode(env, agent, seed=3, offset_km=5.0)
    lqr_reason, lqr_errors, lqr_total = _episode(env, LQRAgent(env), seed=3, offset_km=5.0)
    assert reason == "" and lqr_reason == ""  # both survive the 600 s
    assert abs(errors[0]) == pytest.approx(5.0, abs=1e-6)
    assert np.max(np.abs(errors[-200:])) < 1.0  # the error has shrunk below 1 km over the last 100 s
    assert np.mean(errors[-200:] ** 2) <= np.mean(lqr_errors[-200:] ** 2) * 1.5
    assert total >= 0.98 * lqr_total  # the return (altitude-first) at least about the LQR's
    assert agent.stats["failures"] == 0 and agent.stats["resets"] == 1
    assert len(agent.stats["solve_times_s"]) == len(errors) - 1
    row = agent.episode_statistics(0)  # what the evaluation reports for the episode
    assert row["planner_failures"] == 0
    assert 0 < row["solve_time_median_ms"] <= row["solve_time_p99_ms"] <= row["solve_time_max_ms"]
    assert row["solve_time_max_ms"] == pytest.approx(1e3 * max(agent.stats["solve_times_s"]))


def test_a_failed_solve_falls_back_and_is_counted(agent: NMPCAgent, monkeypatch):
    agent.reset_stats()
    obs = _equilibrium_obs(agent.lam_eq)
    obs[0] = 0.3  # 3 km high
    first, _ = agent.predict(obs, episode_start=np.array([True]))  # a plan to fall back on
    assert agent.stats["failures"] == 0
    monkeypatch.setattr(agent, "_qp_solve", lambda *args: (None, False))
    # With a plan: the shifted plan's next lambda.
    plan_next = agent._shift(agent._plans[0]).u[0]
    obs[PREVIOUS_LAMBDA] = first[0]
    second, _ = agent.predict(obs)
    assert agent.stats["failures"] == 1 and agent.stats["fallback_plan"] == 1
    assert float(second[0]) == pytest.approx(np.clip(plan_next, first[0] - 0.05, first[0] + 0.05), abs=1e-6)
    # Without one (a fresh episode): the LQR's command, slew-limited.
    assert agent.episode_statistics(0)["planner_failures"] == 1
    fresh, _ = agent.predict(obs, episode_start=np.array([True]))
    assert agent.stats["failures"] == 2 and agent.stats["fallback_lqr"] == 1
    assert agent.episode_statistics(0)["planner_failures"] == 1  # the fresh episode's own count
    assert float(fresh[0]) == pytest.approx(float(agent.lqr.act(obs)[0]), abs=1e-6)
    assert abs(float(fresh[0]) - float(obs[PREVIOUS_LAMBDA])) <= agent.max_step + 1e-6


def test_the_lqr_fallback_drops_the_plan(agent: NMPCAgent, monkeypatch):
    """``fallback="lqr"``: a failed solve with a plan at hand still takes the LQR's command, and the next step
    starts a fresh plan (a stale open-loop plan is not replayed)."""
    agent.reset_stats()
    monkeypatch.setattr(agent, "fallback", "lqr")
    obs = _equilibrium_obs(agent.lam_eq)
    obs[0] = 0.3
    first, _ = agent.predict(obs, episode_start=np.array([True]))
    real_qp = agent._qp_solve
    monkeypatch.setattr(agent, "_qp_solve", lambda *args: (None, False))
    obs[PREVIOUS_LAMBDA] = first[0]
    second, _ = agent.predict(obs)
    assert agent.stats["failures"] == 1 and agent.stats["fallback_lqr"] == 1 and agent.stats["fallback_plan"] == 0
    assert float(second[0]) == pytest.approx(float(agent.lqr.act(obs)[0]), abs=1e-6)
    assert 0 not in agent._plans
    monkeypatch.setattr(agent, "_qp_solve", real_qp)
    agent.predict(obs)
    assert agent.stats["resets"] == 2 and 0 in agent._plans  # planned afresh


def test_the_lqrs_command_at_a_state_is_its_command_for_that_states_observation(env: gym.Env):
    """What the filter evaluates along its plan is the law the LQR applies to observations."""
    lqr = LQRAgent(env)
    rng = np.random.default_rng(4)
    obs = np.zeros((16, N_OBS), dtype=np.float32)
    obs[:, :7] = rng.uniform(-1.0, 1.0, size=(16, 7))
    psi = rng.uniform(0.0, 2.0 * np.pi, size=16)
    obs[:, SIN_PSI], obs[:, COS_PSI] = np.sin(psi), np.cos(psi)
    lam = lqr.command_at(state_deviation(obs), obs[:, SIN_PSI], obs[:, COS_PSI])
    np.testing.assert_allclose(lam, lqr.command(obs)[:, 0], rtol=0.0, atol=1e-6)
    assert np.ptp(lam) > 0.1  # the states differ enough to move the command


@pytest.fixture(scope="module")
def lqr_filter(env: gym.Env) -> NMPCAgent:
    return NMPCAgent(env, blocks=FILTER_BLOCKS, jit=False, cost="lqr_filter", fallback="lqr")


def test_the_filter_is_the_lqr_where_the_constraints_hold(env: gym.Env, lqr_filter: NMPCAgent):
    """From a 3 km start below the tension stays above 50 N (the floor: 20 N) and the probe level: over the first 60 s
    the filter commands the LQR's own (slew-limited) action to within 1e-3 at every step, where the plain NMPC
    departs from it by more than 0.05."""
    lqr = LQRAgent(env)
    worst = {}
    for name, agent in (("filter", lqr_filter), ("regulation", NMPCAgent(env, blocks=BLOCKS, jit=False))):
        obs, info = env.reset(seed=3, options={"altitude_offset_km": -3.0})
        gaps = []
        for k in range(120):
            action, _ = agent.predict(obs, episode_start=np.array([k == 0]))
            gaps.append(abs(float(action[0]) - float(lqr.act(obs)[0])))
            obs, _, terminated, _, info = env.step(action)
            assert not terminated and info["tension_N"] > 50.0
        worst[name] = max(gaps)
    assert worst["filter"] < 1e-3 and worst["regulation"] > 0.05, worst
    assert lqr_filter.stats["failures"] == 0


def test_the_filter_keeps_the_tether_taut_where_the_lqr_slackens_it():
    """Episode 98 of the held-thrust suite starts 9.9 km below the equilibrium: the LQR's plate loop, at its
    slew limit every step, slackens the tether 7.5 s in. The filter departs from the LQR's action by less
    than 0.02 in lambda, keeps the tension near its 20 N floor at the worst, and holds the tether taut for the
    whole minute."""
    from agents.workbench.suites import suite_episodes

    [spec] = [s for s in suite_episodes("orbit_held", 0) if s.index == 98]
    env = gym.make("AtmoTether-v0", episode_duration_s=60.0, **spec.env_kwargs)
    lqr = LQRAgent(env)
    obs, info = env.reset(seed=spec.seed, options=dict(spec.options))
    steps, terminated = 0, False
    while not terminated and steps < 120:
        obs, _, terminated, _, info = env.step(lqr.act(obs))
        steps += 1
    assert terminated and info["termination"] == "slack_tether" and steps < 20

    lqr_filter = NMPCAgent(env, blocks=FILTER_BLOCKS, jit=False, cost="lqr_filter", fallback="lqr")
    obs, info = env.reset(seed=spec.seed, options=dict(spec.options))
    gaps, tensions = [], []
    for k in range(120):
        action, _ = lqr_filter.predict(obs, episode_start=np.array([k == 0]))
        gaps.append(abs(float(action[0]) - float(lqr.act(obs)[0])))
        obs, _, terminated, truncated, info = env.step(action)
        tensions.append(info["tension_N"])
        assert not terminated, (k, info["termination"])
    assert truncated and min(tensions) > 15.0
    assert 1e-3 < max(gaps) < 0.02
    assert lqr_filter.stats["failures"] == 0


def test_a_tension_ceiling_keeps_the_recovery_within_the_tethers_strength():
    """The nominal suite's first episode: in its first minute the LQR pulls the tether to 951 N, past the
    Kevlar's 707 N; the filter with that strength as its ceiling keeps it there (to 1%) and ends the minute
    within 0.2 km of the LQR's altitude error."""
    from agents.workbench.suites import suite_episodes
    from tether_env.physics.params import TETHER_STRENGTH_N

    spec = suite_episodes("nominal", 0)[0]
    env = gym.make("AtmoTether-v0", episode_duration_s=60.0, **spec.env_kwargs)
    capped = NMPCAgent(env, blocks=FILTER_BLOCKS, jit=False, cost="lqr_filter", tension_ceiling_N=TETHER_STRENGTH_N)
    peak, error = {}, {}
    for name, agent in (("lqr", LQRAgent(env)), ("capped", capped)):
        obs, info = env.reset(seed=spec.seed, options=dict(spec.options))
        tensions = []
        for k in range(120):
            action, _ = agent.predict(obs, episode_start=np.array([k == 0]))
            obs, _, terminated, _, info = env.step(action)
            tensions.append(info["tension_N"])
            assert not terminated
        peak[name], error[name] = max(tensions), info["altitude_error_km"]
    assert peak["lqr"] > 1.2 * TETHER_STRENGTH_N and peak["capped"] < 1.01 * TETHER_STRENGTH_N, peak
    assert abs(error["capped"] - error["lqr"]) < 0.2, error


def test_the_full_nlp_is_built_for_the_regulation_cost_only(lqr_filter: NMPCAgent):
    from agents.controllers.nmpc import build_nlp

    with pytest.raises(ValueError, match=r"agent.cost = 'lqr_filter': build_nlp builds the 'regulation' cost only"):
        build_nlp(lqr_filter, "ipopt")


def test_a_new_episode_is_detected_without_episode_start(agent: NMPCAgent):
    agent.reset_stats()
    obs = _equilibrium_obs(agent.lam_eq)
    agent.predict(obs, episode_start=np.array([True]))
    agent.predict(obs)  # the same phase a step later is 4.75e-4 rad off: continues the plan
    assert agent.stats["resets"] == 1
    other = obs.copy()
    other[SIN_PSI], other[COS_PSI] = 1.0, 0.0  # another bulge phase: another episode
    agent.predict(other)
    assert agent.stats["resets"] == 2


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"slew_per_s": 0.0}, r"slew_per_s = 0.*\(0, inf\)"),
        ({"slew_per_s": "fast"}, r"slew_per_s = 'fast'"),
        ({"R": -1.0}, r"R = -1.*\(0, inf\)"),
        ({"tension_floor_N": -5.0}, r"tension_floor_N = -5.*\[0, inf\)"),
        ({"tension_ceiling_N": 10.0}, r"tension_ceiling_N = 10.0 is outside the allowed range \(20, inf\)"),
        ({"attitude_bound_rad": 2.0}, r"attitude_bound_rad = 2.*\(0, 1.5708\]"),
        ({"blocks": ()}, r"blocks = \(\).*>= 1"),
        ({"blocks": (1, 0)}, r"blocks = \(1, 0\).*>= 1"),
        ({"blocks": (300, 200)}, r"blocks = \(300, 200\).*\[1, 400\]"),
        ({"sqp_iterations": 0}, r"sqp_iterations = 0.*\[1, 50\]"),
        ({"start_iterations": 2.5}, r"start_iterations = 2.5.*\[1, 50\]"),
        ({"qp_solver": "cplex"}, r"qp_solver = 'cplex' is not one of \('daqp'"),
        ({"jit": "yes"}, r"jit = 'yes' must be True, False or 'auto'"),
        ({"fallback": "none"}, r"fallback = 'none' is not one of \('plan', 'lqr'\)"),
        ({"cost": "lqr"}, r"cost = 'lqr' is not one of \('regulation', 'lqr_filter'\)"),
        ({"Q": (1.0, 2.0)}, r"Q = \[1.0, 2.0\] must be 7 finite weights"),
    ],
)
def test_bad_arguments_raise_value_error_naming_them(env: gym.Env, kwargs, message):
    with pytest.raises(ValueError, match=message):
        NMPCAgent(env, **{"jit": False, **kwargs})


def test_needs_an_atmotether_env():
    with pytest.raises(ValueError, match="NMPCAgent needs an AtmoTether-v0 environment"):
        NMPCAgent(gym.make("CartPole-v1"), jit=False)


@pytest.mark.slow
def test_nmpc_held_holds_a_held_thrust_orbit_that_the_nmpc_loses():
    """Episode 5 of the held-thrust suite (a start 7.5 km below): the NMPC loses the tether at 1,874 s
    (docs/orbit.md); with lqr_held's tether-angle weighting it holds the whole orbit. Compiled (jit "auto"):
    about two minutes."""
    from agents.workbench.runner import build_agent, run_labelled
    from agents.workbench.suites import suite_episodes

    specs = [s for s in suite_episodes("orbit_held", 0) if s.index == 5]
    kwargs = dict(specs[0].env_kwargs)
    [plain] = run_labelled(build_agent("nmpc", kwargs), "nmpc", specs)
    [held] = run_labelled(build_agent("nmpc_held", kwargs), "nmpc_held", specs)
    assert (plain.success, plain.termination) == (False, "slack_tether")
    assert held.success
