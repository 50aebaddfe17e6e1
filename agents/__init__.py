"""Control agents for AtmoTether-v0, all behind Stable-Baselines3's ``predict`` interface.

* ``lqr``: :class:`agents.lqr.LQRAgent`, the reference policy built from the environment's linearisation.
* ``ppo``, ``sac``: Stable-Baselines3 policies trained from ``configs/``, shipped in ``agents/models/``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym

AGENTS = ("lqr", "ppo", "sac")
MODELS_DIR = Path(__file__).resolve().parent / "models"


def make_agent(name: str, env: gym.Env) -> Any:
    """The agent called ``name`` for ``env`` (one of :data:`AGENTS`)."""
    if name == "lqr":
        from agents.lqr import LQRAgent

        return LQRAgent(env)
    if name in ("ppo", "sac"):
        model_dir = MODELS_DIR / name
        if not (model_dir / "model.zip").exists():
            raise FileNotFoundError(
                f"agent {name!r}: no trained model is shipped in {model_dir}; train one with "
                f"`python -m scripts.train --config configs/{name}.yaml` and ship it with `python -m scripts.ship`"
            )
        from agents.sb3 import SB3Agent

        return SB3Agent(model_dir, algorithm=name)
    raise ValueError(f"agent = {name!r} is not one of {AGENTS}")
