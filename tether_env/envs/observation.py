"""What agents see and how their commands reach the plant: the one definition of AtmoTether-v0's observation
and of the slew limit, shared by the environments, the compiled step and the agents.

Observations are float32 arrays of ``N_OBS = 10`` entries. The first seven are the state deviations of the
paper's Eq. 13 from the equilibrium, each divided by its scale in ``OBSERVATION_SCALE`` (the paper's
normalised state, lengths / R_p, velocities / (R_p phidot), rates / phidot, rescaled to order one) and
clipped to ``+/-STATE_BOUND``; a non-finite deviation reads ``+STATE_BOUND``. Then the bulge phase
``psi = phi - phi_b`` as its sine and cosine, and the lambda applied at the previous step. The table of the
entries, with their names (``OBSERVATION_NAMES``), scales and bounds, is the observation table of
AtmoTether-v0's docstring (:mod:`tether_env.envs.atmotether`), where users look for it; a test keeps the
two in step.

The state entries follow :mod:`tether_env.physics.state` (index ``R`` is the radius error, ``THETA_P_DOT``
the pitch rate, ...); :func:`state_deviation` turns observations back into SI deviations.

The action is one value, the commanded lambda, saturated to [-1, 1]. An environment with
``action_rate_limit_per_s`` and the agents that limit their own slew rate move lambda at most ``max_step``
per step from the previous one with :func:`slew_limit` (:func:`slew_limited` reads the previous lambda from
the observation, so a policy that limits itself can stay stateless).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from tether_env.physics.state import N_LINEAR_STATE

#: Entries of an observation.
N_OBS = N_LINEAR_STATE + 3
#: Observation indices of sin and cos of the bulge phase psi = phi - phi_b.
SIN_PSI, COS_PSI = N_LINEAR_STATE, N_LINEAR_STATE + 1
#: Observation index of the lambda applied at the previous step.
PREVIOUS_LAMBDA = N_LINEAR_STATE + 2
#: Names of the observation entries, in order (the table above).
OBSERVATION_NAMES = (
    "radius_error",
    "tether_angle_error",
    "attitude_error",
    "radial_velocity",
    "orbital_rate_error",
    "tether_rate",
    "pitch_rate",
    "sin_bulge_phase",
    "cos_bulge_phase",
    "previous_lambda",
)
#: Clip of the state entries (their scaled deviations).
STATE_BOUND = 10.0
#: Scales (SI) that bring the 7 state deviations to order one; read-only.
OBSERVATION_SCALE = np.array([10e3, 0.05, 0.3, 50.0, 4e-6, 1e-4, 0.5])
OBSERVATION_SCALE.flags.writeable = False
#: The commanded lambda's range; commands outside it are saturated.
LAMBDA_RANGE = (-1.0, 1.0)


def observation_space() -> spaces.Box:
    """The observation space: ``Box`` of ``N_OBS`` float32 entries with the bounds of the table."""
    high = np.concatenate([np.full(N_LINEAR_STATE, STATE_BOUND), np.ones(N_OBS - N_LINEAR_STATE)])
    return spaces.Box(-high.astype(np.float32), high.astype(np.float32), dtype=np.float32)


def action_space() -> spaces.Box:
    """The action space: ``Box(-1, 1, (1,), float32)``, the commanded lambda."""
    return spaces.Box(*LAMBDA_RANGE, shape=(1,), dtype=np.float32)


def state_deviation(observation: ArrayLike) -> NDArray[np.float64]:
    """The SI state deviations (..., 7) that observations (..., 10) encode (exact inside the clip bounds)."""
    return np.asarray(observation, dtype=np.float64)[..., :N_LINEAR_STATE] * OBSERVATION_SCALE


def slew_limit(command: float | NDArray, previous: float | NDArray, max_step: float) -> float | NDArray[np.float64]:
    """``command`` moved at most ``max_step`` from ``previous``, element by element (floats or arrays): the
    rate limit of the environments' actuator and of the agents that limit their own slew rate."""
    if isinstance(command, float) and isinstance(previous, float):  # one environment's step: no numpy call
        return min(max(command, previous - max_step), previous + max_step)
    return np.minimum(np.maximum(command, previous - max_step), previous + max_step)


def slew_limited(command: ArrayLike, observation: ArrayLike, max_step: float) -> NDArray[np.float32]:
    """Commands (..., 1) slew-limited (:func:`slew_limit`) against the previous lambda that observations
    (..., 10) report, then saturated to [-1, 1]."""
    previous = np.asarray(observation, dtype=np.float64)[..., PREVIOUS_LAMBDA : PREVIOUS_LAMBDA + 1]
    lam = slew_limit(np.asarray(command, dtype=np.float64), previous, max_step)
    return np.clip(lam, *LAMBDA_RANGE).astype(np.float32)
