"""Is there a lambda history that holds the probe? A trajectory optimisation over a whole episode.

The question of ``docs/orbit.md``: with the orbiter's thrust held (the paper's case), can any lambda history
keep the tether taut and the probe within +/-1 km through a whole orbit, at the bulge phases where the
reference LQR loses it? The search is over a correction added to the reference agent's command, so the
plate loop keeps the fast dynamics stable and the optimiser only has to shape the slow motion:

    lambda_k = slew_limit(LQR(obs_k) + c(t_k)),    c piecewise linear through ``n_knots`` values in [-0.5, 0.5],

with the bulge (amplitude and phase) known in advance, as in an open-loop plan. The objective is the mean
over the episode of ``min(dh^2, dh_max^2)`` (km^2), the recovery window weighted by 0.1, and every step after
a termination counted at the failure bound ``dh_max`` (the environment's ``max_altitude_error_km``), so that
surviving longer always lowers it. Powell's method (derivative-free: the objective is piecewise smooth, with
jumps where an episode ends) starts from no correction.

A found history is a proof that one exists (for that episode, under this actuator model); an optimiser that
finds none is evidence, not proof, that none does.

:mod:`agents.workbench.plan_search` searches the same family of plans by CMA-ES with the candidates batched
(the oracle's ``--method search``), and answers more (docs/orbit.md); this search stays for the table and the
figure of docs/orbit.md that it produced.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from agents.controllers.lqr import LQRAgent
from agents.workbench.evaluation import run_episode
from agents.workbench.runner import parallel_map
from agents.workbench.suites import EpisodeSpec
from tether_env import ENV_ID
from tether_env.envs.atmotether import RECOVERY_S
from tether_env.envs.observation import slew_limited
from tether_env.physics.params import check_range

CORRECTION_BOUND = 0.5
_RECOVERY_WEIGHT = 0.1


@dataclass(frozen=True)
class Trajectory:
    """One closed-loop episode: times (n,) s, altitude error (n,) km, lambda applied (n,), tension (n,) N."""

    time_s: NDArray[np.float64]
    altitude_error_km: NDArray[np.float64]
    lam: NDArray[np.float64]
    tension_N: NDArray[np.float64]
    termination: str

    def max_error_after_recovery_km(self) -> float:
        """Largest |dh| after the recovery window, km (NaN if the episode ended before it)."""
        late = np.abs(self.altitude_error_km[self.time_s >= RECOVERY_S])
        return float(late.max()) if late.size else float("nan")


@dataclass(frozen=True)
class FeasibilityResult:
    """The reference episode and the optimised one (``episodes``), the correction (its knots, s, and values)
    and the search: the two objectives (reference, optimised), the episodes it ran and its wall time, s."""

    episodes: tuple[Trajectory, Trajectory]
    knots_s: NDArray[np.float64]
    correction: NDArray[np.float64]
    objectives: tuple[float, float]
    evaluations: int
    wall_s: float

    @property
    def reference(self) -> Trajectory:
        return self.episodes[0]

    @property
    def optimised(self) -> Trajectory:
        return self.episodes[1]

    def summary(self) -> dict[str, Any]:
        """The numbers ``docs/orbit.md`` reports, as plain JSON types."""
        return {
            "reference_termination": self.reference.termination,
            "reference_end_s": float(self.reference.time_s[-1]),
            "optimised_termination": self.optimised.termination,
            "optimised_end_s": float(self.optimised.time_s[-1]),
            "optimised_max_error_after_recovery_km": self.optimised.max_error_after_recovery_km(),
            "optimised_min_tension_N": float(self.optimised.tension_N.min()),
            "optimised_lambda_range": [float(self.optimised.lam.min()), float(self.optimised.lam.max())],
            "objective_reference": self.objectives[0],
            "objective_optimised": self.objectives[1],
            "evaluations": self.evaluations,
            "wall_s": self.wall_s,
            "correction": self.correction.tolist(),
        }


class CorrectedAgent:
    """The reference agent with a known correction ``c(t)`` (piecewise linear through ``knots_s``) added to its
    command before its slew limit; SB3's ``predict``, for one environment or a batch.

    ``correction`` is (n_knots,), one correction for every row, or (rows, n_knots), one per row of a batch
    (a population of candidates on copies of one episode). Each row's clock restarts where ``episode_start``
    says so; the clock is the agent's, so a row must step once per control period from its reset.
    """

    def __init__(self, agent: LQRAgent, knots_s: NDArray, correction: NDArray) -> None:
        self.agent, self.knots_s = agent, np.asarray(knots_s, dtype=float)
        self.correction = np.asarray(correction, dtype=float)
        if self.correction.shape[-1] != self.knots_s.size or self.correction.ndim > 2:
            raise ValueError(
                f"correction must have shape ({self.knots_s.size},) or (rows, {self.knots_s.size}) for "
                f"{self.knots_s.size} knots, got {self.correction.shape}"
            )
        self._time_s: NDArray[np.float64] = np.zeros(1)

    def extra(self, time_s: NDArray[np.float64]) -> NDArray[np.float64]:
        """The correction at each row's time (rows,), piecewise linear, held at the end knots."""
        c = np.broadcast_to(self.correction, (time_s.size, self.knots_s.size))
        j = np.clip(np.searchsorted(self.knots_s, time_s, side="right") - 1, 0, self.knots_s.size - 2)
        left, right = self.knots_s[j], self.knots_s[j + 1]
        w = np.clip((time_s - left) / (right - left), 0.0, 1.0)
        rows = np.arange(time_s.size)
        return (1.0 - w) * c[rows, j] + w * c[rows, j + 1]

    def predict(
        self, observation: NDArray, state: Any = None, episode_start: NDArray | None = None, deterministic: bool = True
    ) -> tuple[NDArray[np.float32], Any]:
        obs = np.asarray(observation)
        rows = obs.shape[0] if obs.ndim == 2 else 1
        if self._time_s.size != rows:
            self._time_s = np.zeros(rows)
        if episode_start is not None:
            self._time_s = np.where(np.asarray(episode_start, dtype=bool).reshape(-1), 0.0, self._time_s)
        extra = self.extra(self._time_s)
        self._time_s = self._time_s + self.agent.control_period_s
        command = self.agent.command(obs) + (extra[:, None] if obs.ndim == 2 else extra)
        return slew_limited(command, obs, self.agent.max_step), state


def run_with_correction(
    env: gym.Env, agent: LQRAgent, seed: int, options: dict[str, Any], knots_s: NDArray, correction: NDArray
) -> Trajectory:
    """The episode of ``seed`` and reset ``options`` with ``correction`` (at ``knots_s``) added to the agent's
    command before its slew limit (the per-step values, without the initial state)."""
    spec = EpisodeSpec("orbit", 0, {}, seed, options, record=True)
    result = run_episode(env, CorrectedAgent(agent, knots_s, correction), spec)
    series = {k: np.asarray(v[1:], dtype=float) for k, v in (result.series or {}).items()}
    return Trajectory(
        series["time_s"], series["altitude_error_km"], series["lambda"], series["tension_N"], result.termination
    )


def objective(trajectory: Trajectory, max_steps: int, max_error_km: float) -> float:
    """Mean of ``min(dh^2, dh_max^2)`` over ``max_steps`` steps, km^2 (see the module docstring)."""
    squared = np.minimum(trajectory.altitude_error_km**2, max_error_km**2)
    weight = np.where(trajectory.time_s < RECOVERY_S, _RECOVERY_WEIGHT, 1.0)
    missing = max_steps - trajectory.time_s.size
    return float((np.sum(weight * squared) + missing * max_error_km**2) / max_steps)


def optimise_correction(
    seed: int,
    options: dict[str, Any],
    env_kwargs: dict[str, Any] | None = None,
    n_knots: int = 16,
    max_evaluations: int = 800,
) -> FeasibilityResult:
    """Search a lambda correction for one episode (see the module docstring).

    Parameters
    ----------
    seed, options
        The episode (``env.reset(seed=seed, options=options)``).
    env_kwargs
        Keywords of ``gym.make("AtmoTether-v0")``, e.g. ``{"thrust_law": "held"}``.
    n_knots
        The correction's knots, evenly spaced over the episode, in [2, 200].
    max_evaluations
        Episodes the optimiser may run, in [1, 1e6] (each is a whole episode; the time one takes: docs/orbit.md).

    Returns
    -------
    FeasibilityResult
        The reference and the optimised episode, the knots and the correction found, their objectives, the
        evaluations run and the wall-clock time.

    Raises
    ------
    ValueError
        If ``n_knots`` or ``max_evaluations`` is outside its range.
    """
    check_range("n_knots", n_knots, 2, 200)
    check_range("max_evaluations", max_evaluations, 1, 1e6)
    start = time.perf_counter()
    env = gym.make(ENV_ID, **(env_kwargs or {}))
    agent = LQRAgent(env)
    task = env.unwrapped.task
    knots = np.linspace(0.0, task.episode_duration_s, int(n_knots))
    max_error_km = task.max_error_m / 1e3
    evaluations = 0

    def cost(c: NDArray) -> float:
        nonlocal evaluations
        evaluations += 1
        trajectory = run_with_correction(
            env, agent, seed, options, knots, np.clip(c, -CORRECTION_BOUND, CORRECTION_BOUND)
        )
        return objective(trajectory, task.max_steps, max_error_km)

    zero = np.zeros(knots.size)
    reference = run_with_correction(env, agent, seed, options, knots, zero)
    found = minimize(cost, zero, method="Powell", options={"maxfev": int(max_evaluations), "xtol": 1e-3, "ftol": 1e-4})
    best = np.clip(found.x, -CORRECTION_BOUND, CORRECTION_BOUND)
    optimised = run_with_correction(env, agent, seed, options, knots, best)
    env.close()
    return FeasibilityResult(
        episodes=(reference, optimised),
        knots_s=knots,
        correction=best,
        objectives=(
            objective(reference, task.max_steps, max_error_km),
            objective(optimised, task.max_steps, max_error_km),
        ),
        evaluations=evaluations,
        wall_s=time.perf_counter() - start,
    )


@dataclass(frozen=True)
class Case:
    """One episode the reference agent loses: its seed, reset options, how it ended and where it started."""

    seed: int
    options: dict[str, Any]
    termination: str
    initial_altitude_error_km: float


def failing_cases(thrust_law: str, seed: int, workers: int) -> list[Case]:
    """The orbit suite's episodes (master ``seed``) that the reference LQR loses with ``thrust_law``, in the
    order of their bulge apex phase (the suite runs on :mod:`agents.workbench.runner`)."""
    from agents.workbench.runner import plan_evaluation, run_evaluation

    plan = plan_evaluation(["lqr"], ["orbit"], seed, workers=workers, thrust_law=thrust_law, anchors=False)
    options = {spec.seed: spec.options for spec in plan.specs if not spec.scenario}
    lost = [e for e in run_evaluation(plan).episodes if e.terminated and not e.scenario]
    lost.sort(key=lambda e: e.bulge_apex_longitude_rad)
    return [Case(e.seed, options[e.seed], e.termination, e.initial_altitude_error_km) for e in lost]


def _optimise_worker(job: tuple[Case, dict[str, Any], int, int]) -> FeasibilityResult:
    case, env_kwargs, n_knots, max_evaluations = job
    return optimise_correction(case.seed, case.options, env_kwargs, n_knots, max_evaluations)


def study(
    thrust_law: str, seed: int, n_cases: int, n_knots: int, max_evaluations: int, workers: int
) -> tuple[int, list[Case], list[FeasibilityResult]]:
    """Run the orbit suite with the reference LQR and ``thrust_law``, then optimise a correction for up to
    ``n_cases`` of the episodes it loses, spread evenly over their phases. Returns the number of episodes
    lost, the chosen cases and their results."""
    lost = failing_cases(thrust_law, seed, workers)
    if not lost:
        return 0, [], []
    picks = sorted({round(i * (len(lost) - 1) / max(n_cases - 1, 1)) for i in range(min(n_cases, len(lost)))})
    cases = [lost[i] for i in picks]
    jobs = [(c, {"thrust_law": thrust_law}, n_knots, max_evaluations) for c in cases]
    results = parallel_map(_optimise_worker, jobs, workers)
    return len(lost), cases, results


def plot_study(cases: list[Case], results: list[FeasibilityResult], path: str) -> None:
    """The reference and the optimised episodes, one column per case: altitude error, lambda, tension."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, len(cases), figsize=(4.2 * len(cases), 8), sharex=True, squeeze=False)
    for k, (case, result) in enumerate(zip(cases, results, strict=True)):
        phase = case.options["bulge_apex_longitude_rad"]
        for traj, style, label in ((result.reference, "C3", "reference LQR"), (result.optimised, "C0", "optimised")):
            hours = traj.time_s / 3600.0
            axes[0, k].plot(hours, traj.altitude_error_km, style, lw=1, label=label)
            axes[1, k].plot(hours, traj.lam, style, lw=0.8)
            axes[2, k].plot(hours, traj.tension_N, style, lw=0.8)
        axes[0, k].axhspan(-1, 1, color="green", alpha=0.1)
        axes[0, k].set_ylim(-12, 12)
        axes[1, k].axhline(0.0, color="k", lw=0.5)
        axes[0, k].set_title(f"apex {phase:.2f} rad, start {case.initial_altitude_error_km:+.1f} km", fontsize=9)
        axes[2, k].set_xlabel("time (h)")
    axes[0, 0].set_ylabel("altitude error (km)")
    axes[1, 0].set_ylabel("lambda applied")
    axes[2, 0].set_ylabel("tension (N)")
    axes[0, 0].legend(fontsize=8)
    for a in axes.ravel():
        a.grid(alpha=0.3)
    fig.suptitle("Thrust held: episodes the reference LQR loses, and the lambda histories the optimisation finds")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
