"""Control agents for AtmoTether-v0, all behind Stable-Baselines3's ``predict`` interface.

* ``lqr``: :class:`agents.lqr.LQRAgent`, the reference policy built from the environment's linearisation.
* ``ppo``, ``sac``: Stable-Baselines3 policies (not shipped yet: asking for them is a clear error).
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
        raise FileNotFoundError(
            f"agent {name!r}: no trained model is shipped yet (expected in {MODELS_DIR / name}); only 'lqr' is "
            "available in this version"
        )
    raise ValueError(f"agent = {name!r} is not one of {AGENTS}")
