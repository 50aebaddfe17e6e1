"""Native batched AtmoTether-v0: a batch engine, and a Gymnasium vector environment over it.

``gym.make_vec("AtmoTether-v0", num_envs=N)`` (``vectorization_mode="vector_entry_point"``, the default for
this id) returns :class:`AtmoTetherVectorEnv`. All N environments advance in one call of the compiled
:func:`tether_env.envs.kernels.step_batch` (rows in parallel over the cores), with the same task
(:class:`~tether_env.envs.atmotether.AtmoTetherTask`) and the same step kernel as the single environment:
sub-environment ``i`` reset with seed ``s + i`` follows exactly the trajectory of ``gym.make("AtmoTether-v0")``
reset with seed ``s + i`` under the same actions.

Autoreset is ``NEXT_STEP`` (Gymnasium's default): the step after a sub-environment ends resets it, returning
its first observation with reward 0 and both flags false. Truncation at the time limit is counted inside.
``infos`` holds each quantity of the single environment's ``info`` as an array of N, with Gymnasium's
``_key`` masks (the same builder, :meth:`~tether_env.envs.atmotether.AtmoTetherTask.info`): the same keys on
every step, every mask all true; ``termination`` is the reason where an episode terminated and "" elsewhere
(also on the step that autoresets a sub-environment). ``step`` before the first ``reset`` raises
``gymnasium.error.ResetNeeded``. ``reset(seed=...)`` takes an integer >= 0 (environment ``i`` gets
``seed + i``), a list of ``num_envs`` such integers or None entries, or None; anything else (a string, a
bool, a float, a negative number) raises ``ValueError``, as do bad actions and options (see
:mod:`tether_env.envs.validation`).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from tether_env.envs import kernels
from tether_env.envs.atmotether import AtmoTetherConfig, AtmoTetherTask
from tether_env.envs.observation import N_OBS, OBSERVATION_SCALE, STATE_BOUND
from tether_env.envs.validation import batch_seeds, validated_actions
from tether_env.physics.model import pack_params
from tether_env.physics.params import check_range
from tether_env.physics.state import LAMBDA, N_STATE

#: Below this many environments one thread steps them all: starting the parallel loop costs more.
_PARALLEL_FROM = 32


class TetherBatch:
    """``num_envs`` AtmoTether-v0 environments as arrays, stepped together.

    Parameters
    ----------
    num_envs
        How many environments, an integer in [1, 1e6].
    task
        The task they share (configuration, equilibrium, spaces).

    Raises
    ------
    ValueError
        If ``num_envs`` is not an integer in [1, 1e6].
    """

    def __init__(self, num_envs: int, task: AtmoTetherTask) -> None:
        if not isinstance(num_envs, (int, np.integer)) or isinstance(num_envs, bool):
            raise ValueError(f"num_envs = {num_envs!r} must be an integer >= 1")
        check_range("num_envs", num_envs, 1, 1e6)
        n = int(num_envs)
        self.num_envs = n
        self.task = task
        p0 = pack_params(task.model)
        self.X = np.tile(task.x_eq, (n, 1))
        self.U = np.tile(task.inputs(task.lam_eq), (n, 1))
        self.P = np.tile(p0, (n, 1))
        self.work = np.empty((n, 5, N_STATE))
        self.obs = np.zeros((n, N_OBS), dtype=np.float32)
        self.tension = np.zeros(n)
        self.rewards = np.zeros(n)
        self.codes = np.zeros(n, dtype=np.int64)
        self.q = np.zeros(n)
        self.steps = np.zeros(n, dtype=np.int64)
        self.bulge_amplitude = np.zeros(n)
        self.rngs: list[np.random.Generator] = [seeding.np_random(None)[0] for _ in range(n)]
        self._step = kernels.step_batch if n >= _PARALLEL_FROM else kernels.step_batch_serial
        if task.flexible:  # the bead states, and the rigid states X they show
            y0 = task.flexible_equilibrium.y
            self.Y = np.tile(y0, (n, 1))
            self.segments = np.tile(task.flexible_equilibrium.tensions, (n, 1))
            self.work = np.empty((n, 5, y0.size))
            parallel = n >= _PARALLEL_FROM
            self._step_flexible = kernels.step_flexible_batch if parallel else kernels.step_flexible_batch_serial
        #: Steps after which an episode is truncated (the task's time limit unless a caller shortens it).
        self.max_steps = task.max_steps

    def seed(self, seed: Any) -> None:
        """Reseed the per-environment generators (:func:`~tether_env.envs.validation.batch_seeds`): an int
        ``s`` gives environment ``i`` the seed ``s + i``; a list gives each its own, and a None entry (or
        ``seed=None``) keeps that generator as it is."""
        for i, s in enumerate(batch_seeds(seed, self.num_envs)):
            if s is not None:
                self.rngs[i] = seeding.np_random(s)[0]

    def reset_one(self, i: int, options: Any = None) -> None:
        """Start a new episode in environment ``i`` from its own generator (the task's one reset)."""
        start = self.task.start(self.rngs[i], options)
        self.X[i] = start.x
        self.U[i] = start.u
        if self.task.flexible:
            self.Y[i] = start.y
            self.segments[i] = start.segment_tension_N
        self._set_params(i, start.p)
        self.obs[i] = start.observation
        self.tension[i] = start.tension_N
        self.q[i] = start.dynamic_pressure_Pa
        self.bulge_amplitude[i] = start.bulge_amplitude
        self.steps[i] = 0
        self.codes[i] = kernels.RUNNING
        self.rewards[i] = 0.0

    def _set_params(self, i: int, p: NDArray[np.float64]) -> None:
        # Plant overrides of the tether length or the scale height change the number of quadrature nodes at
        # the end of the packed vector: rows are padded with zeros (the core reads only its N_QUAD nodes).
        if p.size > self.P.shape[1]:
            self.P = np.pad(self.P, ((0, 0), (0, p.size - self.P.shape[1])))
        self.P[i, : p.size] = p
        self.P[i, p.size :] = 0.0

    def step(self, lam: NDArray[np.float64], active: NDArray[np.bool_]) -> None:
        """Advance the ``active`` environments one period with attachment points ``lam`` (already valid)."""
        t = self.task
        self.U[active, LAMBDA] = lam[active]
        results = (self.tension, self.rewards, self.codes, self.q)
        if t.flexible:
            shared = (
                t.tether_substep_s,
                t.tether_substeps,
                t.x_eq,
                OBSERVATION_SCALE,
                STATE_BOUND,
                t.lam_eq,
                t.max_error_m,
            )
            self._step_flexible(
                active, self.Y, self.X, self.U, self.P, self.work, self.segments, self.obs, shared, t.mesh, results
            )
        else:
            shared = (t.substep_s, t.substeps, t.x_eq, OBSERVATION_SCALE, STATE_BOUND, t.lam_eq, t.max_error_m)
            self._step(active, self.X, self.U, self.P, self.work, self.obs, shared, results)
        self.steps[active] += 1

    def terminated(self) -> NDArray[np.bool_]:
        return self.codes != kernels.RUNNING

    def truncated(self) -> NDArray[np.bool_]:
        return ~self.terminated() & (self.steps >= self.max_steps)

    def info_arrays(self) -> dict[str, NDArray]:
        """The single environment's ``info`` quantities, one array of N each (the task's one builder)."""
        flexible = (self.segments, self.Y, self.P) if self.task.flexible else (None, None, None)
        return self.task.info(
            self.X, self.U[:, LAMBDA], self.tension, self.steps, self.q, self.bulge_amplitude, self.codes, *flexible
        )

    def validated_actions(self, actions: Any) -> NDArray[np.float64]:
        """The lambdas (N,) to apply for ``actions`` (N,) or (N, 1): saturated, slew-limited if the task is
        (:meth:`~tether_env.envs.atmotether.AtmoTetherTask.applied_lambda`); ``ValueError`` if not valid."""
        return self.task.applied_lambda(validated_actions(actions, self.num_envs), self.U[:, LAMBDA])


def _with_masks(values: dict[str, NDArray], mask: NDArray[np.bool_]) -> dict[str, Any]:
    infos: dict[str, Any] = {}
    for key, value in values.items():
        infos[key] = value
        infos["_" + key] = mask.copy()
    return infos


class AtmoTetherVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` AtmoTether-v0 environments in one process, stepped by one compiled call.

    Keywords are those of :class:`~tether_env.envs.atmotether.AtmoTetherEnv` (validated the same way), plus
    ``num_envs`` and ``max_episode_steps``: an episode is truncated after at most that many steps, or at its
    own time limit if that comes first, as ``gym.make``'s ``TimeLimit`` does for the single environment
    (``gym.make_vec`` passes the registered one, :data:`tether_env.DEFAULT_EPISODE_STEPS`, unless given
    another; None: the episode's own time limit alone). Rendering is not offered by the batch; render a single
    environment instead.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self, num_envs: int = 1, render_mode: str | None = None, max_episode_steps: int | None = None, **kwargs: Any
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode = {render_mode!r}: the vector environment does not render")
        self.render_mode = None
        extra = ("max_episode_steps", "num_envs", "render_mode")
        self.task = AtmoTetherTask(AtmoTetherConfig.from_keywords(kwargs, "AtmoTetherVectorEnv.__init__", extra))
        self.batch = TetherBatch(num_envs, self.task)
        if max_episode_steps is not None:
            if isinstance(max_episode_steps, bool) or not isinstance(max_episode_steps, (int, np.integer)):
                raise ValueError(f"max_episode_steps = {max_episode_steps!r} must be an integer in [1, inf) or None")
            check_range("max_episode_steps", max_episode_steps, 1)
            self.batch.max_steps = min(self.batch.max_steps, int(max_episode_steps))
        #: The most steps an episode runs (its own time limit, or max_episode_steps if that comes first).
        self.max_episode_steps = self.batch.max_steps
        self.num_envs = self.batch.num_envs
        self.single_action_space = self.task.action_space
        self.single_observation_space = self.task.observation_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.equilibrium = self.task.equilibrium
        self.reward_range = self.task.reward_range
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._started = False

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        seeds = batch_seeds(seed, self.num_envs)
        super().reset(seed=seeds[0] if isinstance(seed, (int, np.integer)) else None)
        self.batch.seed(seeds)
        self._started = False
        for i in range(self.num_envs):
            self.batch.reset_one(i, options)
        self._autoreset[:] = False
        self._started = True
        return self.batch.obs.copy(), _with_masks(self.batch.info_arrays(), np.ones(self.num_envs, dtype=bool))

    def step(self, actions: Any):
        if not self._started:
            raise ResetNeeded("AtmoTetherVectorEnv: call reset() before step()")
        b = self.batch
        lam = b.validated_actions(actions)
        restart = self._autoreset.copy()
        b.step(lam, ~restart)
        for i in np.flatnonzero(restart):
            b.reset_one(int(i))
        terminated = b.terminated()
        truncated = b.truncated()
        rewards = b.rewards.copy()
        rewards[restart] = 0.0
        terminated[restart] = False
        truncated[restart] = False
        self._autoreset = terminated | truncated
        infos = _with_masks(b.info_arrays(), np.ones(self.num_envs, dtype=bool))
        return b.obs.copy(), rewards, terminated, truncated, infos
