"""The reference policy: an LQR built from the environment's own equilibrium and linearisation.

How it is designed for the environment's control period (0.5 s by default): the paper's continuous LQR
(Sec. VII) damps the plate with a closed-loop pole near -390 rad/s and is unstable once sampled, so this
agent uses the two-time-scale design of :func:`tether_env.analysis.lqr.design_two_time_scale`: the paper's
normalisation and R = 10 for a slow LQR on the model with the plate quasi-static, plus a discrete pole
placement for the plate itself on its ZOH model, composed into one law. Two limits keep the sampled loop
inside the envelope where the linear design holds: the slow part of the command is bounded
(``slow_limit``), so saturation never takes away the plate loop's authority, and the command moves at most
``slew_per_s`` per second from the previous lambda (read from the observation, so the policy stays
stateless): a step in lambda moves the tether's attachment point at once and can slacken the tether for an
instant.

Through whole orbits two more things matter (measured in ``docs/orbit.md``):

* **The bulge as a known periodic disturbance.** Its phase is observed and its amplitude is the one the
  environment is configured with, so the agent feeds forward the periodic steady state of
  :func:`tether_env.analysis.disturbance.bulge_regulator` (the lambda cycle and the tether swing along which
  the linear model holds the altitude exactly) and regulates the deviation from it, instead of chasing the
  bulge with feedback alone.
* **The tether angle's weight.** The paper's ``Q`` weights theta_t 1e9 times less than the altitude, which
  leaves the tether-swing mode to drift for thousands of seconds after a large recovery; over an orbit it
  drifts into the region where the tether slackens. ``DEFAULT_Q_SLOW`` raises that one weight from 0.1 to
  300. The design sweep behind that value and the agent's results over whole orbits are measured in
  ``docs/orbit.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from agents.controllers.base import task_of
from tether_env.analysis.disturbance import bulge_regulator
from tether_env.analysis.linearize import LinearModel, linearize
from tether_env.analysis.lqr import PAPER_Q, PAPER_R, SLOW_STATES, SampledDesign, design_two_time_scale
from tether_env.envs.observation import COS_PSI, N_OBS, SIN_PSI, slew_limited, state_deviation
from tether_env.physics.params import check_range
from tether_env.physics.state import R

#: Slow-LQR weights on (R_p, theta_t, Rdot_p, phidot, thetadot_t): the paper's Eq. 16 on those states, but
#: theta_t's 0.1 raised to 300 (see the module docstring).
DEFAULT_Q_SLOW = (PAPER_Q[SLOW_STATES[0]], 300.0, *(PAPER_Q[i] for i in SLOW_STATES[2:]))

#: The tether angle's weight for the held thrust (the ``lqr_held`` agent): with the thrust held, the energy
#: lost on the dense side of the orbit swings the tether further, and a stiffer tether-swing loop keeps it
#: taut. Chosen on a draw of the held-thrust orbit apart from the suite's (``suite_episodes("orbit_held", 1)``,
#: docs/orbit.md): the largest success among the weights whose mean return was not below 300's. Where the
#: thrust tracks the bulge it costs return (docs/orbit.md), so the reference keeps 300.
HELD_THRUST_THETA_T_WEIGHT = 1000.0
HELD_THRUST_Q_SLOW = (DEFAULT_Q_SLOW[0], HELD_THRUST_THETA_T_WEIGHT, *DEFAULT_Q_SLOW[2:])

#: The registered periodic-reference LQRs' blend (``reference_blend_km``): the periodic orbit at the
#: equilibrium, the linear steady state from 2 km of altitude error on. Chosen on the held-thrust draw apart from
#: the suite (``suite_episodes("orbit_held", 1)``, as ``HELD_THRUST_THETA_T_WEIGHT``) with ``lqr_held``'s weights:
#: of 2, 4 and 8 km (99 of 100 each; no blend 98 with the periodic orbit, 98 with the linear), the highest mean
#: return (14,377; 14,034 without a blend, 13,682 linear).
PERIODIC_BLEND_KM = 2.0

#: The periodic steady states a controller can track: the linear model's and the nonlinear model's.
REFERENCES = ("linear", "periodic")


class BulgeReference(Protocol):
    """A periodic steady state under the bulge: the deviations from the equilibrium at given phases."""

    def steady_state(self, bulge_amplitude: float, sin_psi: NDArray, cos_psi: NDArray) -> tuple[NDArray, NDArray]:
        """``(dx (..., 7), dlambda (...))`` at bulge phases given by their sines and cosines."""
        ...


def check_reference(reference: str) -> None:
    """``ValueError`` naming ``reference`` unless it is one of :data:`REFERENCES`."""
    if reference not in REFERENCES:
        raise ValueError(f"reference = {reference!r} is not one of {REFERENCES}")


def bulge_reference(
    task: Any, reference: str, bulge_amplitude: float, linear_model: LinearModel | None = None
) -> BulgeReference:
    """The steady state ``reference`` names (one of :data:`REFERENCES`) for ``task``'s equilibrium (the linear
    one on ``linear_model``, by default the equilibrium's linearisation). Without a bulge (``bulge_amplitude``
    0) the nonlinear model's periodic orbit is the equilibrium itself, which the linear steady state (zero) is
    exactly, so ``"periodic"`` gives the linear one there.

    Raises
    ------
    ValueError
        For an unknown name.
    """
    check_reference(reference)
    if reference == "periodic" and bulge_amplitude > 0.0:
        from agents.controllers.periodic import periodic_orbit

        return periodic_orbit(task)
    return bulge_regulator(linearize(task.equilibrium) if linear_model is None else linear_model)


class LQRAgent:
    """LQR reference agent with the Stable-Baselines3 predictor interface.

    Parameters
    ----------
    env
        An ``AtmoTether-v0`` environment, wrapped or not: single, Gymnasium vector or SB3 VecEnv (or its
        :class:`~tether_env.envs.atmotether.AtmoTetherTask`); its equilibrium, linearisation and control
        period define the design.
    Q_slow, R_slow
        Slow-LQR weights on (R_p, theta_t, Rdot_p, phidot, thetadot_t), normalised units (default:
        ``DEFAULT_Q_SLOW`` and the paper's R).
    plate_frequency, plate_damping
        The closed-loop plate poles, rad/s and dimensionless.
    slow_limit
        Bound on the slow part of the command, units of lambda.
    slew_per_s
        Largest change of lambda per second, > 0.
    bulge_feedforward
        Feed the bulge's periodic steady state forward (the amplitude the environment is configured with; its
        phase is observed) and regulate the deviation from it.
    reference
        Which periodic steady state: ``"linear"``, the linear model's
        (:func:`~tether_env.analysis.disturbance.bulge_regulator`), or ``"periodic"``, the nonlinear model's
        orbit with the altitude held (:func:`agents.controllers.periodic.periodic_orbit`; needs casadi;
        without a bulge, or with its feedforward off, the two are the same: the equilibrium).
    reference_blend_km
        With ``reference="periodic"``: fade the periodic reference into the linear one as the altitude error
        grows, all periodic at 0 and all linear from this error on, km, > 0 (``None``: periodic everywhere).
        Far below the equilibrium the orbit's lambda, lower than the linear one on part of the cycle, can pull
        lambda down until the tether slackens; near the equilibrium the orbit is what holds the altitude
        (docs/nmpc.md, "A periodic reference").

    Raises
    ------
    ValueError
        If ``env`` is not an AtmoTether-v0 environment, ``slew_per_s`` is not positive, or ``reference`` is not
        one of :data:`REFERENCES`.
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
        reference: str = "linear",
        reference_blend_km: float | None = None,
    ) -> None:
        task = task_of(env, "LQRAgent")
        check_range("slew_per_s", slew_per_s, 0.0, low_open=True)
        check_reference(reference)
        if reference_blend_km is not None:
            check_range("reference_blend_km", reference_blend_km, 0.0, low_open=True)
            if reference != "periodic":
                raise ValueError(f"reference_blend_km = {reference_blend_km!r} needs reference = 'periodic'")
        self.equilibrium = task.equilibrium
        self.control_period_s = task.control_period_s
        self.design: SampledDesign = design_two_time_scale(
            linearize(task.equilibrium),
            task.control_period_s,
            Q_slow=Q_slow,
            R_slow=R_slow,
            plate_frequency=plate_frequency,
            plate_damping=plate_damping,
            slow_limit=slow_limit,
        )
        self.max_step = slew_per_s * task.control_period_s
        self.bulge_amplitude = float(task.config.resolved("bulge_amplitude")) if bulge_feedforward else 0.0
        self.reference = reference
        self.regulator: BulgeReference = bulge_reference(
            task, reference, self.bulge_amplitude, self.design.linear_model
        )
        self.reference_blend_km = None if reference_blend_km is None else float(reference_blend_km)
        #: The blend's linear end (None without a blend).
        self.linear_regulator = None if reference_blend_km is None else bulge_regulator(self.design.linear_model)
        self.observation_space = task.observation_space
        self.action_space = task.action_space

    def act(self, observation: NDArray) -> NDArray[np.float32]:
        """Actions (..., 1) for observations (..., 10)."""
        obs = np.asarray(observation, dtype=np.float64)
        if obs.shape[-1] != N_OBS:
            raise ValueError(f"observation must have {N_OBS} entries in its last axis, got shape {obs.shape}")
        return slew_limited(self.command(obs), obs, self.max_step)

    def command(self, observation: NDArray) -> NDArray[np.float32]:
        """The control law's lambda before the slew limit, saturated to [-1, 1], (..., 1)."""
        obs = np.asarray(observation, dtype=np.float64)
        lam = self.command_at(state_deviation(obs), obs[..., SIN_PSI], obs[..., COS_PSI])
        return lam[..., None].astype(np.float32)

    def command_at(self, dx: NDArray, sin_psi: NDArray, cos_psi: NDArray) -> NDArray[np.float64]:
        """The control law's lambda (...), saturated to [-1, 1], before the slew limit, for SI state deviations
        ``dx`` (..., 7) from the equilibrium at bulge phases given by their sines and cosines (...): what
        :meth:`command` gives for the observation of that state, as a function a planner can evaluate along
        its predicted states."""
        dx = np.asarray(dx, dtype=np.float64)
        dx_ss, dlam_ss = self.steady_state_at(sin_psi, cos_psi, dx[..., R])
        lam = self.equilibrium.lam + dlam_ss + self.design.delta_lambda(dx - dx_ss)
        return np.clip(lam, -1.0, 1.0)

    def steady_state(self, observation: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The reference the law regulates about at observations (..., 10): ``(dx_ss (..., 7) SI,
        dlambda_ss (...))``, the periodic steady state at the observed bulge phase (blended by the altitude
        error with ``reference_blend_km``)."""
        obs = np.asarray(observation, dtype=np.float64)
        return self.steady_state_at(obs[..., SIN_PSI], obs[..., COS_PSI], state_deviation(obs)[..., R])

    def steady_state_at(
        self, sin_psi: NDArray, cos_psi: NDArray, altitude_error_m: NDArray | float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(dx_ss (..., 7) SI, dlambda_ss (...))`` at bulge phases given by their sines and cosines, with the
        altitude error (m, broadcast with the phases) that the blend fades the periodic orbit by: all orbit at
        0, all linear steady state from ``reference_blend_km`` on (without a blend, the reference itself)."""
        dx_ss, dlam_ss = self.regulator.steady_state(self.bulge_amplitude, sin_psi, cos_psi)
        if self.reference_blend_km is None or self.linear_regulator is None:
            return dx_ss, dlam_ss
        dx_lin, dlam_lin = self.linear_regulator.steady_state(self.bulge_amplitude, sin_psi, cos_psi)
        error_km = np.abs(np.asarray(altitude_error_m, dtype=float)) / 1e3
        w = np.clip(1.0 - error_km / self.reference_blend_km, 0.0, 1.0)
        w = np.broadcast_to(w, np.shape(dlam_ss))
        return dx_lin + w[..., None] * (dx_ss - dx_lin), dlam_lin + w * (dlam_ss - dlam_lin)

    def predict(
        self,
        observation: NDArray,
        state: tuple[NDArray, ...] | None = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], tuple[NDArray, ...] | None]:
        """Stable-Baselines3's ``predict``: the action for one observation (10,) or a batch (n, 10). The
        policy is deterministic and stateless, so ``state`` is returned unchanged."""
        return self.act(observation), state
