"""Tolerance curves: how far each plant error alone can go before an agent loses the probe (``atmotether tolerance``).

::

    from agents.workbench.tolerance import plan_tolerance, run_tolerance, write_tolerance

    plan = plan_tolerance(["lqr"], ["density_scale"], n_episodes=8)      # checks everything first
    result = run_tolerance(plan)
    result.rows[0]  # {"parameter": "density_scale", "value": 0.5, "thrust_law": ..., "success_rate": ...}
    write_tolerance(result, Path("tolerance"))                           # CSV, JSON, figure, markdown

**The grid.** Each :class:`ToleranceGrid` of :data:`TOLERANCE_GRIDS` sweeps one error with every other setting
at the environment's default, and says how its value reaches the environment:

| parameter                  | values            | reaches the episode as                                       |
|----------------------------|-------------------|--------------------------------------------------------------|
| density_scale              | 0.5 to 1.5 by 0.1 | the plant override ``density_scale`` (the agents' model: 1)  |
| bulge_amplitude            | 0 to 0.6 by 0.1   | the ``bulge_amplitude`` keyword: the agents are told (the    |
|                            |                   | LQR feeds that amplitude forward)                            |
| r_cp_scale                 | 0.7 to 1.3 by 0.1 | the plant override ``r_cp``, the nominal times the value     |
| I_p_scale                  | 0.7 to 1.3 by 0.1 | the plant override ``I_p``, the nominal times the value      |
| bulge_amplitude_unmodelled | 0 to 0.6 by 0.1   | the reset option ``bulge_amplitude``: the agents are built    |
|                            |                   | for the default 25% (as in the stress suite); not a default  |

**The episodes.** Every grid point runs ``n_episodes`` whole-orbit episodes (the environment's default length
unless ``episode_duration_s`` is given) of the nominal distribution: offsets uniform in +/-10 km, and the bulge
apex stratified over the orbit (one phase uniform in each of ``n_episodes`` equal bins of [0, 2 pi), set as the
reset option ``bulge_apex_longitude_rad``). A point's reset seeds and phases are drawn from
``SeedSequence([seed, sha256("tolerance/NAME=VALUE")[:4]])`` (:func:`agents.workbench.suites.suite_seed`), so
they depend on the master seed, the parameter and the value alone: not on the other points, the order of the
parameters, or the agents. Every agent and every thrust law runs the same episodes (paired); the thrust law is
the ``thrust_law`` keyword.

**The rows** (:func:`tolerance_rows`), one per parameter, value, thrust law and agent: the episode count,
successes (survived the whole episode with the final altitude error within 1 km) and the success rate with
its 95% Wilson interval, the mean return with its 95% t-interval (:func:`~agents.workbench.evaluation.mean_ci95`),
the mean residual altitude oscillation over the episodes that survived (NaN if none did), the mean RMS
altitude error, and the terminations by reason.

**Whether a steady state exists** (:func:`steady_states`): for each density scale ``s``, the quasi-static trim
of :mod:`tether_env.reproduction.orbit` (the probe at the equilibrium's radius, every generalized acceleration
zero, the unknowns theta_t, theta_p, phidot and lambda) on a plant whose density is ``s`` times the model's,
at the bulge factors ``b = 1 + eps cos(psi)`` of ``n_phases`` phases psi of the orbit: the held thrust stays at
the equilibrium's, the bulge-tracking thrust is the equilibrium's times ``b`` (it follows the bulge, not the
density error). A trim exists where :func:`~tether_env.reproduction.orbit.min_trim_residual`'s multi-start
search over the whole admissible box reaches a residual below :data:`TRIM_EXISTS_RESIDUAL`. For the held thrust
this is the trim of the analysis at ``f = s b`` (its fold: ``f* = 1.0762``, docs/orbit.md). The
station-keeping thrust follows the drag, so its question is another: whether some lambda of
:data:`STATION_KEEPING_LAMBDAS` has an equilibrium at the radius whose thrust (:func:`station_keeping_level`)
lies within the propulsion's limit, at every phase (the row's ``thrust_level_ratio`` is that thrust over the
equilibrium's at the mean density, ``mean_density_lambda`` its lambda).

**The stress suite split by cause** (:func:`stress_split`): an agent's stress-suite episodes counted in bins of
each drawn perturbation (:data:`STRESS_FACTORS`: the density scale, the bulge amplitude, the r_cp and I_p
factors, all read from the suite's episode specs, and the initial altitude offset, read from the results),
with the successes, mean return and terminations per bin.
"""

from __future__ import annotations

import csv
import dataclasses
import itertools
import json
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from scipy import stats

from agents.controllers.registry import agent_label
from agents.workbench.evaluation import EPISODE_COLUMNS, EpisodeResult, mean_ci95
from agents.workbench.runner import build_agent, parallel_map, run_specs
from agents.workbench.suites import EpisodeSpec, suite_seed
from tether_env.analysis.equilibrium import (
    Equilibrium,
    EquilibriumError,
    equilibrium_at_radius,
    solve_equilibrium,
)
from tether_env.envs.atmotether import AtmoTetherConfig, AtmoTetherTask
from tether_env.physics.params import TetherModel, check_range
from tether_env.physics.state import THRUST_Y, R
from tether_env.physics.thrust import OPEN_LOOP_THRUST_LAWS, THRUST_LAWS, ThrustLaw

#: The ``suite`` of every tolerance episode (:class:`~agents.workbench.suites.EpisodeSpec`).
SUITE = "tolerance"
#: How a grid's value reaches an episode: a ``gym.make`` keyword, a plant override, or a reset option.
TARGETS = ("keyword", "plant_override", "reset_option")
#: Below this scaled residual (max-norm) a quasi-static trim exists (as ``min_trim_residual``'s roots).
TRIM_EXISTS_RESIDUAL = 1e-9
#: The line style, marker and marker fill of each thrust law in the figure.
LINE_STYLES = MappingProxyType(
    {"bulge_tracking": ("-", "o", "full"), "held": ("--", "s", "none"), "station_keeping": (":", "^", "full")}
)
#: The columns of ``tolerance.csv`` (the JSON's rows have the terminations as a mapping).
ROW_COLUMNS = (
    "parameter",
    "value",
    "nominal",
    "thrust_law",
    "agent",
    "n",
    "successes",
    "success_rate",
    "success_ci95_low",
    "success_ci95_high",
    "mean_return",
    "mean_return_ci95_low",
    "mean_return_ci95_high",
    "residual_altitude_oscillation_km",
    "rms_altitude_error_km",
    "terminations",
)


@dataclass(frozen=True)
class ToleranceGrid:
    """One plant error swept alone.

    Parameters
    ----------
    name
        Its name on the command line and in the rows.
    description
        One line for ``--help``, the tables and the figure's axis.
    values
        The grid, strictly increasing, each within ``limits``.
    nominal
        The value the agents are designed for (marked in the figure), within ``limits``.
    target
        How a value reaches the episode (:data:`TARGETS`): ``"keyword"`` (``gym.make``'s, so the agents are built
        for it too), ``"plant_override"`` (the reset option ``plant_overrides``: the plant alone) or
        ``"reset_option"`` (another reset option: the episode alone).
    key
        The keyword, plant field or reset option it sets.
    limits
        The range the environment accepts for the value (for a factor: the override's range over its nominal).
    unit
        What one unit of the value is in ``key``'s units: 1, or the nominal value for a factor (r_cp, I_p).

    Raises
    ------
    ValueError
        Naming the grid, the bad value and the allowed range or choices.
    """

    name: str
    description: str
    values: tuple[float, ...]
    nominal: float
    target: str
    key: str
    limits: tuple[float, float]
    unit: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"tolerance grid name = {self.name!r} must be a non-empty str")
        if self.target not in TARGETS:
            raise ValueError(f"{self.name}: target = {self.target!r} is not one of {TARGETS}")
        if not isinstance(self.key, str) or not self.key:
            raise ValueError(f"{self.name}: key = {self.key!r} must be a non-empty str")
        low, high = (float(v) for v in self.limits)
        check_range(f"{self.name} unit", self.unit, 0.0, low_open=True)
        values = tuple(self.values) if isinstance(self.values, (list, tuple)) else ()
        if not values:
            raise ValueError(f"{self.name}: values = {self.values!r} must be a non-empty list of numbers")
        for value in values:
            check_range(f"{self.name} value", value, low, high)
        if any(b <= a for a, b in itertools.pairwise(values)):
            raise ValueError(f"{self.name}: values = {list(values)} must be strictly increasing")
        check_range(f"{self.name} nominal", self.nominal, low, high)
        object.__setattr__(self, "values", tuple(float(v) for v in values))
        object.__setattr__(self, "limits", (low, high))

    def env_kwargs(self, value: float) -> dict[str, Any]:
        """The ``gym.make`` keywords that ``value`` sets (none unless the target is a keyword)."""
        return {self.key: float(value) * self.unit} if self.target == "keyword" else {}

    def options(self, value: float) -> dict[str, Any]:
        """The reset options that ``value`` sets (none if the target is a keyword)."""
        if self.target == "plant_override":
            return {"plant_overrides": {self.key: float(value) * self.unit}}
        if self.target == "reset_option":
            return {self.key: float(value) * self.unit}
        return {}

    @property
    def maps_to(self) -> str:
        """How a value reaches the episode, in words (for the JSON and the tables)."""
        scaled = f" x {self.unit:g}" if self.unit != 1.0 else ""
        where = {"keyword": "gym.make keyword", "plant_override": "plant override", "reset_option": "reset option"}
        return f"{where[self.target]} {self.key} = value{scaled}"


def _grid(start: float, stop: float, step: float) -> tuple[float, ...]:
    n = round((stop - start) / step)
    return tuple(round(start + k * step, 10) for k in range(n + 1))


def _grids() -> MappingProxyType[str, ToleranceGrid]:
    system = TetherModel().system
    grids = (
        ToleranceGrid(
            "density_scale",
            "density scale (x the model's rho0)",
            _grid(0.5, 1.5, 0.1),
            1.0,
            "plant_override",
            "density_scale",
            (0.25, 4.0),
        ),
        ToleranceGrid(
            "bulge_amplitude",
            "bulge amplitude eps (the agents are told)",
            _grid(0.0, 0.6, 0.1),
            0.25,
            "keyword",
            "bulge_amplitude",
            (0.0, 0.9),
        ),
        ToleranceGrid(
            "r_cp_scale",
            "r_cp scale (x the model's r_cp)",
            _grid(0.7, 1.3, 0.1),
            1.0,
            "plant_override",
            "r_cp",
            (0.5, 2.0),
            system.r_cp,
        ),
        ToleranceGrid(
            "I_p_scale",
            "I_p scale (x the model's I_p)",
            _grid(0.7, 1.3, 0.1),
            1.0,
            "plant_override",
            "I_p",
            (0.5, 2.0),
            system.I_p,
        ),
        ToleranceGrid(
            "bulge_amplitude_unmodelled",
            "bulge amplitude eps (the agents are built for 0.25)",
            _grid(0.0, 0.6, 0.1),
            0.25,
            "reset_option",
            "bulge_amplitude",
            (0.0, 0.9),
        ),
    )
    return MappingProxyType({grid.name: grid for grid in grids})


#: The registered grids, by name.
TOLERANCE_GRIDS = _grids()
#: The grids a tolerance evaluation sweeps unless told otherwise: the issue's four plant errors.
DEFAULT_PARAMETERS = ("density_scale", "bulge_amplitude", "r_cp_scale", "I_p_scale")


def tolerance_grid(name: str) -> ToleranceGrid:
    """The registered grid ``name``; a :class:`~agents.errors.UserError` naming the registered ones otherwise."""
    from agents.errors import UnknownNameError

    if name not in TOLERANCE_GRIDS:
        raise UnknownNameError(f"parameter = {name!r} is not one of {tuple(TOLERANCE_GRIDS)}")
    return TOLERANCE_GRIDS[name]


def point_episodes(
    grid: ToleranceGrid,
    value: float,
    n_episodes: int,
    seed: int = 0,
    thrust_law: str = "bulge_tracking",
    first_index: int = 0,
    env_kwargs: Mapping[str, Any] | None = None,
) -> list[EpisodeSpec]:
    """The episodes of one grid point (see the module docstring): the same seeds and bulge phases for every
    agent and thrust law.

    Parameters
    ----------
    grid, value
        The grid and its value (any value within the grid's limits).
    n_episodes
        Episodes at the point, >= 1.
    seed
        The master seed, an integer >= 0.
    thrust_law
        The ``thrust_law`` keyword of the episodes.
    first_index
        The index of the first episode (an evaluation's episodes need distinct indices).
    env_kwargs
        Further ``gym.make`` keywords of every episode (``episode_duration_s``).

    Returns
    -------
    list[EpisodeSpec]
        ``n_episodes`` specs of suite :data:`SUITE`.
    """
    check_range(f"{grid.name} value", value, *grid.limits)
    if isinstance(n_episodes, bool) or not isinstance(n_episodes, int | np.integer) or n_episodes < 1:
        raise ValueError(f"n_episodes = {n_episodes!r} must be an integer >= 1")
    law = ThrustLaw.parse(thrust_law).value
    root = np.random.SeedSequence([int(seed), suite_seed(f"{SUITE}/{grid.name}={float(value):.6g}")])
    seeds = [int(s.generate_state(1)[0]) for s in root.spawn(int(n_episodes))]
    rng = np.random.default_rng(root.spawn(1)[0].generate_state(4))
    phases = 2.0 * math.pi * (np.arange(n_episodes) + rng.uniform(size=n_episodes)) / n_episodes
    kwargs = {**dict(env_kwargs or {}), "thrust_law": law, **grid.env_kwargs(value)}
    return [
        EpisodeSpec(SUITE, first_index + i, kwargs, s, {**grid.options(value), "bulge_apex_longitude_rad": float(phi)})
        for i, (s, phi) in enumerate(zip(seeds, phases, strict=True))
    ]


def with_env_kwargs(spec: EpisodeSpec, env_kwargs: Mapping[str, Any]) -> EpisodeSpec:
    """``spec`` with ``env_kwargs`` over its ``gym.make`` keywords (a suite's episodes, shortened)."""
    return dataclasses.replace(spec, env_kwargs={**spec.env_kwargs, **env_kwargs})


@dataclass(frozen=True)
class ToleranceCase:
    """One grid point under one thrust law, and its episodes."""

    parameter: str
    value: float
    thrust_law: str
    specs: tuple[EpisodeSpec, ...]


@dataclass(frozen=True)
class TolerancePlan:
    """A checked tolerance evaluation: the agents (as given and as labelled), the grids, the thrust laws, and
    every case's episodes."""

    agents: tuple[str, ...]
    labels: tuple[str, ...]
    grids: tuple[ToleranceGrid, ...]
    thrust_laws: tuple[str, ...]
    n_episodes: int
    seed: int
    workers: int
    env_kwargs: Mapping[str, Any]
    cases: tuple[ToleranceCase, ...]

    @property
    def specs(self) -> tuple[EpisodeSpec, ...]:
        """Every case's episodes, in case order."""
        return tuple(spec for case in self.cases for spec in case.specs)


@dataclass(frozen=True)
class ToleranceResult:
    """What a plan gave: every episode (agent, then episode order), the rows, and the wall-clock seconds."""

    plan: TolerancePlan
    episodes: list[EpisodeResult]
    rows: list[dict[str, Any]]
    elapsed_s: float


def _distinct(what: str, names: Sequence[str]) -> tuple[str, ...]:
    if not names:
        raise ValueError(f"{what} = []: name at least one")
    if len(set(names)) != len(names):
        raise ValueError(f"{what} = {list(names)}: each may be named once")
    return tuple(names)


def plan_tolerance(
    agents: Sequence[str],
    parameters: Sequence[str | ToleranceGrid] = DEFAULT_PARAMETERS,
    thrust_laws: Sequence[str] = THRUST_LAWS[::-1],
    n_episodes: int = 8,
    seed: int = 0,
    workers: int = 1,
    episode_duration_s: float | None = None,
) -> TolerancePlan:
    """Check a tolerance evaluation before anything runs and list its episodes.

    Every agent is built once, so that a bad agent name or model folder fails here, before a worker starts.

    Parameters
    ----------
    agents
        Names the registry parses (:func:`~agents.controllers.registry.parse_agent`), each with its own label.
    parameters
        Names of :data:`TOLERANCE_GRIDS`, or grids of one's own.
    thrust_laws
        ``"bulge_tracking"`` and/or ``"held"``.
    n_episodes
        Episodes per grid point, >= 1.
    seed
        The master seed, an integer >= 0.
    workers
        Processes to spread the episodes over, >= 1.
    episode_duration_s
        The episodes' length; ``None``: the environment's, the recovery plus one orbit.

    Returns
    -------
    TolerancePlan
        The checked plan, its episodes listed.

    Raises
    ------
    ValueError
        Naming what is wrong (an unknown parameter: :class:`~agents.errors.UnknownNameError`).
    """
    labels = tuple(agent_label(name) for name in _distinct("agents", list(agents)))
    if len(set(labels)) != len(labels):
        raise ValueError(f"agents = {list(agents)}: every agent needs its own label")
    grids = tuple(p if isinstance(p, ToleranceGrid) else tolerance_grid(p) for p in parameters)
    _distinct("parameters", [g.name for g in grids])
    laws = _distinct("thrust_laws", [ThrustLaw.parse(law).value for law in thrust_laws])
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"seed = {seed!r} must be an integer >= 0")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r} must be an integer >= 1")
    env_kwargs = {} if episode_duration_s is None else {"episode_duration_s": float(episode_duration_s)}
    AtmoTetherConfig.from_kwargs(**env_kwargs)  # a bad duration fails here
    cases, index = [], 0
    for grid in grids:
        for value in grid.values:
            for law in laws:
                specs = point_episodes(grid, value, n_episodes, int(seed), law, index, env_kwargs)
                cases.append(ToleranceCase(grid.name, value, law, tuple(specs)))
                index += len(specs)
    for name in agents:
        build_agent(name, {**env_kwargs, "thrust_law": laws[0]})
    return TolerancePlan(
        tuple(agents), labels, grids, laws, int(n_episodes), int(seed), workers, env_kwargs, tuple(cases)
    )


def run_stress(
    agents: Sequence[str],
    specs: Sequence[EpisodeSpec],
    thrust_laws: Sequence[str],
    workers: int = 1,
    progress: bool = True,
) -> list[EpisodeResult]:
    """The stress suite's episodes ``specs`` for every agent under each thrust law (the ``thrust_law`` keyword
    over the specs'), the same episodes for every law; with more than one law each result's agent is labelled
    ``"AGENT [LAW]"``, so that :func:`stress_split` counts each pair apart."""
    episodes: list[EpisodeResult] = []
    for law in thrust_laws:
        law = ThrustLaw.parse(law).value
        found = run_specs(
            agents, [with_env_kwargs(s, {"thrust_law": law}) for s in specs], workers, progress, f"stress, {law}"
        )
        if len(thrust_laws) > 1:
            found = [dataclasses.replace(e, agent=f"{e.agent} [{law}]") for e in found]
        episodes += found
    return episodes


def run_tolerance(plan: TolerancePlan, progress: bool = True) -> ToleranceResult:
    """Run every agent of ``plan`` on every episode, on ``plan.workers`` processes; the episodes and the rows."""
    start = time.time()
    episodes = run_specs(plan.agents, plan.specs, plan.workers, progress, "tolerance episodes")
    return ToleranceResult(plan, episodes, tolerance_rows(plan, episodes), time.time() - start)


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
    """The 95% Wilson score interval of a success rate of ``successes`` in ``n`` trials."""
    ci = stats.binomtest(int(successes), int(n)).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def _terminations(episodes: Iterable[EpisodeResult]) -> dict[str, int]:
    reasons = [e.termination for e in episodes if e.termination]
    return {reason: reasons.count(reason) for reason in sorted(set(reasons))}


def _finite_mean(values: Iterable[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def summary_row(episodes: Sequence[EpisodeResult]) -> dict[str, Any]:
    """The metrics of one group of episodes: ``n``, ``successes``, ``success_rate`` with its Wilson interval,
    ``mean_return`` with its t-interval, the mean residual over the survivors, the mean RMS error and the
    terminations by reason."""
    n = len(episodes)
    successes = sum(e.success for e in episodes)
    low, high = wilson_interval(successes, n)
    mean, lo, hi = mean_ci95([e.episode_return for e in episodes])
    return {
        "n": n,
        "successes": successes,
        "success_rate": successes / n,
        "success_ci95_low": low,
        "success_ci95_high": high,
        "mean_return": mean,
        "mean_return_ci95_low": lo,
        "mean_return_ci95_high": hi,
        "residual_altitude_oscillation_km": _finite_mean(e.residual_altitude_oscillation_km for e in episodes),
        "rms_altitude_error_km": _finite_mean(e.rms_altitude_error_km for e in episodes),
        "terminations": _terminations(episodes),
    }


def tolerance_rows(plan: TolerancePlan, episodes: Sequence[EpisodeResult]) -> list[dict[str, Any]]:
    """One row per parameter, value, thrust law and agent (the module docstring), in the plan's order.

    Raises
    ------
    ValueError
        If an agent's episode of the plan is missing from ``episodes``.
    """
    by_key = {(e.agent, e.episode): e for e in episodes}
    nominal = {grid.name: grid.nominal for grid in plan.grids}
    rows = []
    for case in plan.cases:
        for label in plan.labels:
            missing = [s.index for s in case.specs if (label, s.index) not in by_key]
            if missing:
                raise ValueError(f"agent {label!r}: episodes {missing} of {case.parameter} = {case.value:g} missing")
            mine = [by_key[(label, s.index)] for s in case.specs]
            rows.append(
                {
                    "parameter": case.parameter,
                    "value": case.value,
                    "nominal": math.isclose(case.value, nominal[case.parameter]),
                    "thrust_law": case.thrust_law,
                    "agent": label,
                    **summary_row(mine),
                }
            )
    return rows


# ------------------------------------------------------------------------------------------- steady state


def _min_residual(task: tuple[Any, float, float, str]) -> dict[str, Any]:
    """``min_trim_residual`` of one (equilibrium, density scale, bulge factor, thrust law)."""
    from tether_env.reproduction.orbit import min_trim_residual

    eq, scale, factor, law = task
    plant = dataclasses.replace(eq, model=eq.model.replace(density_scale=float(scale)))
    return min_trim_residual(plant, float(factor), ThrustLaw(law))


def steady_states(
    density_scales: Sequence[float],
    thrust_laws: Sequence[str] = THRUST_LAWS[::-1],
    bulge_amplitude: float = 0.25,
    n_phases: int = 8,
    workers: int = 1,
) -> list[dict[str, Any]]:
    """Whether a quasi-static trim exists at the equilibrium's altitude (the module docstring) for each density
    scale and thrust law, at ``n_phases`` evenly spaced phases of the orbit.

    Parameters
    ----------
    density_scales
        The plant's density over the model's, each in (0, 2) over the largest bulge factor.
    thrust_laws
        ``"bulge_tracking"`` and/or ``"held"``.
    bulge_amplitude
        The bulge's eps, [0, 0.9]; 0 asks about the mean density alone.
    n_phases
        Phases psi = 2 pi k / n_phases, k = 0 .. n_phases - 1, >= 1 (k = 0 is the bulge's apex).
    workers
        Processes for the searches, >= 1.

    Returns
    -------
    list[dict]
        Per scale and law: ``density_scale``, ``thrust_law``, ``bulge_amplitude``, ``n_phases``,
        ``exists_at_mean_density`` (b = 1, where the two laws coincide), ``orbit_fraction`` (the share of the
        phases with a trim), ``exists_over_orbit``, ``largest_min_residual`` (the worst phase's smallest
        residual), ``apex_min_residual``, and the trim at the mean density nearest the equilibrium's tether
        angle (``mean_density_lambda``, ``mean_density_theta_t_deviation_rad``; NaN without one).
    """
    check_range("bulge_amplitude", bulge_amplitude, 0.0, 0.9)
    check_range("n_phases", n_phases, 1, 360)
    laws = [ThrustLaw.parse(law).value for law in thrust_laws]
    factors = [1.0 + bulge_amplitude * math.cos(2.0 * math.pi * k / n_phases) for k in range(int(n_phases))]
    eq = AtmoTetherTask(AtmoTetherConfig()).equilibrium

    def key(scale: float, factor: float, law: str) -> tuple[float, float, str]:
        # Without a bulge (b = 1) the two laws apply the same thrust: one search serves both.
        return round(float(scale), 12), round(factor, 12), "held" if math.isclose(factor, 1.0) else law

    open_loop = [law for law in laws if law in OPEN_LOOP_THRUST_LAWS]
    keys = sorted({key(s, b, law) for s in density_scales for b in [*factors, 1.0] for law in open_loop})
    tasks = [(eq, s, b, law) for s, b, law in keys]
    found = parallel_map(_min_residual, tasks, workers)
    search = dict(zip(keys, found, strict=True))
    theta_eq = float(eq.x[1])
    rows = []
    for scale in density_scales:
        for law in laws:
            if law not in OPEN_LOOP_THRUST_LAWS:
                rows.append(_station_keeping_row(eq, float(scale), factors, bulge_amplitude))
                continue
            residuals = [search[key(scale, b, law)]["min_residual"] for b in factors]
            mean = search[key(scale, 1.0, law)]
            roots = sorted(mean["roots"], key=lambda r: abs(r["theta_t_rad"] - theta_eq))
            exists = [r < TRIM_EXISTS_RESIDUAL for r in residuals]
            rows.append(
                {
                    "density_scale": float(scale),
                    "thrust_law": law,
                    "bulge_amplitude": float(bulge_amplitude),
                    "n_phases": int(n_phases),
                    "exists_at_mean_density": bool(mean["min_residual"] < TRIM_EXISTS_RESIDUAL),
                    "orbit_fraction": sum(exists) / len(exists),
                    "exists_over_orbit": all(exists),
                    "largest_min_residual": float(max(residuals)),
                    "apex_min_residual": float(residuals[0]),
                    "mean_density_lambda": float(roots[0]["lambda"]) if roots else math.nan,
                    "mean_density_theta_t_deviation_rad": float(roots[0]["theta_t_rad"] - theta_eq)
                    if roots
                    else math.nan,
                    "thrust_level_ratio": 1.0,
                }
            )
    return rows


#: The attachment points at which :func:`station_keeping_level` looks for a steady state, nearest the
#: equilibrium's first: the probe's controller may hold the altitude at another lambda than the model's.
STATION_KEEPING_LAMBDAS = (0.5, 0.3, 0.7, 0.1, 0.9, -0.1, -0.3)


def station_keeping_level(
    eq: Equilibrium,
    density_factor: float,
    max_ratio: float = math.inf,
    lambdas: Sequence[float] = STATION_KEEPING_LAMBDAS,
    step: float = 0.1,
) -> tuple[float, float]:
    """The station-keeping thrust's steady state where the density is ``density_factor`` times the model's at
    the probe: the along-track thrust, over the equilibrium's, of the first of ``lambdas`` whose equilibrium
    holds the probe at the equilibrium's radius (:func:`~tether_env.analysis.equilibrium.equilibrium_at_radius`,
    continued from the model's density in steps of at most ``step``) with a thrust in ``[0, max_ratio]``, and
    that lambda; ``(nan, nan)`` where none does."""
    check_range("density_factor", density_factor, 0.0, low_open=True)
    n = max(1, math.ceil(abs(math.log(density_factor)) / step))
    for lam in lambdas:
        try:
            trim = eq if lam == eq.lam else solve_equilibrium(eq.model, float(lam), guess=eq)
            for k in range(1, n + 1):
                factor = float(density_factor ** (k / n))
                trim = equilibrium_at_radius(trim, float(eq.x[R]), trim.model.replace(density_scale=factor))
        except EquilibriumError:
            continue
        ratio = float(trim.u[THRUST_Y] / eq.u[THRUST_Y])
        if 0.0 <= ratio <= max_ratio:
            return ratio, float(lam)
    return math.nan, math.nan


def _station_keeping_row(
    eq: Equilibrium, scale: float, factors: Sequence[float], bulge_amplitude: float
) -> dict[str, Any]:
    """:func:`steady_states`' row of the station-keeping law: a steady state exists at a phase where the
    thrust it needs there is within the propulsion's limit ``station_keeping_max_thrust_N``."""
    t_max = eq.model.options.station_keeping_max_thrust_N / float(eq.u[THRUST_Y])
    exists = [math.isfinite(station_keeping_level(eq, scale * b, t_max)[0]) for b in factors]
    mean, lam = station_keeping_level(eq, scale, t_max)
    return {
        "density_scale": scale,
        "thrust_law": ThrustLaw.STATION_KEEPING.value,
        "bulge_amplitude": float(bulge_amplitude),
        "n_phases": len(factors),
        "exists_at_mean_density": math.isfinite(mean),
        "orbit_fraction": sum(exists) / len(exists),
        "exists_over_orbit": all(exists),
        "largest_min_residual": math.nan,
        "apex_min_residual": math.nan,
        "mean_density_lambda": lam,
        "mean_density_theta_t_deviation_rad": math.nan,
        "thrust_level_ratio": mean,
    }


# ------------------------------------------------------------------------------------ the stress split


@dataclass(frozen=True)
class StressFactor:
    """One perturbation of the stress suite, and the bins its episodes are counted in.

    Parameters
    ----------
    name
        Its name in the tables.
    description
        What it is, with its unit.
    edges
        The bins' edges, strictly increasing (at least two); the last bin includes its upper edge.
    read
        ``read(spec, result)``: the episode's value (from its spec's reset options or its result).
    """

    name: str
    description: str
    edges: tuple[float, ...]
    read: Callable[[EpisodeSpec, EpisodeResult], float]

    def __post_init__(self) -> None:
        edges = tuple(float(e) for e in self.edges)
        if len(edges) < 2 or any(b <= a for a, b in itertools.pairwise(edges)) or not all(map(math.isfinite, edges)):
            raise ValueError(f"{self.name}: edges = {list(self.edges)} must be at least two increasing finite numbers")
        object.__setattr__(self, "edges", edges)

    def bin_of(self, value: float) -> int:
        """The index of the bin holding ``value``; ``ValueError`` naming the factor if it lies outside them."""
        check_range(f"{self.name} value", value, self.edges[0], self.edges[-1])
        return min(int(np.searchsorted(self.edges, value, side="right")) - 1, len(self.edges) - 2)


def _override(key: str, unit: float = 1.0) -> Callable[[EpisodeSpec, EpisodeResult], float]:
    def read(spec: EpisodeSpec, result: EpisodeResult) -> float:
        return float(spec.options["plant_overrides"][key]) / unit

    return read


def _bulge(spec: EpisodeSpec, result: EpisodeResult) -> float:
    return float(spec.options["bulge_amplitude"])


def _offset(spec: EpisodeSpec, result: EpisodeResult) -> float:
    return float(result.initial_altitude_error_km)


def _stress_factors() -> MappingProxyType[str, StressFactor]:
    system = TetherModel().system
    factors = (
        StressFactor("density_scale", "density scale", _grid(0.7, 1.3, 0.1), _override("density_scale")),
        StressFactor("bulge_amplitude", "bulge amplitude eps", _grid(0.0, 0.4, 0.1), _bulge),
        StressFactor("r_cp_scale", "r_cp / the model's", _grid(0.85, 1.15, 0.05), _override("r_cp", system.r_cp)),
        StressFactor("I_p_scale", "I_p / the model's", _grid(0.85, 1.15, 0.05), _override("I_p", system.I_p)),
        StressFactor("initial_offset_km", "initial altitude offset, km", _grid(-20.0, 20.0, 5.0), _offset),
    )
    return MappingProxyType({factor.name: factor for factor in factors})


#: The stress suite's perturbations and their bins (:func:`stress_split`).
STRESS_FACTORS = _stress_factors()


def stress_split(
    specs: Sequence[EpisodeSpec],
    episodes: Sequence[EpisodeResult],
    factors: Sequence[StressFactor] | None = None,
) -> list[dict[str, Any]]:
    """The stress suite's results counted by bins of each drawn perturbation.

    Parameters
    ----------
    specs
        The suite's episodes (:func:`agents.workbench.suites.suite_episodes` of ``"stress"``): the results carry
        no perturbation, so they are read from here, matched by episode index.
    episodes
        Their results, of one or more agents (labelled).
    factors
        The perturbations (default: every one of :data:`STRESS_FACTORS`).

    Returns
    -------
    list[dict]
        Per agent (in order of appearance), factor and bin: ``agent``, ``factor``, ``low``, ``high`` and the
        metrics of :func:`summary_row` (``n`` is 0 and the rates NaN for an empty bin). Each episode is counted
        once per factor.

    Raises
    ------
    ValueError
        If an episode has no spec of its index and seed, or a value lies outside its factor's bins.
    """
    factors = list(STRESS_FACTORS.values() if factors is None else factors)
    by_index = _matched(specs, episodes)
    rows = []
    for label in dict.fromkeys(e.agent for e in episodes):
        mine = [e for e in episodes if e.agent == label]
        for factor in factors:
            bins: list[list[EpisodeResult]] = [[] for _ in factor.edges[1:]]
            for e in mine:
                bins[factor.bin_of(factor.read(by_index[e.episode], e))].append(e)
            for k, group in enumerate(bins):
                row = {"agent": label, "factor": factor.name, "low": factor.edges[k], "high": factor.edges[k + 1]}
                rows.append({**row, **(summary_row(group) if group else _empty_row())})
    return rows


def _matched(specs: Sequence[EpisodeSpec], episodes: Sequence[EpisodeResult]) -> dict[int, EpisodeSpec]:
    """The specs by index, after checking that every episode is one of them (its index, suite and seed)."""
    by_index = {spec.index: spec for spec in specs}
    for e in episodes:
        spec = by_index.get(e.episode)
        if spec is None or spec.seed != e.seed or spec.suite != e.suite:
            raise ValueError(
                f"agent {e.agent!r}: episode {e.episode} (suite {e.suite!r}, seed {e.seed}) is not one of the specs' "
                "episodes: split results with the specs they were run on"
            )
    return by_index


def stress_episode_rows(
    specs: Sequence[EpisodeSpec],
    episodes: Sequence[EpisodeResult],
    factors: Sequence[StressFactor] | None = None,
) -> list[dict[str, Any]]:
    """Every stress-suite episode with its drawn perturbations (one column per factor, from the specs as in
    :func:`stress_split`) and its result (``agent``, ``episode``, ``seed``, ``success``, ``termination``,
    ``steps``, ``return``): for cross-tabulations the split's one-factor tables do not give."""
    factors = list(STRESS_FACTORS.values() if factors is None else factors)
    by_index = _matched(specs, episodes)
    rows = []
    for e in episodes:
        values = {f.name: f.read(by_index[e.episode], e) for f in factors}
        row = e.row()
        keep = ("agent", "episode", "seed", "success", "termination", "steps", "return")
        rows.append({**{k: row[k] for k in keep[:3]}, **values, **{k: row[k] for k in keep[3:]}})
    return rows


def _empty_row() -> dict[str, Any]:
    nan = math.nan
    return {
        "n": 0,
        "successes": 0,
        "success_rate": nan,
        "success_ci95_low": nan,
        "success_ci95_high": nan,
        "mean_return": nan,
        "mean_return_ci95_low": nan,
        "mean_return_ci95_high": nan,
        "residual_altitude_oscillation_km": nan,
        "rms_altitude_error_km": nan,
        "terminations": {},
    }


# ------------------------------------------------------------------------------------------------ files


def _number(value: float) -> str:
    """A number as the tables print it: thousands with separators and no decimals, smaller with 3 digits."""
    if not math.isfinite(value):
        return "nan" if value != value else str(value)
    return f"{value:,.0f}" if abs(value) >= 1000 else f"{value:.3g}"


def _reasons(terminations: Mapping[str, int]) -> str:
    return ";".join(f"{reason}:{count}" for reason, count in terminations.items())


def _cell(row: Mapping[str, Any], with_return: bool = True) -> str:
    text = f"{row['successes']}/{row['n']}"
    if with_return and row["n"]:
        text += f" ({_number(row['mean_return'])})"
    if row["terminations"]:
        reason, count = max(row["terminations"].items(), key=lambda item: item[1])
        text += f", {count} {reason}"
    return text


def tolerance_markdown(result: ToleranceResult, command: str = "") -> str:
    """The tables: per parameter, a row per value and a column per agent and thrust law, each cell
    ``successes/n (mean return), k <the most frequent termination>``."""
    plan = result.plan
    columns = [(label, law) for label in plan.labels for law in plan.thrust_laws]
    by_key = {(r["parameter"], r["value"], r["thrust_law"], r["agent"]): r for r in result.rows}
    lines = ["# Tolerance curves", ""]
    if command:
        lines += [f"`{command}`", ""]
    duration = plan.env_kwargs.get("episode_duration_s")
    length = f"{duration:g}-s episodes" if duration is not None else "whole-orbit episodes (1,500 s + one orbit)"
    lines += [
        f"{plan.n_episodes} {length} per grid point (seed {plan.seed}), the same for every agent and thrust law; "
        "each cell: successes/episodes (mean return), and the most frequent termination.",
        "",
    ]
    for grid in plan.grids:
        lines += [f"## {grid.name}: {grid.description}", "", f"{grid.maps_to}; nominal {grid.nominal:g}.", ""]
        lines.append(f"| {grid.name} | " + " | ".join(f"{label}, {law}" for label, law in columns) + " |")
        lines.append("|---" * (len(columns) + 1) + "|")
        for value in grid.values:
            shown = f"**{value:g}** (nominal)" if math.isclose(value, grid.nominal) else f"{value:g}"
            cells = [_cell(by_key[(grid.name, value, law, label)]) for label, law in columns]
            lines.append(f"| {shown} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def steady_state_markdown(rows: Sequence[Mapping[str, Any]]) -> str:
    """The steady-state table: per density scale, whether a trim exists at the mean density, and over which
    share of the orbit's phases, for each thrust law."""
    if not rows:
        return ""
    laws = list(dict.fromkeys(r["thrust_law"] for r in rows))
    scales = list(dict.fromkeys(r["density_scale"] for r in rows))
    by_key = {(r["density_scale"], r["thrust_law"]): r for r in rows}
    first = rows[0]
    lines = [
        "## A steady state at the equilibrium's altitude",
        "",
        f"Quasi-static trim (probe at the equilibrium's radius), bulge eps = {first['bulge_amplitude']:g} at "
        f"{first['n_phases']} phases of the orbit: `yes` where the multi-start search reaches a residual below "
        f"{TRIM_EXISTS_RESIDUAL:g}; at the mean density the two thrust laws coincide.",
        "",
        "| density scale | trim at the mean density (lambda) | "
        + " | ".join(f"{law}: share of the orbit with a trim" for law in laws)
        + " |",
        "|---" * (len(laws) + 2) + "|",
    ]
    for scale in scales:
        mean = by_key[(scale, laws[0])]
        at_mean = f"yes ({mean['mean_density_lambda']:.3f})" if mean["exists_at_mean_density"] else "no"
        shares = [f"{by_key[(scale, law)]['orbit_fraction']:.3g}" for law in laws]
        lines.append(f"| {scale:g} | {at_mean} | " + " | ".join(shares) + " |")
    return "\n".join([*lines, ""])


def stress_markdown(rows: Sequence[Mapping[str, Any]], n_episodes: int | None = None) -> str:
    """The stress split's tables: per factor, a row per bin and a column per agent, each cell
    ``successes/n, k <the most frequent termination>``."""
    if not rows:
        return ""
    labels = list(dict.fromkeys(r["agent"] for r in rows))
    names = list(dict.fromkeys(r["factor"] for r in rows))
    lines = ["## The stress suite by cause", ""]
    if n_episodes is not None:
        lines += [
            f"{n_episodes} stress-suite episodes; each cell: successes/episodes, the most frequent termination.",
            "",
        ]
    for name in names:
        factor = STRESS_FACTORS.get(name)
        lines += [f"### {name}{': ' + factor.description if factor else ''}", ""]
        lines += ["| bin | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
        bins = [(r["low"], r["high"]) for r in rows if r["factor"] == name and r["agent"] == labels[0]]
        by_key = {(r["agent"], r["low"], r["high"]): r for r in rows if r["factor"] == name}
        for k, (low, high) in enumerate(bins):
            shown = f"[{low:g}, {high:g}{']' if k == len(bins) - 1 else ')'}"
            lines.append(f"| {shown} | " + " | ".join(_cell(by_key[(a, low, high)], False) for a in labels) + " |")
        lines.append("")
    return "\n".join(lines)


def plot_tolerance(result: ToleranceResult, path: Path) -> None:
    """The figure: one panel per parameter, the success rate against the value, one line per agent (colour)
    and thrust law (solid: bulge_tracking, dashed: held, dotted: station_keeping), the nominal value marked.
    The lines are dodged sideways by a little (at most 2% of the panel's range) so that equal curves stay
    visible; with more than four lines the legend sits beside the panels."""
    plan = result.plan
    n = len(plan.grids)
    ncols = min(2, n)
    nrows = math.ceil(n / ncols)
    lines = [(k, label, law) for k, label in enumerate(plan.labels) for law in plan.thrust_laws]
    # Many lines: the legend goes beside the panels rather than over the curves.
    beside = len(lines) > 4
    fig = Figure(figsize=(5.5 * ncols + (2.6 if beside else 0.0), 3.6 * nrows + 0.4), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax, grid in zip(axes, plan.grids, strict=False):
        span = (grid.values[-1] - grid.values[0]) or 1.0
        for j, (k, label, law) in enumerate(lines):
            mine = [r for r in result.rows if r["parameter"] == grid.name and r["agent"] == label]
            mine = [r for r in mine if r["thrust_law"] == law]
            dodge = (j - (len(lines) - 1) / 2) * min(0.02 / max(len(lines) - 1, 1), 0.006) * span
            linestyle, marker, fill = LINE_STYLES[law]
            ax.plot(
                [r["value"] + dodge for r in mine],
                [r["success_rate"] for r in mine],
                linestyle,
                marker=marker,
                markersize=4,
                fillstyle=fill,
                color=f"C{k}",
                label=f"{label}, {law}",
            )
        ax.axvline(grid.nominal, color="0.5", linestyle=":", linewidth=1.2, label="nominal")
        ax.set_xlabel(grid.description)
        ax.set_ylabel("success rate")
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
        ax.set_title(grid.name)
    for ax in axes[n:]:
        ax.set_visible(False)
    if beside:
        fig.legend(*axes[0].get_legend_handles_labels(), fontsize=8, loc="outside right upper")
    else:
        axes[0].legend(fontsize=8, loc="best")
    duration = plan.env_kwargs.get("episode_duration_s")
    length = "whole-orbit episodes" if duration is None else f"{duration:g}-s episodes"
    fig.suptitle(f"Success rate: {plan.n_episodes} {length} per point\nevery line at a point runs the same episodes")
    fig.savefig(path, dpi=120)


def _write_rows(path: Path, rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns))
        writer.writeheader()
        for row in rows:
            writer.writerow({**row, "terminations": _reasons(row["terminations"])})


def _json_safe(value: Any) -> Any:
    """NaN and infinities as null, recursively (strict JSON)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Mapping):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


#: The columns of ``stress_split.csv``.
STRESS_COLUMNS = ("agent", "factor", "low", "high", *ROW_COLUMNS[5:])


def write_tolerance(
    result: ToleranceResult,
    out: Path,
    command: str = "",
    steady: Sequence[Mapping[str, Any]] = (),
    stress: Sequence[Mapping[str, Any]] = (),
    stress_episodes: int | None = None,
    elapsed_s: float | None = None,
    stress_rows: Sequence[Mapping[str, Any]] = (),
    commit: str | None = None,
) -> list[str]:
    """Write the files into the folder ``out`` (which must exist); their names.

    ``tolerance.csv`` (:data:`ROW_COLUMNS`, the terminations as ``reason:count;...``), ``tolerance.json`` (the
    grids, the rows, and the steady states and stress split when given), ``tolerance.png``
    (:func:`plot_tolerance`), ``tolerance.md`` (every table), ``episodes.csv`` (every episode, with its
    parameter, value and thrust law), ``stress_split.csv`` (when ``stress`` is given), ``stress_episodes.csv``
    (when ``stress_rows`` are: :func:`stress_episode_rows`) and ``run.json`` (the command, the plan, the wall
    time, the code and package versions; ``commit``, the code's at the study's start, else read now).
    """
    from tether_env.provenance import run_provenance

    plan = result.plan
    _write_rows(out / "tolerance.csv", result.rows, ROW_COLUMNS)
    case_of = {spec.index: case for case in plan.cases for spec in case.specs}
    with (out / "episodes.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=["parameter", "value", "thrust_law", *EPISODE_COLUMNS])
        writer.writeheader()
        for e in result.episodes:
            case = case_of[e.episode]
            writer.writerow(
                {"parameter": case.parameter, "value": case.value, "thrust_law": case.thrust_law, **e.row()}
            )
    files = ["tolerance.csv", "episodes.csv", "tolerance.json", "tolerance.png", "tolerance.md", "run.json"]
    if stress:
        _write_rows(out / "stress_split.csv", stress, STRESS_COLUMNS)
        files.append("stress_split.csv")
    if stress_rows:
        with (out / "stress_episodes.csv").open("w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(stress_rows[0]))
            writer.writeheader()
            writer.writerows(stress_rows)
        files.append("stress_episodes.csv")
    grids = {g.name: {**dataclasses.asdict(g), "maps_to": g.maps_to} for g in plan.grids}
    body = {
        "n_episodes": plan.n_episodes,
        "seed": plan.seed,
        "thrust_laws": list(plan.thrust_laws),
        "agents": list(plan.labels),
        "env_kwargs": dict(plan.env_kwargs),
        "grids": grids,
        "rows": result.rows,
        "steady_states": list(steady),
        "stress_split": list(stress),
    }
    (out / "tolerance.json").write_text(json.dumps(_json_safe(body), indent=1))
    plot_tolerance(result, out / "tolerance.png")
    parts = [
        tolerance_markdown(result, command),
        steady_state_markdown(steady),
        stress_markdown(stress, stress_episodes),
    ]
    (out / "tolerance.md").write_text("\n".join(part for part in parts if part))
    run = {
        **run_provenance(command, commit),
        "agents": list(plan.agents),
        "labels": list(plan.labels),
        "parameters": [g.name for g in plan.grids],
        "thrust_laws": list(plan.thrust_laws),
        "episodes_per_point": plan.n_episodes,
        "seed": plan.seed,
        "workers": plan.workers,
        "env_kwargs": dict(plan.env_kwargs),
        "stress_episodes": stress_episodes,
        "tolerance_elapsed_s": result.elapsed_s,
        "elapsed_s": elapsed_s if elapsed_s is not None else result.elapsed_s,
        "files": files,
    }
    (out / "run.json").write_text(json.dumps(_json_safe(run), indent=1))
    return files
