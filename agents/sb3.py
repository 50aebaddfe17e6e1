"""Trained Stable-Baselines3 policies behind the same ``predict`` as the LQR agent.

A model folder holds ``model.zip`` (the SB3 policy) and, if it was trained with normalised observations,
``vecnormalize.pkl`` (the running statistics); ``agents/models/ppo`` and ``agents/models/sac`` are the shipped
ones, and every run directory of ``scripts/train.py`` is one too. The agent normalises observations with
the frozen statistics, then asks the policy for its deterministic action.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.config import algorithm_class


class SB3Agent:
    """A trained policy and its observation normalisation.

    Parameters
    ----------
    model_dir: folder with ``model.zip`` (and ``vecnormalize.pkl`` if the observations were normalised).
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
        """SB3's ``predict`` on raw AtmoTether-v0 observations (one (10,) or a batch (n, 10))."""
        action, state = self.model.predict(
            self.normalize(observation), state=state, episode_start=episode_start, deterministic=deterministic
        )
        return np.asarray(action, dtype=np.float32), state
