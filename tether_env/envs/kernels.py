"""The task's step in compiled form: integrate, observe, reward, terminate, for one environment or a batch.

One function, :func:`step_single`, computes the observation, the reward and the termination test
(:func:`tether_env.physics.termination.termination_code`, shared with the analysis' closed-loop runs) of
AtmoTether-v0 (the formulas are documented in :mod:`tether_env.envs.atmotether`, the observation's layout is
:mod:`tether_env.envs.observation`); the single environment, the Gymnasium vector environment and the
Stable-Baselines3 VecEnv all call it, so they cannot drift apart. The physics is
:func:`tether_env.physics.core.rk4_inplace`; on the flexible plant (``plant="flexible"``) it is
:func:`tether_env.physics.bead.rk4_inplace`, through :func:`step_flexible`, which shows the bead state as the
rigid model's and then observes, rewards and terminates with the same functions.
"""

from __future__ import annotations

import math

from numba import njit, prange

from tether_env.envs.observation import COS_PSI, PREVIOUS_LAMBDA, SIN_PSI
from tether_env.physics import bead, core
from tether_env.physics.state import LAMBDA, N_LINEAR_STATE, PHI, R
from tether_env.physics.termination import (
    ALTITUDE_ERROR,
    FLIPPED_PROBE,
    NON_FINITE,
    REASONS,
    RUNNING,
    SLACK_TETHER,
    termination_code,
)

# The termination codes and their names are those of tether_env.physics.termination (re-exported here).
__all__ = [
    "ALTITUDE_ERROR",
    "ALTITUDE_SCALE_M",
    "FLIPPED_PROBE",
    "LAMBDA_COST",
    "NON_FINITE",
    "REASONS",
    "RUNNING",
    "SLACK_TETHER",
    "observe",
    "reward",
    "step_batch",
    "step_batch_serial",
    "step_flexible",
    "step_flexible_batch",
    "step_flexible_batch_serial",
    "step_single",
]

ALTITUDE_SCALE_M = 1e3  # the reward's altitude scale
LAMBDA_COST = 0.1  # the reward's weight on (lambda - lambda_eq)^2


@njit(cache=True)
def observe(x, lam, p, x_eq, obs_scale, state_bound, obs):
    """Fill ``obs`` (10,) float32 for state ``x`` and the lambda just applied: the layout of
    :mod:`tether_env.envs.observation`, whose ``OBSERVATION_SCALE`` and ``STATE_BOUND`` are passed in (not
    compiled in, so that numba's cache cannot keep stale values)."""
    for i in range(N_LINEAR_STATE):
        v = (x[i] - x_eq[i]) / obs_scale[i]
        obs[i] = min(max(v, -state_bound), state_bound) if math.isfinite(v) else state_bound
    phase = x[PHI] - p[core.P_BULGE_PHI]
    obs[SIN_PSI] = math.sin(phase) if math.isfinite(phase) else 0.0
    obs[COS_PSI] = math.cos(phase) if math.isfinite(phase) else 1.0
    obs[PREVIOUS_LAMBDA] = lam


@njit(cache=True)
def reward(x, lam, x_eq, lam_eq):
    """``exp(-(dh / 1 km)^2 / 2) - 0.1 (lambda - lambda_eq)^2``; the altitude term is 0 for a non-finite state."""
    dh = (x[R] - x_eq[R]) / ALTITUDE_SCALE_M
    altitude = math.exp(-0.5 * dh * dh) if math.isfinite(dh) else 0.0
    return altitude - LAMBDA_COST * (lam - lam_eq) ** 2


@njit(cache=True)
def step_single(x, u, p, dt, n_sub, work, x_eq, obs_scale, state_bound, lam_eq, max_error_m, obs):
    """Advance one environment by one control period in place.

    Returns (tension N, reward, reason code, dynamic pressure Pa). A station-keeping orbiter's thrust level
    ``u[THRUST_Y]`` moves first (:func:`tether_env.physics.core.station_keeping`), so ``u`` persists between
    steps as the orbiter's state.
    """
    core.station_keeping(x, u, p, dt * n_sub)
    tension = core.rk4_inplace(x, u, p, dt, n_sub, work)
    return _after_step(x, u[LAMBDA], tension, p, x_eq, obs_scale, state_bound, lam_eq, max_error_m, obs)


@njit(cache=True)
def _after_step(x, lam, tension, p, x_eq, obs_scale, state_bound, lam_eq, max_error_m, obs):
    """Observe, terminate and reward the state ``x`` reached with ``lam`` applied and ``tension`` at the probe:
    ``(tension, reward, reason code, dynamic pressure)``, the end of every plant's step."""
    observe(x, lam, p, x_eq, obs_scale, state_bound, obs)
    code = termination_code(x, tension, x_eq[R], max_error_m)
    q = core.dynamic_pressure(x, p) if code != NON_FINITE else math.nan
    return tension, reward(x, lam, x_eq, lam_eq), code, q


@njit(cache=True)
def _step_row(i, active, X, U, P, work, OBS, task, results):
    if active[i]:
        dt, n_sub, x_eq, obs_scale, state_bound, lam_eq, max_error_m = task
        tension, rewards, reasons, q = results
        tension[i], rewards[i], reasons[i], q[i] = step_single(
            X[i], U[i], P[i], dt, n_sub, work[i], x_eq, obs_scale, state_bound, lam_eq, max_error_m, OBS[i]
        )


@njit(cache=True, parallel=True)
def step_batch(active, X, U, P, work, OBS, task, results):
    """:func:`step_single` for the rows of a batch where ``active`` is true, rows in parallel.

    ``task = (dt, n_sub, x_eq, obs_scale, state_bound, lam_eq, max_error_m)`` is what every row shares (the
    arguments of :func:`step_single`); ``results = (tension, rewards, reasons, q)`` receive its outputs.
    """
    for i in prange(X.shape[0]):
        _step_row(i, active, X, U, P, work, OBS, task, results)


@njit(cache=True)
def step_batch_serial(active, X, U, P, work, OBS, task, results):
    """:func:`step_batch` on one thread, for small batches where starting threads costs more than it saves."""
    for i in range(X.shape[0]):
        _step_row(i, active, X, U, P, work, OBS, task, results)


@njit(cache=True)
def step_flexible(
    y, x, u, p, mesh, dt, n_sub, work, seg_tension, x_eq, obs_scale, state_bound, lam_eq, max_error_m, obs
):
    """:func:`step_single` on the flexible plant (:mod:`tether_env.physics.bead`): advance the bead state
    ``y`` one control period in place, with the attachment point sliding at a constant rate from where it
    was to ``u[LAMBDA]``, then show it as the rigid model's state ``x`` (the chord as the tether angle), which
    the observation, the reward and the termination read as on the rigid plant. ``mesh = (lengths, masses,
    EA, tau)``; the segments' tensions go into ``seg_tension``, and the tension returned is the one at the
    probe (zero: slack).
    """
    lengths, masses, ea, tau = mesh
    lam = u[LAMBDA]
    u[LAMBDA] = (lam - y[bead.LAM]) / (dt * n_sub)  # the bead model's input is the attachment point's rate
    bead.rk4_inplace(y, u, p, lengths, masses, ea, tau, dt, n_sub, work, seg_tension)
    u[LAMBDA] = lam
    y[bead.LAM] = lam
    bead.to_rigid(y, p, x)
    return _after_step(x, lam, seg_tension[0], p, x_eq, obs_scale, state_bound, lam_eq, max_error_m, obs)


@njit(cache=True)
def _step_flexible_row(i, active, Y, X, U, P, work, T, OBS, task, mesh, results):
    if active[i]:
        dt, n_sub, x_eq, obs_scale, state_bound, lam_eq, max_error_m = task
        tension, rewards, reasons, q = results
        tension[i], rewards[i], reasons[i], q[i] = step_flexible(
            Y[i],
            X[i],
            U[i],
            P[i],
            mesh,
            dt,
            n_sub,
            work[i],
            T[i],
            x_eq,
            obs_scale,
            state_bound,
            lam_eq,
            max_error_m,
            OBS[i],
        )


@njit(cache=True, parallel=True)
def step_flexible_batch(active, Y, X, U, P, work, T, OBS, task, mesh, results):
    """:func:`step_flexible` for the active rows of a batch, rows in parallel: bead states ``Y``, the rigid
    states they show ``X``, segment tensions ``T`` (B, N); ``task`` and ``results`` as :func:`step_batch`'s,
    ``mesh`` as :func:`step_flexible`'s."""
    for i in prange(Y.shape[0]):
        _step_flexible_row(i, active, Y, X, U, P, work, T, OBS, task, mesh, results)


@njit(cache=True)
def step_flexible_batch_serial(active, Y, X, U, P, work, T, OBS, task, mesh, results):
    """:func:`step_flexible_batch` on one thread."""
    for i in range(Y.shape[0]):
        _step_flexible_row(i, active, Y, X, U, P, work, T, OBS, task, mesh, results)
