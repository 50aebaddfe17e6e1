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
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from scipy import stats

import tether_env  # noqa: F401  (registers AtmoTether-v0)
from tether_env.physics.params import TetherModel

SUITES = ("paper", "nominal", "stress")
SETTLED_KM = 1.0
NOMINAL_EPISODES = 100
STRESS_EPISODES = 100


@dataclass(frozen=True)
class EpisodeSpec:
    """One episode: where it belongs, how to make its environment, and how to reset it."""

    suite: str
    index: int
    env_kwargs: dict[str, Any]
    seed: int
    options: dict[str, Any] = field(default_factory=dict)
    record: bool = False  # keep the time series (the paper scenarios are plotted)


def suite_episodes(suite: str, seed: int, n_episodes: int | None = None) -> list[EpisodeSpec]:
    """The episodes of ``suite`` for master ``seed``; ``n_episodes`` overrides the default count."""
    if suite not in SUITES:
        raise ValueError(f"suite = {suite!r} is not one of {SUITES}")
    if n_episodes is not None and n_episodes < 1:
        raise ValueError(f"n_episodes = {n_episodes!r} is outside the allowed range [1, inf)")
    if suite == "paper":
        return [
            EpisodeSpec("paper", i, {"scenario": name}, seed, record=True)
            for i, name in enumerate(("paper-fig10", "paper-fig11"))
        ]
    root = np.random.SeedSequence([seed, SUITES.index(suite)])
    n = n_episodes or (NOMINAL_EPISODES if suite == "nominal" else STRESS_EPISODES)
    seeds = [int(s.generate_state(1)[0]) for s in root.spawn(n)]
    if suite == "nominal":
        return [EpisodeSpec("nominal", i, {}, s) for i, s in enumerate(seeds)]
    rng = np.random.default_rng(root.spawn(1)[0].generate_state(4))
    nominal = TetherModel().system
    specs = []
    for i, s in enumerate(seeds):
        options = {
            "bulge_amplitude": float(rng.uniform(0.0, 0.4)),
            "plant_overrides": {
                "density_scale": float(rng.uniform(0.7, 1.3)),
                "r_cp": float(nominal.r_cp * rng.uniform(0.85, 1.15)),
                "I_p": float(nominal.I_p * rng.uniform(0.85, 1.15)),
            },
        }
        specs.append(EpisodeSpec("stress", i, {"altitude_offset_km": 20.0}, s, options))
    return specs


Predictor = Any  # anything with SB3's predict(obs, state, episode_start, deterministic) -> (action, state)
AgentFactory = Callable[[gym.Env], Predictor]


def run_episode(env: gym.Env, agent: Predictor, spec: EpisodeSpec) -> dict[str, Any]:
    """Run ``agent`` for one episode of ``spec`` on ``env`` (made with ``spec.env_kwargs``).

    Returns the episode's metrics and, if ``spec.record``, its time series under ``"series"``.
    """
    base = env.unwrapped
    lam_eq = base.equilibrium.lam
    dt = base.control_period_s
    obs, info = env.reset(seed=spec.seed, options=spec.options or None)
    errors, lams, times, attitudes = [info["altitude_error_km"]], [], [info["time_s"]], [info["theta_p_rad"]]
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
        if terminated or truncated:
            break
    err = np.asarray(errors)
    lam = np.asarray(lams)
    outside = np.flatnonzero(np.abs(err) > SETTLED_KM)
    settled = not terminated and abs(err[-1]) <= SETTLED_KM
    settling = (times[outside[-1] + 1] if outside.size else 0.0) if settled else math.nan
    result = {
        "suite": spec.suite,
        "episode": spec.index,
        "seed": spec.seed,
        "return": float(total),
        "steps": len(lam),
        "terminated": bool(terminated),
        "termination": info.get("termination", ""),
        "success": bool(settled),
        "rms_altitude_error_km": float(np.sqrt(np.mean(err**2))) if np.all(np.isfinite(err)) else math.inf,
        "max_altitude_error_km": float(np.max(np.abs(err))) if np.all(np.isfinite(err)) else math.inf,
        "settling_time_s": float(settling),
        "lambda_squared_integral": float(np.sum((lam - lam_eq) ** 2) * dt),
        "saturation_fraction": float(np.mean(np.abs(lam) >= 1.0 - 1e-9)),
        "initial_altitude_error_km": float(err[0]),
    }
    if spec.record:
        result["series"] = {
            "time_s": times,
            "altitude_error_km": errors,
            "lambda": [lam_eq, *lams],
            "theta_p_deg": list(np.degrees(attitudes)),
        }
    return result


def mean_ci95(values: Sequence[float]) -> tuple[float, float, float]:
    """Mean and its 95% Student-t confidence interval (NaN bounds for fewer than two values)."""
    x = np.asarray(values, dtype=float)
    mean = float(np.mean(x))
    if x.size < 2:
        return mean, math.nan, math.nan
    half = float(stats.t.ppf(0.975, x.size - 1) * np.std(x, ddof=1) / math.sqrt(x.size))
    return mean, mean - half, mean + half


def aggregate(episodes: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The suite metrics of one agent's episodes (see the module docstring)."""
    returns = [e["return"] for e in episodes]
    mean, lo, hi = mean_ci95(returns)
    settling = [e["settling_time_s"] for e in episodes if math.isfinite(e["settling_time_s"])]
    return {
        "n_episodes": len(episodes),
        "success_rate": float(np.mean([e["success"] for e in episodes])),
        "mean_return": mean,
        "mean_return_ci95": [lo, hi],
        "rms_altitude_error_km": float(np.mean([e["rms_altitude_error_km"] for e in episodes])),
        "max_altitude_error_km": float(np.max([e["max_altitude_error_km"] for e in episodes])),
        "settling_time_s": float(np.median(settling)) if settling else math.nan,
        "settled_fraction": len(settling) / len(episodes),
        "lambda_squared_integral": float(np.mean([e["lambda_squared_integral"] for e in episodes])),
        "saturation_fraction": float(np.mean([e["saturation_fraction"] for e in episodes])),
        "terminations": {
            reason: sum(e["termination"] == reason for e in episodes)
            for reason in sorted({e["termination"] for e in episodes if e["termination"]})
        },
    }


def paired_difference(episodes: Sequence[dict[str, Any]], reference: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Mean paired return difference (agent - reference) with its 95% t-interval, episode by episode."""
    ref = {e["episode"]: e["return"] for e in reference}
    diffs = [e["return"] - ref[e["episode"]] for e in episodes]
    mean, lo, hi = mean_ci95(diffs)
    return {"mean": mean, "ci95": [lo, hi]}
