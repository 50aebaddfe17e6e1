"""The trajectory-optimisation oracle: the best lambda history for one episode, known in advance.

What the best controller that knows the plant could do on an episode of a suite: the same start, plant
(density scale, r_cp, I_p), bulge (amplitude and apex) and thrust law, all known in advance, and the
controllers' actuator (lambda in [-1, 1], the LQR's and the NMPC's slew limit). Direct multiple shooting over
the whole episode, solved by IPOPT on its sparse structure:

* **Nodes**: the state after every control step, one shooting interval per step. The interval is the
  environment's step, its RK4 substeps on the episode's own packed parameters, by the CasADi twin of the
  physics (:mod:`tether_env.physics.symbolic`), compiled once with its Jacobian (the parameters stay an
  input, so one library serves every episode).
* **Controls**: lambda at knots every ``knot_steps`` control steps, linear between them, one value per step
  (what the environment applies), so that a plan is a command sequence the environment takes as it is.
* **Objective**: the sum over steps of ``w(t) [ (dh / 1 km)^2 / 2 + 0.1 (lambda - lambda_eq)^2 ]``, the
  reward's second-order expansion (``exp(-dh^2/2) ~ 1 - dh^2/2``), with ``w = 0.1`` in the recovery window
  (``RECOVERY_S``) and 1 after it: the squared altitude error after the recovery, with the control's cost.
* **Constraints**: lambda in [-1, 1]; the slew limit ``slew_per_s`` (from lambda_eq at the reset, as the
  controllers'); the tension after every step at or above ``tension_floor_N``; ``|theta_p| <=
  attitude_bound_rad`` and ``|dh| <= altitude_bound_km`` at every node: inside the environment's termination
  rules, with a margin.
* **Solver**: IPOPT (MUMPS) with its limited-memory quasi-Newton Hessian (the exact Hessian and the
  objective's alone, a constrained Gauss-Newton, were measured against it: docs/orbit.md), the variables
  scaled about the initial guess (:data:`NODE_SCALE`), within an iteration budget. The guess is the
  reference LQR's closed loop on the same episode (after the LQR loses the tether, the bulge's periodic
  steady state of the linear model).

The plan found is replayed, open loop, on the environment itself
(:func:`agents.workbench.evaluation.run_episode`): the replay's metrics are the oracle's, in the same form as
any agent's, so that an oracle row pairs with the suite's other rows episode by episode. A plan that holds the
episode proves that one exists (for this actuator); a solve that ends infeasible, or at its iteration budget,
is evidence, not proof, that none does, and a plan from a solve stopped at its budget is a lower bound on what
the best plan scores.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import multiprocessing
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg
from gymnasium.utils import seeding
from numpy.typing import NDArray

from agents.controllers.lqr import LQRAgent
from agents.controllers.nmpc import DEFAULT_CACHE, _casadi, compiled
from agents.workbench.evaluation import EpisodeResult, run_episode
from agents.workbench.plan_search import SearchSettings
from agents.workbench.runner import as_finished
from agents.workbench.suites import EpisodeSpec
from tether_env import ENV_ID
from tether_env.analysis.lqr import FAST_STATES, SLOW_STATES
from tether_env.envs import kernels
from tether_env.envs.atmotether import RECOVERY_S, AtmoTetherConfig, AtmoTetherTask
from tether_env.envs.observation import OBSERVATION_SCALE, STATE_BOUND
from tether_env.physics.core import P_BULGE_PHI, P_EXACT_TETHER_DRAG, P_N_QUAD, P_THRUST_LAW
from tether_env.physics.params import check_integer, check_range
from tether_env.physics.state import LAMBDA, N_LINEAR_STATE, N_STATE, PHI, THETA_P, R
from tether_env.physics.thrust import ThrustLaw

log = logging.getLogger(__name__)

#: The reward's weight on (lambda - lambda_eq)^2 (``tether_env.envs.kernels.LAMBDA_COST``).
_LAMBDA_WEIGHT = kernels.LAMBDA_COST
#: The objective's weight in the recovery window (1 after it).
RECOVERY_WEIGHT = 0.1
#: Scales of the node variables about the initial guess (the state's units, ``physics.state``): 1 km, the
#: angles 0.05 and 0.1 rad, 5 m/s, the rates 4e-6, 1e-4 and 0.1 rad/s, 1e-3 rad of longitude; the shooting
#: defects are divided by the same, so that IPOPT sees variables and constraints of order one.
NODE_SCALE = (1e3, 0.05, 0.1, 5.0, 4e-6, 1e-4, 0.1, 1e-3)
#: The tension constraint's scale, N.
TENSION_SCALE_N = 100.0


@dataclass(frozen=True)
class OracleSettings:
    """The oracle's problem and solver.

    Parameters
    ----------
    knot_steps
        Control steps between lambda knots, an integer in [1, 100] (4: a knot every 2 s).
    slew_per_s
        Largest change of lambda per second, > 0 (the LQR's and the NMPC's 0.1).
    tension_floor_N
        Lower bound on the tension after every step, N, >= 0 (the NMPC's 20).
    attitude_bound_rad
        Bound on |theta_p| at every node, rad, in (0, pi/2) (the environment ends an episode at pi/2).
    altitude_bound_km
        Bound on |dh| at every node, km, > 0 (the environment's default end is 40 km).
    max_iterations
        IPOPT's iteration limit, an integer in [1, 10000].
    tolerance
        IPOPT's convergence tolerance, in (0, 1).
    jit
        Compile the step and its Jacobian with gcc (cached on disk, about a minute the first time); False:
        CasADi's virtual machine (no compiler; for short episodes).
    """

    knot_steps: int = 4
    slew_per_s: float = 0.1
    tension_floor_N: float = 20.0
    attitude_bound_rad: float = 1.2
    altitude_bound_km: float = 39.0
    max_iterations: int = 400
    tolerance: float = 1e-6
    jit: bool = True

    def __post_init__(self) -> None:
        check_integer("knot_steps", self.knot_steps, 1, 100)
        check_integer("max_iterations", self.max_iterations, 1, 10000)
        check_range("slew_per_s", self.slew_per_s, 0.0, low_open=True)
        check_range("tension_floor_N", self.tension_floor_N, 0.0)
        check_range("attitude_bound_rad", self.attitude_bound_rad, 0.0, math.pi / 2, low_open=True, high_open=True)
        check_range("altitude_bound_km", self.altitude_bound_km, 0.0, low_open=True)
        check_range("tolerance", self.tolerance, 0.0, 1.0, low_open=True, high_open=True)


@dataclass(frozen=True)
class OracleResult:
    """One episode's oracle: the replayed episode and the solve.

    Attributes
    ----------
    spec
        The episode solved.
    episode
        The plan replayed on the environment: its metrics (``agent = "oracle"``), series recorded.
    lam
        The plan's lambda at every step, (steps,).
    plan_altitude_error_km
        The plan's dh after every step, (steps,), km.
    status, iterations, wall_s
        IPOPT's return status, its iterations and the wall time of the whole oracle (guess, solve, replay), s.
    objective, guess_objective
        The objective of the plan and of the initial guess (the LQR's history where it held).
    replay_deviation_km
        The largest |dh| difference between the plan and its replay over the steps the replay ran, km (NaN
        for the plan search, whose plan is its closed loop: the replay is the plan).
    method
        ``"shooting"`` (this module's IPOPT solve) or ``"search"`` (:mod:`agents.workbench.plan_search`, for
        which ``status`` is why the search stopped, ``iterations`` its generations and the objectives minus
        the returns).
    details
        The method's own numbers (the search's evaluations, knots, correction and best return per generation).
    """

    spec: EpisodeSpec
    episode: EpisodeResult
    lam: NDArray[np.float64]
    plan_altitude_error_km: NDArray[np.float64]
    status: str
    iterations: int
    wall_s: float
    objective: float
    guess_objective: float
    replay_deviation_km: float
    method: str = "shooting"
    details: Mapping[str, Any] = dataclasses.field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """The solve's numbers, as plain JSON types."""
        return {
            "method": self.method,
            **self.details,
            "status": self.status,
            "iterations": self.iterations,
            "wall_s": self.wall_s,
            "objective": self.objective,
            "guess_objective": self.guess_objective,
            "replay_deviation_km": self.replay_deviation_km,
            "lambda_range": [float(self.lam.min()), float(self.lam.max())],
        }


def lqr_law(lqr: LQRAgent, x: Any, apex: Any) -> Any:
    """The reference LQR's command before its saturation and slew limit, as a CasADi expression of the state
    ``x`` (8) and the bulge apex: :meth:`agents.controllers.lqr.LQRAgent.command` (the two-time-scale law of
    :class:`tether_env.analysis.lqr.SampledDesign` about the bulge's steady state), on the exact state rather
    than its float32 observation."""
    casadi = _casadi()
    design, regulator = lqr.design, lqr.regulator
    psi = x[PHI] - apex
    bulge = lqr.bulge_amplitude * casadi.vertcat(casadi.cos(psi), casadi.sin(psi))
    dx_ss = casadi.mtimes(casadi.DM(regulator.Pi), bulge)
    dlam_ss = casadi.dot(casadi.DM(regulator.Gamma), bulge)
    x_eq = lqr.equilibrium.x
    xn = (x[:N_LINEAR_STATE] - casadi.DM(x_eq[:N_LINEAR_STATE]) - dx_ss) / casadi.DM(design.linear_model.S)
    x_slow = casadi.vertcat(*[xn[i] for i in SLOW_STATES])
    x_fast = casadi.vertcat(*[xn[i] for i in FAST_STATES])
    u_slow = -casadi.dot(casadi.DM(design.K_slow), x_slow)
    u_slow = casadi.fmin(casadi.fmax(u_slow, -design.slow_limit), design.slow_limit)
    z_qs = casadi.mtimes(casadi.DM(design.quasi_static), casadi.vertcat(x_slow, u_slow))
    return float(lqr.equilibrium.lam) + dlam_ss + u_slow - casadi.dot(casadi.DM(design.K_fast), x_fast - z_qs)


#: The packed parameters that select a formula rather than enter one (the thrust law, the tether-drag model,
#: the quadrature's size): folded into the compiled step as constants, so that its expression keeps one branch.
STRUCTURAL_PARAMS = (P_THRUST_LAW, P_EXACT_TETHER_DRAG, P_N_QUAD)


def step_function(
    task: AtmoTetherTask,
    p: NDArray[np.float64],
    settings: OracleSettings,
    cache_dir: Path = DEFAULT_CACHE,
) -> Any:
    """``oracle_step(x (8), c (1), p) -> [x_next (8); tension; lambda]``: one control step of ``task`` (its RK4
    substeps, the thrust at the equilibrium's command) on packed parameters ``p`` with lambda the reference
    LQR's law (:func:`lqr_law`) plus the correction ``c``, compiled with its Jacobian in ``(x, c)`` (none in
    ``p``: the oracle's parameters are fixed). The entries :data:`STRUCTURAL_PARAMS` are those of the ``p``
    given (one library per thrust law and drag model); every other entry is an input. ``settings.jit=False``:
    the expression graph itself, evaluated by CasADi's virtual machine (no compiler, slower)."""
    casadi = _casadi()
    from tether_env.physics import symbolic

    n_quad = symbolic.n_quad_of(p)
    x = casadi.SX.sym("x", N_STATE)
    c = casadi.SX.sym("c", 1)
    p_in = casadi.SX.sym("p", symbolic.n_params(n_quad))
    p_used = casadi.vertcat(
        *[casadi.SX(float(p[i])) if i in STRUCTURAL_PARAMS else p_in[i] for i in range(p_in.numel())]
    )
    lam = lqr_law(LQRAgent(task, slew_per_s=settings.slew_per_s), x, p_used[P_BULGE_PHI]) + c
    u = casadi.vertcat(lam, float(task.equilibrium.u[1]), float(task.equilibrium.u[2]))
    x_next, tension = symbolic.rk4_step(x, u, p_used, task.substep_s, task.substeps, n_quad)
    out = casadi.vertcat(x_next, tension, lam)
    step = casadi.Function("oracle_step", [x, c, p_in], [out], ["x", "c", "p"], ["out"])
    if not settings.jit:
        return step
    o = casadi.SX.sym("o", out.numel())
    jac = casadi.Function(
        "jac_oracle_step",
        [x, c, p_in, o],
        [casadi.jacobian(out, x), casadi.jacobian(out, c), casadi.SX(out.numel(), p_in.numel())],
        ["x", "c", "p", "out_out"],
        ["jac_out_x", "jac_out_c", "jac_out_p"],
    )
    return compiled(step, Path(cache_dir), jacobian=jac)


def episode_start(task: AtmoTetherTask, seed: int, options: Mapping[str, Any] | None) -> Any:
    """The start (:class:`~tether_env.envs.atmotether.EpisodeStart`) of ``env.reset(seed=seed, options=options)``:
    the task's one reset, drawn from the generator Gymnasium seeds with ``seed``."""
    rng, _ = seeding.np_random(int(seed))
    return task.start(rng, dict(options) if options else None)


def knot_matrix(n_steps: int, knot_steps: int) -> sp.csr_matrix:
    """``A`` (n_steps, n_knots): lambda at every step from the knots, linear between knots ``knot_steps`` apart."""
    n_knots = -(-n_steps // knot_steps) + 1
    k = np.arange(n_steps)
    j, a = k // knot_steps, (k % knot_steps) / knot_steps
    rows = np.concatenate([k, k])
    cols = np.concatenate([j, j + 1])
    values = np.concatenate([1.0 - a, a])
    return sp.csr_matrix((values, (rows, cols)), shape=(n_steps, n_knots))


def lqr_guess(
    task: AtmoTetherTask, start: Any, settings: OracleSettings
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """The initial guess: the reference LQR's closed loop on the environment's own step from ``start``, the
    states after every step (steps, 8) and the lambda of every step (steps,), and the steps it held. After
    the LQR loses the tether the rest is the bulge's periodic steady state of the linear model at the advancing
    longitude (going on past the loss, the rigid model's states leave the range where its functions are finite,
    and IPOPT stops at its first iteration)."""
    lqr = LQRAgent(task, slew_per_s=settings.slew_per_s)
    n = task.max_steps
    xs = np.empty((n, N_STATE))
    lams = np.empty(n)
    x, u, p = start.x.copy(), start.u.copy(), start.p
    obs = start.observation.copy()
    work = np.empty((5, N_STATE))
    ended, finite = n, n
    for k in range(n):
        u[LAMBDA] = float(lqr.act(obs)[0])
        _, _, code, _ = kernels.step_single(
            x, u, p, task.substep_s, task.substeps, work, task.x_eq, OBSERVATION_SCALE, STATE_BOUND,
            task.lam_eq, task.max_error_m, obs,
        )  # fmt: skip
        if code != kernels.RUNNING:
            ended = finite = k
            break
        xs[k], lams[k] = x, u[LAMBDA]
    if finite < n:
        regulator = lqr.regulator
        t = (np.arange(finite, n) + 1) * task.control_period_s
        last = xs[finite - 1] if finite else start.x
        phi = last[PHI] + task.equilibrium.orbital_rate * (t - finite * task.control_period_s)
        apex = float(p[P_BULGE_PHI])
        dx, dlam = regulator.steady_state(float(start.bulge_amplitude), np.sin(phi - apex), np.cos(phi - apex))
        xs[finite:] = task.x_eq
        xs[finite:, :N_LINEAR_STATE] += dx
        xs[finite:, PHI] = phi
        lams[finite:] = np.clip(task.lam_eq + dlam, -1.0, 1.0)
    return xs, lams, ended


def _weights(task: AtmoTetherTask) -> NDArray[np.float64]:
    t = (np.arange(task.max_steps) + 1) * task.control_period_s
    return np.where(t < RECOVERY_S, RECOVERY_WEIGHT, 1.0)


def objective_value(task: AtmoTetherTask, xs: NDArray, lams: NDArray) -> float:
    """The oracle's objective (the module docstring) of states (steps, 8) and per-step lambdas (steps,)."""
    dh = (xs[:, R] - task.x_eq[R]) / 1e3
    return float(np.sum(_weights(task) * (0.5 * dh**2 + _LAMBDA_WEIGHT * (lams - task.lam_eq) ** 2)))


class PlanAgent:
    """A plan's lambda at every step, played back in order (SB3's ``predict``, one environment); after the
    plan's last step it holds its last value."""

    def __init__(self, lam: NDArray[np.float64]) -> None:
        self.lam = np.asarray(lam, dtype=float)
        self._k = 0

    def predict(
        self, observation: NDArray, state: Any = None, episode_start: NDArray | None = None, deterministic: bool = True
    ) -> tuple[NDArray[np.float32], Any]:
        if episode_start is not None and bool(np.asarray(episode_start).ravel()[0]):
            self._k = 0
        lam = self.lam[min(self._k, self.lam.size - 1)]
        self._k += 1
        return np.array([lam], dtype=np.float32), state


def solve_episode(
    spec: EpisodeSpec,
    settings: OracleSettings = OracleSettings(),
    cache_dir: Path = DEFAULT_CACHE,
    ipopt_options: Mapping[str, Any] | None = None,
) -> OracleResult:
    """The oracle of one episode (see the module docstring).

    Parameters
    ----------
    spec
        The episode: its environment keywords, seed and reset options (the thrust law held or bulge tracking).
    settings
        The problem and the solver.
    cache_dir
        Where the compiled step is kept.
    ipopt_options
        IPOPT options over the oracle's (e.g. ``{"print_level": 5}``).

    Returns
    -------
    OracleResult
        The plan replayed on the environment, and the solve's numbers.

    Raises
    ------
    ValueError
        For a station-keeping orbiter (its thrust is a state of the orbiter, outside the oracle's model).
    """
    casadi = _casadi()
    begin = time.perf_counter()
    task = AtmoTetherTask(AtmoTetherConfig.from_kwargs(**dict(spec.env_kwargs)))
    if task.thrust_law is ThrustLaw.STATION_KEEPING:
        raise ValueError("thrust_law = 'station_keeping' is outside the oracle's model: use 'held' or 'bulge_tracking'")
    start = episode_start(task, spec.seed, spec.options)
    p = np.asarray(start.p, dtype=float)
    step = step_function(task, p, settings, cache_dir)

    n = task.max_steps
    A = knot_matrix(n, settings.knot_steps)
    n_knots = A.shape[1]
    max_step = settings.slew_per_s * task.control_period_s
    w = _weights(task)

    # The initial guess, and the variables scaled about it: node k is x_k = guess_k + D z_k; the correction's
    # knots start where they give the guess's lambda (the LQR's saturation and slew limit, as corrections).
    xs, lams, _ = lqr_guess(task, start, settings)
    guess_objective = objective_value(task, xs, lams)
    x_in = np.vstack([start.x, xs[:-1]])
    feedback = np.asarray(step.map(n, "serial")(x_in.T, np.zeros((1, n)), p))[N_STATE + 1]
    knots0 = scipy.sparse.linalg.lsqr(A, lams - feedback, atol=1e-12, btol=1e-12)[0]
    D = np.asarray(NODE_SCALE)
    Z = casadi.MX.sym("Z", N_STATE, n)
    C = casadi.MX.sym("C", n_knots)
    X = casadi.DM(xs.T) + casadi.mtimes(casadi.diag(casadi.DM(D)), Z)
    A_csc = A.tocsc()
    A_dm = casadi.DM(casadi.Sparsity(n, n_knots, A_csc.indptr.tolist(), A_csc.indices.tolist()), A_csc.data)
    inputs = casadi.horzcat(casadi.DM(start.x), X[:, : n - 1])
    out = step.map(n, "serial")(inputs, casadi.mtimes(A_dm, C).T, casadi.DM(p))
    # Lambda of every step is a variable too, tied to the step's output by an equality: the objective is then
    # a quadratic of the variables, whose gradient costs nothing (through the map it costs a Jacobian).
    Lam = casadi.MX.sym("Lam", n)
    dh = (X[R, :].T - float(task.x_eq[R])) / 1e3
    f = casadi.sum1(casadi.DM(w) * (0.5 * dh**2 + _LAMBDA_WEIGHT * (Lam - task.lam_eq) ** 2))
    g = casadi.vertcat(
        casadi.vec(casadi.mtimes(casadi.diag(casadi.DM(1.0 / D)), X - out[:N_STATE, :])),
        out[N_STATE, :].T / TENSION_SCALE_N,
        Lam - out[N_STATE + 1, :].T,
        Lam - casadi.vertcat(task.lam_eq, Lam[:-1]),
    )
    floor = settings.tension_floor_N / TENSION_SCALE_N
    zeros = np.zeros(N_STATE * n)
    lbg = np.concatenate([zeros, np.full(n, floor), np.zeros(n), np.full(n, -max_step)])
    ubg = np.concatenate([zeros, np.full(n, np.inf), np.zeros(n), np.full(n, max_step)])
    lbz = np.full((N_STATE, n), -np.inf)
    ubz = np.full((N_STATE, n), np.inf)
    theta_bound, r_bound = settings.attitude_bound_rad, 1e3 * settings.altitude_bound_km
    lbz[THETA_P], ubz[THETA_P] = (
        (-theta_bound - xs[:, THETA_P]) / D[THETA_P],
        (theta_bound - xs[:, THETA_P]) / D[THETA_P],
    )
    r_eq = float(task.x_eq[R])
    lbz[R], ubz[R] = (r_eq - r_bound - xs[:, R]) / D[R], (r_eq + r_bound - xs[:, R]) / D[R]
    lbx = np.concatenate([lbz.ravel(order="F"), np.full(n_knots, -2.0), -np.ones(n)])
    ubx = np.concatenate([ubz.ravel(order="F"), np.full(n_knots, 2.0), np.ones(n)])

    wv = casadi.vertcat(casadi.vec(Z), C, Lam)
    options = {
        "print_level": 0,
        "max_iter": int(settings.max_iterations),
        "tol": settings.tolerance,
        "acceptable_tol": 1e-4,
        "mu_strategy": "adaptive",
        "linear_solver": "mumps",
        "hessian_approximation": "limited-memory",
        **dict(ipopt_options or {}),
    }
    solver = casadi.nlpsol("oracle", "ipopt", {"x": wv, "f": f, "g": g}, {"print_time": False, "ipopt": options})
    w0 = np.concatenate([zeros, np.clip(knots0, -2.0, 2.0), np.clip(lams, -1.0, 1.0)])
    sol = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    stats = solver.stats()
    wopt = np.asarray(sol["x"]).ravel()
    x_plan = xs + wopt[: N_STATE * n].reshape((n, N_STATE)) * D
    planned = np.asarray(casadi.Function("lam", [wv], [out[N_STATE + 1, :].T])(wopt)).ravel()
    lam_plan = _within_limits(planned, task.lam_eq, max_step)

    env = gym.make(ENV_ID, **dict(spec.env_kwargs))
    try:
        replay = run_episode(
            env,
            PlanAgent(lam_plan),
            EpisodeSpec(spec.suite, spec.index, spec.env_kwargs, spec.seed, spec.options, record=True),
        )
    finally:
        env.close()
    plan_dh = (x_plan[:, R] - task.x_eq[R]) / 1e3
    replay_dh = np.asarray(replay.series["altitude_error_km"][1:]) if replay.series else np.zeros(0)
    deviation = float(np.max(np.abs(replay_dh - plan_dh[: replay_dh.size]))) if replay_dh.size else math.nan
    return OracleResult(
        spec=spec,
        episode=dataclasses.replace(replay, agent="oracle"),
        lam=lam_plan,
        plan_altitude_error_km=plan_dh,
        status=str(stats.get("return_status", "")),
        iterations=int(stats.get("iter_count", -1)),
        wall_s=time.perf_counter() - begin,
        objective=float(sol["f"]),
        guess_objective=guess_objective,
        replay_deviation_km=deviation,
    )


def _within_limits(lam: NDArray[np.float64], lam_eq: float, max_step: float) -> NDArray[np.float64]:
    """``lam`` in [-1, 1] and within ``max_step`` of the previous step's (the first of ``lam_eq``): IPOPT meets
    its bounds to its tolerance (1e-8), the plan exactly."""
    out = np.empty_like(lam)
    previous = lam_eq
    for k, value in enumerate(lam):
        previous = out[k] = min(max(value, previous - max_step, -1.0), previous + max_step, 1.0)
    return out


def solve_episodes(
    specs: Sequence[EpisodeSpec],
    settings: OracleSettings = OracleSettings(),
    workers: int = 1,
    on_result: Callable[[OracleResult], None] | None = None,
) -> list[OracleResult]:
    """:func:`solve_episode` of every spec, on ``workers`` processes (the compiled step is built first, once),
    in the order of ``specs``; ``on_result`` is called with each result as it comes (a progress file)."""
    from tqdm import tqdm

    if not specs:
        return []
    built = set()
    for spec in specs:  # compile each library once, here, before the workers need it
        task = AtmoTetherTask(AtmoTetherConfig.from_kwargs(**dict(spec.env_kwargs)))
        p = np.asarray(episode_start(task, spec.seed, spec.options).p)
        key = (repr(sorted(spec.env_kwargs.items())), *(float(p[i]) for i in STRUCTURAL_PARAMS))
        if key not in built:
            built.add(key)
            step_function(task, p, settings)
    jobs = [(spec, settings) for spec in specs]
    results: list[OracleResult] = []
    with tqdm(total=len(jobs), desc="oracle", unit="ep") as bar:
        for _, result in as_finished(_solve, jobs, workers):
            results.append(result)
            if on_result is not None:
                on_result(result)
            bar.update(1)
    order = {(s.index, s.scenario): i for i, s in enumerate(specs)}
    return sorted(results, key=lambda r: order[(r.spec.index, r.spec.scenario)])


def search_episodes(
    specs: Sequence[EpisodeSpec],
    settings: SearchSettings | None = None,
    workers: int = 1,
    on_result: Callable[[OracleResult], None] | None = None,
) -> list[OracleResult]:
    """The plan search (:func:`agents.workbench.plan_search.search_plans`) of every spec, as oracle results:
    the episodes grouped by their environment keywords and each group split over ``workers`` processes, whose
    populations share batches; in the order of ``specs``, ``on_result`` called as each group's part ends."""
    from tqdm import tqdm

    settings = settings or SearchSettings()
    groups: dict[str, list[EpisodeSpec]] = {}
    for spec in specs:
        groups.setdefault(repr(sorted(spec.env_kwargs.items())), []).append(spec)
    jobs = [(group[k::workers], settings) for group in groups.values() for k in range(min(workers, len(group)))]
    results: list[OracleResult] = []
    with tqdm(total=len(specs), desc="plan search", unit="ep") as bar:
        for _, part in as_finished(_search, jobs, workers):
            for result in part:
                results.append(result)
                if on_result is not None:
                    on_result(result)
            bar.update(len(part))
    order = {(s.index, s.scenario): i for i, s in enumerate(specs)}
    return sorted(results, key=lambda r: order[(r.spec.index, r.spec.scenario)])


def _search(job: tuple[list[EpisodeSpec], SearchSettings]) -> list[OracleResult]:
    from agents.workbench import plan_search

    specs, settings = job
    if multiprocessing.parent_process() is not None:  # a spawned worker logs nowhere until told to
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")

    def report(generation: int, best: NDArray[np.float64]) -> None:
        log.info("plan search, generation %d: best returns %s", generation, np.round(best).astype(int).tolist())

    out = []
    for found in plan_search.search_plans(specs, settings, report):
        episode = plan_search.replay(found)
        series = episode.series
        assert series is not None, "plan_search.replay records the episode's series"
        lam = np.asarray(series["lambda"], dtype=float)
        dh = np.asarray(series["altitude_error_km"][1:], dtype=float)
        details = {
            "evaluations": found.evaluations,
            "restarts": found.restarts,
            "search_return": found.best_return,
            "reference_return": found.reference_return,
            "replay_return_difference": abs(episode.episode_return - found.best_return),
            "best_return_per_generation": list(found.history),
            "knots_s": found.knots_s.tolist(),
            "correction": found.correction.tolist(),
        }
        out.append(
            OracleResult(found.spec, episode, lam, dh, found.stop, len(found.history) - 1, found.wall_s,
                         -found.best_return, -found.reference_return, math.nan, "search", details)
        )  # fmt: skip
    return out


def _solve(job: tuple[EpisodeSpec, OracleSettings]) -> OracleResult:
    return solve_episode(*job)


@dataclass(frozen=True)
class OracleStudy:
    """The oracle over a suite's episodes: the reference LQR's episodes and the oracle's, paired.

    Attributes
    ----------
    suite
        The suite's name.
    reference
        The LQR's episodes that were solved.
    results
        The oracle of each, in the same order.
    lost
        The indices (in ``reference``) of the episodes the LQR loses.
    n_candidates
        The suite's episodes considered (after the stride), before ``--lost`` kept the lost ones.
    settings
        The oracle's settings.
    """

    suite: str
    reference: list[EpisodeResult]
    results: list[OracleResult]
    lost: list[int]
    n_candidates: int
    settings: OracleSettings | SearchSettings


def select_indices(specs: Sequence[EpisodeSpec], indices: Sequence[int] | None) -> list[EpisodeSpec]:
    """The episodes of ``specs`` whose index is in ``indices`` (all of them for None); a ``ValueError`` naming
    the indices that are not among them."""
    if indices is None:
        return list(specs)
    known = {s.index for s in specs}
    if unknown := sorted(set(indices) - known):
        raise ValueError(f"indices = {unknown} are not among the episodes {min(known)} to {max(known)} given")
    return [s for s in specs if s.index in set(indices)]


def study(
    suite: str,
    seed: int,
    n_episodes: int | None,
    stride: int,
    lost_only: bool,
    settings: OracleSettings | SearchSettings,
    workers: int,
    on_result: Callable[[OracleResult], None] | None = None,
    indices: Sequence[int] | None = None,
) -> OracleStudy:
    """The LQR on the suite's episodes (every ``stride``-th, or those of ``indices``), then the oracle of each
    (or of those it loses):
    direct multiple shooting for :class:`OracleSettings`, the plan search for
    :class:`~agents.workbench.plan_search.SearchSettings`; ``on_result`` as :func:`solve_episodes`'."""
    from agents.workbench.runner import build_agent, chunks, run_labelled
    from agents.workbench.suites import suite_episodes

    specs = select_indices(suite_episodes(suite, seed, n_episodes, stride=stride), indices)
    specs = [s for s in specs if s.env_kwargs.get("thrust_law") != "station_keeping"]
    reference: list[EpisodeResult] = []
    for chunk in chunks(specs):
        reference += run_labelled(build_agent("lqr", chunk[0].env_kwargs), "lqr", chunk)
    order = {(s.index, s.scenario): i for i, s in enumerate(specs)}
    reference.sort(key=lambda e: order[(e.episode, e.scenario)])
    chosen = [i for i, e in enumerate(reference) if not (lost_only and e.success)]
    solved_specs = [specs[i] for i in chosen]
    log.info("oracle: %d episodes of %s on %d workers", len(solved_specs), suite, workers)
    if isinstance(settings, SearchSettings):
        results = search_episodes(solved_specs, settings, workers, on_result)
    else:
        results = solve_episodes(solved_specs, settings, workers, on_result)
    kept = [reference[i] for i in chosen]
    return OracleStudy(suite, kept, results, [k for k, e in enumerate(kept) if not e.success], len(specs), settings)


def write_study(result: OracleStudy, out: Path, command: str, elapsed_s: float, commit: str | None = None) -> str:
    """``oracle.json``, ``episodes.csv``, ``results.json``, ``results.md`` and ``run.json`` of a study in
    ``out``; the markdown. ``commit``: the code's version when the study started (a study lasts long enough
    for the checkout to move on); None: now."""
    import csv
    import json

    from agents.workbench.evaluation import EPISODE_COLUMNS, aggregate, paired_difference
    from agents.workbench.report import metric_rows
    from tether_env.provenance import run_provenance

    out = Path(out)
    oracle_episodes = [r.episode for r in result.results]
    per_agent: dict[str, Any] = {}
    if oracle_episodes:
        per_agent = {"lqr": aggregate(result.reference), "oracle": aggregate(oracle_episodes)}
        per_agent["oracle"]["paired_return_difference_vs_lqr"] = paired_difference(oracle_episodes, result.reference)
    (out / "results.json").write_text(json.dumps({result.suite: per_agent}, indent=1, default=float))
    rows = []
    for ref, r in zip(result.reference, result.results, strict=True):
        rows.append(
            {
                "episode": ref.episode,
                "scenario": ref.scenario,
                "seed": ref.seed,
                "bulge_apex_longitude_rad": ref.bulge_apex_longitude_rad,
                "initial_altitude_error_km": ref.initial_altitude_error_km,
                "lqr": {"success": ref.success, "termination": ref.termination, "steps": ref.steps,
                        "return": ref.episode_return},
                "oracle": {"success": r.episode.success, "termination": r.episode.termination,
                           "steps": r.episode.steps, "return": r.episode.episode_return,
                           "max_error_after_recovery_km": _max_after_recovery(r.episode), **r.summary()},
            }
        )  # fmt: skip
    (out / "oracle.json").write_text(
        json.dumps({"suite": result.suite, "settings": vars(result.settings), "episodes": rows}, indent=1)
    )
    with open(out / "episodes.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=EPISODE_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for e in [*result.reference, *oracle_episodes]:
            writer.writerow(e.row())
    held = sum(r.episode.success for r in result.results)
    lost_held = sum(result.results[k].episode.success for k in result.lost)
    lines = [
        f"# The oracle on {result.suite}",
        "",
        f"`{command}`",
        "",
        f"{len(result.results)} episodes solved of the {result.n_candidates} considered; the LQR loses "
        f"{len(result.lost)} of them, the oracle holds {lost_held} of those and {held} of all "
        f"{len(result.results)}. Elapsed {elapsed_s:.0f} s.",
        "",
        *(metric_rows(per_agent) if per_agent else ["Nothing to solve.", ""]),
        "| episode | apex (rad) | start (km) | LQR | oracle | stop (IPOPT's status or the search's) "
        "| iterations (or generations) | solve (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lqr, orc = row["lqr"], row["oracle"]
        lines.append(
            f"| {row['scenario'] or row['episode']} | {row['bulge_apex_longitude_rad']:.2f} | "
            f"{row['initial_altitude_error_km']:+.1f} | {_outcome(lqr)} | {_outcome(orc)} | {orc['status']} | "
            f"{orc['iterations']} | {orc['wall_s']:.0f} |"
        )
    markdown = "\n".join(lines) + "\n"
    (out / "results.md").write_text(markdown)
    run_info = {
        **run_provenance(command, commit),
        "settings": vars(result.settings),
        "elapsed_s": elapsed_s,
    }
    (out / "run.json").write_text(json.dumps(run_info, indent=1))
    return markdown


def _outcome(row: Mapping[str, Any]) -> str:
    if row["success"]:
        return "held"
    return f"{row['termination']} at step {row['steps']}" if row["termination"] else "outside 1 km at the end"


def _max_after_recovery(e: EpisodeResult) -> float:
    if not e.series:
        return math.nan
    t = np.asarray(e.series["time_s"])
    late = np.abs(np.asarray(e.series["altitude_error_km"]))[t >= RECOVERY_S]
    return float(late.max()) if late.size else math.nan


def plot_oracle(result: OracleStudy, path: str, max_columns: int = 13) -> None:
    """The episodes the LQR loses, one column each (at most ``max_columns``): dh, lambda and tension of the
    LQR's episode (re-run recorded) and of the oracle's replay."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    picks = result.lost[:max_columns]
    fig, axes = plt.subplots(3, len(picks), figsize=(3.2 * len(picks), 7.5), sharex=True, squeeze=False)
    for col, k in enumerate(picks):
        ref, orc = result.reference[k], result.results[k].episode
        spec = dataclasses.replace(result.results[k].spec, record=True)
        env = gym.make(ENV_ID, **dict(spec.env_kwargs))
        try:
            slew = {} if isinstance(result.settings, SearchSettings) else {"slew_per_s": result.settings.slew_per_s}
            lqr_run = run_episode(env, LQRAgent(env, **slew), spec)
        finally:
            env.close()
        for e, style, label in ((lqr_run, "C3", "LQR"), (orc, "C0", "oracle")):
            s = e.series
            if s is None:
                raise ValueError(f"episode {k}: the {label}'s run holds no recorded series to plot")
            hours = np.asarray(s["time_s"]) / 3600.0
            axes[0, col].plot(hours, s["altitude_error_km"], style, lw=0.9, label=label)
            axes[1, col].plot(hours, s["lambda"], style, lw=0.7)
            axes[2, col].plot(hours, s["tension_N"], style, lw=0.7)
        axes[0, col].axhspan(-1, 1, color="green", alpha=0.1)
        axes[0, col].set_ylim(-12, 12)
        axes[0, col].set_title(
            f"apex {ref.bulge_apex_longitude_rad:.2f} rad\nstart {ref.initial_altitude_error_km:+.1f} km", fontsize=8
        )
        axes[2, col].set_xlabel("time (h)")
    axes[0, 0].set_ylabel("altitude error (km)")
    axes[1, 0].set_ylabel("lambda")
    axes[2, 0].set_ylabel("tension (N)")
    axes[0, 0].legend(fontsize=7)
    for a in axes.ravel():
        a.grid(alpha=0.3)
    fig.suptitle(f"{result.suite}: the episodes the reference LQR loses, and the oracle's plans replayed")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
