"""Held-out validation: choosing the model to ship on episodes that nothing else has seen.

A run keeps two models: its final one and ``best/``, the one whose training-time evaluation scored highest
(:mod:`agents.workbench.training_evaluation`). That evaluation replays the same 32 episodes every 500,000
steps, so the best checkpoint's score is the largest of some sixty noisy readings and sits above what the model
would score on other episodes; choosing between a run's final and best models, or among seeds, by those same
readings would reward that luck. :func:`validate` plays every candidate model and the LQR on the same fresh
episodes of the runs' training distribution, drawn from seeds of their own (:func:`validation_episodes`:
neither a run's evaluation episodes nor a suite's), and :func:`agents.workbench.shipping.choose_model` ships
the candidate furthest above the LQR on them. So three disjoint sets of episodes do three jobs: the
training-time evaluations pick each run's best checkpoint, validation picks the model, and the evaluation
suites (:mod:`agents.workbench.suites`) measure it.

::

    cands = candidates([Path("runs/ppo_scratch_s0"), Path("runs/ppo_scratch_s1")], "both")
    result = validate(cands, n_episodes=64, workers=2)
    print("\\n".join(result.lines())); result.chosen
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import TrainConfig
from agents.controllers.model_folder import read_model_folder
from agents.errors import UserError
from agents.workbench.runner import run_specs
from agents.workbench.runs import BEST
from agents.workbench.suites import EpisodeSpec
from agents.workbench.training_evaluation import PairedSummary, paired_summary

#: The models of a run: the final one, and ``best/`` (the best training-time evaluation's).
CHECKPOINTS = ("final", "best")
#: What ``atmotether ship --checkpoint`` chooses among: one of :data:`CHECKPOINTS` or ``both``.
CHOICES = (*CHECKPOINTS, "both")
#: The validation episodes' master seed, and the offset that keeps their seeds apart from a run's evaluation
#: episodes (``[seed, EVAL_SEED_OFFSET]``) and from the suites' (``[seed, suite_seed(name)]``).
VALIDATION_SEED = 0
VALIDATION_SEED_OFFSET = 2_000_003
#: The name the episodes go by in results (they belong to no suite).
VALIDATION_SUITE = "validation"


@dataclass(frozen=True)
class Candidate:
    """One model of one run: ``checkpoint`` is ``"final"`` (the run folder itself) or ``"best"`` (its ``best/``)."""

    run: Path
    checkpoint: str

    def __post_init__(self) -> None:
        if self.checkpoint not in CHECKPOINTS:
            raise UserError(f"checkpoint = {self.checkpoint!r} must be one of {', '.join(CHECKPOINTS)}")

    @property
    def folder(self) -> Path:
        """The candidate's model folder."""
        return self.run if self.checkpoint == "final" else self.run / BEST

    @property
    def label(self) -> str:
        """How the candidate is shown: ``RUN_NAME/final`` or ``RUN_NAME/best``."""
        return f"{self.run.name}/{self.checkpoint}"


def candidates(runs: Sequence[Path], which: str) -> list[Candidate]:
    """The candidates among ``runs``: each run's final model, its best checkpoint, or both (``which``, one of
    :data:`CHOICES`), every one checked to be a complete model folder (an error names the file)."""
    if which not in CHOICES:
        raise UserError(f"checkpoint = {which!r} must be one of {', '.join(CHOICES)}")
    kinds = CHECKPOINTS if which == "both" else (which,)
    out = [Candidate(Path(run), kind) for run in runs for kind in kinds]
    for candidate in out:
        if candidate.checkpoint == "best" and not candidate.folder.is_dir():
            raise UserError(f"{candidate.run} has no best checkpoint ({candidate.folder} does not exist)")
        read_model_folder(candidate.folder)
    return out


def validation_episodes(cfg: TrainConfig, n_episodes: int, seed: int = VALIDATION_SEED) -> list[EpisodeSpec]:
    """``n_episodes`` episodes of ``cfg``'s training distribution (its ``env_kwargs``), from master ``seed``."""
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int) or n_episodes < 2:
        raise UserError(f"validation episodes = {n_episodes!r} must be an integer >= 2 (a paired interval needs two)")
    seeds = np.random.SeedSequence([seed, VALIDATION_SEED_OFFSET]).generate_state(n_episodes, dtype=np.uint32)
    return [EpisodeSpec(VALIDATION_SUITE, i, dict(cfg.env_kwargs), int(s)) for i, s in enumerate(seeds)]


@dataclass(frozen=True)
class Validation:
    """Every candidate against the LQR on the same validation episodes.

    Attributes
    ----------
    n_episodes, seed
        The episodes (:func:`validation_episodes`).
    scores
        Per candidate, its results paired with the LQR's (:class:`PairedSummary`), in the candidates' order.
    """

    n_episodes: int
    seed: int
    scores: Mapping[Candidate, PairedSummary]

    @property
    def chosen(self) -> Candidate:
        """The candidate with the largest mean paired difference with the LQR (the first of equals)."""
        return max(self.scores, key=lambda c: self.scores[c].paired_difference)

    def lines(self) -> list[str]:
        """The table the command line prints: one line per candidate, the chosen one marked."""
        first, chosen = next(iter(self.scores.values())), self.chosen
        out = [
            f"held-out validation: {self.n_episodes} episodes of the training distribution (seed {self.seed}); "
            f"the LQR {first.lqr_mean_return:.1f}, success {first.lqr_success_rate:.0%}"
        ]
        for candidate, s in self.scores.items():
            lo, hi = s.paired_ci95
            mark = "  <- chosen" if candidate == chosen else ""
            out.append(
                f"  {candidate.label}: return {s.mean_return:.1f}, success {s.success_rate:.0%}, paired vs the LQR "
                f"{s.paired_difference:+.1f} [{lo:+.1f}, {hi:+.1f}]{mark}"
            )
        return out

    def record(self) -> dict[str, Any]:
        """The choice as the shipped folder's ``shipping.json`` keeps it."""
        chosen = self.chosen
        return {
            "run": str(chosen.run),
            "checkpoint": chosen.checkpoint,
            "chosen_by": "held-out validation (agents/workbench/validation.py)",
            "validation": {"episodes": self.n_episodes, "seed": self.seed, "offset": VALIDATION_SEED_OFFSET},
            "candidates": [
                {
                    "run": str(c.run),
                    "checkpoint": c.checkpoint,
                    "mean_return": s.mean_return,
                    "success_rate": s.success_rate,
                    "paired_difference_vs_lqr": s.paired_difference,
                    "paired_ci95": list(s.paired_ci95),
                }
                for c, s in self.scores.items()
            ],
            "lqr_mean_return": next(iter(self.scores.values())).lqr_mean_return,
        }


def validate(
    cands: Sequence[Candidate],
    n_episodes: int,
    workers: int = 1,
    seed: int = VALIDATION_SEED,
    progress: bool = True,
) -> Validation:
    """Play the LQR and every candidate on the same ``n_episodes`` validation episodes of their runs' training
    distribution, on ``workers`` processes (:func:`agents.workbench.runner.run_specs`).

    Parameters
    ----------
    cands
        The candidates (:func:`candidates`), of runs trained on one distribution (their configs' ``env_kwargs``
        equal; otherwise a :class:`UserError` naming them).
    n_episodes
        Validation episodes (>= 2).
    workers
        Processes (>= 1).
    seed
        The episodes' master seed.
    progress
        Show a progress bar of the episodes.
    """
    if not cands:
        raise UserError("no candidates to validate")
    configs = {c: read_model_folder(c.folder).config for c in cands}
    distributions = {c.label: dict(cfg.env_kwargs) for c, cfg in configs.items()}
    first = next(iter(distributions.values()))
    if any(kwargs != first for kwargs in distributions.values()):
        named = "; ".join(f"{label}: {kwargs}" for label, kwargs in distributions.items())
        raise UserError(f"the candidates were trained on different distributions (env_kwargs): {named}")
    specs = validation_episodes(configs[cands[0]], n_episodes, seed)
    labels = {f"candidate{i}": c for i, c in enumerate(cands)}
    names = ["lqr", *(f"{label}={c.folder}" for label, c in labels.items())]
    episodes = run_specs(names, specs, workers, progress, "validation")
    lqr = [e for e in episodes if e.agent == "lqr"]
    scores = {c: paired_summary([e for e in episodes if e.agent == label], lqr) for label, c in labels.items()}
    return Validation(n_episodes, seed, scores)
