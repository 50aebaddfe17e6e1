"""A Stable-Baselines3 ``VecEnv`` over the batched AtmoTether-v0 kernel.

SB3 does not take Gymnasium vector environments, so this adapter speaks SB3's protocol over the same
:class:`~tether_env.envs.vector.TetherBatch`: an environment that ends is reset within the same step, its
last observation goes into ``infos[i]["terminal_observation"]``, and ``infos[i]["TimeLimit.truncated"]``
says whether the episode ended by the time limit, so that SB3 bootstraps its value there. Wrap it in
``VecMonitor`` for episode statistics and ``VecNormalize`` as usual.

``infos[i]`` carries ``altitude_error_km``, ``lambda_applied`` and ``termination`` (the reason an episode
terminated, "" on every other step) every step (more would cost a dict per environment per step);
``vec_env.batch`` exposes every array of the batch for diagnostics.

The environments share one task, so SB3's per-environment calls work on views of single rows
(:class:`SubEnvironment`): ``env_method("reset", indices=[0])`` resets environment 0 alone and returns its
``(observation, info)``; ``get_attr`` and ``set_attr`` read and set an attribute of the chosen environments
only (an attribute the whole batch shares, such as ``task``, can only be set for all of them at once).
``seed`` takes an integer >= 0 or None; anything else (a string, a bool, a float) is a ``ValueError``.
``step_async``/``step_wait`` before the first ``reset`` raise ``gymnasium.error.ResetNeeded``; actions and
options are checked as in the other environments (:mod:`tether_env.envs.validation`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.error import ResetNeeded
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv

from tether_env.envs import kernels
from tether_env.envs.atmotether import START_KEYWORDS, AtmoTetherConfig, AtmoTetherTask
from tether_env.envs.validation import check_seed
from tether_env.envs.vector import TetherBatch
from tether_env.physics.state import LAMBDA

__all__ = ["AtmoTetherSB3VecEnv", "SubEnvironment", "check_seed"]

#: Names of :class:`SubEnvironment` itself, which ``set_attr`` must not replace.
_VIEW_NAMES = ("vec_env", "index", "reset", "get_wrapper_attr")


class SubEnvironment:
    """Environment ``index`` of an :class:`AtmoTetherSB3VecEnv`, as SB3's ``env_method``, ``get_attr`` and
    ``set_attr`` see it: ``reset`` acts on that row alone, attributes set here belong to it alone, and the
    batch's shared attributes (``task``, ``render_mode``, the spaces, ...) read through.

    Parameters
    ----------
    vec_env
        The batch.
    index
        The environment's row in it.
    """

    def __init__(self, vec_env: AtmoTetherSB3VecEnv, index: int) -> None:
        self.vec_env = vec_env
        self.index = index

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        """Start a new episode in this environment only (Gymnasium's signature); the others keep running."""
        v, i = self.vec_env, self.index
        if seed is not None:
            seed = check_seed(seed)
            v.batch.seed([seed if j == i else None for j in range(v.num_envs)])
        v.batch.reset_one(i, options)
        return v.batch.obs[i].copy(), {}

    def get_wrapper_attr(self, name: str) -> Any:
        """The attribute ``name`` of this environment (Gymnasium's accessor)."""
        return getattr(self, name)

    def __getattr__(self, name: str) -> Any:
        # Called only for names not set on this view: the batch's shared, non-callable attributes.
        if name.startswith("__") or name in _VIEW_NAMES:
            raise AttributeError(name)
        value = getattr(self.vec_env, name)
        if callable(value):
            raise AttributeError(
                f"{name!r} is a method of the whole batch, not of environment {self.index}; per-environment "
                f"methods: ['reset', 'get_wrapper_attr']"
            )
        return value


class AtmoTetherSB3VecEnv(VecEnv):
    """``num_envs`` AtmoTether-v0 environments as one SB3 ``VecEnv``.

    Parameters
    ----------
    num_envs
        How many environments.
    **kwargs
        The keywords of ``gym.make("AtmoTether-v0", ...)``, validated the same way.
    """

    def __init__(self, num_envs: int, **kwargs: Any) -> None:
        self.task = AtmoTetherTask(
            AtmoTetherConfig.from_keywords(kwargs, "AtmoTetherSB3VecEnv.__init__", ("num_envs",))
        )
        self._keywords = dict(kwargs)
        self.batch = TetherBatch(num_envs, self.task)
        self.render_mode = None
        self.envs = [SubEnvironment(self, i) for i in range(self.batch.num_envs)]
        super().__init__(self.batch.num_envs, self.task.observation_space, self.task.action_space)
        self._actions: Any = None
        self._waiting = False  # step_async has given actions that step_wait has not used yet
        self._started = False

    def set_start_distribution(self, **kwargs: Any) -> None:
        """Start the episodes that begin from now on as ``kwargs`` say, over the keywords the batch was made
        with (no keywords: those alone again). Only :data:`~tether_env.envs.atmotether.START_KEYWORDS` may be
        given: the plant and its equilibrium stay, so the episodes running go on unchanged, and each is
        truncated at the new time limit (a training curriculum's stage, :mod:`agents.workbench.curriculum`).

        Raises
        ------
        ValueError
            For a keyword outside ``START_KEYWORDS`` or a value the environment refuses.
        """
        fixed = sorted(set(kwargs) - set(START_KEYWORDS))
        if fixed:
            raise ValueError(
                f"set_start_distribution: {fixed} change the plant or the step, not where episodes start; "
                f"allowed: {list(START_KEYWORDS)}"
            )
        config = AtmoTetherConfig.from_keywords({**self._keywords, **kwargs}, "set_start_distribution")
        self.task = self.batch.task = AtmoTetherTask(config)
        self.batch.max_steps = self.task.max_steps

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds for the next ``reset``: ``seed + i`` for environment ``i`` (a random one if None).

        Parameters
        ----------
        seed
            An integer >= 0, or None.

        Returns
        -------
        Sequence[int | None]
            The seed of each environment.

        Raises
        ------
        ValueError
            If ``seed`` is not None and not an integer >= 0.
        """
        if seed is not None:
            check_seed(seed)
        return super().seed(None if seed is None else int(seed))

    def reset(self) -> NDArray[np.float32]:
        self.batch.seed(self._seeds)
        self._started = False
        for i in range(self.num_envs):
            self.batch.reset_one(i, self._options[i])
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._reset_seeds()
        self._reset_options()
        self._started = True
        return self.batch.obs.copy()

    def step_async(self, actions: NDArray) -> None:
        self._require_reset()
        self._actions, self._waiting = actions, True

    def step_wait(self):
        self._require_reset()
        if not self._waiting:
            raise RuntimeError("AtmoTetherSB3VecEnv: step_wait() without step_async(actions) before it")
        b = self.batch
        actions, self._actions, self._waiting = self._actions, None, False
        b.step(b.validated_actions(actions), np.ones(self.num_envs, dtype=bool))
        terminated = b.terminated()
        truncated = b.truncated()
        dones = terminated | truncated
        rewards = b.rewards.astype(np.float32)
        errors = self.task.altitude_error_km(b.X)
        infos: list[dict[str, Any]] = [
            {
                "altitude_error_km": float(errors[i]),
                "lambda_applied": float(b.U[i, LAMBDA]),
                "termination": kernels.REASONS[b.codes[i]],
            }
            for i in range(self.num_envs)
        ]
        for i in np.flatnonzero(dones):
            info = infos[i]
            info["terminal_observation"] = b.obs[i].copy()
            info["TimeLimit.truncated"] = bool(truncated[i])
            b.reset_one(int(i))
        return b.obs.copy(), rewards, dones, infos

    def close(self) -> None:
        """Nothing to release: the batch lives in this process."""

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """The attribute of each chosen environment (its own if set there, else the batch's)."""
        return [getattr(self.envs[i], attr_name) for i in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set the attribute on the chosen environments only; a shared one of the batch only for all."""
        chosen = self._indices(indices)
        if attr_name in _VIEW_NAMES:
            raise ValueError(f"{attr_name!r} is a name of the per-environment view itself; choose another")
        if attr_name in vars(self) or hasattr(type(self), attr_name):
            if sorted(chosen) != list(range(self.num_envs)):
                raise ValueError(
                    f"{attr_name!r} is shared by all {self.num_envs} environments of the batch: set it with "
                    f"indices=None, not indices={indices!r}"
                )
            setattr(self, attr_name, value)
            return
        for i in chosen:
            setattr(self.envs[i], attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any) -> list:
        """Call the method on each chosen environment (see :class:`SubEnvironment`)."""
        return [getattr(self.envs[i], method_name)(*method_args, **method_kwargs) for i in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def _require_reset(self) -> None:
        if not self._started:
            raise ResetNeeded("AtmoTetherSB3VecEnv: call reset() before step() (step_async/step_wait)")

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        chosen = [indices] if isinstance(indices, (int, np.integer)) else list(indices)
        for i in chosen:
            if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < self.num_envs:
                raise ValueError(f"indices = {indices!r}: each must be an integer in [0, {self.num_envs - 1}]")
        return [int(i) for i in chosen]
