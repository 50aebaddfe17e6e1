"""Potential-based reward shaping for training on AtmoTether-v0.

The task's altitude reward, ``exp(-(dh / 1 km)^2 / 2)``, is flat beyond a few kilometres: an agent that
starts 10 km off sees almost no reward until it has come within 3 km, and learning stalls for millions of
steps. Training adds ``gamma * Phi(s') - Phi(s)`` with the potential

    Phi(s) = w_h (1 - |dh| / dh_max) + w_p exp(-E_p / 2),
    E_p = (thetadot_p / 0.5 rad/s)^2 + (omega_p dtheta_p / 0.5 rad/s)^2,

``dh_max`` the environment's ``max_altitude_error_km``, ``E_p`` the plate mode's energy (``omega_p`` its
frequency), and ``Phi = 0`` after a termination. The plate term is there because the reward barely sees the
plate: a growing pitch oscillation costs no altitude until it slackens the tether.

A potential-based term leaves the optimal policies of the task unchanged (Ng, Harada & Russell, ICML 1999):
over an episode it adds ``gamma^T Phi(s_T) - Phi(s_0)``, which no action after the first can change but by
ending the episode sooner (which it then penalises by ``Phi``). It only gives the gradient the flat reward
lacks. Evaluation, ``VecMonitor``'s episode returns and the learning curves all use the task's own reward.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from tether_env.envs.observation import state_deviation
from tether_env.physics.params import check_range
from tether_env.physics.state import THETA_P, THETA_P_DOT, R

PLATE_FREQUENCY = 2.2  # rad/s: the plate mode's (Table 3 of the paper; ours: 2.22)
PLATE_RATE_SCALE = 0.5  # rad/s: the pitch rate that counts as one unit of plate energy


class PotentialShaping(VecEnvWrapper):
    """Add the shaping term above to the rewards of an AtmoTether-v0 ``VecEnv`` (raw observations).

    It is configured as a zoo ``vec_env_wrapper`` (``agents.workbench.shaping.PotentialShaping: {altitude: 100,
    gamma: 0.999}``); the config checks that ``gamma`` is the learner's.

    Parameters
    ----------
    venv
        The environments, observations not yet normalised.
    altitude
        ``w_h``, the altitude term's potential at zero error, reward units (>= 0).
    plate
        ``w_p``, the plate term's potential at rest, reward units (>= 0).
    gamma
        The learner's discount factor, in (0, 1].
    max_error_km
        The altitude error where the altitude term reaches 0, km; None: the environment's termination bound
        (``max_altitude_error_km``).
    """

    def __init__(
        self,
        venv: VecEnv,
        altitude: float = 0.0,
        plate: float = 0.0,
        gamma: float = 0.99,
        max_error_km: float | None = None,
    ) -> None:
        check_range("altitude", altitude, 0.0)
        check_range("plate", plate, 0.0)
        check_range("gamma", gamma, 0.0, 1.0, low_open=True)
        if max_error_km is None:
            max_error_km = venv.get_attr("task", indices=[0])[0].config.max_altitude_error_km
        check_range("max_error_km", max_error_km, 0.0, low_open=True)
        super().__init__(venv)
        self.altitude = float(altitude)
        self.plate = float(plate)
        self.gamma = float(gamma)
        self.max_error_m = 1e3 * float(max_error_km)
        self._phi = np.zeros(venv.num_envs)

    def potential(self, observations: NDArray) -> NDArray[np.float64]:
        """``Phi`` (n,) for raw observations (n, 10)."""
        deviation = state_deviation(observations)
        altitude = np.clip(1.0 - np.abs(deviation[..., R]) / self.max_error_m, 0.0, 1.0)
        rate = deviation[..., THETA_P_DOT] / PLATE_RATE_SCALE
        angle = PLATE_FREQUENCY * deviation[..., THETA_P] / PLATE_RATE_SCALE
        return self.altitude * altitude + self.plate * np.exp(-0.5 * (rate**2 + angle**2))

    def reset(self) -> NDArray:
        obs = self.venv.reset()
        self._phi = self.potential(obs)
        return obs

    def step_wait(self) -> tuple[NDArray, NDArray, NDArray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        phi_obs = self.potential(obs)
        phi_next = phi_obs.copy()
        for i in np.flatnonzero(dones):
            # obs[i] already starts the next episode: the step ended in the terminal observation, whose
            # potential counts only if the episode was cut by the time limit (the value is bootstrapped there).
            truncated = infos[i].get("TimeLimit.truncated", False)
            phi_next[i] = self.potential(infos[i]["terminal_observation"]) if truncated else 0.0
        shaped = rewards + (self.gamma * phi_next - self._phi).astype(rewards.dtype)
        self._phi = phi_obs
        return obs, shaped, dones, infos
