"""How often a training run evaluates and checkpoints (:class:`TrainSettings`), apart from
:mod:`agents.workbench.training` so that reading it (for a command's ``--help``) imports neither torch nor SB3."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from agents.config import ConfigError


@dataclass(frozen=True)
class TrainSettings:
    """How often a run evaluates and checkpoints; saved in ``run.json`` and kept by every resume.

    :param eval_freq: environment steps between evaluations (>= 1).
    :param eval_episodes: episodes per evaluation (>= 1).
    :param checkpoint_freq: environment steps between checkpoints (>= 1).
    """

    eval_freq: int = 100_000
    eval_episodes: int = 32
    checkpoint_freq: int = 500_000

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} = {value!r} must be an integer >= 1")
