"""Trained Stable-Baselines3 policies behind the same ``predict`` as the LQR agent.

A model folder (:mod:`agents.workbench.runs`) holds ``model.zip`` (the SB3 policy), ``config.yaml`` (the config it was
trained with) and, if that config normalises, ``normalization.npz`` (the frozen observation statistics, plain
arrays); ``agents/models/ppo`` and ``agents/models/sac`` are the shipped ones, and every finished run folder
of ``scripts/train.py`` is one too. A folder that lacks one of them is refused with an error naming the file:
without them the policy would act as a different controller. The agent normalises observations with the
statistics, then asks the policy for its deterministic action.

If the policy was trained with a slew limit (``action_rate_limit_per_s`` in its config's ``env_kwargs``),
the agent applies the same limit to its own commands, against the previous lambda in the observation, as
the LQR agent does: the limit is part of the controller the policy learned to be, so it goes wherever the
policy goes, whatever environment evaluates it.

Loading runs no pickle of this project's (the statistics are an npz read with ``allow_pickle=False``), but
SB3's own ``load`` of ``model.zip`` unpickles part of the archive with ``cloudpickle`` (the policy class, the
spaces, the schedules): load only model folders you trust. See :mod:`agents.workbench.runs`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.config import algorithm_class
from agents.controllers.model_folder import read_model_folder
from agents.errors import RunFolderError
from tether_env.envs.atmotether import AtmoTetherConfig
from tether_env.envs.observation import slew_limited


class SB3Agent:
    """A trained policy and its observation normalisation.

    Parameters
    ----------
    model_dir: a model folder: ``model.zip``, ``config.yaml``, ``normalization.npz`` if the config
        normalises, and ``run.json`` unless ``algorithm`` is given.
    algorithm: one of :data:`agents.config.ALGORITHMS`; read from the folder's ``run.json`` when not given.
    """

    def __init__(self, model_dir: str | Path, algorithm: str | None = None) -> None:
        folder = read_model_folder(model_dir, algorithm)
        self.algorithm = folder.algorithm
        self.config = folder.config
        self.stats = folder.normalization
        try:
            self.model = algorithm_class(folder.algorithm).load(folder.model, device="cpu")
        except Exception as err:  # a truncated or foreign file: whatever SB3 raises, name the file
            reason = " ".join(f"{type(err).__name__}: {err}".split())
            raise RunFolderError(f"{folder.model} does not load as a {folder.algorithm} model ({reason})") from err
        self.observation_space = self.model.observation_space
        self.action_space = self.model.action_space
        if self.stats is not None and self.stats.obs_mean.shape != self.observation_space.shape:
            raise RunFolderError(
                f"{folder.path}: the statistics' shape {self.stats.obs_mean.shape} does not fit the policy's "
                f"observations {self.observation_space.shape}"
            )
        self.max_step: float | None = None
        env_kwargs = folder.config.env_kwargs
        rate = env_kwargs.get("action_rate_limit_per_s")
        if rate is not None:
            period = env_kwargs.get("control_period_s", AtmoTetherConfig.control_period_s)
            self.max_step = float(rate) * float(period)

    def normalize(self, observation: NDArray) -> NDArray[np.float32]:
        """The observation as the policy saw it in training."""
        if self.stats is None:
            return np.asarray(observation, dtype=np.float32)
        return self.stats.normalize_obs(observation)

    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """SB3's ``predict`` on raw AtmoTether-v0 observations (one (10,) or a batch (n, 10)); the actions
        are slew-limited if the policy was trained so."""
        action, state = self.predict_raw(observation, state, episode_start, deterministic)
        if self.max_step is not None:
            return slew_limited(action, observation, self.max_step), state
        return action, state

    def predict_raw(
        self, observation: NDArray, state: Any = None, episode_start: NDArray | None = None, deterministic: bool = True
    ) -> tuple[NDArray[np.float32], Any]:
        """The policy's own actions on raw observations, before any slew limit (a residual policy's
        corrections, :mod:`agents.controllers.residual`)."""
        action, state = self.model.predict(
            self.normalize(observation), state=state, episode_start=episode_start, deterministic=deterministic
        )
        return np.asarray(action, dtype=np.float32), state

    def command(self, observation: NDArray) -> NDArray[np.float32]:
        """The policy's deterministic lambda command before any slew limit, (..., 1)."""
        return self.predict_raw(observation, deterministic=True)[0]


def load_policy_agent(model_dir: str | Path, env: Any, algorithm: str | None = None) -> Any:
    """The agent of a model folder on ``env``: an :class:`SB3Agent`, or for a residual policy (its config
    wraps :class:`agents.controllers.residual.ResidualLQR`) a :class:`agents.controllers.residual.ResidualAgent` on
    the LQR agent
    designed from ``env``."""
    agent = SB3Agent(model_dir, algorithm)
    scale = agent.config.residual_scale
    if scale is None:
        return agent
    from agents.controllers.residual import ResidualAgent

    return ResidualAgent(agent, env, scale)
