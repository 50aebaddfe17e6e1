"""Controllers for AtmoTether-v0 and the workbench that evaluates, trains and ships them.

The package has three floors, each importing only the ones below it:

* :mod:`agents.errors`, :mod:`agents.files`, :mod:`agents.config`: the errors a user can fix, atomic
  writes, and the rl-baselines3-zoo configs;
* :mod:`agents.controllers`: the agents and their registry (:data:`AGENT_SPECS`): the LQR reference, the
  constant-trim baseline, the trained SB3 and residual policies, and policies brought from outside
  (``LABEL=package.module:attribute``);
* :mod:`agents.workbench`: suites and paired evaluation, training, tuning, seeds, shipping, reports;
* :mod:`agents.cli`: the ``atmotether`` command.

Evaluating a policy of your own, paired with the LQR, from Python::

    import agents

    result = agents.evaluate_policy(lambda obs: my_net(obs), suite="nominal", episodes=20)
    print(result.table())
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from agents.controllers.registry import (
    AGENT_SPECS,
    BASELINE,
    MODELS_DIR,
    REFERENCE,
    AgentKind,
    AgentSpec,
    agent_label,
    make_agent,
)

if TYPE_CHECKING:
    from agents.workbench.scores import SuiteResult


def evaluate_policy(policy: Any, suite: str = "nominal", **kwargs: Any) -> SuiteResult:
    """Evaluate ``policy`` on ``suite``, paired with the LQR and the trim baseline on the same episodes:
    :func:`agents.workbench.scores.evaluate_policy` (its parameters)."""
    from agents.workbench.scores import evaluate_policy as evaluate

    return evaluate(policy, suite, **kwargs)


__all__ = [
    "AGENT_SPECS",
    "BASELINE",
    "MODELS_DIR",
    "REFERENCE",
    "AgentKind",
    "AgentSpec",
    "agent_label",
    "evaluate_policy",
    "make_agent",
]
