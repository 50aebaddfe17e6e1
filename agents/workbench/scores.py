"""Evaluate a policy of your own, from Python, paired with the LQR and scored against it.

::

    import agents

    result = agents.evaluate_policy(my_policy, suite="nominal", episodes=20)  # a callable obs -> action
    print(result.table())
    result.normalized_score          # 0: lambda held at trim; 100: the LQR
    result.paired_difference         # mean return - the LQR's on the same episodes, with its 95% interval

The policy runs on the suite's own episodes (:mod:`agents.workbench.suites`) beside the reference LQR and the
constant-trim baseline, in this process. On the command line the same is
``atmotether evaluate --agents mine=package.module:attribute --suite nominal``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from agents.controllers.external import as_agent
from agents.controllers.registry import AGENT_SPECS, BASELINE, REFERENCE
from agents.errors import UnknownNameError
from agents.workbench.evaluation import EpisodeResult
from agents.workbench.runner import build_agent, chunks, run_labelled, summarize
from agents.workbench.suites import suite_episodes


@dataclass(frozen=True)
class SuiteResult:
    """One policy's results on one suite, beside the reference and the baseline on the same episodes.

    Parameters
    ----------
    suite
        The suite's name.
    label
        The policy's label.
    metrics
        ``{label: metrics}`` for the policy, the LQR and trim (:func:`agents.workbench.evaluation.aggregate`,
        with ``paired_return_difference_vs_lqr`` and ``normalized_score``).
    episodes
        Every episode's metrics, every agent's.
    """

    suite: str
    label: str
    metrics: dict[str, dict[str, Any]]
    episodes: list[EpisodeResult]

    @property
    def normalized_score(self) -> float:
        """The policy's score: 0 for lambda held at trim, 100 for the LQR."""
        return float(self.metrics[self.label]["normalized_score"])

    @property
    def paired_difference(self) -> dict[str, Any]:
        """The policy's mean return minus the LQR's on the same episodes, ``{"mean", "ci95"}``."""
        return dict(self.metrics[self.label]["paired_return_difference_vs_lqr"])

    @property
    def success_rate(self) -> float:
        """The share of the suite's episodes the policy holds."""
        return float(self.metrics[self.label]["success_rate"])

    def table(self) -> str:
        """The suite's metrics table in Markdown, every agent a column."""
        from agents.workbench.report import metric_rows

        return "\n".join([f"## {self.suite}", "", *metric_rows(self.metrics)])


def evaluate_policy(
    policy: Any,
    suite: str = "nominal",
    episodes: int | None = None,
    seed: int = 0,
    label: str = "policy",
    tether_length_km: float | None = None,
    thrust_law: str | None = None,
) -> SuiteResult:
    """Evaluate ``policy`` on ``suite``, paired with the LQR and the constant-trim baseline.

    Parameters
    ----------
    policy
        A callable ``observations (n, 10) -> actions (n,) or (n, 1)``, or an object with SB3's ``predict``
        (:mod:`agents.controllers.external`).
    suite
        A registered suite (:data:`agents.workbench.suites.SUITE_SPECS`).
    episodes
        Episodes of a random suite (default: the suite's own, 100).
    seed
        The suites' master seed: the same seed gives the same episodes as ``atmotether evaluate --seed``.
    label
        The policy's name in the results; not a registered agent's.
    tether_length_km, thrust_law
        Environment keywords of the suite's episodes (default: the environment's).

    Returns
    -------
    SuiteResult
        The three agents' metrics and every episode.
    """
    if label in AGENT_SPECS:
        raise UnknownNameError(f"label = {label!r} is a registered agent's name: choose another")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed = {seed!r} must be an integer >= 0")
    agent = as_agent(policy, label)
    specs = suite_episodes(suite, seed, episodes, tether_length_km, thrust_law)
    results: list[EpisodeResult] = []
    for chunk in chunks(specs):
        results += run_labelled(agent, label, chunk)
        for name in (REFERENCE, BASELINE):
            results += run_labelled(build_agent(name, chunk[0].env_kwargs), name, chunk)
    labels: Sequence[str] = (label, REFERENCE, BASELINE)
    results.sort(key=lambda e: (labels.index(e.agent), e.episode))
    return SuiteResult(suite, label, summarize(results, [suite], labels)[suite], results)
