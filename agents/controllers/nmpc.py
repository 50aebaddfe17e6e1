"""A nonlinear model-predictive controller (NMPC) on the CasADi twin of the physics: the ``nmpc`` planner.

Formulation (the measurements behind each choice are in ``docs/nmpc.md``):

* **Model.** The planner predicts with :mod:`tether_env.physics.symbolic`: each shooting interval is one
  control period of the environment (0.5 s) as the environment's RK4 step (its ``substeps``, 5 x 0.1 s), on
  the environment's *nominal* plant (``task.model``, what the LQR is designed on), with the thrust held at the
  equilibrium's command and the task's thrust law (``"station_keeping"`` is predicted as ``"bulge_tracking"``:
  the orbiter's current thrust level is not observed, so the planner takes it to be the equilibrium's, as the
  LQR's model does). The packed parameters are folded into the function (a fixed plant), which removes the
  unused drag branch and the constants.
* **What it knows** is what the LQR knows: the observation's scaled state deviation (inverted with
  :func:`tether_env.envs.observation.state_deviation`), the bulge phase psi from its sine and cosine (the
  model's longitude is psi and its bulge apex 0, so the density is the same function of time), the bulge
  amplitude the environment is configured with, and the previous lambda.
* **Decision variables.** Multiple shooting over ``horizon_steps`` intervals with lambda piecewise constant;
  move blocking: ``blocks`` gives the number of intervals each free lambda value is held for (default: 8 free
  single steps, then 2 blocks of 2 and 2 of 4: 20 intervals, 10 s, in 12 values).
* **Cost**, in the paper's normalised units (the LQR's): the squared deviation of the 7 states from the
  bulge's periodic steady state of :func:`tether_env.analysis.disturbance.bulge_regulator` (the reference
  the LQR's feedforward tracks; its altitude row is zero, so the altitude reference is the equilibrium's),
  weighted by ``Q`` (default the LQR's slow weights, theta_t raised to 300, and the paper's on the plate),
  plus ``R (lambda - lambda_ss)^2``; the terminal cost ``dx_N' P dx_N`` with ``P`` the discrete Riccati
  solution of the same weights on the ZOH model at the control period (the infinite-horizon cost of the
  discrete LQR, so the horizon's tail is that LQR's cost-to-go). Or, with ``cost="lqr_filter"``, a predictive
  safety filter on the fallback LQR: ``R (lambda_k - a_k)^2`` on every interval, ``a_k`` the LQR's action
  (slew-limited) at the plan's predicted state, so that the LQR's own closed loop costs nothing and the plan
  leaves it only where the constraints below would break (``nmpc_filter``: ``lqr_held_periodic`` filtered,
  every interval free; docs/nmpc.md).
* **Constraints**: lambda in [-1, 1]; the slew limit ``slew_per_s`` (0.05 per 0.5 s step, from the previous
  lambda the observation carries, and between consecutive blocks); the tether tension at the end of every
  interval above ``tension_floor_N`` and ``|theta_p| <= attitude_bound_rad`` at every node, both soft (one
  slack each, with an exact linear and a quadratic penalty), so that the subproblem is always feasible.
* **Solver**: sequential quadratic programming with a Gauss-Newton Hessian, one iteration per control step
  (the real-time iteration of Diehl et al.): the intervals are linearised at the shifted previous plan (the
  Jacobians of the folded RK4 step, evaluated for all intervals in one mapped call), the defects are kept
  (multiple shooting), the linearised problem is condensed onto the blocked lambda values and solved as a
  small dense QP (``qp_solver``, DAQP through CasADi by default). ``sqp_iterations`` more iterations per step
  and ``start_iterations`` on a fresh episode (where the initial guess is the LQR's closed loop on the model).
  The full NLP solved to convergence with IPOPT, CasADi's SQP or FATROP is measured against this in
  ``docs/nmpc.md`` (:func:`build_nlp`).
* **Fallback**: when the QP fails or returns a non-finite step, the command is the previous plan shifted by
  one step if there is one, else the LQR's command, both slew-limited (``fallback="plan"``); or always the
  LQR's command, the plan dropped so that the next step plans afresh from the LQR's closed loop
  (``fallback="lqr"``: after a deep start, a plan the solver could not repair replayed open loop for several
  steps slackened the tether; docs/nmpc.md). ``stats["failures"]`` counts them.

The agent is stateful (the warm start). It resets a row's plan when ``episode_start`` says so, and also when
the observation does not continue the plan (the bulge phase or the radius away from what the plan predicted:
a new episode); without ``episode_start`` an environment reset to the same state and phase would go
undetected, but the plan is then still a valid warm start. A batch (n, 10) is solved row by row, each row with
its own plan; a row whose sine and cosine of psi are both zero (the evaluation's padding of finished
episodes) is not a real observation and gets lambda_eq without a solve.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from agents.controllers.base import task_of
from agents.controllers.lqr import (
    DEFAULT_Q_SLOW,
    HELD_THRUST_THETA_T_WEIGHT,
    BulgeReference,
    LQRAgent,
    check_reference,
)
from tether_env.analysis.linearize import linearize
from tether_env.analysis.lqr import PAPER_Q, PAPER_R, zoh
from tether_env.envs.observation import (
    COS_PSI,
    N_OBS,
    OBSERVATION_SCALE,
    PREVIOUS_LAMBDA,
    SIN_PSI,
    state_deviation,
)
from tether_env.physics.model import pack_params, with_bulge, with_thrust_law
from tether_env.physics.params import check_integer, check_range
from tether_env.physics.state import LAMBDA, N_LINEAR_STATE, N_STATE, PHI, THETA_P, R
from tether_env.physics.thrust import ThrustLaw

#: State weights (normalised units) on the 7 states: the LQR's slow weights (theta_t raised to 300) with the
#: altitude's 1e8 raised to 1e9 (measured in docs/nmpc.md: the recovery is faster and the return higher), and
#: the paper's on the plate (theta_p 10, thetadot_p 1).
DEFAULT_Q = (
    10.0 * DEFAULT_Q_SLOW[0],
    DEFAULT_Q_SLOW[1],
    PAPER_Q[2],
    DEFAULT_Q_SLOW[2],
    DEFAULT_Q_SLOW[3],
    DEFAULT_Q_SLOW[4],
    PAPER_Q[6],
)
#: The ``nmpc_held`` agent's weights: :data:`DEFAULT_Q` with the tether angle's weight to the altitude's in the
#: ratio of the ``lqr_held`` design (1000 to 1e8; the NMPC's altitude weight is 10 times the LQR's, so 1e4).
HELD_THRUST_Q = (
    DEFAULT_Q[0],
    HELD_THRUST_THETA_T_WEIGHT * DEFAULT_Q[0] / DEFAULT_Q_SLOW[0],
    *DEFAULT_Q[2:],
)
#: What a failed solve falls back on: the previous plan shifted (the LQR where there is none), or the LQR.
FALLBACKS = ("plan", "lqr")
#: What the planner minimises: the states' deviation from the periodic steady state with the Riccati tail
#: (``"regulation"``), or the commands' deviation from the fallback LQR's law along the predicted states, the
#: LQR made to respect the constraints (``"lqr_filter"``, a predictive safety filter).
COSTS = ("regulation", "lqr_filter")
#: Default move blocking: the intervals each free lambda value holds (20 intervals of 0.5 s, 12 values).
DEFAULT_BLOCKS = (1, 1, 1, 1, 1, 1, 1, 1, 2, 2, 4, 4)
#: The filter's horizon (``cost="lqr_filter"``): the same 20 intervals, each free, so that the LQR's own closed
#: loop, whose plate loop moves lambda every period, is a plan (blocked, the tail cannot follow it, and the
#: plate the blocks leave undamped predicts tension and attitude violations that are not there).
FILTER_BLOCKS = (1,) * sum(DEFAULT_BLOCKS)
#: The QP solvers the agent accepts (CasADi conic plugins that take a dense QP).
QP_SOLVERS = ("daqp", "qpoases", "osqp", "qrqp")
#: Where compiled model functions are cached (``jit=True``): ``$ATMOTETHER_NMPC_CACHE`` or this.
DEFAULT_CACHE = Path(os.environ.get("ATMOTETHER_NMPC_CACHE", Path.home() / ".cache" / "atmotether" / "nmpc"))


def _casadi() -> Any:
    try:
        import casadi
    except ImportError as error:  # pragma: no cover - the tests skip without casadi
        raise ImportError(
            'the nmpc agent needs casadi: install it with `pip install -c constraints.txt -e ".[nmpc]"`'
        ) from error
    return casadi


def planner_params(task: Any) -> NDArray[np.float64]:
    """The packed parameters the planner predicts with: the task's nominal model, the bulge amplitude the
    environment is configured with at apex longitude 0 (the model's longitude is the bulge phase psi), the
    task's thrust law (station keeping predicted as bulge tracking at the equilibrium's level)."""
    law = task.thrust_law
    if law is ThrustLaw.STATION_KEEPING:
        law = ThrustLaw.BULGE_TRACKING
    p = with_bulge(pack_params(task.model), float(task.config.resolved("bulge_amplitude")), 0.0)
    return with_thrust_law(p, law)


def interval_function(task: Any, p: NDArray[np.float64] | None = None) -> Any:
    """``casadi.Function("interval", [x (8), lam (1)], [x_next (8), tension, jac (9 x 9)])``: one control
    period of the environment (its RK4 substeps) on the planner's plant with the thrust at the equilibrium's
    command, the tension at its end and the Jacobian of ``(x_next, tension)`` in ``(x, lam)``."""
    casadi = _casadi()
    from tether_env.physics import symbolic

    p = planner_params(task) if p is None else p
    x = casadi.SX.sym("x", N_STATE)
    lam = casadi.SX.sym("lam", 1)
    u = casadi.vertcat(lam, float(task.equilibrium.u[1]), float(task.equilibrium.u[2]))
    x_next, tension = symbolic.rk4_step(x, u, casadi.DM(p), task.substep_s, task.substeps, symbolic.n_quad_of(p))
    out = casadi.vertcat(x_next, tension)
    jac = casadi.jacobian(out, casadi.vertcat(x, lam))
    return casadi.Function("interval", [x, lam], [x_next, tension, jac], ["x", "lam"], ["x_next", "tension", "jac"])


def compiled(
    function: Any, cache_dir: Path = DEFAULT_CACHE, flags: Sequence[str] = ("-O1",), jacobian: Any = None
) -> Any:
    """``function`` generated as C, compiled with the system's ``gcc`` into ``cache_dir`` (keyed by the
    function's serialisation and the flags, so a second build loads it at once) and loaded as an external.
    ``jacobian``, a function named ``"jac_" + function.name()`` with CasADi's Jacobian signature, goes into
    the same library, where CasADi finds it for the external's derivatives (without one the external has
    none).

    Raises
    ------
    RuntimeError
        If no ``gcc`` is on the path or it fails.
    """
    casadi = _casadi()
    gcc = shutil.which("gcc")
    if gcc is None:
        raise RuntimeError("jit=True needs gcc on the path")
    extra = [] if jacobian is None else [jacobian]
    serial = "".join(f.serialize() for f in (function, *extra))
    key = hashlib.sha256((serial + " ".join(flags) + casadi.__version__).encode()).hexdigest()[:20]
    name = f"{function.name()}_{key}"
    library = Path(cache_dir) / f"{name}.so"
    if not library.exists():
        library.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
            source = Path(tmp) / f"{name}.c"
            cg = casadi.CodeGenerator(source.name, {"with_header": False})
            for f in (function, *extra):
                cg.add(f)
            cg.generate(tmp + os.sep)
            built = Path(tmp) / f"{name}.so"
            result = subprocess.run(
                [gcc, *flags, "-shared", "-fPIC", str(source), "-o", str(built), "-lm"],
                capture_output=True,
                text=True,
                check=False,
            )
            if result.returncode != 0:
                raise RuntimeError(f"gcc failed on the NMPC model: {result.stderr[-2000:]}")
            os.replace(built, library)  # atomic: a concurrent build finds a whole library or none
    return casadi.external(function.name(), str(library))


def _check_blocks(blocks: Sequence[int]) -> tuple[int, ...]:
    try:
        values = tuple(blocks)
    except TypeError:
        raise ValueError(f"blocks = {blocks!r} must be a sequence of positive integers") from None
    if not values or any(isinstance(b, bool) or not isinstance(b, (int, np.integer)) or b < 1 for b in values):
        raise ValueError(f"blocks = {blocks!r} must be a non-empty sequence of positive integers (allowed: >= 1 each)")
    if sum(values) > 400:
        raise ValueError(f"blocks = {blocks!r} spans {sum(values)} intervals; allowed range [1, 400]")
    return tuple(int(b) for b in values)


@dataclass
class _Plan:
    """One row's warm start: the shooting nodes (N+1, 8) and the blocked lambda values (n_u,)."""

    x: NDArray[np.float64]
    u: NDArray[np.float64]


class NMPCAgent:
    """Nonlinear MPC with the Stable-Baselines3 predictor interface (see the module docstring).

    Parameters
    ----------
    env
        An ``AtmoTether-v0`` environment, wrapped or not (or its task): its nominal model, equilibrium,
        control period, substeps, thrust law and configured bulge amplitude define the planner.
    blocks
        Move blocking: how many control periods each free lambda value is held; their sum is the horizon
        (default :data:`DEFAULT_BLOCKS`, 20 periods = 10 s in 12 values).
    Q, R
        Stage weights on the 7 states and on lambda, normalised units (default :data:`DEFAULT_Q`, the paper's
        R = 10); the terminal weight is their discrete Riccati solution.
    slew_per_s
        Largest change of lambda per second, > 0 (the LQR's 0.1).
    tension_floor_N
        Soft lower bound on the tether tension at the end of each interval, N, >= 0.
    tension_ceiling_N
        Soft upper bound on the same tension, N, above ``tension_floor_N`` (``None``: none); the floor's slack
        measures the worst violation of either (Kevlar 49 breaks at 707 N on this tether,
        :data:`tether_env.physics.params.TETHER_STRENGTH_N`).
    attitude_bound_rad
        Soft bound on |theta_p| at every node, rad, in (0, pi/2].
    sqp_iterations, start_iterations
        Gauss-Newton SQP iterations per control step (1: the real-time iteration) and on a fresh plan.
    qp_solver
        The CasADi conic plugin for the condensed QP, one of :data:`QP_SOLVERS`.
    jit
        Compile the model's interval function with gcc (cached on disk; ``"auto"``: if gcc is present).
    cache_dir
        Where compiled functions are kept.
    reference
        The periodic steady state the cost is taken about, and the fallback LQR tracks: ``"linear"`` (the
        linear model's) or ``"periodic"`` (the nonlinear model's orbit with the altitude held,
        :func:`agents.controllers.periodic.periodic_orbit`).
    reference_blend_km
        With ``reference="periodic"``: fade the orbit into the linear steady state by the measured altitude
        error, all linear from this error on, km (``None``: the orbit everywhere); the fallback LQR blends
        the same way (``LQRAgent``'s ``reference_blend_km``, which validates it).
    fallback
        What a failed solve commands, one of :data:`FALLBACKS`: ``"plan"``, the previous plan shifted (the LQR
        where there is none), or ``"lqr"``, the LQR's command with the plan dropped.
    cost
        What the plan minimises, one of :data:`COSTS`: ``"regulation"``, the stage cost ``Q``, ``R`` about the
        periodic steady state and the Riccati tail; or ``"lqr_filter"``, ``R`` times the squared difference
        between the plan's lambda and the fallback LQR's command at the plan's predicted state on every
        interval (``Q`` unused): the LQR's closed loop wherever it keeps the soft constraints, the nearest
        plan that keeps them where it would not.
    lqr_Q_slow
        The fallback LQR's slow weights (``LQRAgent``'s ``Q_slow``, which validates them): the initial guess,
        the fallback, and with ``cost="lqr_filter"`` the law the plan follows.

    Attributes
    ----------
    stats
        ``{"solves", "failures", "fallback_plan", "fallback_lqr", "resets", "solve_times_s"}``: QPs solved,
        failed solves, the fallbacks used, plans reset, and the wall time of each control step's solve.

    Raises
    ------
    ValueError
        For an environment that is not AtmoTether-v0, or a parameter outside its range (the message names it,
        its value and the allowed range).
    """

    def __init__(
        self,
        env: gym.Env,
        blocks: Sequence[int] = DEFAULT_BLOCKS,
        Q: Sequence[float] = DEFAULT_Q,
        R: float = PAPER_R,
        slew_per_s: float = 0.1,
        tension_floor_N: float = 20.0,
        tension_ceiling_N: float | None = None,
        attitude_bound_rad: float = 1.2,
        sqp_iterations: int = 1,
        start_iterations: int = 5,
        qp_solver: str = "daqp",
        jit: bool | str = "auto",
        cache_dir: str | Path = DEFAULT_CACHE,
        reference: str = "linear",
        reference_blend_km: float | None = None,
        fallback: str = "plan",
        cost: str = "regulation",
        lqr_Q_slow: Sequence[float] = DEFAULT_Q_SLOW,
    ) -> None:
        casadi = _casadi()
        task = task_of(env, "NMPCAgent")
        check_reference(reference)
        if fallback not in FALLBACKS:
            raise ValueError(f"fallback = {fallback!r} is not one of {FALLBACKS}")
        self.fallback = fallback
        if cost not in COSTS:
            raise ValueError(f"cost = {cost!r} is not one of {COSTS}")
        self.cost = cost
        self.blocks = _check_blocks(blocks)
        Q = np.asarray(Q, dtype=float)
        if Q.shape != (N_LINEAR_STATE,) or not np.all(np.isfinite(Q)) or np.any(Q < 0):
            raise ValueError(f"Q = {np.asarray(Q).tolist()} must be {N_LINEAR_STATE} finite weights in [0, inf)")
        check_range("R", R, 0.0, low_open=True)
        check_range("slew_per_s", slew_per_s, 0.0, low_open=True)
        check_range("tension_floor_N", tension_floor_N, 0.0)
        if tension_ceiling_N is not None:
            check_range("tension_ceiling_N", tension_ceiling_N, float(tension_floor_N), low_open=True)
        check_range("attitude_bound_rad", attitude_bound_rad, 0.0, math.pi / 2, low_open=True)
        check_integer("sqp_iterations", sqp_iterations, 1, 50)
        check_integer("start_iterations", start_iterations, 1, 50)
        self.sqp_iterations, self.start_iterations = int(sqp_iterations), int(start_iterations)
        if qp_solver not in QP_SOLVERS:
            raise ValueError(f"qp_solver = {qp_solver!r} is not one of {QP_SOLVERS}")
        if jit not in (True, False, "auto"):
            raise ValueError(f"jit = {jit!r} must be True, False or 'auto'")

        self.task = task
        self.equilibrium = task.equilibrium
        self.lam_eq = float(task.lam_eq)
        self.control_period_s = float(task.control_period_s)
        self.max_step = float(slew_per_s) * self.control_period_s
        self.tension_floor_N = float(tension_floor_N)
        self.tension_ceiling_N = None if tension_ceiling_N is None else float(tension_ceiling_N)
        self.attitude_bound_rad = float(attitude_bound_rad)
        self.qp_solver = qp_solver
        self.observation_space = task.observation_space
        self.action_space = task.action_space
        self.x_eq = task.x_eq.copy()
        self.bulge_amplitude = float(task.config.resolved("bulge_amplitude"))

        # The fallback and the initial guess, whose reference (the bulge's periodic steady state, blended or
        # not) the cost is taken about.
        self.lqr = LQRAgent(
            task,
            Q_slow=lqr_Q_slow,
            slew_per_s=slew_per_s,
            reference=reference,
            reference_blend_km=reference_blend_km,
        )
        lm = linearize(task.equilibrium)
        self.scales = lm.S.copy()
        self.reference = reference
        self.orbital_rate = float(self.equilibrium.orbital_rate)

        # Weights and the terminal cost: the discrete LQR's Riccati solution on the ZOH model.
        self.Q = np.diag(Q)
        self.R = float(R)
        Phi, Gamma = zoh(lm.A_n, lm.B_n[:, [LAMBDA]], self.control_period_s)
        self.P = scipy.linalg.solve_discrete_are(Phi, Gamma, self.Q, np.array([[self.R]]))
        self.P = 0.5 * (self.P + self.P.T)
        K = np.linalg.solve(self.R + Gamma.T @ self.P @ Gamma, Gamma.T @ self.P @ Phi)
        #: The eigenvalues of the discrete LQR's closed loop (the terminal cost's controller), all inside 1.
        self.terminal_eigenvalues = np.linalg.eigvals(Phi - Gamma @ K)

        # Horizon and blocking.
        self.n_intervals = sum(self.blocks)
        self.n_u = len(self.blocks)
        self.block_of = np.repeat(np.arange(self.n_u), self.blocks)
        self.block_first = np.concatenate([[0], np.cumsum(self.blocks)[:-1]])
        self.horizon_s = self.n_intervals * self.control_period_s

        # The model: one interval, folded plant, mapped over the horizon.
        self.params = planner_params(task)
        interval = interval_function(task, self.params)
        use_jit = jit is True or (jit == "auto" and shutil.which("gcc") is not None)
        if use_jit:
            interval = compiled(interval, Path(cache_dir))
        self.jit = bool(use_jit)
        self.interval = interval
        self._map = interval.map(self.n_intervals)

        # The condensed QP: variables [dlam (n_u), s_tension, s_attitude].
        n_z = self.n_u + 2
        n_rows = self.n_u + self.n_intervals + 2 * self.n_intervals
        if self.tension_ceiling_N is not None:
            n_rows += self.n_intervals
        self._n_z, self._n_rows = n_z, n_rows
        qp_opts: dict[str, Any] = {"error_on_fail": False}
        if qp_solver == "qrqp":
            qp_opts.update({"print_iter": False, "print_header": False, "print_info": False})
        elif qp_solver == "osqp":
            qp_opts.update({"osqp": {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 20000}})
        elif qp_solver == "qpoases":
            qp_opts.update({"printLevel": "none"})
        self._qp = casadi.conic(
            "nmpc_qp",
            qp_solver,
            {"h": casadi.Sparsity.dense(n_z, n_z), "a": casadi.Sparsity.dense(n_rows, n_z)},
            qp_opts,
        )
        # Slack penalties: (linear, quadratic) per N of tension and per rad of attitude.
        self.tension_penalty = (100.0, 10.0)
        self.attitude_penalty = (1e4, 1e5)

        self._plans: dict[int, _Plan] = {}
        #: Per batch row, since its last ``episode_start``: solve times, s, and failed solves.
        self._row_times: dict[int, list[float]] = {}
        self._row_failures: dict[int, int] = {}
        self.stats: dict[str, Any] = {}
        self.reset_stats()

    # --- bookkeeping --------------------------------------------------------------------------------------

    @property
    def regulator(self) -> BulgeReference:
        """The periodic steady state the cost is taken about: the fallback LQR's (``reference``)."""
        return self.lqr.regulator

    def reset_stats(self) -> None:
        """Zero the counters of :attr:`stats`."""
        self.stats = {
            "solves": 0,
            "failures": 0,
            "fallback_plan": 0,
            "fallback_lqr": 0,
            "resets": 0,
            "solve_times_s": [],
        }

    def solve_time_summary(self) -> dict[str, float]:
        """Median, p99 and max of the per-step solve times, ms, and the failure count."""
        t = np.asarray(self.stats["solve_times_s"], dtype=float) * 1e3
        if t.size == 0:
            return {"steps": 0, "median_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan, "failures": 0}
        return {
            "steps": int(t.size),
            "median_ms": float(np.median(t)),
            "p99_ms": float(np.percentile(t, 99)),
            "max_ms": float(t.max()),
            "failures": int(self.stats["failures"]),
        }

    def episode_statistics(self, row: int) -> dict[str, float]:
        """The solve-time statistics of batch row ``row``'s episode (since its ``episode_start``): median,
        p99 and max solve time per control step, ms, and the failed solves (the
        :class:`~agents.controllers.base.PlannerStatistics` protocol)."""
        t = np.asarray(self._row_times.get(row, []), dtype=float) * 1e3
        if t.size == 0:
            return {
                "solve_time_median_ms": math.nan,
                "solve_time_p99_ms": math.nan,
                "solve_time_max_ms": math.nan,
                "planner_failures": 0,
            }
        return {
            "solve_time_median_ms": float(np.median(t)),
            "solve_time_p99_ms": float(np.percentile(t, 99)),
            "solve_time_max_ms": float(t.max()),
            "planner_failures": int(self._row_failures.get(row, 0)),
        }

    def reset(self) -> None:
        """Forget every row's plan (the next call starts fresh)."""
        self._plans.clear()

    # --- the model's state from an observation ----------------------------------------------------------

    def model_state(self, obs: NDArray) -> NDArray[np.float64]:
        """The planner's state (8,) for one observation (10,): the equilibrium plus the observed deviation,
        the longitude the bulge phase psi (the model's apex is at 0)."""
        x = self.x_eq.copy()
        x[:N_LINEAR_STATE] += state_deviation(obs)
        x[PHI] = math.atan2(float(obs[SIN_PSI]), float(obs[COS_PSI]))
        return x

    def _reference(self, x0: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The bulge's periodic steady state along the horizon from the planner's state ``x0`` (8,): states
        (N+1, 7) SI deviations from the equilibrium at the nodes and lambda (N,) on the intervals (with a
        blend, weighted by ``x0``'s altitude error over the whole horizon)."""
        t = np.arange(self.n_intervals + 1) * self.control_period_s
        psi = float(x0[PHI]) + self.orbital_rate * t
        dx, dlam = self.lqr.steady_state_at(np.sin(psi), np.cos(psi), float(x0[R] - self.x_eq[R]))
        return dx, self.lam_eq + dlam[:-1]

    # --- the plan -----------------------------------------------------------------------------------------

    def _rollout_lqr(self, x0: NDArray[np.float64], lam_prev: float) -> _Plan:
        """The initial guess: the LQR's closed loop on the planner's model from ``x0``."""
        xs = np.empty((self.n_intervals + 1, N_STATE))
        lams = np.empty(self.n_intervals)
        xs[0] = x0
        obs = np.zeros(N_OBS)
        prev = lam_prev
        for k in range(self.n_intervals):
            obs[:N_LINEAR_STATE] = (xs[k, :N_LINEAR_STATE] - self.x_eq[:N_LINEAR_STATE]) / OBSERVATION_SCALE
            obs[SIN_PSI], obs[COS_PSI] = math.sin(xs[k, PHI]), math.cos(xs[k, PHI])
            obs[PREVIOUS_LAMBDA] = prev
            lam = float(self.lqr.act(obs)[0])
            x_next = np.asarray(self.interval(xs[k], lam)[0]).ravel()
            if not np.all(np.isfinite(x_next)):
                x_next = xs[k]
            xs[k + 1], lams[k], prev = x_next, lam, lam
        return _Plan(xs, lams[self.block_first].copy())

    def _shift(self, plan: _Plan) -> _Plan:
        """The plan one control period later: nodes shifted (the last extrapolated), lambda per interval
        shifted and re-blocked."""
        x = np.empty_like(plan.x)
        x[:-1] = plan.x[1:]
        x[-1] = 2.0 * plan.x[-1] - plan.x[-2]
        per_interval = plan.u[self.block_of]
        shifted = np.concatenate([per_interval[1:], per_interval[-1:]])
        return _Plan(x, shifted[self.block_first].copy())

    def _consistent(self, plan: _Plan, x0: NDArray[np.float64]) -> bool:
        """Whether the observed state continues the (shifted) plan: the same bulge phase to 0.01 rad and the
        radius within 2 km of the prediction; otherwise the observation is from another episode."""
        dpsi = math.remainder(x0[PHI] - plan.x[0, PHI], 2.0 * math.pi)
        return abs(dpsi) < 0.01 and abs(x0[R] - plan.x[0, R]) < 2e3

    def _qp_solve(self, H, g, A, lba, uba, lbx, ubx, z0) -> tuple[NDArray[np.float64] | None, bool]:
        """The condensed QP's solution and whether the solver succeeded (the seam the failure test uses)."""
        sol = self._qp(h=H, g=g, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx, x0=z0)
        z = np.asarray(sol["x"]).ravel()
        return z, bool(self._qp.stats().get("success", False))

    def _regulation_cost(
        self, x0: NDArray, xbar: NDArray, c: NDArray, M: NDArray, u_int: NDArray, lam_prev: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Hessian (n_u, n_u) and gradient (n_u,) in the blocked steps of the regulation cost: ``Q`` on the
        nodes' deviation from the periodic steady state (``P`` on the last), ``R`` on lambda's from its own."""
        N, n_u = self.n_intervals, self.n_u
        dx_ref, lam_ref = self._reference(x0)
        W = 1.0 / self.scales
        e0 = (xbar[1:, :N_LINEAR_STATE] + c[1:, :N_LINEAR_STATE] - self.x_eq[:N_LINEAR_STATE] - dx_ref[1:]) * W
        Me = M[1:, :N_LINEAR_STATE, :] * W[None, :, None]  # (N, 7, n_u)
        weights = np.repeat(self.Q[None], N, axis=0)
        weights[-1] = self.P
        QM = np.einsum("kij,kjn->kin", weights, Me)
        H = np.einsum("kim,kin->mn", Me, QM)
        g = np.einsum("ki,kin->n", e0, QM)
        # Lambda cost: R (ubar + dlam - lam_ref)^2 on every interval.
        H += np.diag(self.R * np.asarray(self.blocks, dtype=float))
        g += self.R * np.bincount(self.block_of, weights=u_int - lam_ref, minlength=n_u)
        return 2.0 * H, 2.0 * g

    def _filter_cost(
        self, x0: NDArray, xbar: NDArray, c: NDArray, M: NDArray, u_int: NDArray, lam_prev: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Hessian (n_u, n_u) and gradient (n_u,) in the blocked steps of the filter cost ``R sum_k (lambda_k -
        a_k)^2`` over the intervals, ``a_k`` the LQR's action at the predicted node: its command slew-limited
        from the interval before (so that its own closed loop costs nothing), linearised at the plan (the
        command by central differences, which see its saturation and its blend)."""
        N = self.n_intervals
        psi = float(x0[PHI]) + self.orbital_rate * np.arange(N) * self.control_period_s
        dx = xbar[:N, :N_LINEAR_STATE] + c[:N, :N_LINEAR_STATE] - self.x_eq[:N_LINEAR_STATE]  # (N, 7)
        h = 1e-6 * self.scales
        probes = dx[:, None, :] + np.concatenate([np.diag(h), -np.diag(h)])[None]  # (N, 14, 7)
        sin_p, cos_p = (np.broadcast_to(f(psi)[:, None], probes.shape[:2]) for f in (np.sin, np.cos))
        lam_lqr = self.lqr.command_at(dx, np.sin(psi), np.cos(psi))
        probed = self.lqr.command_at(probes, sin_p, cos_p)
        gain = (probed[:, :N_LINEAR_STATE] - probed[:, N_LINEAR_STATE:]) / (2.0 * h)  # d lqr / d x_k, (N, 7)
        d_action = np.einsum("ki,kin->kn", gain, M[:N, :N_LINEAR_STATE, :])  # d a_k / d dlam, (N, n_u)
        before = np.concatenate([[lam_prev], u_int[:-1]])
        action = np.clip(lam_lqr, before - self.max_step, before + self.max_step)
        # Where the slew limit sets the action, it follows the interval before (lam_prev is given).
        held = np.flatnonzero(action != lam_lqr)
        d_action[held] = 0.0
        held = held[held > 0]
        d_action[held, self.block_of[held - 1]] = 1.0
        L = -d_action
        L[np.arange(N), self.block_of] += 1.0
        r0 = u_int - action
        return 2.0 * self.R * (L.T @ L), 2.0 * self.R * (L.T @ r0)

    def _iterate(self, plan: _Plan, x0: NDArray[np.float64], lam_prev: float) -> tuple[_Plan, bool]:
        """One Gauss-Newton SQP iteration of the multiple-shooting problem at ``plan``; ``(new plan, ok)``."""
        N, n_u = self.n_intervals, self.n_u
        xbar = plan.x.copy()
        xbar[0] = x0
        ubar = plan.u
        u_int = ubar[self.block_of]
        out = self._map(xbar[:-1].T, u_int[None, :])
        F = np.asarray(out[0]).T  # (N, 8)
        T = np.asarray(out[1]).ravel()  # (N,)
        J = np.asarray(out[2]).reshape(N_STATE + 1, N, N_STATE + 1).transpose(1, 0, 2)  # (N, 9, 9): J[k] = block k
        if not (np.all(np.isfinite(F)) and np.all(np.isfinite(J)) and np.all(np.isfinite(T))):
            return plan, False
        A, B = J[:, :N_STATE, :N_STATE], J[:, :N_STATE, N_STATE]
        Tx, Tu = J[:, N_STATE, :N_STATE], J[:, N_STATE, N_STATE]

        # Condensing: dx_k = c_k + M_k dlam, k = 0..N (dx_0 = 0: the first node is the measurement).
        c = np.zeros((N + 1, N_STATE))
        M = np.zeros((N + 1, N_STATE, n_u))
        for k in range(N):
            c[k + 1] = A[k] @ c[k] + F[k] - xbar[k + 1]
            M[k + 1] = A[k] @ M[k]
            M[k + 1, :, self.block_of[k]] += B[k]

        n_z = self._n_z
        H = np.zeros((n_z, n_z))
        g = np.zeros(n_z)
        cost = self._regulation_cost if self.cost == "regulation" else self._filter_cost
        H[:n_u, :n_u], g[:n_u] = cost(x0, xbar, c, M, u_int, lam_prev)
        lin_t, quad_t = self.tension_penalty
        lin_a, quad_a = self.attitude_penalty
        H[n_u, n_u] = 2.0 * quad_t
        H[n_u + 1, n_u + 1] = 2.0 * quad_a
        g[n_u], g[n_u + 1] = lin_t, lin_a

        # Rows: slew (n_u), tension (N), attitude (2 N), and with a ceiling the tension again (N).
        rows = np.zeros((self._n_rows, n_z))
        lba = np.full(self._n_rows, -np.inf)
        uba = np.full(self._n_rows, np.inf)
        rows[0, 0] = 1.0
        lba[0] = lam_prev - self.max_step - ubar[0]
        uba[0] = lam_prev + self.max_step - ubar[0]
        for j in range(1, n_u):
            rows[j, j], rows[j, j - 1] = 1.0, -1.0
            lba[j] = -self.max_step - (ubar[j] - ubar[j - 1])
            uba[j] = self.max_step - (ubar[j] - ubar[j - 1])
        r0 = n_u
        rows[r0 : r0 + N, :n_u] = np.einsum("ki,kin->kn", Tx, M[:-1])
        rows[r0 + np.arange(N), self.block_of] += Tu
        rows[r0 : r0 + N, n_u] = 1.0
        lba[r0 : r0 + N] = self.tension_floor_N - T - np.einsum("ki,ki->k", Tx, c[:-1])
        r1 = r0 + N
        theta = xbar[1:, THETA_P] + c[1:, THETA_P]
        rows[r1 : r1 + N, :n_u] = M[1:, THETA_P, :]
        rows[r1 : r1 + N, n_u + 1] = 1.0
        lba[r1 : r1 + N] = -self.attitude_bound_rad - theta
        r2 = r1 + N
        rows[r2 : r2 + N, :n_u] = M[1:, THETA_P, :]
        rows[r2 : r2 + N, n_u + 1] = -1.0
        uba[r2 : r2 + N] = self.attitude_bound_rad - theta
        if self.tension_ceiling_N is not None:  # the tension's rows again, bounded above by the same slack
            r3 = r2 + N
            rows[r3 : r3 + N, :n_u] = rows[r0 : r0 + N, :n_u]
            rows[r3 : r3 + N, n_u] = -1.0
            uba[r3 : r3 + N] = self.tension_ceiling_N - T - np.einsum("ki,ki->k", Tx, c[:-1])
        lbx = np.concatenate([-1.0 - ubar, [0.0, 0.0]])
        ubx = np.concatenate([1.0 - ubar, [np.inf, np.inf]])
        z0 = np.zeros(n_z)

        self.stats["solves"] += 1
        z, ok = self._qp_solve(H, g, rows, lba, uba, lbx, ubx, z0)
        if not ok or z is None or not np.all(np.isfinite(z)):
            return plan, False
        du = z[:n_u]
        x_new = xbar + c + M @ du
        u_new = np.clip(ubar + du, -1.0, 1.0)
        return _Plan(x_new, u_new), True

    def _act_one(self, obs: NDArray, row: int, fresh: bool) -> float:
        """The command for one observation row, updating that row's plan."""
        start = time.perf_counter()
        lam_prev = float(obs[PREVIOUS_LAMBDA])
        if float(obs[SIN_PSI]) ** 2 + float(obs[COS_PSI]) ** 2 < 0.5:  # padding, not an observation
            self._plans.pop(row, None)
            return self.lam_eq
        if fresh or row not in self._row_times:
            self._row_times[row], self._row_failures[row] = [], 0
        x0 = self.model_state(obs)
        plan = self._plans.get(row)
        if plan is not None:
            plan = self._shift(plan)
            if fresh or not self._consistent(plan, x0):
                plan = None
        iterations = self.sqp_iterations
        if plan is None:
            self.stats["resets"] += 1
            plan = self._rollout_lqr(x0, lam_prev)
            iterations = self.start_iterations
            shifted = None
        else:
            shifted = plan
        ok = True
        for _ in range(iterations):
            plan, ok = self._iterate(plan, x0, lam_prev)
            if not ok:
                break
        if ok:
            lam = float(plan.u[0])
            self._plans[row] = plan
        else:
            self.stats["failures"] += 1
            self._row_failures[row] += 1
            if self.fallback == "plan" and shifted is not None and np.all(np.isfinite(shifted.u)):
                self.stats["fallback_plan"] += 1
                lam = float(shifted.u[0])
                self._plans[row] = shifted
            else:
                self.stats["fallback_lqr"] += 1
                lam = float(self.lqr.command(obs)[0])
                self._plans.pop(row, None)
        lam = min(max(lam, lam_prev - self.max_step), lam_prev + self.max_step)
        lam = min(max(lam, -1.0), 1.0)
        if row in self._plans:
            self._plans[row].u[0] = lam
        elapsed = time.perf_counter() - start
        self.stats["solve_times_s"].append(elapsed)
        self._row_times[row].append(elapsed)
        return lam

    # --- the predictor interface ----------------------------------------------------------------------------

    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """Stable-Baselines3's ``predict``: the action (1,) for one observation (10,) or (n, 1) for a batch
        (n, 10), one plan per row. ``episode_start`` (bools, one per row) resets a row's plan; ``state`` is
        returned unchanged (the plans live in the agent)."""
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape[-1] != N_OBS or obs.ndim not in (1, 2):
            raise ValueError(f"observation must have shape ({N_OBS},) or (n, {N_OBS}), got {obs.shape}")
        rows = obs[None] if obs.ndim == 1 else obs
        starts = np.zeros(len(rows), dtype=bool)
        if episode_start is not None:
            starts = np.broadcast_to(np.asarray(episode_start, dtype=bool).ravel(), (len(rows),))
        actions = np.array([[self._act_one(row, i, bool(starts[i]))] for i, row in enumerate(rows)], dtype=np.float32)
        return (actions[0] if obs.ndim == 1 else actions), state


def build_nlp(agent: NMPCAgent, solver: str, options: dict[str, Any] | None = None) -> tuple[Any, Any]:
    """The agent's multiple-shooting problem as a full NLP for ``casadi.nlpsol`` (``"ipopt"``,
    ``"sqpmethod"``, ``"fatrop"``), solved to convergence: what the measurement of ``docs/nmpc.md`` sets
    against the agent's one Gauss-Newton iteration per step.

    The same model (the folded RK4 interval, as SX, expanded), blocking, cost, slew limits and bounds; the
    soft tension and attitude bounds as squared-hinge plus linear penalties of the violation (the agent
    uses one slack each, the same penalty). Decision variables stage-wise, ``x_0, u_0, x_1, u_1, ...,
    x_N`` (FATROP's structure detection wants that order), ``u_k`` the interval's lambda, equal within a
    block by an equality constraint.

    Returns ``(solver, pack)``: the nlpsol and ``pack(x0, lam_prev, plan)``, the keyword arguments
    of a call warm-started from ``plan``.

    Raises
    ------
    ValueError
        For an agent whose ``cost`` is not ``"regulation"`` (the filter's cost is not built here).
    """
    if agent.cost != "regulation":
        raise ValueError(f"agent.cost = {agent.cost!r}: build_nlp builds the 'regulation' cost only")
    casadi = _casadi()
    from tether_env.physics import symbolic

    N = agent.n_intervals
    task = agent.task
    xs, ls = casadi.SX.sym("x", N_STATE), casadi.SX.sym("lam", 1)
    u = casadi.vertcat(ls, float(task.equilibrium.u[1]), float(task.equilibrium.u[2]))
    xn, tn = symbolic.rk4_step(
        xs, u, casadi.DM(agent.params), task.substep_s, task.substeps, symbolic.n_quad_of(agent.params)
    )
    step = casadi.Function("step", [xs, ls], [xn, tn])
    x_sym = [casadi.MX.sym(f"x{k}", N_STATE) for k in range(N + 1)]
    u_sym = [casadi.MX.sym(f"u{k}", 1) for k in range(N)]
    p = casadi.MX.sym("p", N_STATE + 1 + 7 * (N + 1) + N)
    x0, lam_prev = p[:N_STATE], p[N_STATE]
    ref = casadi.reshape(p[N_STATE + 1 : N_STATE + 1 + 7 * (N + 1)], 7, N + 1)  # column k: node k
    lam_ref = p[N_STATE + 1 + 7 * (N + 1) :]
    W = casadi.DM(1.0 / agent.scales)
    x_eq7 = casadi.DM(agent.x_eq[:N_LINEAR_STATE])
    f = 0
    g, lbg, ubg = [x_sym[0] - x0], [0.0] * N_STATE, [0.0] * N_STATE
    for k in range(N):
        x_next, tension = step(x_sym[k], u_sym[k])
        prev = lam_prev if k == 0 else u_sym[k - 1]
        free = k == 0 or agent.block_of[k] != agent.block_of[k - 1]
        g += [u_sym[k] - prev, x_sym[k + 1] - x_next]
        lbg += [-agent.max_step if free else 0.0] + [0.0] * N_STATE
        ubg += [agent.max_step if free else 0.0] + [0.0] * N_STATE
        viol_t = casadi.fmax(agent.tension_floor_N - tension, 0.0)
        f += agent.tension_penalty[1] * viol_t**2 + agent.tension_penalty[0] * viol_t
        e = (x_sym[k + 1][:N_LINEAR_STATE] - x_eq7 - ref[:, k + 1]) * W
        f += casadi.bilin(casadi.DM(agent.P if k == N - 1 else agent.Q), e, e) + agent.R * (u_sym[k] - lam_ref[k]) ** 2
        viol_a = casadi.fmax(casadi.fabs(x_sym[k + 1][THETA_P]) - agent.attitude_bound_rad, 0.0)
        f += agent.attitude_penalty[1] * viol_a**2 + agent.attitude_penalty[0] * viol_a
    w = []
    for k in range(N):
        w += [x_sym[k], u_sym[k]]
    w.append(x_sym[N])
    nlp = {"x": casadi.vertcat(*w), "f": f, "g": casadi.vertcat(*g), "p": p}
    lbw = ([-np.inf] * N_STATE + [-1.0]) * N + [-np.inf] * N_STATE
    ubw = ([np.inf] * N_STATE + [1.0]) * N + [np.inf] * N_STATE
    options = {"expand": True, **(options or {})}
    if solver == "fatrop":
        options.setdefault("equality", [lo == hi for lo, hi in zip(lbg, ubg, strict=True)])
    solver_fn = casadi.nlpsol("nmpc_nlp", solver, nlp, options)

    def pack(x0v: NDArray, lam_prev_v: float, plan: _Plan) -> dict[str, Any]:
        dx_ref, lam_ref_v = agent._reference(x0v)
        u_int = plan.u[agent.block_of]
        guess: list[float] = []
        for k in range(N):
            guess += [*plan.x[k], u_int[k]]
        guess += [*plan.x[N]]
        pv = np.concatenate([x0v, [lam_prev_v], dx_ref.ravel(), lam_ref_v])
        return {"x0": guess, "p": pv, "lbx": lbw, "ubx": ubw, "lbg": lbg, "ubg": ubg}

    return solver_fn, pack


__all__ = [
    "COSTS",
    "DEFAULT_BLOCKS",
    "DEFAULT_Q",
    "FALLBACKS",
    "FILTER_BLOCKS",
    "QP_SOLVERS",
    "NMPCAgent",
    "build_nlp",
    "interval_function",
    "planner_params",
]


# --- measurement (docs/nmpc.md) ------------------------------------------------------------------------------


def run_episode(agent: Any, env: gym.Env, seed: int, options: dict[str, Any] | None = None) -> dict[str, Any]:
    """One episode of ``agent`` on ``env``: termination, return, RMS altitude error (whole episode and after the
    1500 s recovery window), wall time."""
    obs, info = env.reset(seed=seed, options=options)
    errors, total, k = [info["altitude_error_km"]], 0.0, 0
    start = time.perf_counter()
    while True:
        action, _ = agent.predict(obs, episode_start=np.array([k == 0]))
        obs, reward, terminated, truncated, info = env.step(action)
        errors.append(info["altitude_error_km"])
        total, k = total + float(reward), k + 1
        if terminated or truncated:
            break
    e = np.asarray(errors)
    late = e[int(1500.0 / env.unwrapped.control_period_s) :]
    return {
        "steps": k,
        "termination": info["termination"] if terminated else "",
        "return": total,
        "rms_km": float(np.sqrt(np.mean(e**2))),
        "rms_after_recovery_km": float(np.sqrt(np.mean(late**2))) if late.size else math.nan,
        "wall_s": time.perf_counter() - start,
    }


def _episodes_main(args: Any) -> None:
    import json

    import tether_env  # noqa: F401 - registers the environment

    kwargs = json.loads(args.env) if args.env else {}
    for seed in args.seeds:
        env = gym.make("AtmoTether-v0", **kwargs)
        options = {"altitude_offset_km": args.offset_km} if args.offset_km is not None else None
        nmpc = NMPCAgent(env, **(json.loads(args.agent) if args.agent else {}))
        row = {"seed": seed, "lqr": run_episode(LQRAgent(env), env, seed, options)}
        row["nmpc"] = run_episode(nmpc, env, seed, options)
        row["nmpc"].update(nmpc.solve_time_summary())
        print(json.dumps(row), flush=True)


def _solvers_main(args: Any) -> None:
    """Solve states met along an episode with the agent's real-time iteration and with full NLP solvers."""
    import json

    import tether_env  # noqa: F401 - registers the environment

    env = gym.make("AtmoTether-v0")
    agent = NMPCAgent(env)
    obs, _ = env.reset(seed=args.seed, options={"altitude_offset_km": args.offset_km})
    cases = []
    for k in range(args.steps):
        if k > 0 and k % args.every == 0:
            x0 = agent.model_state(obs)
            cases.append((x0, float(obs[PREVIOUS_LAMBDA]), agent._shift(agent._plans[0])))
        action, _ = agent.predict(obs, episode_start=np.array([k == 0]))
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    quiet = {"print_time": False}
    solvers = {
        "ipopt": (
            "ipopt",
            {
                **quiet,
                "ipopt": {
                    "print_level": 0,
                    "mu_strategy": "adaptive",
                    "warm_start_init_point": "yes",
                    "tol": 1e-6,
                    "max_iter": 200,
                    "sb": "yes",
                },
            },
        ),
        "sqpmethod+qrqp": (
            "sqpmethod",
            {
                **quiet,
                "qpsol": "qrqp",
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "max_iter": 50,
                "qpsol_options": {
                    "print_iter": False,
                    "print_header": False,
                    "print_info": False,
                    "error_on_fail": False,
                },
            },
        ),
        "fatrop": ("fatrop", {**quiet, "structure_detection": "auto", "fatrop": {"print_level": 0}}),
    }
    for name, (plugin, options) in solvers.items():
        if args.only and name not in args.only:
            continue
        try:
            t0 = time.perf_counter()
            nlp, pack = build_nlp(agent, plugin, options)
            build = time.perf_counter() - t0
        except Exception as error:
            print(json.dumps({"solver": name, "error": str(error)[:300]}), flush=True)
            continue
        times, ok, first_diff = [], 0, []
        for x0, lam_prev, plan in cases:
            t0 = time.perf_counter()
            try:
                sol = nlp(**pack(x0, lam_prev, plan))
                success = bool(nlp.stats().get("success", False))
            except Exception:
                success, sol = False, None
            times.append(time.perf_counter() - t0)
            ok += success
            if sol is not None:
                first_diff.append(abs(float(sol["x"][N_STATE]) - plan.u[0]))
        t = np.asarray(times) * 1e3
        print(
            json.dumps(
                {
                    "solver": name,
                    "build_s": round(build, 2),
                    "cases": len(cases),
                    "converged": ok,
                    "median_ms": float(np.median(t)),
                    "p99_ms": float(np.percentile(t, 99)),
                    "max_ms": float(t.max()),
                    "median_first_lambda_difference": float(np.median(first_diff)) if first_diff else None,
                }
            ),
            flush=True,
        )


def main(argv: Sequence[str] | None = None) -> None:
    """``python -m agents.controllers.nmpc {episodes,solvers} ...``: the measurements of ``docs/nmpc.md``."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m agents.controllers.nmpc", description=main.__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    ep = sub.add_parser("episodes", help="NMPC and LQR paired on the same seeds, one JSON line per seed")
    ep.add_argument("--seeds", type=int, nargs="+", default=[0])
    ep.add_argument("--env", default="", help="environment keywords as JSON, e.g. '{\"episode_duration_s\": 600}'")
    ep.add_argument("--agent", default="", help="NMPCAgent keywords as JSON, e.g. '{\"blocks\": [1, 1, 2]}'")
    ep.add_argument("--offset-km", type=float, default=None, help="an exact initial offset (reset option)")
    sv = sub.add_parser("solvers", help="full NLP solvers on states met along an episode")
    sv.add_argument("--seed", type=int, default=2)
    sv.add_argument("--offset-km", type=float, default=-8.0)
    sv.add_argument("--steps", type=int, default=400)
    sv.add_argument("--every", type=int, default=20)
    sv.add_argument("--only", nargs="*", default=None)
    args = parser.parse_args(argv)
    (_episodes_main if args.command == "episodes" else _solvers_main)(args)


if __name__ == "__main__":
    main()


def time_episode(duration_s: float | None = None, seed: int = 0) -> dict[str, float]:
    """The NMPC's speed on one episode (the nominal suite's first, master ``seed``), against the reference LQR
    on the same episode in the same run: the solve time per control step (median, p99, max, ms), the
    episode's wall time and the LQR's, s, and their ratio. ``duration_s`` shortens the episode (None: the
    whole orbit, the environment's default)."""
    from agents.workbench.evaluation import run_episode
    from agents.workbench.suites import suite_episodes
    from tether_env import ENV_ID

    spec = suite_episodes("nominal", seed, 1)[0]
    kwargs = {} if duration_s is None else {"episode_duration_s": float(duration_s)}
    env = gym.make(ENV_ID, max_episode_steps=-1, **kwargs)
    try:
        nmpc, lqr = NMPCAgent(env), LQRAgent(env)
        start = time.perf_counter()
        result = run_episode(env, nmpc, spec)
        nmpc_s = time.perf_counter() - start
        start = time.perf_counter()
        run_episode(env, lqr, spec)
        lqr_s = time.perf_counter() - start
    finally:
        env.close()
    return {
        "steps": result.steps,
        "solve_time_median_ms": result.solve_time_median_ms,
        "solve_time_p99_ms": result.solve_time_p99_ms,
        "solve_time_max_ms": result.solve_time_max_ms,
        "planner_failures": result.planner_failures,
        "episode_wall_s": nmpc_s,
        "lqr_episode_wall_s": lqr_s,
        "ratio_to_lqr": nmpc_s / lqr_s,
    }
