"""An LQR reference that adapts to the density scale: the reference of :mod:`agents.controllers.lqr` with the
plant's density scale ``s`` (plant density / model density) estimated online and its operating point re-trimmed
for the estimate (issue 19, item 4; the design and its measurements are in ``docs/adaptive.md``).

What it knows is what the LQR knows: the environment's nominal model and equilibrium, the bulge amplitude the
environment is configured with, the control period and substeps, and the task's thrust law. What it sees is
the observation only (the 7 scaled state deviations, float32; the bulge phase as sine and cosine; the previous
lambda).

**The estimator** (a scalar extended Kalman filter on ``theta = log s``). From the previous observation (the
state ``x_{k-1}``, the bulge phase) and the lambda applied since (the new observation's previous lambda) it
predicts the new state with the plant's own integrator, :func:`tether_env.physics.core.rk4` over one control
period at the substeps of the task, at the density ``s_hat`` (the packed vector's ``rho0`` times ``s_hat``;
the bulge at the configured amplitude with its apex at phase 0, the previous state's longitude set to the
observed phase) and at ``s_hat (1 + delta)`` for the sensitivity ``H = dx_k / dtheta``. With the innovation
``e = x_k - x_hat_k`` in observation units and the measurement noise ``sigma`` per entry,

    P^- = P + q,   P = 1 / (1 / P^- + H.H / sigma^2),   theta += clip(P H.e / sigma^2, +/-max_update),

``theta`` then bounded to ``log`` of ``density_bounds``. The information comes mostly from the pitch rate and
the attitude (the plate's aerodynamic moment is proportional to the density: one per cent of density moves the
pitch rate by about 1.3e-3 rad/s over a 0.5 s period, against a float32 resolution of about 1e-9 rad/s), a
little from the radial velocity. No update is made at an episode's first step (no previous observation:
``s_hat = 1``), when a state entry is at its clip bound or not finite, or when the prediction slackens the
tether. The random walk ``q`` (``process_noise``) keeps it tracking.

**The thrust in the prediction.** Held and bulge-tracking: the equilibrium's thrust as commanded, applied by
the law (the packed vector carries it). Station-keeping: the thrust level is not observed, so the agent runs a
replica of the orbiter's law (:func:`tether_env.physics.core.station_keeping`, with the nominal model's time
constant and limit) on the states it observes and its density estimate, started at the equilibrium's level at
each episode's start, as the environment starts it.

**The feedforward.** The LQR's operating point ``(x_op, lambda_op)`` is the quasi-static trim of
:mod:`tether_env.reproduction.orbit` at the density factor ``s_ff`` with the thrust held at the equilibrium's
(at the bulge's mean the held and bulge-tracking laws apply the same thrust), interpolated linearly in
``log s`` between trims computed once, at construction, on a grid of step ``trim_step``. ``s_ff`` is the
estimate with a dead band: ``log s_ff = sign(theta) max(|theta| - log(1 + deadband), 0)``, so that at
``s = 1`` the agent is the LQR exactly, and it is clipped to ``[trim_min, max_trim_density]``: above the held
thrust's fold (``f* = 1.0762``) no trim exists at the equilibrium's altitude, and the feedforward stays at the
last one below it. The feedback is the LQR's two-time-scale design, the nominal one by default or (with
``relinearize``) re-designed on the linearisation at the grid trim nearest ``s_ff``; the bulge feedforward is
the LQR's, on the same linear model. With the station-keeping law the operating point stays the equilibrium's
(the orbiter, not lambda, makes up the drag) and only the estimate runs.

The agent is stateful (the previous observation, the estimate and its variance per row): ``predict`` keeps a
state per batch row and starts a row afresh where ``episode_start`` is true (a new batch shape starts every
row afresh, as does :meth:`reset`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from agents.controllers.base import task_of
from agents.controllers.lqr import DEFAULT_Q_SLOW, LQRAgent
from tether_env.analysis.disturbance import BulgeRegulator, bulge_regulator
from tether_env.analysis.equilibrium import Equilibrium
from tether_env.analysis.linearize import linearize
from tether_env.analysis.lqr import PAPER_R, SampledDesign, design_two_time_scale
from tether_env.envs.observation import (
    COS_PSI,
    N_OBS,
    OBSERVATION_SCALE,
    PREVIOUS_LAMBDA,
    SIN_PSI,
    STATE_BOUND,
    slew_limited,
    state_deviation,
)
from tether_env.physics import core
from tether_env.physics.model import pack_params, with_bulge
from tether_env.physics.params import check_range
from tether_env.physics.state import LAMBDA, N_LINEAR_STATE, N_STATE, PHI, THRUST_Y
from tether_env.physics.thrust import ThrustLaw
from tether_env.reproduction.orbit import trim_sweep

#: The held thrust's trim fold at the 300 km equilibrium (docs/robustness.md): no trim above it.
HELD_THRUST_FOLD = 1.0762


class LQRAdaptiveAgent(LQRAgent):
    """The LQR reference with the density scale estimated online and the operating point following it.

    Parameters
    ----------
    env
        An ``AtmoTether-v0`` environment (see :class:`~agents.controllers.lqr.LQRAgent`).
    Q_slow, R_slow, plate_frequency, plate_damping, slow_limit, slew_per_s, bulge_feedforward
        The LQR's design (:class:`~agents.controllers.lqr.LQRAgent`).
    density_bounds
        ``(low, high)`` bounds of the estimate ``s_hat``, ``0 < low <= 1 <= high <= 10``.
    initial_std
        Prior standard deviation of ``log s`` at an episode's start, > 0 (at most 5).
    process_noise
        Standard deviation of the random walk of ``log s`` per control period, >= 0 (at most 1).
    measurement_noise
        Standard deviation of the one-step prediction error per observation entry, observation units, > 0.
    max_update
        Largest change of ``log s_hat`` per control period, > 0 (at most 1).
    sensitivity_step
        The relative density step ``delta`` of the sensitivity, in (0, 0.2].
    deadband
        Relative dead band of the feedforward around ``s = 1``, in [0, 0.5).
    trim_step
        Grid step of the trims in ``log s``, in (0, 0.2].
    max_trim_density
        Largest density factor the feedforward is trimmed for, in (1, 1.0762) (the held thrust's fold).
    relinearize
        Re-design the feedback on the linearisation at the grid trim nearest the feedforward's density.

    Raises
    ------
    ValueError
        If ``env`` is not an AtmoTether-v0 environment or an argument is outside its range (the message names
        the parameter, its value and the range).
    """

    def __init__(
        self,
        env: gym.Env,
        Q_slow: Sequence[float] = DEFAULT_Q_SLOW,
        R_slow: float = PAPER_R,
        plate_frequency: float = 2.0,
        plate_damping: float = 0.5,
        slow_limit: float = 0.5,
        slew_per_s: float = 0.1,
        bulge_feedforward: bool = True,
        density_bounds: tuple[float, float] = (0.3, 3.0),
        initial_std: float = 0.5,
        process_noise: float = 0.003,
        measurement_noise: float = 1e-3,
        max_update: float = 0.05,
        sensitivity_step: float = 0.01,
        deadband: float = 0.02,
        trim_step: float = 0.02,
        max_trim_density: float = 1.06,
        relinearize: bool = False,
    ) -> None:
        if not isinstance(density_bounds, (tuple, list)) or len(density_bounds) != 2:
            raise ValueError(f"density_bounds = {density_bounds!r} must be a pair (low, high)")
        check_range("density_bounds[0]", density_bounds[0], 0.0, 1.0, low_open=True)
        check_range("density_bounds[1]", density_bounds[1], 1.0, 10.0)
        check_range("initial_std", initial_std, 0.0, 5.0, low_open=True)
        check_range("process_noise", process_noise, 0.0, 1.0)
        check_range("measurement_noise", measurement_noise, 0.0, 1.0, low_open=True)
        check_range("max_update", max_update, 0.0, 1.0, low_open=True)
        check_range("sensitivity_step", sensitivity_step, 0.0, 0.2, low_open=True)
        check_range("deadband", deadband, 0.0, 0.5, high_open=True)
        check_range("trim_step", trim_step, 0.0, 0.2, low_open=True)
        check_range("max_trim_density", max_trim_density, 1.0, HELD_THRUST_FOLD, low_open=True, high_open=True)
        if not isinstance(relinearize, bool):
            raise ValueError(f"relinearize = {relinearize!r} must be True or False")
        super().__init__(env, Q_slow, R_slow, plate_frequency, plate_damping, slow_limit, slew_per_s, bulge_feedforward)
        task = task_of(env, "LQRAdaptiveAgent")
        self.thrust_law = task.thrust_law
        self.substeps = task.substeps
        self.substep_s = task.substep_s
        self.configured_bulge_amplitude = float(task.config.resolved("bulge_amplitude"))
        self.theta_bounds = (math.log(density_bounds[0]), math.log(density_bounds[1]))
        self.P0 = float(initial_std) ** 2
        self.q = float(process_noise) ** 2
        self.inv_r = 1.0 / float(measurement_noise) ** 2
        self.max_update = float(max_update)
        self.delta = float(sensitivity_step)
        self.log_deadband = math.log1p(deadband)
        self.relinearize = relinearize
        self._design_args = {
            "Q_slow": Q_slow,
            "R_slow": R_slow,
            "plate_frequency": plate_frequency,
            "plate_damping": plate_damping,
            "slow_limit": slow_limit,
        }
        # The prediction's packed vector: the nominal model, the configured bulge with its apex at phase 0.
        self._p_nominal = with_bulge(pack_params(task.model), self.configured_bulge_amplitude, 0.0)
        self._rho0 = float(self._p_nominal[core.P_RHO0])
        self._u_eq = np.asarray(self.equilibrium.u, dtype=np.float64).copy()
        self._x_eq = np.asarray(self.equilibrium.x, dtype=np.float64).copy()
        self._station_keeping = self.thrust_law is ThrustLaw.STATION_KEEPING
        # The trims on a grid of log s (held thrust: the bulge's mean), from the lower bound to max_trim_density.
        lo = math.log(density_bounds[0])
        hi = math.log(max_trim_density)
        n_lo, n_hi = math.ceil(-lo / trim_step - 1e-9), math.floor(hi / trim_step + 1e-9)
        nodes = np.concatenate([np.arange(-n_lo, n_hi + 1) * trim_step, [hi] if hi > n_hi * trim_step else []])
        nodes[0] = min(nodes[0], lo)
        trims = trim_sweep(self.equilibrium, [float(math.exp(v)) for v in nodes], ThrustLaw.HELD)
        keep = [i for i, t in enumerate(trims) if t is not None]
        # The branch is continuous from f = 1: keep the contiguous run of trims that contains f = 1.
        self._trims = [trims[i] for i in keep]
        self._log_nodes = nodes[keep]
        self._x_op = np.array([t.x[:N_LINEAR_STATE] - self._x_eq[:N_LINEAR_STATE] for t in self._trims])
        self._lam_op = np.array([t.lam for t in self._trims]) - self.equilibrium.lam
        self.log_ff_bounds = (float(self._log_nodes[0]), float(self._log_nodes[-1]))
        self._designs: dict[int, tuple[SampledDesign, BulgeRegulator]] = {}
        self._rows = 0
        self.reset()

    # ------------------------------------------------------------------ the estimate

    def reset(self, n: int | None = None) -> None:
        """Start every row afresh (``n`` rows; the current number if None)."""
        self._rows = self._rows if n is None else int(n)
        n = self._rows
        self.theta = np.zeros(n)
        self.P = np.full(n, self.P0)
        self._previous = np.zeros((n, N_OBS))
        self._has_previous = np.zeros(n, dtype=bool)
        self._level = np.full(n, self._u_eq[THRUST_Y])
        self.updates = np.zeros(n, dtype=np.int64)

    def _start_rows(self, rows: NDArray[np.bool_]) -> None:
        self.theta[rows] = 0.0
        self.P[rows] = self.P0
        self._has_previous[rows] = False
        self._level[rows] = self._u_eq[THRUST_Y]
        self.updates[rows] = 0

    @property
    def density_estimate(self) -> NDArray[np.float64]:
        """``s_hat`` per row (n,)."""
        return np.exp(self.theta)

    def _packed(self, s: float) -> NDArray[np.float64]:
        p = self._p_nominal.copy()
        p[core.P_RHO0] = self._rho0 * s
        return p

    def _state_of(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        x = self._x_eq.copy()
        x[:N_LINEAR_STATE] += obs[:N_LINEAR_STATE] * OBSERVATION_SCALE
        x[PHI] = math.atan2(obs[SIN_PSI], obs[COS_PSI])
        return x

    def _update(self, i: int, obs: NDArray[np.float64]) -> None:
        """One filter step of row ``i`` from its previous observation to ``obs``."""
        prev = self._previous[i]
        if not (np.all(np.isfinite(obs)) and np.all(np.abs(prev[:N_LINEAR_STATE]) < STATE_BOUND)):
            return
        if not np.all(np.abs(obs[:N_LINEAR_STATE]) < STATE_BOUND):
            return
        x_prev = self._state_of(prev)
        s = math.exp(self.theta[i])
        p = self._packed(s)
        u = self._u_eq.copy()
        u[LAMBDA] = obs[PREVIOUS_LAMBDA]
        if self._station_keeping:
            u[THRUST_Y] = self._level[i]
            core.station_keeping(x_prev, u, p, self.control_period_s)
            self._level[i] = u[THRUST_Y]
        out = np.empty(N_STATE)
        out_d = np.empty(N_STATE)
        tension = core.rk4(x_prev, u, p, self.substep_s, self.substeps, out)
        core.rk4(x_prev, u, self._packed(s * (1.0 + self.delta)), self.substep_s, self.substeps, out_d)
        if not (tension > 0.0 and np.all(np.isfinite(out)) and np.all(np.isfinite(out_d))):
            return
        scale = OBSERVATION_SCALE
        H = (out_d[:N_LINEAR_STATE] - out[:N_LINEAR_STATE]) / scale / math.log1p(self.delta)
        e = obs[:N_LINEAR_STATE] - (out[:N_LINEAR_STATE] - self._x_eq[:N_LINEAR_STATE]) / scale
        P_prior = self.P[i] + self.q
        P_post = 1.0 / (1.0 / P_prior + float(H @ H) * self.inv_r)
        step = P_post * float(H @ e) * self.inv_r
        theta = self.theta[i] + min(max(step, -self.max_update), self.max_update)
        self.theta[i] = min(max(theta, self.theta_bounds[0]), self.theta_bounds[1])
        self.P[i] = P_post
        self.updates[i] += 1

    def observe(self, observation: NDArray, episode_start: NDArray | None = None) -> None:
        """Advance the estimate with observations (n, 10) or (10,) (``episode_start`` (n,): rows that start)."""
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float64))
        if obs.shape[-1] != N_OBS or obs.ndim != 2:
            raise ValueError(f"observation must have shape (10,) or (n, 10), got {np.shape(observation)}")
        n = obs.shape[0]
        if n != self._rows:
            self.reset(n)
        if episode_start is not None:
            start = np.broadcast_to(np.asarray(episode_start, dtype=bool).ravel(), (n,))
            self._start_rows(start)
        for i in range(n):
            if self._has_previous[i]:
                self._update(i, obs[i])
        self._previous[:] = obs
        self._has_previous[:] = True

    # ------------------------------------------------------------------ the control law

    def feedforward_log_density(self, theta: NDArray | None = None) -> NDArray[np.float64]:
        """``log s_ff`` per row: the estimate with the dead band, clipped to the trimmed range."""
        theta = self.theta if theta is None else np.asarray(theta, dtype=float)
        if self._station_keeping:
            return np.zeros_like(theta)
        shrunk = np.sign(theta) * np.maximum(np.abs(theta) - self.log_deadband, 0.0)
        return np.clip(shrunk, *self.log_ff_bounds)

    def _design_at(self, node: int) -> tuple[SampledDesign, BulgeRegulator]:
        if node not in self._designs:
            trim = self._trims[node]
            eq0 = self.equilibrium
            model = eq0.model.replace(density_scale=float(math.exp(self._log_nodes[node])))
            eq = Equilibrium(model=model, lam=trim.lam, x=trim.x, u=trim.u, residual=trim.residual)
            lm = linearize(eq)
            design = design_two_time_scale(lm, self.control_period_s, **self._design_args)
            self._designs[node] = (design, bulge_regulator(lm))
        return self._designs[node]

    def command(self, observation: NDArray) -> NDArray[np.float32]:
        """The control law's lambda before the slew limit, saturated to [-1, 1], for the current estimate:
        (..., 1) for observations (..., 10) whose rows are the estimate's rows (or one row for all)."""
        obs = np.asarray(observation, dtype=np.float64)
        batch = obs.reshape(-1, N_OBS)
        log_ff = self.feedforward_log_density()
        if log_ff.shape[0] != batch.shape[0]:
            log_ff = np.zeros(batch.shape[0])
        lam = np.empty(batch.shape[0])
        nominal = log_ff == 0.0
        if np.any(nominal):  # exactly the LQR
            lam[nominal] = super().command(batch[nominal])[:, 0]
        for i in np.flatnonzero(~nominal):
            lam[i] = self._row_command(batch[i], float(log_ff[i]))
        return lam.reshape(*obs.shape[:-1], 1).astype(np.float32)

    def _row_command(self, obs: NDArray[np.float64], log_ff: float) -> float:
        x_op = np.array([np.interp(log_ff, self._log_nodes, self._x_op[:, j]) for j in range(N_LINEAR_STATE)])
        lam_op = float(np.interp(log_ff, self._log_nodes, self._lam_op)) + self.equilibrium.lam
        design, regulator = self.design, self.regulator
        if self.relinearize:
            design, regulator = self._design_at(int(np.argmin(np.abs(self._log_nodes - log_ff))))
        dx_ss, dlam_ss = regulator.steady_state(self.bulge_amplitude, obs[SIN_PSI], obs[COS_PSI])
        lam = lam_op + float(dlam_ss) + float(design.delta_lambda(state_deviation(obs) - x_op - dx_ss))
        return min(max(lam, -1.0), 1.0)

    def act(self, observation: NDArray, episode_start: NDArray | None = None) -> NDArray[np.float32]:
        """Actions (..., 1) for observations (..., 10): the estimate advanced, then the slew-limited law."""
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape[-1] != N_OBS:
            raise ValueError(f"observation must have {N_OBS} entries in its last axis, got shape {obs.shape}")
        self.observe(obs, episode_start)
        return slew_limited(self.command(obs), obs, self.max_step)

    def predict(
        self,
        observation: NDArray,
        state: tuple[NDArray, ...] | None = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], tuple[NDArray, ...] | None]:
        """Stable-Baselines3's ``predict`` for one observation (10,) or a batch (n, 10). The estimate is kept
        in the agent per row; rows with ``episode_start`` true start afresh. ``state`` is returned unchanged."""
        return self.act(observation, episode_start), state
