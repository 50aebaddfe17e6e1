"""Paired evaluation of agents on AtmoTether-v0: suites, episode runs and metrics.

Every agent runs on the same episodes: the same seeds, initial states, bulge phases and plant
perturbations, drawn once per suite from the suite seed. The per-agent numbers are therefore paired, and
the differences between agents are estimated on the differences of paired episodes.

Metrics, per episode and then aggregated per agent and suite:

| metric                   | per episode                                                           |
|--------------------------|-----------------------------------------------------------------------|
| success_rate             | survived to the time limit with the final altitude error within 1 km  |
| mean_return              | the undiscounted return (mean, with a 95% t-interval)                 |
| rms_altitude_error_km    | RMS of the altitude error over the episode                            |
| max_altitude_error_km    | largest absolute altitude error                                       |
| settling_time_s          | first time after which the error stays within +/-1 km (median over     |
|                          | settled episodes; ``settled_fraction`` says how many settled)          |
| lambda_squared_integral  | integral of (lambda - lambda_eq)^2 dt, s: control effort about trim     |
| saturation_fraction      | fraction of steps with |lambda| = 1                                    |
| residual_altitude_       | half the peak-to-peak altitude error after the recovery window         |
| oscillation_km           | (``RECOVERY_S``), as the paper reports Fig. 11; NaN if terminated (mean |
|                          | and max over the episodes that survived)                               |
| max_tension_N            | largest tension at the probe, N (the largest over the episodes)        |
| over_strength_fraction   | share of episodes whose tension passed the tether's 707 N strength     |
|                          | (``TETHER_STRENGTH_N``, Kevlar 49)                                     |

The suites and their episodes are :mod:`agents.workbench.suites`'.

Every episode lasts the environment's default: ``RECOVERY_S`` plus one orbital period, the bulge's period.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from scipy import stats

import tether_env  # noqa: F401  (registers AtmoTether-v0)
from agents.controllers.base import PLANNER_STATISTICS, Agent, PlannerStatistics
from agents.workbench.suites import SUITE_SPECS, EpisodeSpec, base_suite
from tether_env import ENV_ID
from tether_env.envs import kernels
from tether_env.envs.atmotether import RECOVERY_S, AtmoTetherConfig, AtmoTetherTask
from tether_env.envs.vector import TetherBatch
from tether_env.physics.params import TETHER_STRENGTH_N, check_range

SETTLED_KM = 1.0
PHASE_BINS = 8  # the orbit suites' results by bulge apex phase
#: Rows of every :func:`run_episodes` batch (blocks of fewer episodes are padded to it).
BATCH_SIZE = 25


Predictor = Agent
AgentFactory = Callable[[gym.Env], Agent]


@dataclass(frozen=True)
class EpisodeResult:
    """The metrics of one finished episode (the module docstring's table).

    Parameters
    ----------
    suite, episode, seed, scenario
        Which episode: its suite, index, reset seed and named scenario ("" if none).
    episode_return
        The undiscounted return (``return`` in the files).
    steps
        Control steps run.
    terminated, termination
        Whether it ended early, and why (:data:`tether_env.envs.kernels.REASONS`; "" if truncated).
    success
        Survived to the time limit with the final altitude error within :data:`SETTLED_KM`.
    rms_altitude_error_km, max_altitude_error_km, initial_altitude_error_km
        The altitude error's RMS, largest absolute value and value at the reset, km.
    settling_time_s
        First time after which the error stays within +/-1 km; NaN if it did not settle.
    lambda_squared_integral
        Integral of (lambda - lambda_eq)^2 dt, s.
    saturation_fraction
        Share of steps with |lambda| = 1.
    residual_altitude_oscillation_km
        Half the peak-to-peak altitude error after the recovery window; NaN if terminated.
    bulge_apex_longitude_rad
        The bulge apex set by the episode's options; NaN if the environment drew it.
    agent
        The agent's label ("" until the runner labels it).
    max_tension_N
        The largest tether tension at the probe, N (Kevlar 49 breaks at 707 N on this tether:
        :data:`tether_env.physics.params.TETHER_STRENGTH_N`).
    solve_time_median_ms, solve_time_p99_ms, solve_time_max_ms, planner_failures
        For a planner (:class:`~agents.controllers.base.PlannerStatistics`, the NMPC): the median, 99th
        percentile and largest solve time per control step, ms, and its failed solves; NaN and 0 otherwise.
    series
        For recorded episodes: ``time_s``, ``altitude_error_km``, ``lambda``, ``theta_p_deg``, ``tension_N``.
    """

    suite: str
    episode: int
    seed: int
    episode_return: float
    steps: int
    terminated: bool
    termination: str
    success: bool
    rms_altitude_error_km: float
    max_altitude_error_km: float
    settling_time_s: float
    lambda_squared_integral: float
    saturation_fraction: float
    initial_altitude_error_km: float
    residual_altitude_oscillation_km: float
    scenario: str
    bulge_apex_longitude_rad: float
    agent: str = ""
    max_tension_N: float = math.nan
    solve_time_median_ms: float = math.nan
    solve_time_p99_ms: float = math.nan
    solve_time_max_ms: float = math.nan
    planner_failures: int = 0
    series: Mapping[str, list[float]] | None = field(default=None, compare=False, repr=False)

    def row(self) -> dict[str, Any]:
        """The episode as a row of ``episodes.csv`` (:data:`EPISODE_COLUMNS`; the return as ``return``)."""
        values = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "series"}
        values["return"] = values.pop("episode_return")
        return {column: values[column] for column in EPISODE_COLUMNS}


#: The columns of ``episodes.csv``: every field of :class:`EpisodeResult` but the series.
EPISODE_COLUMNS = (
    "suite",
    "agent",
    "episode",
    "seed",
    "return",
    "steps",
    "terminated",
    "termination",
    "success",
    "rms_altitude_error_km",
    "max_altitude_error_km",
    "settling_time_s",
    "lambda_squared_integral",
    "saturation_fraction",
    "initial_altitude_error_km",
    "residual_altitude_oscillation_km",
    "scenario",
    "bulge_apex_longitude_rad",
    "max_tension_N",
    *PLANNER_STATISTICS,
)


def run_episode(env: gym.Env, agent: Predictor, spec: EpisodeSpec) -> EpisodeResult:
    """Run ``agent`` for one episode of ``spec`` on ``env`` (made with ``spec.env_kwargs``).

    Returns the episode's metrics (:func:`episode_result`) and, if ``spec.record``, its time series under
    ``"series"``. :func:`run_episodes` runs many episodes at once.
    """
    base = env.unwrapped
    obs, info = env.reset(seed=spec.seed, options=spec.options or None)
    errors, lams, times, attitudes = [info["altitude_error_km"]], [], [info["time_s"]], [info["theta_p_rad"]]
    tensions = [info["tension_N"]]
    total, state = 0.0, None
    start = np.array([True])
    while True:
        action, state = agent.predict(obs, state=state, episode_start=start, deterministic=True)
        start = np.array([False])
        obs, reward, terminated, truncated, info = env.step(action)
        total += reward
        errors.append(info["altitude_error_km"])
        lams.append(info["lambda_applied"])
        times.append(info["time_s"])
        attitudes.append(info["theta_p_rad"])
        tensions.append(info["tension_N"])
        if terminated or truncated:
            break
    series = {"time_s": times, "altitude_error_km": errors, "theta_p_rad": attitudes, "tension_N": tensions}
    return episode_result(
        spec,
        base.equilibrium.lam,
        base.control_period_s,
        float(total),
        info.get("termination", "") if terminated else "",
        {key: np.asarray(value, dtype=float) for key, value in series.items()},
        np.asarray(lams, dtype=float),
        agent.episode_statistics(0) if isinstance(agent, PlannerStatistics) else None,
    )


def episode_result(
    spec: EpisodeSpec,
    lam_eq: float,
    dt: float,
    total: float,
    termination: str,
    series: dict[str, NDArray[np.float64]],
    lam: NDArray[np.float64],
    planner: Mapping[str, float] | None = None,
) -> EpisodeResult:
    """The metrics of one finished episode (the module docstring's table), the one place they are computed.

    Parameters
    ----------
    spec
        The episode's spec (its suite, index, seed, scenario, options, and whether its series is recorded).
    lam_eq
        The equilibrium's lambda, from which the lambda integral is measured.
    dt
        The control period, s.
    total
        The undiscounted return.
    termination
        Why it terminated (:data:`tether_env.envs.kernels.REASONS`), "" if it was truncated.
    series
        ``time_s``, ``altitude_error_km``, ``theta_p_rad`` and ``tension_N`` at the reset and after every step
        (steps + 1 values each).
    lam
        The applied lambda of every step (steps values).
    planner
        A planner's :data:`~agents.controllers.base.PLANNER_STATISTICS` for the episode, or None.

    Returns
    -------
    EpisodeResult
        The metrics, with the time series (``series``) if ``spec.record``, else None there.
    """
    terminated = bool(termination)
    times, err = series["time_s"], series["altitude_error_km"]
    after_recovery = err[times >= RECOVERY_S]
    residual = 0.5 * float(np.ptp(after_recovery)) if after_recovery.size and not terminated else math.nan
    outside = np.flatnonzero(np.abs(err) > SETTLED_KM)
    settled = not terminated and abs(err[-1]) <= SETTLED_KM
    settling = (times[outside[-1] + 1] if outside.size else 0.0) if settled else math.nan
    recorded = None
    if spec.record:
        recorded = {
            "time_s": times.tolist(),
            "altitude_error_km": err.tolist(),
            "lambda": [float(lam_eq), *lam.tolist()],
            "theta_p_deg": np.degrees(series["theta_p_rad"]).tolist(),
            "tension_N": series["tension_N"].tolist(),
        }
    finite = bool(np.all(np.isfinite(err)))
    return EpisodeResult(
        suite=spec.suite,
        episode=spec.index,
        seed=spec.seed,
        episode_return=float(total),
        steps=len(lam),
        terminated=terminated,
        termination=termination,
        success=bool(settled),
        rms_altitude_error_km=float(np.sqrt(np.mean(err**2))) if finite else math.inf,
        max_altitude_error_km=float(np.max(np.abs(err))) if finite else math.inf,
        settling_time_s=float(settling),
        lambda_squared_integral=float(np.sum((lam - lam_eq) ** 2) * dt),
        saturation_fraction=float(np.mean(np.abs(lam) >= 1.0 - 1e-9)),
        initial_altitude_error_km=float(err[0]),
        residual_altitude_oscillation_km=residual,
        scenario=spec.scenario,
        bulge_apex_longitude_rad=float(spec.options.get("bulge_apex_longitude_rad", math.nan)),
        max_tension_N=float(np.max(series["tension_N"])) if finite else math.inf,
        series=recorded,
        **({k: planner[k] for k in PLANNER_STATISTICS} if planner is not None else {}),
    )


def is_recurrent(agent: Predictor) -> bool:
    """Whether ``agent`` acts through a recurrent policy (RecurrentPPO, directly or as a residual's policy),
    whose state :func:`run_episodes` does not carry per row."""
    policy = getattr(agent, "policy", agent)
    return "ppo_lstm" in (getattr(agent, "algorithm", None), getattr(policy, "algorithm", None))


def run_episodes(
    env_kwargs: dict[str, Any], agent: Predictor, specs: Sequence[EpisodeSpec], batch_size: int = BATCH_SIZE
) -> list[EpisodeResult]:
    """:func:`run_episode` for every spec of ``specs`` (all made with ``env_kwargs``), in lockstep: blocks of
    ``batch_size`` episodes advance together, one ``agent.predict`` on their observations and one batched
    physics step (:class:`~tether_env.envs.vector.TetherBatch`) per period.

    Every block is padded to ``batch_size`` rows and the agent always sees all of them (an ended episode's row
    is held at zeros), so that a policy's batched arithmetic, whose last bits depend on the batch's shape
    (PyTorch's linear layers do), sees the same shape whatever else is in the block: an episode's metrics do
    not depend on the other episodes of its block. Recurrent agents (:func:`is_recurrent`) run episode by
    episode through :func:`run_episode`.
    """
    specs = list(specs)
    if is_recurrent(agent):
        env = gym.make(ENV_ID, max_episode_steps=-1, **env_kwargs)  # the task ends its own episodes
        try:
            return [run_episode(env, agent, spec) for spec in specs]
        finally:
            env.close()
    check_range("batch_size", batch_size, 1, 1e6)
    task = AtmoTetherTask(AtmoTetherConfig.from_kwargs(**env_kwargs))
    out = []
    for first in range(0, len(specs), batch_size):
        out += _run_block(task, agent, specs[first : first + batch_size], int(batch_size))
    return out


def _run_block(task: AtmoTetherTask, agent: Predictor, specs: list[EpisodeSpec], rows: int) -> list[EpisodeResult]:
    """Up to ``rows`` episodes of ``task`` in one :class:`TetherBatch` of ``rows`` (the rest padding)."""
    n = len(specs)
    batch = TetherBatch(rows, task)
    padded = specs + [specs[0]] * (rows - n)  # padding rows start as the first episode, and never step
    batch.seed([spec.seed for spec in padded])
    for i, spec in enumerate(padded):
        batch.reset_one(i, spec.options or None)
    keys = ("time_s", "altitude_error_km", "theta_p_rad", "tension_N")
    store = {key: np.empty((task.max_steps + 1, rows)) for key in (*keys, "lambda_applied")}

    def record(k: int) -> None:
        info = batch.info_arrays()
        for key, values in store.items():
            values[k] = info[key]

    record(0)
    active = np.arange(rows) < n
    totals = np.zeros(rows)
    ends = np.zeros(rows, dtype=np.int64)
    start = np.ones(rows, dtype=bool)
    state = None
    k = 0
    while active.any():
        obs = np.where(active[:, None], batch.obs, np.float32(0.0))
        action, state = agent.predict(obs, state=state, episode_start=start, deterministic=True)
        start = np.zeros(rows, dtype=bool)
        command = np.where(active, np.asarray(action, dtype=np.float64).reshape(rows), 0.0)
        batch.step(batch.validated_actions(command), active)
        totals[active] += batch.rewards[active]
        k += 1
        record(k)
        ended = active & (batch.terminated() | batch.truncated())
        ends[ended] = k
        active &= ~ended
    results = []
    for i, spec in enumerate(specs):
        steps = int(ends[i])
        terminated = batch.codes[i] != kernels.RUNNING
        results.append(
            episode_result(
                spec,
                task.lam_eq,
                task.control_period_s,
                float(totals[i]),
                kernels.REASONS[batch.codes[i]] if terminated else "",
                {key: np.ascontiguousarray(store[key][: steps + 1, i]) for key in keys},
                np.ascontiguousarray(store["lambda_applied"][1 : steps + 1, i]),
                agent.episode_statistics(i) if isinstance(agent, PlannerStatistics) else None,
            )
        )
    return results


def mean_ci95(values: Sequence[float]) -> tuple[float, float, float]:
    """Mean and its 95% Student-t confidence interval (NaN bounds for fewer than two values)."""
    x = np.asarray(values, dtype=float)
    mean = float(np.mean(x))
    if x.size < 2:
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.975, x.size - 1) * np.std(x, ddof=1) / math.sqrt(x.size))
    return mean, mean - half, mean + half


def _finite_mean_max(values: Sequence[float]) -> tuple[float, float]:
    finite = [v for v in values if math.isfinite(v)]
    return (float(np.mean(finite)), float(np.max(finite))) if finite else (math.nan, math.nan)


def phase_bins(episodes: Sequence[EpisodeResult], n_bins: int = PHASE_BINS) -> list[dict[str, Any]]:
    """Success rate, mean return and mean residual of the episodes in each of ``n_bins`` equal bins of the
    bulge apex phase (episodes without a set phase are left out)."""
    width = 2.0 * math.pi / n_bins
    bins = []
    for k in range(n_bins):
        mine = [e for e in episodes if k * width <= e.bulge_apex_longitude_rad < (k + 1) * width]
        residual, _ = _finite_mean_max([e.residual_altitude_oscillation_km for e in mine])
        bins.append(
            {
                "phase_rad": [k * width, (k + 1) * width],
                "n_episodes": len(mine),
                "success_rate": float(np.mean([e.success for e in mine])) if mine else math.nan,
                "mean_return": float(np.mean([e.episode_return for e in mine])) if mine else math.nan,
                "residual_altitude_oscillation_km": residual,
            }
        )
    return bins


def _split_scenarios(episodes: Sequence[EpisodeResult]) -> tuple[list[EpisodeResult], list[EpisodeResult]]:
    """A suite's distribution episodes, and the named-scenario episodes its spec reports apart (the orbit
    suite's paper-fig11)."""

    def is_named(e: EpisodeResult) -> bool:
        suite = SUITE_SPECS.get(base_suite(e.suite))
        return suite is not None and suite.scenarios_apart and bool(e.scenario)

    return [e for e in episodes if not is_named(e)], [e for e in episodes if is_named(e)]


def aggregate(episodes: Sequence[EpisodeResult]) -> dict[str, Any]:
    """The suite metrics of one agent's episodes (see the module docstring). In the orbit suite the named
    scenario's episode is reported on its own (``paper-fig11``) and the phase bins are added."""
    episodes, scenario = _split_scenarios(episodes)
    returns = [e.episode_return for e in episodes]
    mean, lo, hi = mean_ci95(returns)
    settling = [e.settling_time_s for e in episodes if math.isfinite(e.settling_time_s)]
    residual_mean, residual_max = _finite_mean_max([e.residual_altitude_oscillation_km for e in episodes])
    extra: dict[str, Any] = {}
    if any(math.isfinite(e.bulge_apex_longitude_rad) for e in episodes):
        bins = phase_bins(episodes)
        extra["phase_bins"] = bins
        extra["worst_phase_bin"] = min(bins, key=lambda b: (b["success_rate"], b["mean_return"]))
    for e in scenario:
        row = e.row()
        extra[e.scenario] = {
            k: row[k]
            for k in (
                "return",
                "success",
                "termination",
                "settling_time_s",
                "max_altitude_error_km",
                "residual_altitude_oscillation_km",
            )
        }
    if any(math.isfinite(e.solve_time_median_ms) for e in episodes):
        extra["planner"] = planner_summary(episodes)
    return {
        "n_episodes": len(episodes),
        "success_rate": float(np.mean([e.success for e in episodes])),
        "mean_return": mean,
        "mean_return_ci95": [lo, hi],
        "rms_altitude_error_km": float(np.mean([e.rms_altitude_error_km for e in episodes])),
        "max_altitude_error_km": float(np.max([e.max_altitude_error_km for e in episodes])),
        "settling_time_s": float(np.median(settling)) if settling else math.nan,
        "settled_fraction": len(settling) / len(episodes),
        "lambda_squared_integral": float(np.mean([e.lambda_squared_integral for e in episodes])),
        "saturation_fraction": float(np.mean([e.saturation_fraction for e in episodes])),
        "residual_altitude_oscillation_km": residual_mean,
        "max_residual_altitude_oscillation_km": residual_max,
        "max_tension_N": float(np.max([e.max_tension_N for e in episodes])),
        "over_strength_fraction": float(np.mean([e.max_tension_N > TETHER_STRENGTH_N for e in episodes])),
        "terminations": {
            reason: sum(e.termination == reason for e in episodes)
            for reason in sorted({e.termination for e in episodes if e.termination})
        },
        **extra,
    }


def planner_summary(episodes: Sequence[EpisodeResult]) -> dict[str, float]:
    """A planner's solve times over a suite's episodes: the median of the episodes' medians, the largest of
    their 99th percentiles and of their largest times, ms, and the failed solves in all."""
    solved = [e for e in episodes if math.isfinite(e.solve_time_median_ms)]
    return {
        "solve_time_median_ms": float(np.median([e.solve_time_median_ms for e in solved])),
        "solve_time_p99_ms_worst_episode": float(np.max([e.solve_time_p99_ms for e in solved])),
        "solve_time_max_ms": float(np.max([e.solve_time_max_ms for e in solved])),
        "planner_failures": int(sum(e.planner_failures for e in episodes)),
    }


def paired_difference(episodes: Sequence[EpisodeResult], reference: Sequence[EpisodeResult]) -> dict[str, Any]:
    """Mean paired return difference (agent - reference) with its 95% t-interval, episode by episode."""
    ref = {e.episode: e.episode_return for e in _split_scenarios(reference)[0]}
    diffs = [e.episode_return - ref[e.episode] for e in _split_scenarios(episodes)[0]]
    mean, lo, hi = mean_ci95(diffs)
    return {"mean": mean, "ci95": [lo, hi]}


def normalized_score(mean_return: float, zero: float, hundred: float) -> float:
    """``100 (R - R_0) / (R_100 - R_0)``: 0 for the baseline's mean return ``zero`` (the constant-trim policy),
    100 for the reference's ``hundred`` (the LQR), as offline-RL benchmarks normalise between a random and an
    expert policy; NaN when the two anchors coincide."""
    span = hundred - zero
    if not math.isfinite(span) or abs(span) < 1e-12:
        return math.nan
    return 100.0 * (mean_return - zero) / span
