"""The adaptive LQR reference (agents/controllers/adaptive.py): it is the LQR at s = 1, its density estimate
converges on a constant error, it respects the action bounds and the slew limit, and it refuses bad arguments."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import tether_env  # noqa: F401  (registers AtmoTether-v0)
from agents.controllers.adaptive import HELD_THRUST_FOLD, LQRAdaptiveAgent
from agents.controllers.lqr import LQRAgent
from tether_env.envs.observation import PREVIOUS_LAMBDA


@pytest.fixture(scope="module")
def env():
    e = gym.make("AtmoTether-v0")
    yield e
    e.close()


def _run(env, agent, steps, s, seed, reference=None):
    """Steps of one episode at density scale ``s``: the agent's actions, its estimates, the previous lambdas and
    the reference's actions on the same observations."""
    obs, _ = env.reset(seed=seed, options={"plant_overrides": {"density_scale": s}})
    start = np.array([True])
    actions, estimates, previous, ref = [], [], [], []
    for _ in range(steps):
        a, _ = agent.predict(obs, episode_start=start)
        start = np.array([False])
        actions.append(float(a[0]))
        previous.append(float(obs[PREVIOUS_LAMBDA]))
        if reference is not None:
            ref.append(float(reference.act(obs)[0]))
        obs, _, terminated, truncated, _ = env.step(a)
        estimates.append(float(agent.density_estimate[0]))
        if terminated or truncated:
            break
    return np.array(actions), np.array(estimates), np.array(previous), np.array(ref)


def test_matches_the_lqr_at_the_model_density(env):
    agent, lqr = LQRAdaptiveAgent(env), LQRAgent(env)
    actions, estimates, _, ref = _run(env, agent, 400, 1.0, seed=7, reference=lqr)
    assert len(actions) == 400
    np.testing.assert_allclose(actions, ref, rtol=0.0, atol=1e-7)
    # Only float32 rounding of the observation is left to explain: the estimate stays at 1 to 1e-4.
    assert np.max(np.abs(estimates - 1.0)) < 1e-4


@pytest.mark.parametrize("s", [0.7, 1.2])
def test_estimate_converges_on_a_constant_density_error(env, s):
    agent = LQRAdaptiveAgent(env)
    _, estimates, _, _ = _run(env, agent, 200, s, seed=11)
    assert len(estimates) == 200
    # Measured: within 0.1% after 20 steps (10 s; the per-step bound of 0.05 in log s sets the pace); asserted
    # within 1% from step 40 on.
    assert np.max(np.abs(estimates[40:] / s - 1.0)) < 0.01


def test_estimate_converges_with_the_station_keeping_orbiter():
    env = gym.make("AtmoTether-v0", thrust_law="station_keeping")
    agent = LQRAdaptiveAgent(env)
    _, estimates, _, _ = _run(env, agent, 200, 1.2, seed=5)
    assert len(estimates) == 200
    assert np.max(np.abs(estimates[40:] / 1.2 - 1.0)) < 0.01
    # The operating point stays the equilibrium's (the orbiter makes up the drag).
    assert np.all(agent.feedforward_log_density() == 0.0)
    env.close()


def test_bounds_and_slew_limit(env):
    agent = LQRAdaptiveAgent(env)
    for s in (0.5, 1.3):
        actions, _, previous, _ = _run(env, agent, 300, s, seed=3)
        assert np.all(np.abs(actions) <= 1.0)
        assert np.all(np.abs(actions - previous) <= agent.max_step + 1e-6)


def test_feedforward_clips_above_the_fold(env):
    agent = LQRAdaptiveAgent(env)
    top = agent.log_ff_bounds[1]
    assert top <= math.log(HELD_THRUST_FOLD)
    assert agent.feedforward_log_density(np.array([math.log(1.3)]))[0] == pytest.approx(top)
    assert agent.feedforward_log_density(np.array([0.01]))[0] == 0.0  # inside the dead band


def test_batches_keep_a_state_per_row(env):
    """Two rows, one restarted: each row's actions are those of a single-row agent."""
    agent, single = LQRAdaptiveAgent(env), LQRAdaptiveAgent(env)
    obs, _ = env.reset(seed=2, options={"plant_overrides": {"density_scale": 0.7}})
    trajectory = []
    start = np.array([True])
    for _ in range(30):
        a, _ = single.predict(obs, episode_start=start)
        trajectory.append(obs.copy())
        start = np.array([False])
        obs, *_ = env.step(a)
    zero = np.zeros_like(trajectory[0])
    for k, o in enumerate(trajectory):
        batch = np.stack([o, zero])
        a, _ = agent.predict(batch, episode_start=np.array([k == 0, True]))
    assert agent.density_estimate[0] == pytest.approx(single.density_estimate[0], rel=1e-12)
    assert agent.density_estimate[1] == 1.0


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"density_bounds": (0.0, 3.0)}, "density_bounds[0]"),
        ({"density_bounds": (0.3, 0.9)}, "density_bounds[1]"),
        ({"initial_std": 0.0}, "initial_std"),
        ({"process_noise": -1.0}, "process_noise"),
        ({"measurement_noise": 0.0}, "measurement_noise"),
        ({"max_update": 0.0}, "max_update"),
        ({"sensitivity_step": 0.5}, "sensitivity_step"),
        ({"deadband": 0.5}, "deadband"),
        ({"trim_step": 0.0}, "trim_step"),
        ({"max_trim_density": 1.2}, "max_trim_density"),
        ({"slew_per_s": 0.0}, "slew_per_s"),
    ],
)
def test_bad_arguments_raise(env, kwargs, name):
    with pytest.raises(ValueError, match="allowed range") as err:
        LQRAdaptiveAgent(env, **kwargs)
    value = next(iter(kwargs.values()))
    value = value[0] if name == "density_bounds[0]" else value[1] if name == "density_bounds[1]" else value
    assert f"{name} = {value:g}" in str(err.value)


def test_bad_pair_and_flag_raise(env):
    with pytest.raises(ValueError, match="density_bounds"):
        LQRAdaptiveAgent(env, density_bounds=0.5)
    with pytest.raises(ValueError, match="relinearize"):
        LQRAdaptiveAgent(env, relinearize="yes")
    with pytest.raises(ValueError, match="AtmoTether-v0"):
        LQRAdaptiveAgent(object())


def test_it_is_registered_as_a_designed_agent_that_does_not_ship():
    from agents.controllers.registry import AGENT_SPECS, AgentKind

    spec = AGENT_SPECS["lqr_adaptive"]
    assert spec.kind is AgentKind.DESIGNED and not spec.shippable
