"""Trained Stable-Baselines3 policies behind the same ``predict`` as the LQR agent.

A model folder holds ``model.zip`` (the SB3 policy) and, if it was trained with normalised observations,
``vecnormalize.pkl`` (the running statistics); ``agents/models/ppo`` and ``agents/models/sac`` are the shipped
ones, and every run directory of ``scripts/train.py`` is one too. The agent normalises observations with
the frozen statistics, then asks the policy for its deterministic action.

If the policy was trained with a slew limit (``action_rate_limit_per_s`` in its config's ``env_kwargs``),
the agent applies the same limit to its own commands, against the previous lambda in the observation, as
the LQR agent does: the limit is part of the controller the policy learned to be, so it goes wherever the
policy goes, whatever environment evaluates it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from agents.config import algorithm_class, parse_config
from tether_env.envs.atmotether import AtmoTetherConfig, slew_limited


class SB3Agent:
    """A trained policy and its observation normalisation.

    Parameters
    ----------
    model_dir: folder with ``model.zip`` (and ``vecnormalize.pkl`` if the observations were normalised,
        ``config.yaml`` if it was trained with a slew limit).
    algorithm: "ppo" or "sac"; read from the folder's ``run.json`` when not given.
    """

    def __init__(self, model_dir: str | Path, algorithm: str | None = None) -> None:
        model_dir = Path(model_dir)
        if not (model_dir / "model.zip").exists():
            raise FileNotFoundError(f"no model.zip in {model_dir}")
        if algorithm is None:
            info = model_dir / "run.json"
            if not info.exists():
                raise ValueError(f"{model_dir}: no run.json to tell the algorithm; pass algorithm='ppo' or 'sac'")
            algorithm = json.loads(info.read_text())["algorithm"]
        self.algorithm = algorithm
        self.model = algorithm_class(algorithm).load(model_dir / "model.zip", device="cpu")
        self.obs_mean: NDArray[np.float64] | None = None
        stats = model_dir / "vecnormalize.pkl"
        if stats.exists():
            import pickle

            with stats.open("rb") as fh:
                vecnorm = pickle.load(fh)  # our own file, written by VecNormalize.save
            self.obs_mean = vecnorm.obs_rms.mean
            self.obs_std = np.sqrt(vecnorm.obs_rms.var + vecnorm.epsilon)
            self.clip_obs = vecnorm.clip_obs if vecnorm.norm_obs else None
        self.max_step: float | None = None
        config = model_dir / "config.yaml"
        if config.exists():
            env_kwargs = parse_config(yaml.safe_load(config.read_text()), algorithm).env_kwargs
            rate = env_kwargs.get("action_rate_limit_per_s")
            if rate is not None:
                period = env_kwargs.get("control_period_s", AtmoTetherConfig.control_period_s)
                self.max_step = float(rate) * float(period)
        self.observation_space = self.model.observation_space
        self.action_space = self.model.action_space

    def normalize(self, observation: NDArray) -> NDArray[np.float32]:
        """The observation as the policy saw it in training."""
        obs = np.asarray(observation, dtype=np.float64)
        if self.obs_mean is None or self.clip_obs is None:
            return obs.astype(np.float32)
        return np.clip((obs - self.obs_mean) / self.obs_std, -self.clip_obs, self.clip_obs).astype(np.float32)

    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """SB3's ``predict`` on raw AtmoTether-v0 observations (one (10,) or a batch (n, 10)); the actions
        are slew-limited if the policy was trained so."""
        action, state = self.model.predict(
            self.normalize(observation), state=state, episode_start=episode_start, deterministic=deterministic
        )
        if self.max_step is not None:
            return slew_limited(action, observation, self.max_step), state
        return np.asarray(action, dtype=np.float32), state

    def command(self, observation: NDArray) -> NDArray[np.float32]:
        """The policy's deterministic lambda command before any slew limit, (..., 1)."""
        action, _ = self.model.predict(self.normalize(observation), deterministic=True)
        return np.asarray(action, dtype=np.float32)
