"""The evaluation suites, one :class:`SuiteSpec` each in :data:`SUITE_SPECS`, and their episodes.

Every agent runs on the same episodes of a suite: the same seeds, initial states, bulge phases and plant
perturbations, drawn once from the suite's seed. An episode's seed is derived from the master seed and the
suite's *name* (:func:`suite_seed`), never from its place in a list, so that adding a suite changes no other
suite's episodes. Adding a suite is one :class:`SuiteSpec` here.

| suite      | episodes | what                                                                         |
|------------|----------|------------------------------------------------------------------------------|
| paper      | 2        | the paper's Fig. 10 and Fig. 11 scenarios (thrust held), each a whole orbit  |
| nominal    | 100      | the default distribution (random bulge apex)                                 |
| stress     | 100      | offsets to +/-20 km, bulge 0-40%, density +/-30%, plant r_cp and I_p +/-15%  |
| orbit      | 100 + 1  | the default distribution with the bulge apex stratified over [0, 2 pi) (one  |
|            |          | phase drawn in each of 100 equal bins), plus paper-fig11 reported apart      |
| orbit_held | 100      | the orbit suite's stratified phases with the orbiter's thrust held (the      |
|            |          | paper's thrust law), where the linear design loses some orbits               |

Every episode lasts the environment's default: the recovery window plus one orbital period, the bulge's
period.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from agents.errors import UnknownNameError


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: where it belongs, how to make its environment, and how to reset it.

    Parameters
    ----------
    suite
        The suite's name.
    index
        Its index in the suite.
    env_kwargs
        The ``gym.make`` keywords of its environment.
    seed
        The reset seed.
    options
        The reset options (bulge apex, plant overrides).
    record
        Keep the time series (the paper scenarios are plotted).
    """

    suite: str
    index: int
    env_kwargs: Mapping[str, Any]
    seed: int
    options: Mapping[str, Any] = field(default_factory=dict)
    record: bool = False

    @property
    def scenario(self) -> str:
        """The named scenario this episode runs, or ""."""
        return str(self.env_kwargs.get("scenario", ""))


#: Builds a suite's episodes from its name, the master seed's sequence and the episode count.
EpisodeBuilder = Callable[[str, np.random.SeedSequence, int, int], list[EpisodeSpec]]


@dataclass(frozen=True)
class SuiteSpec:
    """One evaluation suite.

    Parameters
    ----------
    name
        Its name on the command line; also what its episodes' seeds are derived from.
    description
        One line for ``--help`` and the docs.
    build
        ``build(name, root, n_episodes, master_seed)``: the episodes, drawn from ``root`` only.
    n_episodes
        The default episode count of a random suite; ``None`` for a fixed list of scenarios.
    in_all
        Whether ``--suite all`` includes it.
    scenarios_apart
        Whether its named-scenario episodes are reported apart from its distribution (the orbit suite's
        paper-fig11).
    """

    name: str
    description: str
    build: EpisodeBuilder
    n_episodes: int | None = 100
    in_all: bool = True
    scenarios_apart: bool = False

    def episodes(self, seed: int, n_episodes: int | None = None) -> list[EpisodeSpec]:
        """The suite's episodes for master ``seed``; ``n_episodes`` overrides a random suite's count."""
        if n_episodes is not None and (isinstance(n_episodes, bool) or n_episodes < 1):
            raise ValueError(f"n_episodes = {n_episodes!r} is outside the allowed range [1, inf)")
        n = (n_episodes or self.n_episodes) if self.n_episodes is not None else 0
        return self.build(self.name, np.random.SeedSequence([seed, suite_seed(self.name)]), n, seed)


def suite_seed(name: str) -> int:
    """The 32-bit key a suite's episodes are drawn with besides the master seed: the first four bytes of
    the SHA-256 of its name (stable across Python versions and machines, unlike ``hash``)."""
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:4], "little")


def _episode_seeds(root: np.random.SeedSequence, n: int) -> list[int]:
    return [int(s.generate_state(1)[0]) for s in root.spawn(n)]


def _rng(root: np.random.SeedSequence) -> np.random.Generator:
    """The suite's draws apart from its episode seeds (spawned after them, so those stay fixed)."""
    return np.random.default_rng(root.spawn(1)[0].generate_state(4))


def _paper(name: str, root: np.random.SeedSequence, n: int, seed: int) -> list[EpisodeSpec]:
    return [
        EpisodeSpec(name, i, {"scenario": scenario}, seed, record=True)
        for i, scenario in enumerate(("paper-fig10", "paper-fig11"))
    ]


def _nominal(name: str, root: np.random.SeedSequence, n: int, seed: int) -> list[EpisodeSpec]:
    return [EpisodeSpec(name, i, {}, s) for i, s in enumerate(_episode_seeds(root, n))]


def _stratified_phases(
    name: str, root: np.random.SeedSequence, n: int, env_kwargs: dict[str, Any]
) -> list[EpisodeSpec]:
    """One bulge apex phase uniform in each of ``n`` equal bins of [0, 2 pi), so that every phase is covered."""
    seeds = _episode_seeds(root, n)
    phases = 2.0 * math.pi * (np.arange(n) + _rng(root).uniform(size=n)) / n
    return [
        EpisodeSpec(name, i, env_kwargs, s, {"bulge_apex_longitude_rad": float(phi)})
        for i, (s, phi) in enumerate(zip(seeds, phases, strict=True))
    ]


def _orbit(name: str, root: np.random.SeedSequence, n: int, seed: int) -> list[EpisodeSpec]:
    fig11 = EpisodeSpec(name, n, {"scenario": "paper-fig11"}, seed, record=True)
    return [*_stratified_phases(name, root, n, {}), fig11]


def _orbit_held(name: str, root: np.random.SeedSequence, n: int, seed: int) -> list[EpisodeSpec]:
    return _stratified_phases(name, root, n, {"thrust_law": "held"})


def _stress(name: str, root: np.random.SeedSequence, n: int, seed: int) -> list[EpisodeSpec]:
    from tether_env.physics.params import TetherModel

    nominal = TetherModel().system
    rng = _rng(root)
    specs = []
    for i, s in enumerate(_episode_seeds(root, n)):
        options = {
            "bulge_amplitude": float(rng.uniform(0.0, 0.4)),
            "plant_overrides": {
                "density_scale": float(rng.uniform(0.7, 1.3)),
                "r_cp": float(nominal.r_cp * rng.uniform(0.85, 1.15)),
                "I_p": float(nominal.I_p * rng.uniform(0.85, 1.15)),
            },
        }
        specs.append(EpisodeSpec(name, i, {"altitude_offset_km": 20.0}, s, options))
    return specs


SUITE_SPECS: MappingProxyType[str, SuiteSpec] = MappingProxyType(
    {
        spec.name: spec
        for spec in (
            SuiteSpec("paper", "the paper's Fig. 10 and Fig. 11 scenarios, each over a whole orbit", _paper, None),
            SuiteSpec("nominal", "the default distribution (random bulge apex)", _nominal),
            SuiteSpec(
                "stress",
                "offsets to +/-20 km, bulge 0-40%, density +/-30%, plant r_cp and I_p +/-15%",
                _stress,
            ),
            SuiteSpec(
                "orbit",
                "the bulge apex stratified over the orbit, plus paper-fig11",
                _orbit,
                scenarios_apart=True,
            ),
            SuiteSpec(
                "orbit_held", "the orbit suite's phases with the orbiter's thrust held (the paper's)", _orbit_held
            ),
        )
    }
)
#: The name that stands for every suite with ``in_all``.
ALL = "all"
#: What names a suite's episodes on the flexible plant when both plants run (``nominal@flexible``).
FLEXIBLE_SUFFIX = "@flexible"


def base_suite(name: str) -> str:
    """The registered suite that ``name`` runs: itself, or the suite of its flexible-plant twin."""
    return name.removesuffix(FLEXIBLE_SUFFIX)


def expand_suites(suite: str) -> tuple[str, ...]:
    """The suites ``suite`` stands for: itself, or every suite with ``in_all`` for ``"all"``."""
    if suite == ALL:
        return tuple(name for name, spec in SUITE_SPECS.items() if spec.in_all)
    suite_spec(suite)
    return (suite,)


def suite_spec(name: str) -> SuiteSpec:
    """The registered suite ``name``; a :class:`~agents.errors.UserError` naming the registered ones otherwise."""
    if name not in SUITE_SPECS:
        raise UnknownNameError(f"suite = {name!r} is not one of {(*SUITE_SPECS, ALL)}")
    return SUITE_SPECS[name]


def suite_episodes(
    suite: str,
    seed: int,
    n_episodes: int | None = None,
    tether_length_km: float | None = None,
    thrust_law: str | None = None,
    stride: int = 1,
    plant: str | None = None,
) -> list[EpisodeSpec]:
    """The episodes of ``suite`` for master ``seed``.

    Parameters
    ----------
    suite
        A name of :data:`SUITE_SPECS`.
    seed
        The master seed, an integer >= 0.
    n_episodes
        Overrides a random suite's episode count.
    tether_length_km, thrust_law
        Override the environment's keywords of those names in every episode that is not a named scenario.
    stride
        Keep every ``stride``-th episode (indices 0, stride, 2 stride, ...) of the distribution, and every named
        scenario: a subsample of the same episodes with the same indices, so that it pairs with the whole
        suite's results. In the orbit suites, whose episodes are in phase-bin order, it is stratified over the
        bulge phase (one episode per ``stride`` bins).
    plant
        ``"flexible"``: every episode, the named scenarios too, on the flexible tether (the same seeds and
        options, so that each pairs with its rigid-plant twin); None or ``"rigid"``: the rod.
    """
    if isinstance(stride, bool) or not isinstance(stride, int | np.integer) or stride < 1:
        raise ValueError(f"stride = {stride!r} must be an integer >= 1")
    specs = suite_spec(suite).episodes(seed, n_episodes)
    if stride > 1:
        specs = [spec for spec in specs if spec.scenario or spec.index % stride == 0]
    changes = {k: v for k, v in (("tether_length_km", tether_length_km), ("thrust_law", thrust_law)) if v is not None}
    if changes:
        specs = [spec if spec.scenario else replace(spec, env_kwargs={**spec.env_kwargs, **changes}) for spec in specs]
    if plant not in (None, "rigid"):
        specs = [replace(spec, env_kwargs={**spec.env_kwargs, "plant": plant}) for spec in specs]
    return specs
