"""A training curriculum: the start distribution widened in stages as the agent learns.

A config's top-level ``curriculum`` (:class:`agents.config.CurriculumConfig`) lists stages, each a few
``env_kwargs`` over the config's own (smaller offsets, shorter episodes, no held thrust). Training starts on
the first; when ``promote_at`` of the stage's last ``window`` training episodes reached the stage's time limit
(and, with ``settled_km``, ended that near the target altitude), the episodes that start from then on are the
next stage's, and after the last listed stage the config's own distribution, where training stays. The
evaluations always play the config's own distribution, so the learning curve measures the task and not the
stage.

Why: the task rewards being near the target altitude (``exp(-(dh / 1 km)^2 / 2)``), so from a start 10 km off
an untrained policy earns almost nothing before it loses the tether, and losing it costs nothing; from the
equilibrium every step it survives earns nearly 1, which is the signal that teaches it to hold the tether
first (the measurements: docs/training.md).

The promotions are recorded in the run folder (``curriculum.json``, :data:`agents.workbench.runs.CURRICULUM`)
as they happen; a resumed run returns to the stage it had reached at the checkpoint it resumes from.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv

from agents.config import CurriculumConfig, TrainConfig
from agents.workbench import runs
from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

log = logging.getLogger(__name__)

#: Steps between the log's lines on the current stage's progress.
REPORT_EVERY = 1_000_000


def tether_vec_env(venv: VecEnv) -> AtmoTetherSB3VecEnv:
    """The batched environments under ``venv``'s wrappers (``VecNormalize``, ``VecMonitor``, shaping)."""
    base = venv.unwrapped  # SB3's: the VecEnv under every VecEnvWrapper
    if not isinstance(base, AtmoTetherSB3VecEnv):
        raise TypeError(
            f"a curriculum needs the batched AtmoTetherSB3VecEnv under the wrappers, got {type(base).__name__}"
        )
    return base


class Curriculum(BaseCallback):
    """Moves the training environments through the stages of ``config`` (see the module's docstring).

    Parameters
    ----------
    config
        The curriculum.
    run
        The run folder, where the promotions are recorded.
    elapsed
        The run's training wall-clock so far, in seconds (recorded with each promotion).
    """

    def __init__(self, config: CurriculumConfig, run: Path, elapsed: Callable[[], float]) -> None:
        super().__init__()
        self.config, self.run, self.elapsed = config, run, elapsed
        self.outcomes: deque[bool] = deque(maxlen=config.window)
        self.stage = 0
        self._next_report = 0

    @property
    def final(self) -> int:
        """The index of the config's own distribution, the stage after the listed ones."""
        return len(self.config.stages)

    def _init_callback(self) -> None:
        # A resumed run goes back to the stage it had at its checkpoint; later promotions are forgotten.
        promotions = [p for p in runs.read_promotions(self.run) if p["timesteps"] <= self.model.num_timesteps]
        runs.write_promotions(self.run, promotions)
        self.promotions = promotions
        self.stage = len(promotions)
        self._apply()

    def _apply(self) -> None:
        kwargs = self.config.stages[self.stage] if self.stage < self.final else {}
        tether_vec_env(self.training_env).set_start_distribution(**kwargs)
        log.info(
            "curriculum stage %d of %d: %s",
            self.stage,
            self.final,
            kwargs or "the config's own distribution",
        )

    def held(self, info: dict) -> bool:
        """Whether the episode that ended with ``info`` held: reached its time limit, and with ``settled_km``
        ended that near the target altitude."""
        if not info.get("TimeLimit.truncated", False):
            return False
        settled = self.config.settled_km
        return settled is None or abs(float(info["altitude_error_km"])) <= settled

    def held_share(self) -> float:
        """The share of the stage's last episodes (up to ``window``) that held (:meth:`held`; NaN before one
        has ended)."""
        return float(np.mean(self.outcomes)) if self.outcomes else float("nan")

    def _on_rollout_end(self) -> None:
        # So that a person can follow a stage that takes millions of steps: TensorBoard every rollout, the log
        # every REPORT_EVERY steps.
        self.logger.record("curriculum/stage", self.stage)
        if self.outcomes:
            self.logger.record("curriculum/held_share", self.held_share())
        if self.stage < self.final and self.model.num_timesteps >= self._next_report:
            self._next_report = self.model.num_timesteps + REPORT_EVERY
            held = (
                f"{100 * self.held_share():.0f}% of the last {len(self.outcomes)} episodes held"
                if self.outcomes
                else "no episode of the stage has ended yet"
            )
            log.info(
                "curriculum stage %d of %d at %d steps: %s (promotion at %.0f%% of %d)",
                self.stage,
                self.final,
                self.model.num_timesteps,
                held,
                100 * self.config.promote_at,
                self.config.window,
            )

    def _on_step(self) -> bool:
        dones, infos = self.locals["dones"], self.locals["infos"]
        for i in np.flatnonzero(dones):
            self.outcomes.append(self.held(infos[i]))
        full = len(self.outcomes) == self.config.window
        if self.stage < self.final and full and self.held_share() >= self.config.promote_at:
            log.info(
                "curriculum: %.0f%% of the last %d episodes held at %d steps",
                100 * self.held_share(),
                self.config.window,
                self.model.num_timesteps,
            )
            self.stage += 1
            self.outcomes.clear()
            self.promotions.append(
                {"stage": self.stage, "timesteps": int(self.model.num_timesteps), "wall_s": float(self.elapsed())}
            )
            runs.write_promotions(self.run, self.promotions)
            self._apply()
        return True


def callbacks(cfg: TrainConfig, run: Path, elapsed: Callable[[], float]) -> list[BaseCallback]:
    """The curriculum's callback for ``cfg``, none if it has no curriculum."""
    return [] if cfg.curriculum is None else [Curriculum(cfg.curriculum, run, elapsed)]
