"""The constant-trim baseline: lambda held at the equilibrium's lambda_eq, whatever happens.

It is the score's zero: :func:`agents.workbench.evaluation.normalized_score` puts this policy at 0 and the
reference LQR at 100 on every suite, as offline-RL benchmarks normalise between a random and an expert policy.
Holding the trim is what the plant does with no controller at all, so a score says how much of what the LQR
adds a controller recovers.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from agents.controllers.base import task_of


class TrimAgent:
    """Commands lambda_eq on every step.

    Parameters
    ----------
    env
        An ``AtmoTether-v0`` environment (or its task): its equilibrium's lambda is the command.
    """

    def __init__(self, env: gym.Env) -> None:
        task = task_of(env, "TrimAgent")
        self.lam_eq = float(task.lam_eq)
        self.observation_space = task.observation_space
        self.action_space = task.action_space

    def command(self, observation: NDArray[Any]) -> NDArray[np.float32]:
        """lambda_eq for every observation, shape (..., 1)."""
        obs = np.asarray(observation)
        return np.full((*obs.shape[:-1], 1), self.lam_eq, dtype=np.float32)

    def predict(
        self,
        observation: NDArray[Any],
        state: Any = None,
        episode_start: NDArray[np.bool_] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """SB3's ``predict``: lambda_eq for one observation (10,) or a batch (n, 10)."""
        return self.command(observation), state
