"""Residual reinforcement learning on the reference LQR (Silver et al. 2018; Johannink et al. 2019).

A residual policy does not command lambda itself: it adds a bounded correction to the LQR agent's command,

    lambda = slew_limit(clip(lambda_LQR(obs) + scale * a, -1, 1)),   a in [-1, 1],

with the LQR agent's own slew limit against the previous lambda in the observation, so that a zero
correction is exactly the LQR agent (:func:`zero_initial_correction` makes the untrained policy's
deterministic action exactly zero). Learning starts from the reference controller's behaviour instead of
from scratch, and the policy spends its capacity on what the linear design misses: the plant mismatch of
the stress suite, the nonlinearity of large recoveries, the bulge amplitude that its feed-forward assumes.

* :class:`ResidualLQR` is the training side: a ``VecEnvWrapper`` that turns the policy's actions into lambda
  commands. It is configured the rl-baselines3-zoo way (``vec_env_wrapper`` in the config), so the zoo
  trains residual configs unchanged.
* :class:`ResidualAgent` is the evaluation side: a trained policy plus the LQR agent built from the
  environment it is evaluated on, behind SB3's ``predict``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from agents.controllers.lqr import LQRAgent
from tether_env.envs.observation import slew_limited
from tether_env.physics.params import check_range

#: The default bound on the correction, units of lambda (the LQR's slow part is bounded by 0.5).
DEFAULT_SCALE = 0.2


def corrected_command(lqr: LQRAgent, correction: NDArray, observation: NDArray, scale: float) -> NDArray[np.float64]:
    """The lambda command (..., 1) before the slew limit: the LQR agent's command plus ``scale`` times the
    correction ``a`` (..., 1) clipped to [-1, 1], clipped to [-1, 1], on observations (..., 10)."""
    base = lqr.command(observation)
    a = np.clip(np.asarray(correction, dtype=np.float64).reshape(base.shape), -1.0, 1.0)
    return np.clip(base + scale * a, -1.0, 1.0)


def residual_command(lqr: LQRAgent, correction: NDArray, observation: NDArray, scale: float) -> NDArray[np.float32]:
    """The lambda (..., 1) applied: :func:`corrected_command` under the LQR agent's slew limit."""
    obs = np.asarray(observation, dtype=np.float64)
    return slew_limited(corrected_command(lqr, correction, obs, scale), obs, lqr.max_step)


class ResidualLQR(VecEnvWrapper):
    """Actions of the wrapped AtmoTether-v0 ``VecEnv`` become corrections on the reference LQR's command.

    Place it below ``VecNormalize`` (the LQR reads raw observations), as the zoo's ``vec_env_wrapper`` does.

    Parameters
    ----------
    venv
        AtmoTether-v0 environments (the batched SB3 VecEnv or the zoo's DummyVecEnv of ``gym.make``).
    scale
        The correction's bound, units of lambda, in (0, 2].

    Raises
    ------
    ValueError
        If ``scale`` is outside (0, 2], or ``venv`` is not of AtmoTether-v0 (:class:`LQRAgent`).
    """

    def __init__(self, venv: VecEnv, scale: float = DEFAULT_SCALE) -> None:
        check_range("scale", scale, 0.0, 2.0, low_open=True)
        super().__init__(venv)
        self.scale = float(scale)
        self.lqr = LQRAgent(venv.get_attr("task", indices=[0])[0])
        self._obs: NDArray | None = None

    def reset(self) -> NDArray:
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions: NDArray) -> None:
        if self._obs is None:
            raise RuntimeError("ResidualLQR: call reset() before step()")
        self.venv.step_async(residual_command(self.lqr, actions, self._obs, self.scale))

    def step_wait(self) -> tuple[NDArray, NDArray, NDArray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        self._obs = obs
        return obs, rewards, dones, infos


def zero_initial_correction(model: Any) -> None:
    """Zero the last layer of ``model``'s action mean (PPO, RecurrentPPO: ``action_net``; SAC, TQC:
    ``actor.mu``), so that the untrained policy's deterministic correction is exactly 0."""
    import torch

    layer = getattr(model.policy, "action_net", None)
    if layer is None:
        layer = model.policy.actor.mu
    with torch.no_grad():
        layer.weight.zero_()
        layer.bias.zero_()


class ResidualAgent:
    """A trained residual policy on the LQR agent built from ``env``, with SB3's ``predict``.

    Parameters
    ----------
    policy
        The policy's agent (:class:`agents.controllers.sb3.SB3Agent`), whose actions are the corrections.
    env
        The AtmoTether-v0 environment it acts on (the LQR is designed from it).
    scale
        The correction's bound, as in training, units of lambda, in (0, 2].

    Raises
    ------
    ValueError
        If ``scale`` is outside (0, 2], or ``env`` is not an AtmoTether-v0 environment (:class:`LQRAgent`).
    """

    def __init__(self, policy: Any, env: Any, scale: float) -> None:
        check_range("scale", scale, 0.0, 2.0, low_open=True)
        self.policy = policy
        self.lqr = LQRAgent(env)
        self.scale = float(scale)
        self.observation_space = self.lqr.observation_space
        self.action_space = self.lqr.action_space

    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """The lambda for one observation (10,) or a batch (n, 10); ``state`` is the policy's (recurrent)."""
        correction, state = self.policy.predict_raw(observation, state, episode_start, deterministic)
        return residual_command(self.lqr, correction, observation, self.scale), state

    def command(self, observation: NDArray) -> NDArray[np.float32]:
        """The whole controller's deterministic lambda before the slew limit, (..., 1)
        (:func:`corrected_command`)."""
        correction, _ = self.policy.predict_raw(observation, deterministic=True)
        return corrected_command(self.lqr, correction, observation, self.scale).astype(np.float32)
