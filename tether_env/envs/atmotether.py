"""AtmoTether-v0: hold a tethered probe's altitude in the Martian atmosphere with its attachment point.

## Description

A probe hangs 300 km below an orbiter on a rigid tether (Biswell & Puig-Suari 1999). Moving the tether's
attachment point along the probe (``lambda``) pitches its lifting plate and so moves it up or down. The
equilibrium at ``lambda = 0.5`` is unstable (a slow radial mode and a fast, lightly damped plate mode), and
a 25% diurnal density bulge pushes the probe around once per orbit. The agent commands ``lambda``. The
orbiter's thrust is part of the plant: by default its along-track part follows the bulge's density cycle
(``thrust_law="bulge_tracking"``); the paper's controlled case holds it at its equilibrium value
(``thrust_law="held"``, the paper scenarios' default). An episode is a recovery from the initial offset
followed by one whole orbit, the bulge's period. The physics is :mod:`tether_env.physics` (the environment
composes it, it does not compute any).

## Action space

``Box(-1, 1, (1,), float32)``: the commanded attachment point lambda. Values outside [-1, 1] are saturated
like the paper's actuator; NaN or infinite actions raise ``ValueError``. With ``action_rate_limit_per_s``
set, lambda moves towards the command at that rate at most (off by default).

## Observation space

``Box(float32)`` with 10 entries, each finite-bounded; state entries are the deviation from the
equilibrium divided by a scale (the paper's normalised state, lengths / R_p, velocities / (R_p phidot),
rates / phidot, rescaled to order one) and clipped to +/-10:

| idx | observation                              | scale (SI)       | bounds  |
|-----|------------------------------------------|------------------|---------|
| 0   | probe radius error R_p - R_eq            | 10 km            | +/-10   |
| 1   | tether angle error theta_t - theta_t,eq  | 0.05 rad         | +/-10   |
| 2   | probe attitude error theta_p - theta_p,eq | 0.3 rad         | +/-10   |
| 3   | radial velocity Rdot_p                   | 50 m/s           | +/-10   |
| 4   | orbital rate error phidot - phidot_eq    | 4e-6 rad/s       | +/-10   |
| 5   | tether rate thetadot_t                   | 1e-4 rad/s       | +/-10   |
| 6   | probe pitch rate thetadot_p              | 0.5 rad/s        | +/-10   |
| 7   | sin(phi - phi_b), bulge phase            | -                | +/-1    |
| 8   | cos(phi - phi_b), bulge phase            | -                | +/-1    |
| 9   | lambda applied at the previous step      | -                | +/-1    |

## Rewards

Each step: ``exp(-(dh / 1 km)^2 / 2) - 0.1 (lambda - lambda_eq)^2``, altitude first (as the paper's Q,
which weights the normalised radius 1e8 times more than anything else) with a small cost on the control.
It lies in [-0.225, 1], so surviving longer never costs, and a controller with smaller altitude errors and
less control effort earns more: the evaluation's altitude metrics and the return rank alike.

## Starting state

The equilibrium (300 km tether, lambda = 0.5, thrust held) plus a probe altitude offset drawn uniformly in
``+/-altitude_offset_km`` (the whole rigid system moves with the probe, as in the paper's Fig. 10), with
the plate trimmed to pitch balance at the displaced altitude (without the trim, a deep offset slackens the
tether within a second whatever the controller does; where the air is too thin for any balance, far above
the equilibrium on the bulge's thin side, the plate keeps the equilibrium attitude), then attitude
perturbations uniform in ``+/-attitude_perturbation_rad`` on theta_t and theta_p and a pitch rate uniform
in ``+/-pitch_rate_perturbation_rad_s``. The bulge apex longitude is uniform in [0, 2 pi) unless
fixed. All randomness comes from ``self.np_random``.

## Episode end

Terminated (``info["termination"]`` names the reason): ``"altitude_error"`` when |dh| exceeds
``max_altitude_error_km`` (40 km: the probe has left the band where the equilibrium's aerodynamics hold),
``"slack_tether"`` when the tension at the probe is zero or negative, ``"flipped_probe"`` when
|theta_p| > 90 deg, ``"non_finite"`` if the state is no longer finite. Truncated at
``episode_duration_s``: by default 1500 s of recovery plus one orbital period ``2 pi / phidot_eq``
(6609 s at 300 km), 8109 s or 16,218 steps in all.

## Timing: why 0.5 s and 5 substeps, and why a whole orbit

The plate mode has a 2.8 s period (2.2 rad/s): a 0.5 s control period gives 5.6 samples per period, enough
for a sampled loop to damp it (the reference LQR places the plate poles at 2 rad/s), while keeping episodes
short. RK4 substeps of 0.1 s (5 per period, omega h = 0.22 for the plate) keep the integration error far
below the physics: over a whole LQR episode the altitude stays within 8 m of a run with 20 substeps, and in
vacuum the energy drifts by 1e-10 per orbit. The reference LQR settles a +10 km offset to within 1 km in
about 500 s; the episode gives three times that (``RECOVERY_S``), then a whole orbit, because the bulge acts
once per orbit and the ways to lose the probe show up only there: over 1500 s episodes the reference LQR
succeeded in 99% of the nominal episodes, over whole orbits with the thrust held in 50-75% (the tether
swings back and slackens 1,800-6,300 s in, see ``docs/orbit.md``). Learning agents can train on shorter
windows (``episode_duration_s``) and are evaluated on the whole orbit.

## Arguments

``gym.make("AtmoTether-v0", **kwargs)``; every keyword is validated (unknown keys and bad values raise an
error naming them):

| keyword                         | default | meaning                                                       |
|---------------------------------|---------|---------------------------------------------------------------|
| render_mode                     | None    | "human" or "rgb_array"                                        |
| scenario                        | None    | "paper-fig10" (+10 km, no bulge), "paper-fig11" (+10 km, 25%) |
| tether_length_km                | 300     | tether length, [250, 340] (see below)                         |
| lambda_eq                       | 0.5     | equilibrium attachment point, (-1, 1)                         |
| bulge_amplitude                 | 0.25    | diurnal bulge eps, [0, 0.9]                                   |
| bulge_apex_longitude_rad        | None    | fixed apex longitude; None: random each reset                 |
| altitude_offset_km              | 10      | initial offsets drawn in +/- this, [0, 30]                    |
| attitude_perturbation_rad       | 0.01    | initial theta_t, theta_p perturbations, [0, 0.2]              |
| pitch_rate_perturbation_rad_s   | 0.01    | initial thetadot_p perturbation, [0, 0.5]                     |
| control_period_s                | 0.5     | time per step, (0, 5]                                         |
| substeps                        | 5       | RK4 substeps per step, [1, 1000]                              |
| episode_duration_s              | None    | time limit, > control period; None: 1500 s + one orbit        |
| thrust_law                      | None    | "bulge_tracking" (default) or "held" (the paper scenarios'    |
|                                 |         | default): see ``tether_env.physics.params.ModelOptions``      |
| max_altitude_error_km           | 40      | termination bound, (0, 60]                                    |
| action_rate_limit_per_s         | None    | lambda slew limit, > 0                                        |
| plant_overrides                 | None    | model fields that differ in the simulated plant only, e.g.    |
|                                 |         | {"r_cp": 4.0, "I_p": 420.0, "density_scale": 1.3}             |

**Why the tether length is limited to [250, 340] km.** The reference controller is a linearised design
(``agents.lqr``) and the range is where it is shown to hold: its success rate on the nominal suite over
whole orbits (``python -m scripts.evaluate --agents lqr --suite nominal --tether-length-km L``) is 86% at
240 km, 93% at 250, 100% at 270 and 300, 99% at 320, 330 and 340, and 91% at 350. Shorter, the equilibrium
at lambda_eq = 0.5 nears the altitude transition (at 180 and 210 km it lies past it, the plate almost
broadside to a 0.1-0.6 Pa flow, and the sampled design is unstable); longer, the probe flies lower, the
plate mode speeds up (2.7 rad/s at 350 km against 2.2 at 300) and starts 10 km deep, where the dynamic
pressure is 3.5 times higher, outrun a plate loop sampled every 0.5 s. The analysis
(:mod:`tether_env.analysis`) covers the paper's whole 180-300 km range.

A scenario fixes the initial state (exactly +10 km, no other perturbation, phi = phi_b = 0) and the bulge,
so it cannot be combined with the keywords that set those.

## Reset options

``reset(seed=..., options={...})`` accepts ``altitude_offset_km`` (an exact offset), ``bulge_amplitude``,
``bulge_apex_longitude_rad`` and ``plant_overrides``, each for that episode only; the evaluation harness uses
them to pair episodes across agents.

## Info

``time_s``, ``altitude_km``, ``altitude_error_km``, ``lambda_applied``, ``tension_N``, ``theta_t_rad``,
``theta_p_rad``, ``dynamic_pressure_Pa``, ``bulge_amplitude``, and ``termination`` when the episode
terminated.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from tether_env.analysis.equilibrium import Equilibrium, EquilibriumError, equilibrium_at, trim_attitude
from tether_env.envs import kernels
from tether_env.physics import core
from tether_env.physics.model import pack_params, packed_point_positions, with_bulge
from tether_env.physics.params import THRUST_LAWS, TetherModel, check_range
from tether_env.physics.state import LAMBDA, N_LINEAR_STATE, N_STATE, THETA_P, THETA_P_DOT, THETA_T, R

SCENARIOS = {
    "paper-fig10": {"altitude_offset_km": 10.0, "bulge_amplitude": 0.0},
    "paper-fig11": {"altitude_offset_km": 10.0, "bulge_amplitude": 0.25},
}

#: Scales (SI) that bring the 7 state deviations to order one; see the observation table.
OBSERVATION_SCALE = np.array([10e3, 0.05, 0.3, 50.0, 4e-6, 1e-4, 0.5])
N_OBS = N_LINEAR_STATE + 3
PREVIOUS_LAMBDA = N_OBS - 1  # observation index of the lambda applied at the previous step

#: Tether lengths the environment accepts, km (see the docstring: where the reference design holds).
TETHER_LENGTH_RANGE_KM = (250.0, 340.0)

_RESET_OPTIONS = ("altitude_offset_km", "bulge_amplitude", "bulge_apex_longitude_rad", "plant_overrides")


@dataclass(frozen=True)
class AtmoTetherConfig:
    """The validated keywords of :class:`AtmoTetherEnv` (see its docstring for meanings and ranges)."""

    scenario: str | None = None
    tether_length_km: float = 300.0
    lambda_eq: float = 0.5
    bulge_amplitude: float | None = None
    bulge_apex_longitude_rad: float | None = None
    altitude_offset_km: float | None = None
    attitude_perturbation_rad: float | None = None
    pitch_rate_perturbation_rad_s: float | None = None
    control_period_s: float = 0.5
    substeps: int = 5
    episode_duration_s: float | None = None
    max_altitude_error_km: float = 40.0
    action_rate_limit_per_s: float | None = None
    plant_overrides: dict[str, float] | None = None
    thrust_law: str | None = None

    def __post_init__(self) -> None:
        if self.scenario is not None:
            if self.scenario not in SCENARIOS:
                raise ValueError(f"scenario = {self.scenario!r} is not one of {sorted(SCENARIOS)} or None")
            fixed = (
                "bulge_amplitude",
                "bulge_apex_longitude_rad",
                "altitude_offset_km",
                "attitude_perturbation_rad",
                "pitch_rate_perturbation_rad_s",
            )
            clash = [name for name in fixed if getattr(self, name) is not None]
            if clash:
                raise ValueError(f"scenario = {self.scenario!r} fixes {clash}; do not pass them with it")
        check_range("tether_length_km", self.tether_length_km, *TETHER_LENGTH_RANGE_KM)
        check_range("lambda_eq", self.lambda_eq, -1.0, 1.0, low_open=True, high_open=True)
        for name, high in (
            ("bulge_amplitude", 0.9),
            ("altitude_offset_km", 30.0),
            ("attitude_perturbation_rad", 0.2),
            ("pitch_rate_perturbation_rad_s", 0.5),
        ):
            if getattr(self, name) is not None:
                check_range(name, getattr(self, name), 0.0, high)
        if self.bulge_apex_longitude_rad is not None:
            check_range("bulge_apex_longitude_rad", self.bulge_apex_longitude_rad)
        check_range("control_period_s", self.control_period_s, 0.0, 5.0, low_open=True)
        if not isinstance(self.substeps, (int, np.integer)) or isinstance(self.substeps, bool):
            raise ValueError(f"substeps = {self.substeps!r} must be an integer in [1, 1000]")
        check_range("substeps", self.substeps, 1, 1000)
        if self.episode_duration_s is not None:
            check_range("episode_duration_s", self.episode_duration_s, self.control_period_s, 1e6, low_open=True)
        if self.thrust_law is not None and self.thrust_law not in THRUST_LAWS:
            raise ValueError(f"thrust_law = {self.thrust_law!r} is not one of {THRUST_LAWS} or None")
        check_range("max_altitude_error_km", self.max_altitude_error_km, 0.0, 60.0, low_open=True)
        if self.action_rate_limit_per_s is not None:
            check_range("action_rate_limit_per_s", self.action_rate_limit_per_s, 0.0, low_open=True)
        if self.plant_overrides is not None:
            _check_overrides(self.plant_overrides)

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> AtmoTetherConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(kwargs) - known)
        if unknown:
            raise TypeError(f"AtmoTether-v0 got unknown keyword(s) {unknown}; known: {sorted(known)}")
        return cls(**kwargs)

    def resolved(self, name: str) -> Any:
        """An initial-state, bulge or thrust setting: the user's, else the scenario's, else the default (a
        scenario's initial state and bulge cannot be set by the user, see ``__post_init__``)."""
        value = getattr(self, name)
        if value is not None:
            return value
        if self.scenario is not None:
            return {**_SCENARIO_DEFAULTS, **SCENARIOS[self.scenario]}.get(name, _DEFAULTS[name])
        return _DEFAULTS[name]


_DEFAULTS = {
    "bulge_amplitude": 0.25,
    "altitude_offset_km": 10.0,
    "attitude_perturbation_rad": 0.01,
    "pitch_rate_perturbation_rad_s": 0.01,
    "thrust_law": "bulge_tracking",
}
_SCENARIO_DEFAULTS = {"attitude_perturbation_rad": 0.0, "pitch_rate_perturbation_rad_s": 0.0, "thrust_law": "held"}

#: Time an episode allows for the recovery from its initial offset before the whole orbit it then holds:
#: three times the 500 s the reference LQR needs to settle a +10 km offset.
RECOVERY_S = 1500.0


def orbit_period_s(equilibrium: Equilibrium) -> float:
    """The equilibrium's orbital period ``2 pi / phidot``, s (the bulge's period as the probe sees it)."""
    return 2.0 * math.pi / equilibrium.orbital_rate


def _check_overrides(overrides: Any) -> None:
    if not isinstance(overrides, dict):
        raise ValueError(f"plant_overrides = {overrides!r} must be a dict of model parameters")
    TetherModel().replace(**overrides)  # raises naming an unknown key or a bad value


class AtmoTetherTask:
    """What an AtmoTether-v0 episode is, shared by the single environment and the vector environments:
    the configuration, the model and its equilibrium, the spaces, how an episode starts and what ``info``
    reports. The step itself is :mod:`tether_env.envs.kernels`.
    """

    def __init__(self, config: AtmoTetherConfig) -> None:
        self.config = config
        self.thrust_law = config.resolved("thrust_law")
        self.model = TetherModel().replace(l_t=config.tether_length_km * 1e3, thrust_law=self.thrust_law)
        self.equilibrium: Equilibrium = equilibrium_at(self.model, config.lambda_eq)
        self.control_period_s = float(config.control_period_s)
        self.substeps = int(config.substeps)
        self.substep_s = self.control_period_s / self.substeps
        self.orbit_period_s = orbit_period_s(self.equilibrium)
        duration = config.episode_duration_s
        self.episode_duration_s = RECOVERY_S + self.orbit_period_s if duration is None else float(duration)
        self.max_steps = math.ceil(self.episode_duration_s / config.control_period_s - 1e-9)
        self.max_error_m = 1e3 * config.max_altitude_error_km
        self.x_eq = self.equilibrium.x.copy()
        self.lam_eq = float(self.equilibrium.lam)
        self._plant_params = pack_params(self.model)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        high = np.concatenate([np.full(N_LINEAR_STATE, kernels.STATE_BOUND), np.ones(3)]).astype(np.float32)
        self.observation_space = spaces.Box(-high, high, dtype=np.float32)

    def inputs(self, lam: float) -> NDArray[np.float64]:
        """``[lambda, T_x, T_y]`` with the thrust held at the equilibrium's."""
        return np.array([lam, self.equilibrium.u[1], self.equilibrium.u[2]])

    def start(self, rng: np.random.Generator, options: dict[str, Any] | None) -> tuple[NDArray, NDArray, float]:
        """An episode's initial state (8,), packed plant parameters and bulge amplitude, drawn from ``rng``
        (see the module docstring's starting state; ``options`` are the reset options)."""
        options = dict(options or {})
        unknown = sorted(set(options) - set(_RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known: {list(_RESET_OPTIONS)}")
        c, eq = self.config, self.equilibrium
        scenario = c.scenario is not None

        offset_max = c.resolved("altitude_offset_km")
        offset = offset_max if scenario else rng.uniform(-offset_max, offset_max)
        att = c.resolved("attitude_perturbation_rad")
        d_tt, d_tp = rng.uniform(-att, att, size=2)
        d_rate = rng.uniform(-1.0, 1.0) * c.resolved("pitch_rate_perturbation_rad_s")
        apex = 0.0 if scenario else rng.uniform(0.0, 2.0 * math.pi)
        if c.bulge_apex_longitude_rad is not None:
            apex = c.bulge_apex_longitude_rad
        amplitude = c.resolved("bulge_amplitude")
        overrides = c.plant_overrides or {}

        if "altitude_offset_km" in options:
            offset = options["altitude_offset_km"]
            check_range("altitude_offset_km", offset, -30.0, 30.0)
        if "bulge_amplitude" in options:
            amplitude = options["bulge_amplitude"]
            check_range("bulge_amplitude", amplitude, 0.0, 0.9)
        if "bulge_apex_longitude_rad" in options:
            apex = options["bulge_apex_longitude_rad"]
            check_range("bulge_apex_longitude_rad", apex)
        if "plant_overrides" in options:
            _check_overrides(options["plant_overrides"])
            overrides = {**overrides, **options["plant_overrides"]}

        plant = self._plant_params if not overrides else pack_params(self.model.replace(**overrides))
        p = with_bulge(plant, float(amplitude), float(apex))
        x = eq.x.copy()
        x[R] += 1e3 * float(offset)
        if not scenario:
            # Trim the plate for the displaced altitude: a probe that drifted off its equilibrium altitude
            # would have pitched to balance there. (The paper's Fig. 10 scenario moves the altitude alone.)
            # High above the equilibrium, in the bulge's thin side, the air may be too thin for any pitch
            # balance: the plate then starts at the equilibrium attitude, as in the paper's scenarios.
            with contextlib.suppress(EquilibriumError):
                x[THETA_P] = trim_attitude(x, self.inputs(eq.lam), p)
        x[THETA_T] += d_tt
        x[THETA_P] += d_tp
        x[THETA_P_DOT] += d_rate
        return x, p, float(amplitude)

    def info(
        self, x: NDArray, lam: float, tension: float, steps: int, q: float, bulge_amplitude: float
    ) -> dict[str, Any]:
        """The physical quantities of ``info`` (see the module docstring); ``q`` is the dynamic pressure."""
        return {
            "time_s": steps * self.control_period_s,
            "altitude_km": (x[R] - self.model.mars.R_planet) / 1e3,
            "altitude_error_km": (x[R] - self.x_eq[R]) / 1e3,
            "lambda_applied": lam,
            "tension_N": tension,
            "theta_t_rad": float(x[THETA_T]),
            "theta_p_rad": float(x[THETA_P]),
            "dynamic_pressure_Pa": q,
            "bulge_amplitude": bulge_amplitude,
        }


def state_deviation(obs: NDArray) -> NDArray[np.float64]:
    """The SI state deviation (..., 7) that observations (..., 10) encode (exact inside the clip bounds)."""
    return np.asarray(obs, dtype=np.float64)[..., :N_LINEAR_STATE] * OBSERVATION_SCALE


def slew_limited(command: NDArray, observation: NDArray, max_step: float) -> NDArray[np.float32]:
    """Commands (..., 1) moved at most ``max_step`` from the lambda the observations (..., 10) report as
    applied at the previous step, then saturated to [-1, 1]: the actuator model of the agents that limit
    their own slew rate (a stateless policy can, since the previous lambda is observed)."""
    previous = np.asarray(observation, dtype=np.float64)[..., PREVIOUS_LAMBDA : PREVIOUS_LAMBDA + 1]
    lam = np.clip(np.asarray(command, dtype=np.float64), previous - max_step, previous + max_step)
    return np.clip(lam, -1.0, 1.0).astype(np.float32)


def validated_action(action: Any) -> float:
    """The commanded lambda of ``action`` (one value), saturated to [-1, 1]; ``ValueError`` if not finite."""
    if isinstance(action, np.ndarray) and action.shape == (1,):
        value = float(action[0])  # the common case, without a copy
    else:
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (1,):
            raise ValueError(f"action must hold one value (lambda), got shape {np.shape(action)}")
        value = float(a[0])
    if not math.isfinite(value):
        raise ValueError(f"action = {value!r} must be finite (a commanded lambda in [-1, 1])")
    return min(max(value, -1.0), 1.0)


class AtmoTetherEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """The AtmoTether-v0 environment; the module docstring documents spaces, reward, termination and
    keywords."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r} is not one of {self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        self.task = AtmoTetherTask(AtmoTetherConfig.from_kwargs(**kwargs))
        self.config = self.task.config
        self.model = self.task.model
        self.equilibrium = self.task.equilibrium
        self.control_period_s = self.task.control_period_s
        self.max_steps = self.task.max_steps
        self.action_space = self.task.action_space
        self.observation_space = self.task.observation_space

        self._x = self.equilibrium.x.copy()
        self._u = self.task.inputs(self.equilibrium.lam)
        self._p = pack_params(self.model)
        self._bulge_amplitude = 0.0
        self._obs = np.zeros(N_OBS, dtype=np.float32)
        self._work = np.empty((5, N_STATE))
        self._tension = 0.0
        self._q = 0.0
        self._steps = 0
        self._history: list[tuple[float, float]] = []
        self._renderer = None

    state_deviation = staticmethod(state_deviation)

    # ------------------------------------------------------------------ Gymnasium API

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._x, self._p, self._bulge_amplitude = self.task.start(self.np_random, options)
        self._u[LAMBDA] = self.task.lam_eq
        self._steps = 0
        self._tension = float(core.derivatives(self._x, self._u, self._p, self._work[0]))
        self._q = float(core.dynamic_pressure(self._x, self._p))
        kernels.observe(self._x, self.task.lam_eq, self._p, self.task.x_eq, OBSERVATION_SCALE, self._obs)
        self._history = [(0.0, self._altitude_error_km())]
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), self._info()

    def step(self, action: NDArray) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        lam = validated_action(action)
        rate = self.config.action_rate_limit_per_s
        if rate is not None:
            step = rate * self.control_period_s
            previous = self._u[LAMBDA]
            lam = min(max(lam, previous - step), previous + step)
        self._u[LAMBDA] = lam
        t = self.task
        tension, reward, code, q = kernels.step_single(
            self._x,
            self._u,
            self._p,
            t.substep_s,
            t.substeps,
            self._work,
            t.x_eq,
            OBSERVATION_SCALE,
            t.lam_eq,
            t.max_error_m,
            self._obs,
        )
        self._tension = float(tension)
        self._q = float(q)
        self._steps += 1
        self._history.append((self._steps * self.control_period_s, self._altitude_error_km()))
        terminated = code != kernels.RUNNING
        truncated = not terminated and self._steps >= self.max_steps
        info = self._info()
        if terminated:
            info["termination"] = kernels.REASONS[code]
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), float(reward), terminated, truncated, info

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if self._renderer is None:
            from tether_env.envs.rendering import TetherRenderer

            self._renderer = TetherRenderer(human=self.render_mode == "human", fps=self.metadata["render_fps"])
        frame = self._renderer.draw(self._render_view())
        return frame if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ internals

    def _altitude_error_km(self) -> float:
        return (self._x[R] - self.equilibrium.x[R]) / 1e3

    def _info(self) -> dict[str, Any]:
        return self.task.info(
            self._x, float(self._u[LAMBDA]), self._tension, self._steps, self._q, self._bulge_amplitude
        )

    def _render_view(self) -> dict[str, Any]:
        pos, _ = packed_point_positions(self._x, float(self._u[LAMBDA]), self._p)
        return {
            "positions_m": pos,
            "theta_p": float(self._x[THETA_P]),
            "R_planet_m": self.model.mars.R_planet,
            "H_m": self.model.mars.H,
            "r_ref_m": self.model.mars.r_ref,
            "history": list(self._history),
            "time_s": self._steps * self.control_period_s,
            "lambda": float(self._u[LAMBDA]),
            "tension_N": self._tension,
            "altitude_error_km": self._altitude_error_km(),
            "max_altitude_error_km": self.config.max_altitude_error_km,
        }

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # matplotlib figures do not pickle; a new one is made on demand
        return state
