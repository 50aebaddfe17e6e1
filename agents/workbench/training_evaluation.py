"""Training-time evaluation that ranks models correctly: the same episodes every time, paired with the LQR.

A run's evaluations (:mod:`agents.workbench.training`) play the current policy on a fixed set of episodes of
the training distribution (the config's ``env_kwargs``), drawn once from the run's seed, on the batched
harness (:func:`agents.workbench.evaluation.run_episodes`), the task's own reward (no shaping). The reference
LQR plays the same episodes once, when the run starts. Because every evaluation sees the same episodes, the
model kept as best (the highest mean return) is also the one with the highest paired difference to the LQR;
the LQR's mean and success on those episodes are the level that the run's learning curve is drawn against.
Evaluations of 8 episodes drawn afresh each time, as before, read the episodes' spread as progress.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.config import TrainConfig
from agents.controllers.base import Agent
from agents.controllers.lqr import LQRAgent
from agents.controllers.residual import ResidualAgent
from agents.controllers.sb3 import LivePolicyAgent
from agents.workbench.evaluation import EpisodeResult, mean_ci95, run_episodes
from agents.workbench.suites import EpisodeSpec
from tether_env.envs.atmotether import AtmoTetherConfig, AtmoTetherTask

#: Evaluation episodes never share seeds with training ones.
EVAL_SEED_OFFSET = 1_000_003
#: The name the episodes go by in results (they belong to no suite).
TRAINING_SUITE = "training"


def training_episodes(cfg: TrainConfig, seed: int, n_episodes: int) -> list[EpisodeSpec]:
    """``n_episodes`` episodes of ``cfg``'s training distribution, their seeds drawn from the run's ``seed``."""
    seeds = np.random.SeedSequence([seed, EVAL_SEED_OFFSET]).generate_state(n_episodes, dtype=np.uint32)
    return [EpisodeSpec(TRAINING_SUITE, i, dict(cfg.env_kwargs), int(s)) for i, s in enumerate(seeds)]


def live_agent(model: Any, cfg: TrainConfig, task: AtmoTetherTask) -> Agent:
    """The controller that ``model`` (being trained with ``cfg``) is on ``task``: the policy alone, or for a
    residual config the policy's correction on the LQR designed from ``task``."""
    policy = LivePolicyAgent(model, cfg)
    scale = cfg.residual_scale
    return policy if scale is None else ResidualAgent(policy, task, scale)


@dataclass(frozen=True)
class PairedSummary:
    """One evaluation against the LQR on the same episodes.

    Attributes
    ----------
    mean_return, success_rate
        The policy's.
    lqr_mean_return, lqr_success_rate
        The LQR's on the same episodes.
    paired_difference, paired_ci95
        Mean of the per-episode return differences (policy - LQR) and its 95% t-interval.
    """

    mean_return: float
    success_rate: float
    lqr_mean_return: float
    lqr_success_rate: float
    paired_difference: float
    paired_ci95: tuple[float, float]


def paired_summary(results: Sequence[EpisodeResult], reference: Sequence[EpisodeResult]) -> PairedSummary:
    """``results`` against the LQR's ``reference`` results on the same episodes, in the same order."""
    mine = np.array([r.episode_return for r in results])
    lqr = np.array([r.episode_return for r in reference])
    mean, lo, hi = mean_ci95((mine - lqr).tolist())
    return PairedSummary(
        mean_return=float(mine.mean()),
        success_rate=float(np.mean([r.success for r in results])),
        lqr_mean_return=float(lqr.mean()),
        lqr_success_rate=float(np.mean([r.success for r in reference])),
        paired_difference=mean,
        paired_ci95=(lo, hi),
    )


class PairedEvaluator:
    """Evaluates models of a run on its fixed evaluation episodes, paired with the LQR.

    Parameters
    ----------
    cfg
        The run's config.
    seed
        The run's seed (draws the episodes).
    n_episodes
        Episodes per evaluation, >= 1.
    """

    def __init__(self, cfg: TrainConfig, seed: int, n_episodes: int) -> None:
        self.cfg = cfg
        self.specs = training_episodes(cfg, seed, n_episodes)
        self.task = AtmoTetherTask(AtmoTetherConfig.from_kwargs(**cfg.env_kwargs))
        self.reference = run_episodes(dict(cfg.env_kwargs), LQRAgent(self.task), self.specs)

    def evaluate(self, model: Any) -> list[EpisodeResult]:
        """The deterministic policy of ``model`` on every evaluation episode."""
        return run_episodes(dict(self.cfg.env_kwargs), live_agent(model, self.cfg, self.task), self.specs)

    def summary(self, results: Sequence[EpisodeResult]) -> PairedSummary:
        """``results`` (of :meth:`evaluate`) against the LQR's on the same episodes."""
        return paired_summary(results, self.reference)

    def reference_record(self) -> dict[str, Any]:
        """The episodes and the LQR's results on them, for ``run.json``."""
        return {
            "episodes": len(self.specs),
            "seeds": [s.seed for s in self.specs],
            "lqr_mean_return": float(np.mean([r.episode_return for r in self.reference])),
            "lqr_success_rate": float(np.mean([r.success for r in self.reference])),
            "lqr_returns": [r.episode_return for r in self.reference],
        }
