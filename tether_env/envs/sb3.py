"""A Stable-Baselines3 ``VecEnv`` over the batched AtmoTether-v0 kernel.

SB3 does not take Gymnasium vector environments, so this adapter speaks SB3's protocol over the same
:class:`~tether_env.envs.vector.TetherBatch`: an environment that ends is reset within the same step, its
last observation goes into ``infos[i]["terminal_observation"]``, and ``infos[i]["TimeLimit.truncated"]``
says whether the episode ended by the time limit, so that SB3 bootstraps its value there. Wrap it in
``VecMonitor`` for episode statistics and ``VecNormalize`` as usual.

``infos[i]`` carries ``altitude_error_km`` and ``lambda_applied`` every step (more would cost a dict per
environment per step); ``vec_env.batch`` exposes every array of the batch for diagnostics.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv

from tether_env.envs import kernels
from tether_env.envs.atmotether import AtmoTetherConfig, AtmoTetherTask
from tether_env.envs.vector import TetherBatch
from tether_env.physics.state import LAMBDA, R


class AtmoTetherSB3VecEnv(VecEnv):
    """``num_envs`` AtmoTether-v0 environments as one SB3 ``VecEnv``.

    Parameters
    ----------
    num_envs: how many environments.
    **kwargs: the keywords of ``gym.make("AtmoTether-v0", ...)``, validated the same way.
    """

    def __init__(self, num_envs: int, **kwargs: Any) -> None:
        self.task = AtmoTetherTask(AtmoTetherConfig.from_kwargs(**kwargs))
        self.batch = TetherBatch(num_envs, self.task)
        self.render_mode = None
        super().__init__(self.batch.num_envs, self.task.observation_space, self.task.action_space)
        self._actions: NDArray | None = None
        self._started = False

    def reset(self) -> NDArray[np.float32]:
        self.batch.seed(self._seeds)
        for i in range(self.num_envs):
            self.batch.reset_one(i, self._options[i] or None)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        self._started = True
        return self.batch.obs.copy()

    def step_async(self, actions: NDArray) -> None:
        self._actions = actions

    def step_wait(self):
        if not self._started:
            raise RuntimeError("reset() must be called before step()")
        b = self.batch
        b.step(b.validated_actions(self._actions), np.ones(self.num_envs, dtype=bool))
        terminated = b.terminated()
        truncated = b.truncated()
        dones = terminated | truncated
        rewards = b.rewards.astype(np.float32)
        errors = (b.X[:, R] - self.task.x_eq[R]) / 1e3
        infos: list[dict[str, Any]] = [
            {"altitude_error_km": float(errors[i]), "lambda_applied": float(b.U[i, LAMBDA])}
            for i in range(self.num_envs)
        ]
        for i in np.flatnonzero(dones):
            info = infos[i]
            info["terminal_observation"] = b.obs[i].copy()
            info["TimeLimit.truncated"] = bool(truncated[i])
            if terminated[i]:
                info["termination"] = kernels.REASONS[b.codes[i]]
            b.reset_one(int(i))
        return b.obs.copy(), rewards, dones, infos

    def close(self) -> None:
        """Nothing to release: the batch lives in this process."""

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list:
        method = getattr(self, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _indices(self, indices: Any) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)
