"""Control agents for AtmoTether-v0, all behind Stable-Baselines3's ``predict`` interface.

* ``lqr``: :class:`agents.lqr.LQRAgent`, the reference policy built from the environment's linearisation.
* ``ppo``, ``sac``, ``tqc``: policies trained from ``configs/`` (Stable-Baselines3, sb3-contrib's TQC),
  shipped in ``agents/models/``.
* ``ppo_residual``, ``sac_residual``: residual policies, a bounded learned correction on the LQR agent's
  command (:mod:`agents.residual`), shipped beside them.
* ``LABEL=MODEL_DIR``: any other trained policy, e.g. ``mine=runs/ppo_s1`` (a run directory of
  ``atmotether train``), shown as ``LABEL``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym

AGENTS = ("lqr", "ppo", "sac", "tqc", "ppo_residual", "sac_residual")
MODELS_DIR = Path(__file__).resolve().parent / "models"


def agent_label(name: str) -> str:
    """How an agent is shown in tables: its name, or the ``LABEL`` of ``LABEL=MODEL_DIR``."""
    if "=" in name:
        label, folder = name.split("=", 1)
        if not label or not folder or label in AGENTS:
            raise ValueError(f"agent = {name!r}: write LABEL=MODEL_DIR with a label other than {AGENTS}")
        return label
    if name not in AGENTS:
        raise ValueError(f"agent = {name!r} is not one of {AGENTS} or LABEL=MODEL_DIR")
    return name


def make_agent(name: str, env: gym.Env) -> Any:
    """The agent called ``name`` for ``env``: one of :data:`AGENTS`, or ``LABEL=MODEL_DIR`` for a trained
    policy in ``MODEL_DIR`` (its algorithm read from the folder's ``run.json``)."""
    agent_label(name)
    from agents.sb3 import load_policy_agent

    if "=" in name:
        return load_policy_agent(name.split("=", 1)[1], env)
    if name == "lqr":
        from agents.lqr import LQRAgent

        return LQRAgent(env)
    model_dir = MODELS_DIR / name
    if not (model_dir / "model.zip").exists():
        from agents.cli import MissingFileError

        raise MissingFileError(
            f"agent {name!r}: no trained model is shipped in {model_dir}; train one with "
            f"`atmotether train --config configs/{name}.yaml` and ship it with `atmotether ship RUN_DIR --as {name}`"
        )
    return load_policy_agent(model_dir, env)
