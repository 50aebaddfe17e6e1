"""What a controller is to the rest of the project: the :class:`Agent` protocol (Stable-Baselines3's
``predict``), the :class:`Commander` protocol of controllers whose command can be analysed, the
:class:`PlannerStatistics` protocol of controllers that solve an optimisation each step, and :func:`task_of`,
the one way a controller reads the task it is built for."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from tether_env.envs.atmotether import AtmoTetherTask


@runtime_checkable
class Agent(Protocol):
    """A controller for ``AtmoTether-v0``: Stable-Baselines3's predictor interface.

    ``predict`` takes one observation, shape (10,), or a batch, shape (n, 10), and returns the commanded
    lambda, shape (1,) or (n, 1), with the recurrent state (``None`` for a stateless controller). The
    evaluation harness always calls it on a batch and with ``deterministic=True``.
    """

    def predict(
        self,
        observation: NDArray[Any],
        state: Any = None,
        episode_start: NDArray[np.bool_] | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """The actions for ``observation`` and the next recurrent state."""
        ...


@runtime_checkable
class Commander(Protocol):
    """A controller whose deterministic command before its slew limit can be read on any observation (the
    policy analysis linearises it about the equilibrium)."""

    def command(self, observation: NDArray[Any]) -> NDArray[np.float32]:
        """The lambda command, shape (..., 1), for observations of shape (..., 10)."""
        ...


#: The keys of :meth:`PlannerStatistics.episode_statistics`, in the order the files list them.
PLANNER_STATISTICS = ("solve_time_median_ms", "solve_time_p99_ms", "solve_time_max_ms", "planner_failures")


@runtime_checkable
class PlannerStatistics(Protocol):
    """A controller that solves an optimisation every step (the NMPC) and keeps, per batch row, the solve times
    and failed solves since that row's last ``episode_start``: the evaluation reports them per episode."""

    def episode_statistics(self, row: int) -> dict[str, float]:
        """:data:`PLANNER_STATISTICS` of batch row ``row``'s current episode: the median, 99th percentile and
        largest solve time per control step, ms, and the failed solves (NaN and 0 if it has not solved)."""
        ...


def task_of(env: gym.Env | AtmoTetherTask | Any, who: str) -> AtmoTetherTask:
    """The :class:`~tether_env.envs.atmotether.AtmoTetherTask` behind ``env``.

    Parameters
    ----------
    env
        An ``AtmoTether-v0`` environment, wrapped or not: single, Gymnasium vector or SB3 VecEnv, or the task.
    who
        The controller asking, for the error message.

    Raises
    ------
    ValueError
        If ``env`` is not an AtmoTether-v0 environment.
    """
    from tether_env.envs.atmotether import AtmoTetherTask  # here: reading --help imports no physics

    task = env if isinstance(env, AtmoTetherTask) else getattr(getattr(env, "unwrapped", env), "task", None)
    if not isinstance(task, AtmoTetherTask):
        raise ValueError(
            f"{who} needs an AtmoTether-v0 environment (single, vector or SB3 VecEnv), got {type(env).__name__}"
        )
    return task
