"""The batched plan search: the best correction of the reference LQR's command for an episode, known in advance.

The oracle's second method (``atmotether oracle --method search``; :mod:`agents.workbench.oracle` is the
first, direct multiple shooting with IPOPT). The plan is the one of :mod:`agents.workbench.feasibility`:

    lambda_k = slew_limit(LQR(obs_k) + c(t_k)),    c piecewise linear through its knots, in [-bound, bound],

with the knots evenly spaced over the episode (and optionally more of them early in the recovery, where a
deep start is lost in seconds: :func:`knot_times`), the episode's start, plant, bulge and thrust law known in
advance. The search maximises the episode's **return** (the reward every table ranks by, so that the plan's
row pairs with the other agents' rows on the same metric) by CMA-ES (``cma``, Hansen's reference
implementation: derivative-free, since the return jumps where an episode ends), starting from no correction,
the LQR itself.

What makes it affordable is the batch: a generation's candidates are rows of one
:class:`~tether_env.envs.vector.TetherBatch` (:func:`agents.workbench.evaluation.run_episodes`), and the
populations of several episodes share a batch, so a whole-orbit episode costs about 0.03 s of one core per
candidate instead of the 1.3 s of one episode alone. The best plan is then replayed on the environment
(:func:`~agents.workbench.evaluation.run_episode`); the replay is the result.

A plan that holds the episode proves that one exists (for this actuator and this family of plans); a search
that finds none is evidence, not proof, that none does. The incumbent is the LQR's own history, so the plan
is never worse than the LQR on its own episode.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from agents.controllers.lqr import LQRAgent
from agents.workbench.evaluation import EpisodeResult, run_episode, run_episodes
from agents.workbench.feasibility import CorrectedAgent
from agents.workbench.suites import EpisodeSpec
from tether_env import ENV_ID
from tether_env.envs.atmotether import RECOVERY_S
from tether_env.physics.params import check_integer, check_range


@dataclass(frozen=True)
class SearchSettings:
    """The plan search's budget and CMA-ES settings.

    Parameters
    ----------
    n_knots
        The correction's knots evenly spaced over the episode, an integer in [2, 200].
    early_knots
        More knots in the recovery window, spaced geometrically from ``first_knot_s`` to ``RECOVERY_S``, an
        integer in [0, 100]: a start deep in dense air is lost in seconds, faster than the even grid can act.
    first_knot_s
        The first of the early knots after 0, s, in (0, ``RECOVERY_S``).
    bound
        The correction's bound, in (0, 2] (lambda is saturated to [-1, 1] after it).
    population
        Candidates per generation per episode, an integer in [2, 1000].
    generations
        The most generations per episode, an integer in [1, 10000].
    patience
        Generations without an improvement of the best return by more than ``min_improvement`` after
        which an episode's search stops (or restarts), an integer in [1, 10000].
    restarts
        Restarts of an episode whose search stopped without a plan that holds it, an integer in [0, 10]:
        each from the best plan so far with twice the population and twice the step size (capped at
        ``bound``), as IPOP-CMA-ES (Auger and Hansen 2005) does; ``generations`` is the budget of all of them.
    min_improvement
        What counts as an improvement of the return, >= 0.
    sigma
        CMA-ES's initial step size, in (0, bound].
    seed
        The searches' seed, an integer in [0, 2**32 - 1]: an episode's CMA-ES samples from a generator of
        this seed, the episode's reset seed and the restart, so that its search does not depend on which
        episodes are searched beside it (their order, the workers).
    batch_size
        Rows of one physics batch, an integer in [1, 4096].
    """

    n_knots: int = 16
    early_knots: int = 0
    first_knot_s: float = 2.0
    bound: float = 0.5
    population: int = 16
    generations: int = 40
    patience: int = 10
    restarts: int = 0
    min_improvement: float = 1.0
    sigma: float = 0.1
    seed: int = 0
    batch_size: int = 64

    def __post_init__(self) -> None:
        check_integer("n_knots", self.n_knots, 2, 200)
        check_integer("early_knots", self.early_knots, 0, 100)
        check_range("first_knot_s", self.first_knot_s, 0.0, RECOVERY_S, low_open=True, high_open=True)
        check_range("bound", self.bound, 0.0, 2.0, low_open=True)
        check_integer("population", self.population, 2, 1000)
        check_integer("generations", self.generations, 1, 10000)
        check_integer("patience", self.patience, 1, 10000)
        check_integer("restarts", self.restarts, 0, 10)
        check_range("min_improvement", self.min_improvement, 0.0)
        check_range("sigma", self.sigma, 0.0, self.bound, low_open=True)
        check_integer("seed", self.seed, 0, 2**32 - 1)
        check_integer("batch_size", self.batch_size, 1, 4096)


@dataclass(frozen=True)
class SearchResult:
    """One episode's plan search.

    Attributes
    ----------
    spec
        The episode.
    knots_s, correction
        The knots, s, and the best correction found there (n_knots,).
    reference_return, best_return
        The return of the LQR alone (no correction) and of the best plan, as the search's batch ran them.
    held
        Whether the best plan's episode succeeded.
    history
        The best return after each generation (generation 0: the LQR's).
    evaluations
        Candidate episodes run.
    restarts
        The restarts the search made (``SearchSettings.restarts``).
    stop
        Why the search stopped: ``"budget"``, ``"patience"`` or CMA-ES's own criterion.
    wall_s
        The search's share of the wall time of its batch (all the episodes searched together), s.
    """

    spec: EpisodeSpec
    knots_s: NDArray[np.float64]
    correction: NDArray[np.float64]
    reference_return: float
    best_return: float
    held: bool
    history: tuple[float, ...]
    evaluations: int
    restarts: int
    stop: str
    wall_s: float


def knot_times(settings: SearchSettings, duration_s: float) -> NDArray[np.float64]:
    """The correction's knots, s: ``n_knots`` evenly over ``duration_s`` and ``early_knots`` geometrically
    from ``first_knot_s`` to the end of the recovery window (those before ``duration_s``), sorted."""
    even = np.linspace(0.0, duration_s, settings.n_knots)
    early = np.geomspace(settings.first_knot_s, RECOVERY_S, settings.early_knots) if settings.early_knots else []
    return np.unique(np.concatenate([even, [t for t in early if t < duration_s]]))


def _lqr_and_knots(env_kwargs: Mapping[str, Any], settings: SearchSettings) -> tuple[LQRAgent, NDArray[np.float64]]:
    env = gym.make(ENV_ID, **dict(env_kwargs))
    try:
        agent = LQRAgent(env)
        knots = knot_times(settings, env.unwrapped.task.episode_duration_s)
    finally:
        env.close()
    return agent, knots


def episode_returns(
    lqr: LQRAgent,
    knots_s: NDArray[np.float64],
    specs: Sequence[EpisodeSpec],
    corrections: NDArray[np.float64],
    batch_size: int,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The return of each episode ``specs[i]`` with ``corrections[i]`` (rows, n_knots), and whether it
    succeeded, run in batches of ``batch_size`` rows (every spec with the environment keywords of the first)."""
    corrections = np.atleast_2d(np.asarray(corrections, dtype=float))
    if corrections.shape != (len(specs), knots_s.size):
        raise ValueError(f"corrections must have shape ({len(specs)}, {knots_s.size}), got {corrections.shape}")
    env_kwargs = dict(specs[0].env_kwargs)
    returns, success = np.empty(len(specs)), np.zeros(len(specs), dtype=bool)
    for first in range(0, len(specs), batch_size):
        block = list(specs[first : first + batch_size])
        padded = np.zeros((batch_size, knots_s.size))  # run_episodes pads a block to batch_size rows
        padded[: len(block)] = corrections[first : first + len(block)]
        results = run_episodes(env_kwargs, CorrectedAgent(lqr, knots_s, padded), block, batch_size=batch_size)
        returns[first : first + len(block)] = [r.episode_return for r in results]
        success[first : first + len(block)] = [r.success for r in results]
    return returns, success


def search_plans(
    specs: Sequence[EpisodeSpec],
    settings: SearchSettings = SearchSettings(),
    on_generation: Callable[[int, NDArray[np.float64]], None] | None = None,
) -> list[SearchResult]:
    """The plan search (module docstring) of every episode of ``specs``, their populations in shared batches.

    Parameters
    ----------
    specs
        The episodes, all with the same environment keywords (one suite's).
    settings
        The budget and CMA-ES's settings.
    on_generation
        Called after each generation with its number and the best return of every episode so far.

    Returns
    -------
    list of SearchResult
        One per episode, in the order of ``specs``.

    Raises
    ------
    ValueError
        If the episodes' environment keywords differ.
    """
    try:
        import cma
    except ImportError as error:  # pragma: no cover - the tests skip without cma
        raise ImportError(
            'the plan search needs cma: install it with `pip install -c constraints.txt -e ".[search]"`'
        ) from error
    specs = list(specs)
    if any(dict(s.env_kwargs) != dict(specs[0].env_kwargs) for s in specs):
        raise ValueError("specs must share their env_kwargs (search one suite's episodes, or group them first)")
    begin = time.perf_counter()
    lqr, knots = _lqr_and_knots(specs[0].env_kwargs, settings)
    n, d = len(specs), knots.size
    best_c = np.zeros((n, d))
    best_r, held = episode_returns(lqr, knots, specs, best_c, settings.batch_size)
    reference = best_r.copy()
    history = [[float(r)] for r in best_r]
    since = np.zeros(n, dtype=int)
    stops = [""] * n
    evaluations = np.ones(n, dtype=int)
    restarts = np.zeros(n, dtype=int)

    def strategy(i: int) -> Any:  # IPOP: each restart doubles the population and the step size
        grow = 2 ** int(restarts[i])
        # Each search samples from its own generator: cma's default draws from numpy's global one, which the
        # searches beside it would share.
        rng = np.random.default_rng([settings.seed, specs[i].seed, int(restarts[i])])
        options = {"bounds": [-settings.bound, settings.bound], "popsize": settings.population * grow,
                   "randn": lambda *shape: rng.standard_normal(shape), "verbose": -9}  # fmt: skip
        return cma.CMAEvolutionStrategy(best_c[i], min(settings.sigma * grow, settings.bound), options)

    strategies = [strategy(i) for i in range(n)]
    for generation in range(1, settings.generations + 1):
        live = [i for i in range(n) if not stops[i]]
        if not live:
            break
        asked = {i: np.asarray(strategies[i].ask()) for i in live}
        returns, success = episode_returns(
            lqr, knots, [specs[i] for i in live for _ in asked[i]], np.vstack([asked[i] for i in live]),
            settings.batch_size,
        )  # fmt: skip
        first = 0
        for i in live:
            rows = slice(first, first + len(asked[i]))
            first = rows.stop
            r = returns[rows]
            strategies[i].tell(list(asked[i]), list(-r))
            evaluations[i] += r.size
            k = int(np.argmax(r))
            since[i] = 0 if r[k] > best_r[i] + settings.min_improvement else since[i] + 1
            if r[k] > best_r[i]:
                best_r[i], best_c[i], held[i] = r[k], asked[i][k], success[rows][k]
            history[i].append(float(best_r[i]))
            stopped = ",".join(strategies[i].stop()) or ("patience" if since[i] >= settings.patience else "")
            if stopped and not held[i] and restarts[i] < settings.restarts:
                restarts[i] += 1
                strategies[i], since[i] = strategy(i), 0
            elif stopped:
                stops[i] = stopped
        if on_generation is not None:
            on_generation(generation, best_r.copy())
    wall = (time.perf_counter() - begin) / n
    return [
        SearchResult(specs[i], knots, best_c[i], float(reference[i]), float(best_r[i]), bool(held[i]),
                     tuple(history[i]), int(evaluations[i]), int(restarts[i]), stops[i] or "budget", wall)
        for i in range(n)
    ]  # fmt: skip


def replay(result: SearchResult) -> EpisodeResult:
    """The search's best plan run on the environment itself, recorded, labelled ``"oracle"``."""
    env = gym.make(ENV_ID, **dict(result.spec.env_kwargs))
    try:
        episode = run_episode(
            env,
            CorrectedAgent(LQRAgent(env), result.knots_s, result.correction),
            dataclasses.replace(result.spec, record=True),
        )
    finally:
        env.close()
    return dataclasses.replace(episode, agent="oracle")
