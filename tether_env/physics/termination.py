"""Where a run stops: the one definition of the termination rules, for the environment's compiled step
(:mod:`tether_env.envs.kernels`) and the closed-loop runs of the analysis (:mod:`tether_env.analysis.lqr`).

A run ends, in this order of precedence when several hold at once:

| code               | reason           | rule                                                                  |
|--------------------|------------------|-----------------------------------------------------------------------|
| ``NON_FINITE``     | "non_finite"     | the state or the tension is not finite                                |
| ``ALTITUDE_ERROR`` | "altitude_error" | ``|R_p - R_eq| > max_altitude_error_m`` (:func:`altitude_margin` < 0) |
| ``SLACK_TETHER``   | "slack_tether"   | the tension at the probe is zero or negative (the rigid-rod model has |
|                    |                  | no meaning past it)                                                   |
| ``FLIPPED_PROBE``  | "flipped_probe"  | ``|theta_p| > MAX_PROBE_ATTITUDE_RAD`` (:func:`attitude_margin` < 0)  |

``RUNNING`` (reason "") while none holds. The margins are continuous, so that an event-locating integrator
can find where they cross zero; :func:`termination_code` applies the same margins to a sampled state.
"""

from __future__ import annotations

import math

from numba import njit

from tether_env.physics.state import THETA_P, R

#: Reason names, indexed by the codes below ("" while running).
REASONS = ("", "non_finite", "altitude_error", "slack_tether", "flipped_probe")
RUNNING, NON_FINITE, ALTITUDE_ERROR, SLACK_TETHER, FLIPPED_PROBE = range(len(REASONS))
#: The reasons a run can stop for (every reason but "").
TERMINATION_REASONS = REASONS[1:]
#: The probe attitude beyond which it has flipped, rad.
MAX_PROBE_ATTITUDE_RAD = 0.5 * math.pi
#: The default bound on the altitude error, m (the environment's ``max_altitude_error_km``: 40 km, where the
#: probe has left the band in which the equilibrium's aerodynamics hold).
MAX_ALTITUDE_ERROR_M = 40e3


@njit(cache=True)
def altitude_margin(x, r_eq, max_altitude_error_m):
    """``max_altitude_error_m - |R_p - r_eq|``, m: negative once the altitude error is beyond its bound."""
    return max_altitude_error_m - abs(x[R] - r_eq)


@njit(cache=True)
def attitude_margin(x):
    """``MAX_PROBE_ATTITUDE_RAD - |theta_p|``, rad: negative once the probe has flipped."""
    return MAX_PROBE_ATTITUDE_RAD - abs(x[THETA_P])


@njit(cache=True)
def termination_code(x, tension, r_eq, max_altitude_error_m):
    """The termination code (the table above) of state ``x`` (8,) with tension ``tension`` (N), for an
    equilibrium radius ``r_eq`` (m) and the altitude-error bound ``max_altitude_error_m`` (m)."""
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return NON_FINITE
    if not math.isfinite(tension):
        return NON_FINITE
    if altitude_margin(x, r_eq, max_altitude_error_m) < 0.0:
        return ALTITUDE_ERROR
    if tension <= 0.0:
        return SLACK_TETHER
    if attitude_margin(x) < 0.0:
        return FLIPPED_PROBE
    return RUNNING
