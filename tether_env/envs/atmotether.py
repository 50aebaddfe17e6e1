"""AtmoTether-v0: hold a tethered probe's altitude in the Martian atmosphere with its attachment point.

## Description

A probe hangs 300 km below an orbiter on a rigid tether (Biswell & Puig-Suari 1999). Moving the tether's
attachment point along the probe (``lambda``) pitches its lifting plate and so moves it up or down. The
equilibrium at ``lambda = 0.5`` is unstable (a slow radial mode and a fast, lightly damped plate mode), and
a 25% diurnal density bulge pushes the probe around once per orbit. The agent commands ``lambda``. The
orbiter's thrust is part of the plant: by default its along-track part follows the bulge's density cycle
(``thrust_law="bulge_tracking"``); the paper's controlled case holds it at its equilibrium value
(``thrust_law="held"``, the paper scenarios' default); a station-keeping orbiter
(``thrust_law="station_keeping"``) also follows, with a lag, the tether's measured pull on it, so that its
thrust matches the drag of an atmosphere denser or thinner than the model's. An episode is a recovery from
the initial offset followed by one whole orbit, the bulge's period. The physics is
:mod:`tether_env.physics` (the environment composes it, it does not compute any).

## Action space

``Box(-1, 1, (1,), float32)``: the commanded attachment point lambda, a real number or an array of one.
Values outside [-1, 1] are saturated like the paper's actuator; NaN or infinite actions, strings, bools,
dicts and arrays of more than one value raise ``ValueError`` naming ``action``. With
``action_rate_limit_per_s`` set, lambda moves towards the command at that rate at most (off by default;
:func:`tether_env.envs.observation.slew_limit`).

## Observation space

``Box(float32)`` with 10 entries, each finite-bounded; state entries are the deviation from the
equilibrium divided by a scale (the paper's normalised state, lengths / R_p, velocities / (R_p phidot),
rates / phidot, rescaled to order one) and clipped to +/-10. The layout, its names and scales are
:mod:`tether_env.envs.observation` (``N_OBS``, ``OBSERVATION_SCALE``, ``STATE_BOUND``, ``SIN_PSI``,
``COS_PSI``, ``PREVIOUS_LAMBDA``, ``state_deviation``):

| idx | name                 | observation                               | scale (SI)  | bounds  |
|-----|----------------------|-------------------------------------------|-------------|---------|
| 0   | radius_error         | probe radius error R_p - R_eq             | 10 km       | +/-10   |
| 1   | tether_angle_error   | tether angle error theta_t - theta_t,eq   | 0.05 rad    | +/-10   |
| 2   | attitude_error       | probe attitude error theta_p - theta_p,eq | 0.3 rad     | +/-10   |
| 3   | radial_velocity      | radial velocity Rdot_p                    | 50 m/s      | +/-10   |
| 4   | orbital_rate_error   | orbital rate error phidot - phidot_eq     | 4e-6 rad/s  | +/-10   |
| 5   | tether_rate          | tether rate thetadot_t                    | 1e-4 rad/s  | +/-10   |
| 6   | pitch_rate           | probe pitch rate thetadot_p               | 0.5 rad/s   | +/-10   |
| 7   | sin_bulge_phase      | sin(phi - phi_b), index ``SIN_PSI``       | -           | +/-1    |
| 8   | cos_bulge_phase      | cos(phi - phi_b), index ``COS_PSI``       | -           | +/-1    |
| 9   | previous_lambda      | lambda applied at the previous step,      | -           | +/-1    |
|     |                      | index ``PREVIOUS_LAMBDA``                 |             |         |

## Rewards

Each step: ``exp(-(dh / 1 km)^2 / 2) - 0.1 (lambda - lambda_eq)^2``, altitude first (as the paper's Q,
which weights the normalised radius 1e8 times more than anything else) with a small cost on the control.
It lies in ``[-0.1 (1 + |lambda_eq|)^2, 1]``, the environment's ``reward_range``: [-0.225, 1] at the default
``lambda_eq = 0.5``, [-0.361, 1] at 0.9 (the altitude term is in [0, 1], and lambda can be as far as
``1 + |lambda_eq|`` from lambda_eq). Near the equilibrium each step earns almost 1, so a controller with
smaller altitude errors and less control effort earns more: the evaluation's altitude metrics and the
return rank alike.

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

Terminated (``info["termination"]`` names the reason, "" while the episode runs; the rules are
:mod:`tether_env.physics.termination`, shared with the analysis): ``"altitude_error"`` when |dh| exceeds
``max_altitude_error_km`` (40 km: the probe has left the band where the equilibrium's aerodynamics hold),
``"slack_tether"`` when the tension at the probe is zero or negative, ``"flipped_probe"`` when
|theta_p| > 90 deg, ``"non_finite"`` if the state is no longer finite. Truncated at
``episode_duration_s``: by default 1500 s of recovery plus one orbital period ``2 pi / phidot_eq``
(6609 s at 300 km), 8109 s or 16,218 steps in all. The environment truncates itself there; the registered
``max_episode_steps`` is that default count (``tether_env.DEFAULT_EPISODE_STEPS``), so the ``TimeLimit`` that
``gym.make`` adds ends the default episode on the same step, with the same flags. An episode longer than
16,218 steps (a tether shorter than 300 km: 16,235 at 250 km; a shorter ``control_period_s``; a longer
``episode_duration_s``) needs ``gym.make(..., max_episode_steps=N)`` with its own count
(``env.unwrapped.max_steps``), or -1 for no ``TimeLimit``; the vector environment takes ``max_episode_steps``
the same way.

Gymnasium's call order is enforced, wrapped or not: ``step`` before the first ``reset``, or after an
episode has terminated or been truncated, raises ``gymnasium.error.ResetNeeded`` (so does ``render`` before
the first ``reset``).

## Timing: why 0.5 s and 5 substeps, and why a whole orbit

The plate mode has a 2.8 s period (2.2 rad/s): a 0.5 s control period gives 5.6 samples per period, enough
for a sampled loop to damp it (the reference LQR places the plate poles at 2 rad/s), while keeping episodes
short. RK4 substeps of 0.1 s (5 per period, omega h = 0.22 for the plate) keep the integration error far
below the physics (the measurements: docs/environment.md, "Timing"). The episode gives the recovery three
times what the reference LQR takes to settle a +10 km offset to within 1 km (``RECOVERY_S``), then a whole
orbit, because the bulge acts once per orbit and the ways to lose the probe show up only there (the success
rates that showed it: docs/environment.md; the whole-orbit results: docs/orbit.md). Learning agents can
train on shorter windows (``episode_duration_s``) and are evaluated on the whole orbit.

## Arguments

``gym.make("AtmoTether-v0", **kwargs)``; every keyword is validated (unknown keys and bad values raise an
error naming them; numbers must be real numbers, int, float or numpy scalars: a string or a bool is refused,
not converted):

| keyword                         | default | meaning                                                       |
|---------------------------------|---------|---------------------------------------------------------------|
| render_mode                     | None    | "human" or "rgb_array"                                        |
| scenario                        | None    | "paper-fig10" (+10 km, no bulge), "paper-fig11" (+10 km, 25%) |
| tether_length_km                | 300     | tether length, [250, 340] (see below)                         |
| lambda_eq                       | 0.5     | equilibrium attachment point, (-1, 1); sets ``reward_range``  |
| bulge_amplitude                 | 0.25    | diurnal bulge eps, [0, 0.9]                                   |
| bulge_apex_longitude_rad        | None    | fixed apex longitude; None: random each reset                 |
| altitude_offset_km              | 10      | initial offsets drawn in +/- this, [0, 30]                    |
| attitude_perturbation_rad       | 0.01    | initial theta_t, theta_p perturbations, [0, 0.2]              |
| pitch_rate_perturbation_rad_s   | 0.01    | initial thetadot_p perturbation, [0, 0.5]                     |
| control_period_s                | 0.5     | time per step, (0, 5]                                         |
| substeps                        | 5       | RK4 substeps per step, an integer in [1, 1000]                |
| episode_duration_s              | None    | time limit, > control period; None: 1500 s + one orbit        |
| thrust_law                      | None    | "bulge_tracking" (default), "held" (the paper scenarios'      |
|                                 |         | default) or "station_keeping" (it follows the tether's pull   |
|                                 |         | on the orbiter; its time constant and limit are plant         |
|                                 |         | overrides): see ``tether_env.physics.thrust``                 |
| max_altitude_error_km           | 40      | termination bound, (0, 60]                                    |
| action_rate_limit_per_s         | None    | lambda slew limit, > 0                                        |
| plant_overrides                 | None    | model fields that differ in the simulated plant only, e.g.    |
|                                 |         | {"r_cp": 4.0, "I_p": 420.0, "density_scale": 1.3}; not        |
|                                 |         | bulge_amplitude, bulge_apex_longitude_rad (the keywords and   |
|                                 |         | reset options of those names set them) or thrust_law (the     |
|                                 |         | keyword): those raise ``ValueError`` saying so; each within   |
|                                 |         | its range (``PLANT_OVERRIDE_RANGES``: a factor of 2 of the    |
|                                 |         | default for most; density_scale [0.25, 4]; l_t [250, 340] km) |
|                                 |         | and, at reset, a start the model can integrate (finite)       |
| density_scale_range             | None    | domain randomisation: each episode's density scale drawn      |
|                                 |         | uniformly in [low, high], within [0.5, 1.5]                   |
| bulge_amplitude_range           | None    | each episode's bulge eps drawn in [low, high], within [0, 0.9] |
| r_cp_scale_range                | None    | each episode's r_cp: the nominal times a factor drawn in      |
|                                 |         | [low, high], within [0.5, 1.5]                                |
| I_p_scale_range                 | None    | the same for I_p                                              |
| untrimmed_start_probability     | 0       | fraction of the episodes starting above the equilibrium whose |
|                                 |         | plate keeps the equilibrium attitude (untrimmed, as in the    |
|                                 |         | paper's +10 km scenarios), [0, 1]; below it, untrimmed starts |
|                                 |         | slacken the tether at once, so they are always trimmed        |
| held_thrust_probability         | 0       | fraction of episodes with the thrust held (the others follow  |
|                                 |         | the bulge), [0, 1]; needs thrust_law "bulge_tracking"         |
| plant                           | "rigid" | "rigid" (the paper's rod) or "flexible": the bead tether of   |
|                                 |         | ``tether_env.physics.bead``, the same spaces, reward and      |
|                                 |         | termination, the chord from the attachment point to the       |
|                                 |         | orbiter shown as theta_t (docs/flexible.md)                   |
| tether_EA_N                     | 24e3    | the flexible tether's axial stiffness, N, [1e3, 1e11]         |
| tether_segments                 | 20      | its segments, [1, 200], graded from 1 km at the probe         |
| tether_damping_s                | 0.1     | its strain-rate damping time, s, [0, 10] (taut segments)      |
| tether_substeps                 | 25      | its RK4 substeps per step, [1, 1000], RK4-stable on the mesh  |

**Domain randomisation.** The ``*_range`` and ``*_probability`` keywords draw the plant of each episode
at reset, from ``self.np_random`` after the draws of the starting state (so that an unrandomised task's
episodes do not change); a range is a pair ``[low, high]`` (a list or a tuple), and one outside its bounds,
reversed, or set together with the fixed value it would draw (``bulge_amplitude``, a scenario,
``plant_overrides`` of the same field) raises ``ValueError`` naming it. Training uses them so that the
evaluation's stress suite (density +/-30%, bulge 0-40%, r_cp and I_p +/-15%) and the paper scenarios
(untrimmed starts, thrust held) are in its distribution; reset options still override what is drawn.

**Why the tether length is limited to [250, 340] km.** The reference controller is a linearised design
(``agents.controllers.lqr``) and the range is where it is shown to hold: its success rate on the nominal suite over
whole orbits (``python -m scripts.evaluate --agents lqr --suite nominal --tether-length-km L``) falls outside it
(the measurements: docs/orbit.md, "Results"). Shorter, the equilibrium at lambda_eq = 0.5 nears the altitude
transition (at 180 and 210 km it lies past it, the plate almost broadside to a 0.1-0.6 Pa flow, and the sampled
design is unstable); longer, the probe flies lower, the plate mode speeds up (2.7 rad/s at 350 km against 2.2 at
300) and starts 10 km deep, where the dynamic pressure is 3.5 times higher, outrun a plate loop sampled every
0.5 s. The analysis
(:mod:`tether_env.analysis`) covers the paper's whole 180-300 km range.

A scenario fixes the initial state (exactly +10 km, no other perturbation, phi = phi_b = 0) and the bulge,
so it cannot be combined with the keywords that set those.

## Reset options

``reset(seed=..., options={...})``: ``seed`` is an integer >= 0 or None (a string, a bool, a float or a
negative number raises ``ValueError``); ``options`` a dict or None, with the keys ``altitude_offset_km``
(an exact offset, [-30, 30]), ``bulge_amplitude`` ([0, 0.9]), ``bulge_apex_longitude_rad`` (finite) and
``plant_overrides`` (as the keyword, merged over it), each for that episode only; the evaluation harness
uses them to pair episodes across agents.

## Info

| key                   | unit | meaning                                                            |
|-----------------------|------|--------------------------------------------------------------------|
| time_s                | s    | time since the reset                                               |
| altitude_km           | km   | probe altitude above the planet's radius                           |
| altitude_error_km     | km   | dh, the probe radius minus the equilibrium's                       |
| lambda_applied        | -    | lambda applied over the last step (saturated, slew-limited);       |
|                       |      | lambda_eq after a reset                                            |
| tension_N             | N    | tether tension at the probe (> 0: taut)                            |
| theta_t_rad           | rad  | tether angle                                                       |
| theta_p_rad           | rad  | probe attitude                                                     |
| dynamic_pressure_Pa   | Pa   | dynamic pressure at the probe                                      |
| bulge_amplitude       | -    | the episode's bulge eps                                            |
| termination           | -    | why the episode terminated (see Episode end) on its last step;     |
|                       |      | "" on every other step and after a reset                           |
| tension_orbiter_N     | N    | the flexible plant only: the tension at the orbiter's end          |
| slack                 | -    | the flexible plant only: whether a segment is slack                |
| bow_km                | km   | the flexible plant only: the largest distance of a bead from the   |
|                       |      | chord                                                              |

The Gymnasium vector environment reports the same quantities as arrays (one builder for both,
:meth:`AtmoTetherTask.info`), every key on every step, with all-true ``_key`` masks; the SB3 VecEnv reports
``altitude_error_km``, ``lambda_applied`` and ``termination`` (and, as SB3 does, ``terminal_observation`` and
``TimeLimit.truncated`` on the step an episode ends).

## Rendering

``render()`` draws the system and a trace of the altitude error over the last ``RENDER_HISTORY_STEPS``
steps (20,000: a whole default episode at the default period), so memory stays flat however long the
episode.
"""

from __future__ import annotations

import contextlib
import math
from collections import deque
from collections.abc import Collection, Mapping
from dataclasses import dataclass, fields
from types import MappingProxyType
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium.error import ResetNeeded
from numpy.typing import NDArray

from tether_env.analysis.equilibrium import Equilibrium, EquilibriumError, equilibrium_at, trim_attitude
from tether_env.analysis.flexible import displaced, flexible_equilibrium
from tether_env.analysis.timing import RECOVERY_S, default_episode_s, orbital_period_s
from tether_env.envs import kernels
from tether_env.envs.observation import (
    N_OBS,
    OBSERVATION_SCALE,
    PREVIOUS_LAMBDA,
    STATE_BOUND,
    action_space,
    observation_space,
    slew_limit,
    slew_limited,
    state_deviation,
)
from tether_env.envs.validation import check_options, check_seed, validated_action
from tether_env.physics import bead, core
from tether_env.physics.model import (
    pack_params,
    packed_point_positions,
    with_bulge,
    with_thrust_law,
)
from tether_env.physics.params import (
    BULGE_AMPLITUDE_RANGE,
    FlexibleTetherParams,
    TetherModel,
    check_integer,
    check_range,
)
from tether_env.physics.state import LAMBDA, N_STATE, THETA_P, THETA_P_DOT, THETA_T, R
from tether_env.physics.thrust import ThrustLaw

__all__ = [
    "N_OBS",
    "OBSERVATION_SCALE",
    "PLANT_OVERRIDE_RANGES",
    "PREVIOUS_LAMBDA",
    "RECOVERY_S",
    "RENDER_HISTORY_STEPS",
    "SCENARIOS",
    "START_KEYWORDS",
    "TETHER_LENGTH_RANGE_KM",
    "AtmoTetherConfig",
    "AtmoTetherEnv",
    "AtmoTetherTask",
    "EpisodeStart",
    "slew_limited",
    "state_deviation",
    "validated_action",
]

SCENARIOS = MappingProxyType(
    {
        "paper-fig10": MappingProxyType({"altitude_offset_km": 10.0, "bulge_amplitude": 0.0}),
        "paper-fig11": MappingProxyType({"altitude_offset_km": 10.0, "bulge_amplitude": 0.25}),
    }
)

#: Tether lengths the environment accepts, km (see the docstring: where the reference design holds).
TETHER_LENGTH_RANGE_KM = (250.0, 340.0)

#: Steps of altitude error that ``render()`` traces (the last ones): a whole default episode at 0.5 s.
RENDER_HISTORY_STEPS = 20_000

_RESET_OPTIONS = ("altitude_offset_km", "bulge_amplitude", "bulge_apex_longitude_rad", "plant_overrides")

#: The keywords that decide only how an episode starts and when it is truncated, not the plant, its
#: equilibrium or the step: a batch can change them between episodes (a training curriculum,
#: :meth:`tether_env.envs.sb3.AtmoTetherSB3VecEnv.set_start_distribution`).
START_KEYWORDS = (
    "altitude_offset_km",
    "attitude_perturbation_rad",
    "pitch_rate_perturbation_rad_s",
    "episode_duration_s",
    "untrimmed_start_probability",
    "held_thrust_probability",
    "bulge_amplitude",
    "bulge_amplitude_range",
    "density_scale_range",
    "r_cp_scale_range",
    "I_p_scale_range",
)

#: Model fields that each episode sets itself, so a plant override of them would be ignored: what sets each.
_EPISODE_FIELDS = MappingProxyType(
    {
        "bulge_amplitude": "the bulge_amplitude keyword or reset option",
        "bulge_apex_longitude_rad": "the bulge_apex_longitude_rad keyword or reset option",
        "thrust_law": "the thrust_law keyword",
    }
)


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
    density_scale_range: tuple[float, float] | None = None
    bulge_amplitude_range: tuple[float, float] | None = None
    r_cp_scale_range: tuple[float, float] | None = None
    I_p_scale_range: tuple[float, float] | None = None
    untrimmed_start_probability: float = 0.0
    held_thrust_probability: float = 0.0
    plant: str = "rigid"
    tether_EA_N: float | None = None
    tether_segments: int | None = None
    tether_damping_s: float | None = None
    tether_substeps: int | None = None

    def __post_init__(self) -> None:
        if self.scenario is not None:
            if not isinstance(self.scenario, str) or self.scenario not in SCENARIOS:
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
        for name, (low, high) in (
            ("bulge_amplitude", BULGE_AMPLITUDE_RANGE),
            ("altitude_offset_km", (0.0, 30.0)),
            ("attitude_perturbation_rad", (0.0, 0.2)),
            ("pitch_rate_perturbation_rad_s", (0.0, 0.5)),
        ):
            if getattr(self, name) is not None:
                check_range(name, getattr(self, name), low, high)
        if self.bulge_apex_longitude_rad is not None:
            check_range("bulge_apex_longitude_rad", self.bulge_apex_longitude_rad)
        check_range("control_period_s", self.control_period_s, 0.0, 5.0, low_open=True)
        check_integer("substeps", self.substeps, 1, 1000)
        if self.episode_duration_s is not None:
            check_range("episode_duration_s", self.episode_duration_s, self.control_period_s, 1e6, low_open=True)
        if self.thrust_law is not None:
            ThrustLaw.parse(self.thrust_law, allowed=" or None")
        check_range("max_altitude_error_km", self.max_altitude_error_km, 0.0, 60.0, low_open=True)
        if self.action_rate_limit_per_s is not None:
            check_range("action_rate_limit_per_s", self.action_rate_limit_per_s, 0.0, low_open=True)
        if self.plant_overrides is not None:
            _check_overrides(self.plant_overrides, "plant_overrides")
        self._check_randomization()
        self._check_plant()

    def _check_plant(self) -> None:
        if not isinstance(self.plant, str) or self.plant not in PLANTS:
            raise ValueError(f"plant = {self.plant!r} is not one of {list(PLANTS)}")
        tether = {name: getattr(self, name) for name in _TETHER_KEYWORDS if getattr(self, name) is not None}
        if self.plant == "rigid":
            if tether:
                raise ValueError(f"{sorted(tether)} describe the flexible tether: pass them with plant='flexible'")
            return
        self.flexible_tether()  # validates EA, the segments and the damping, naming them
        n = DEFAULT_TETHER_SUBSTEPS if self.tether_substeps is None else self.tether_substeps
        check_integer("tether_substeps", n, 1, 1000)
        if self.resolved("thrust_law") == ThrustLaw.STATION_KEEPING:
            raise ValueError("thrust_law = 'station_keeping' is not built for plant='flexible'")
        if "l_t" in (self.plant_overrides or {}):
            raise ValueError("plant_overrides['l_t'] with plant='flexible': set tether_length_km (the mesh follows it)")

    def flexible_tether(self) -> FlexibleTetherParams:
        """The flexible tether's parameters (:class:`~tether_env.physics.params.FlexibleTetherParams`) that the
        ``tether_*`` keywords give, their defaults where None."""
        given = {"EA": self.tether_EA_N, "n_segments": self.tether_segments, "damping_time_s": self.tether_damping_s}
        return FlexibleTetherParams(**{k: v for k, v in given.items() if v is not None})

    def _check_randomization(self) -> None:
        for name, (low, high) in RANDOMIZATION_LIMITS.items():
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _check_interval(name, value, low, high))
        if self.bulge_amplitude_range is not None and (self.bulge_amplitude is not None or self.scenario is not None):
            raise ValueError(
                f"bulge_amplitude_range = {self.bulge_amplitude_range!r} draws each episode's bulge amplitude: do "
                "not pass it with bulge_amplitude or a scenario"
            )
        for name, key in _RANDOMIZED_FIELDS.items():
            if getattr(self, name) is not None and key in (self.plant_overrides or {}):
                raise ValueError(f"plant_overrides[{key!r}] and {name} both set {key}: pass one of them")
        for name in ("untrimmed_start_probability", "held_thrust_probability"):
            check_range(name, getattr(self, name), 0.0, 1.0)
        if self.held_thrust_probability > 0 and self.resolved("thrust_law") == ThrustLaw.HELD:
            raise ValueError(
                f"held_thrust_probability = {self.held_thrust_probability!r} needs thrust_law = 'bulge_tracking' "
                "(with the thrust always held there is nothing to draw)"
            )

    @property
    def randomized(self) -> bool:
        """Whether episodes draw any plant parameter, bulge amplitude, start trim or thrust law at reset."""
        ranges = any(getattr(self, name) is not None for name in RANDOMIZATION_LIMITS)
        return ranges or self.untrimmed_start_probability > 0 or self.held_thrust_probability > 0

    @classmethod
    def from_kwargs(cls, **kwargs: Any) -> AtmoTetherConfig:
        """The configuration of the keywords ``kwargs``; an unknown one raises the ``TypeError`` of
        :meth:`from_keywords`."""
        return cls.from_keywords(kwargs, "AtmoTetherConfig.from_kwargs")

    @classmethod
    def from_keywords(
        cls, kwargs: Mapping[str, Any], owner: str, extra: Collection[str] = ("render_mode",)
    ) -> AtmoTetherConfig:
        """The configuration of the keywords ``kwargs`` of ``owner`` (the callable they were passed to, e.g.
        ``"AtmoTetherEnv.__init__"``).

        An unknown keyword raises the ``TypeError`` Python itself would (``owner() got an unexpected keyword
        argument 'name'``: wrappers such as torchrl's recognise it), followed by the keywords known to
        ``owner``, the configuration's fields and ``extra`` (the ones ``owner`` takes itself).
        """
        known = {f.name for f in fields(cls)}
        unknown = [key for key in kwargs if key not in known]
        if unknown:
            others = f" (and {unknown[1:]!r})" if len(unknown) > 1 else ""
            raise TypeError(
                f"{owner}() got an unexpected keyword argument {unknown[0]!r}{others}; AtmoTether-v0's keywords: "
                f"{sorted(known | set(extra))}"
            )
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


#: The plants: the paper's rigid rod, or the lumped-mass tether (:mod:`tether_env.physics.bead`).
PLANTS = ("rigid", "flexible")
_TETHER_KEYWORDS = ("tether_EA_N", "tether_segments", "tether_damping_s", "tether_substeps")
#: The flexible plant's RK4 substeps per control period by default: 0.02 s at 0.5 s, where RK4's numerical
#: damping of the string's plate mode (5.4 rad/s) stays a few per cent of its own.
DEFAULT_TETHER_SUBSTEPS = 25

_DEFAULTS = MappingProxyType(
    {
        "bulge_amplitude": 0.25,
        "altitude_offset_km": 10.0,
        "attitude_perturbation_rad": 0.01,
        "pitch_rate_perturbation_rad_s": 0.01,
        "thrust_law": ThrustLaw.BULGE_TRACKING,
    }
)
_SCENARIO_DEFAULTS = MappingProxyType(
    {"attitude_perturbation_rad": 0.0, "pitch_rate_perturbation_rad_s": 0.0, "thrust_law": ThrustLaw.HELD}
)

#: The domain-randomisation keywords and the bounds their ranges must lie in: the density scale (multiplies
#: rho0), the bulge amplitude, and factors on the nominal r_cp and I_p.
RANDOMIZATION_LIMITS = MappingProxyType(
    {
        "density_scale_range": (0.5, 1.5),
        "bulge_amplitude_range": BULGE_AMPLITUDE_RANGE,
        "r_cp_scale_range": (0.5, 1.5),
        "I_p_scale_range": (0.5, 1.5),
    }
)
#: The plant field each range draws (r_cp and I_p as factors on their nominal values).
_RANDOMIZED_FIELDS = MappingProxyType(
    {"density_scale_range": "density_scale", "r_cp_scale_range": "r_cp", "I_p_scale_range": "I_p"}
)


def _check_interval(name: str, value: Any, low: float, high: float) -> tuple[float, float]:
    """``(lo, hi)`` from a pair of real numbers with ``low <= lo <= hi <= high``, else ``ValueError`` naming
    ``name``, the value and the allowed bounds."""
    pair = tuple(value) if isinstance(value, (list, tuple)) else None
    if pair is None or len(pair) != 2:
        raise ValueError(f"{name} = {value!r} must be a range [low, high] of two numbers within [{low:g}, {high:g}]")
    for bound, which in zip(pair, ("low", "high"), strict=True):
        check_range(f"{name} {which} end", bound, low, high)
    if pair[0] > pair[1]:
        raise ValueError(f"{name} = {value!r}: the low end exceeds the high end (a range is [low, high])")
    return float(pair[0]), float(pair[1])


def _override_ranges() -> MappingProxyType[str, tuple[float, float]]:
    """:data:`PLANT_OVERRIDE_RANGES` from the factors on the default model's values."""
    nominal = TetherModel()
    values = {f.name: getattr(group, f.name) for group in (nominal.mars, nominal.system) for f in fields(group)}
    ranges = {key: (low * values[key], high * values[key]) for key, (low, high) in _OVERRIDE_FACTORS.items()}
    ranges["l_t"] = (TETHER_LENGTH_RANGE_KM[0] * 1e3, TETHER_LENGTH_RANGE_KM[1] * 1e3)
    ranges["density_scale"] = (0.25, 4.0)
    return MappingProxyType(ranges)


#: Factors on the default model's values (Tables 1 and 2) that bound each plant override: the planet's
#: constants within a few per cent, the atmosphere within a factor of 2 (the scale height) to 10 (the
#: reference density, which density_scale also sets), the bodies within a factor of 2.
_OVERRIDE_FACTORS = MappingProxyType(
    {
        "mu": (0.95, 1.05),
        "Omega_P": (0.0, 2.0),
        "rho0": (0.1, 10.0),
        "r_ref": (0.99, 1.01),
        "H": (0.5, 2.0),
        "m_o": (0.5, 2.0),
        "eta": (0.5, 2.0),
        "d": (0.5, 2.0),
        "C_Dt": (0.0, 2.0),
        "m_p": (0.5, 2.0),
        "A_p": (0.5, 2.0),
        "C_Dp": (0.5, 2.0),
        "A_s": (0.0, 2.0),
        "C_Ds": (0.0, 2.0),
        "r_cp": (0.5, 2.0),
        "I_p": (0.5, 2.0),
    }
)
#: The allowed range of each numeric plant override, SI (``l_t`` that of ``tether_length_km``,
#: ``density_scale`` [0.25, 4]); ``atmosphere`` and ``tether_drag`` take their usual values. A value outside
#: raises ``ValueError`` naming the override, its value and its range, and so does a set of overrides whose
#: episode would not start physically (see :meth:`AtmoTetherTask.start`).
PLANT_OVERRIDE_RANGES = _override_ranges()


def _check_overrides(overrides: Any, name: str) -> None:
    """``ValueError`` unless ``overrides`` is a dict of model parameters that the plant can differ in, each
    within its :data:`PLANT_OVERRIDE_RANGES` range."""
    if not isinstance(overrides, dict):
        raise ValueError(f"{name} = {overrides!r} must be a dict of model parameters")
    for key in overrides:
        if not isinstance(key, str):
            raise ValueError(f"{name} key {key!r} must be a model parameter's name (a str)")
        if key in _EPISODE_FIELDS:
            raise ValueError(
                f"{name}[{key!r}] = {overrides[key]!r} would be ignored: each episode sets {key} itself; "
                f"use {_EPISODE_FIELDS[key]} instead"
            )
    TetherModel().replace(**overrides)  # raises naming an unknown key or a bad value
    for key, value in overrides.items():
        if key in PLANT_OVERRIDE_RANGES:
            check_range(f"{name}[{key!r}]", value, *PLANT_OVERRIDE_RANGES[key])


def _check_rk4_stable(dt: float, substeps: int, mesh: tuple) -> None:
    """``ValueError`` naming the flexible tether's keywords unless RK4 at ``dt`` is stable on the bead mesh's
    fastest axial motion: its frequency is at most ``w`` with ``w^2 = max_i (k_i + k_(i+1)) 2 / m_i``
    (Gershgorin, springs ``k = EA / l``), and the strain-rate damping adds a real rate ``tau w^2``; RK4 needs
    both times ``dt`` below about 2.8 (2.5 is asked, a margin)."""
    lengths, masses, ea, tau = mesh
    k = ea / lengths
    load = k + np.append(k[1:], 0.0)
    w = float(np.sqrt(np.max(2.0 * load / masses)))
    fastest = max(w, tau * w * w)
    if fastest * dt > 2.5:
        needed = math.ceil(fastest * dt * substeps / 2.5)
        raise ValueError(
            f"tether_substeps = {substeps} is too few for tether_EA_N = {ea:g} and tether_damping_s = {tau:g}: "
            f"RK4 is stable on the mesh's fastest axial motion ({fastest:.3g} 1/s) with at least {needed} substeps "
            "per control period (or a softer tether, or less damping)"
        )


def _check_physical_start(
    x: NDArray[np.float64], derivative: NDArray[np.float64], tension: float, q: float, overrides: dict[str, Any]
) -> None:
    """``ValueError`` naming the plant overrides unless the episode's first state is one the equations can
    integrate: a finite state, derivative, tension and dynamic pressure. A finite start whose tether is slack
    is an episode (it terminates at its first step, and the stress suite has a few such starts that no
    controller can save); a non-finite one is a plant the model cannot represent."""
    finite = bool(np.all(np.isfinite(x)) and np.all(np.isfinite(derivative)))
    if finite and math.isfinite(q) and math.isfinite(tension):
        return
    shown = ", ".join(f"{key} = {value!r}" for key, value in overrides.items())
    raise ValueError(
        f"plant_overrides {{{shown}}} give no physical start: tension {tension:g} N, dynamic pressure {q:g} Pa "
        f"and a state derivative {'finite' if finite else 'not finite'} (allowed: all finite); each override is "
        "within its range (PLANT_OVERRIDE_RANGES) but together they make a plant the model cannot integrate"
    )


#: The termination reasons as an array, for a batch's codes (``_REASON_NAMES[codes]``).
_REASON_NAMES = np.array(kernels.REASONS, dtype=object)
_REASON_NAMES.flags.writeable = False


@dataclass(frozen=True, eq=False)
class EpisodeStart:
    """The first state of an episode, as :meth:`AtmoTetherTask.start` draws it (new arrays, the caller's)."""

    x: NDArray[np.float64]  #: state (8,)
    u: NDArray[np.float64]  #: inputs ``[lambda_eq, T_x, T_y]`` (3,)
    p: NDArray[np.float64]  #: packed plant parameters, with the episode's bulge
    observation: NDArray[np.float32]  #: (N_OBS,)
    tension_N: float
    dynamic_pressure_Pa: float
    bulge_amplitude: float
    y: NDArray[np.float64] | None = None  #: the flexible plant's bead state (None on the rigid plant)
    segment_tension_N: NDArray[np.float64] | None = None  #: its segments' tensions, from the probe up


class AtmoTetherTask:
    """What an AtmoTether-v0 episode is, shared by the single environment and the vector environments:
    the configuration, the model and its equilibrium, the spaces, how an episode starts (:meth:`start`), how
    a command becomes the applied lambda (:meth:`applied_lambda`) and what ``info`` reports (:meth:`info`).
    The step itself is :mod:`tether_env.envs.kernels`.
    """

    def __init__(self, config: AtmoTetherConfig) -> None:
        self.config = config
        #: The orbiter's thrust law of the task (an episode may draw the held one instead, see start()).
        self.thrust_law = ThrustLaw.parse(config.resolved("thrust_law"))
        self.model = TetherModel().replace(l_t=config.tether_length_km * 1e3, thrust_law=self.thrust_law)
        self.equilibrium: Equilibrium = equilibrium_at(self.model, config.lambda_eq)
        self.control_period_s = float(config.control_period_s)
        self.substeps = int(config.substeps)
        self.substep_s = self.control_period_s / self.substeps
        self.orbit_period_s = orbital_period_s(self.equilibrium)
        duration = config.episode_duration_s
        self.episode_duration_s = default_episode_s(self.equilibrium) if duration is None else float(duration)
        self.max_steps = math.ceil(self.episode_duration_s / config.control_period_s - 1e-9)
        self.max_error_m = 1e3 * config.max_altitude_error_km
        self.x_eq = self.equilibrium.x.copy()
        self.lam_eq = float(self.equilibrium.lam)
        self._r_eq = float(self.x_eq[R])
        self._r_planet = float(self.model.mars.R_planet)
        rate = config.action_rate_limit_per_s
        #: Largest change of lambda per step (None: no slew limit).
        self.max_step: float | None = None if rate is None else float(rate) * self.control_period_s
        #: Bounds of the reward per step: the altitude term is in [0, 1], |lambda - lambda_eq| <= 1 + |lambda_eq|.
        self.reward_range = (-kernels.LAMBDA_COST * (1.0 + abs(self.lam_eq)) ** 2, 1.0)
        self._plant_params = pack_params(self.model)
        #: Whether the plant is the flexible tether (the rigid model's state is then what it shows).
        self.flexible = config.plant == "flexible"
        if self.flexible:
            self.tether = config.flexible_tether()
            #: The flexible plant's own equilibrium at lambda_eq, where its episodes start (with its thrust).
            self.flexible_equilibrium = flexible_equilibrium(self.model, self.tether, self.lam_eq)
            lengths = self.tether.segment_lengths(self.model.system.l_t)
            masses = bead.bead_masses(lengths, self.model.system.eta, self.model.system.m_o)
            #: ``(lengths, masses, EA, tau)``, as :func:`tether_env.envs.kernels.step_flexible` takes it.
            self.mesh = (lengths, masses, float(self.tether.EA), float(self.tether.damping_time_s))
            substeps = config.tether_substeps
            self.tether_substeps = DEFAULT_TETHER_SUBSTEPS if substeps is None else int(substeps)
            self.tether_substep_s = self.control_period_s / self.tether_substeps
            _check_rk4_stable(self.tether_substep_s, self.tether_substeps, self.mesh)
        self.action_space = action_space()
        self.observation_space = observation_space()

    def inputs(self, lam: float) -> NDArray[np.float64]:
        """``[lambda, T_x, T_y]`` with the thrust held at the equilibrium's."""
        return np.array([lam, self.equilibrium.u[1], self.equilibrium.u[2]])

    def applied_lambda(self, command: float | NDArray, previous: float | NDArray) -> float | NDArray:
        """The lambda applied for a saturated ``command`` after ``previous``: slew-limited if the task has
        ``action_rate_limit_per_s`` (scalars for one environment, arrays for a batch)."""
        return command if self.max_step is None else slew_limit(command, previous, self.max_step)

    def start(self, rng: np.random.Generator, options: Any = None) -> EpisodeStart:
        """An episode's first state, drawn from ``rng`` (see the module docstring's starting state;
        ``options`` are the reset options, validated here): the one reset of every environment."""
        options = check_options(options, _RESET_OPTIONS)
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
        overrides = dict(c.plant_overrides or {})
        untrimmed = False
        thrust_law = self.thrust_law
        if c.randomized:
            # Drawn after everything above, so that the episodes of an unrandomised task stay as they were.
            amplitude, untrimmed, thrust_law = self._draw_randomization(rng, amplitude, overrides)

        if "altitude_offset_km" in options:
            offset = options["altitude_offset_km"]
            check_range("altitude_offset_km", offset, -30.0, 30.0)
        if "bulge_amplitude" in options:
            amplitude = options["bulge_amplitude"]
            check_range("bulge_amplitude", amplitude, *BULGE_AMPLITUDE_RANGE)
        if "bulge_apex_longitude_rad" in options:
            apex = options["bulge_apex_longitude_rad"]
            check_range("bulge_apex_longitude_rad", apex)
        if "plant_overrides" in options:
            _check_overrides(options["plant_overrides"], "options['plant_overrides']")
            if self.flexible and "l_t" in options["plant_overrides"]:
                raise ValueError("options['plant_overrides']['l_t'] with plant='flexible': the mesh is the task's")
            overrides = {**overrides, **options["plant_overrides"]}
        # The overrides the user asked for (the keyword's and the reset option's), not the randomisation's draws.
        requested = {**(c.plant_overrides or {}), **options.get("plant_overrides", {})}

        # Only a start above the equilibrium can be untrimmed: below it, an untrimmed plate slackens the
        # tether within a second whatever the controller does.
        trim = not scenario and not (untrimmed and offset >= 0)
        plant = self._plant_params if not overrides else pack_params(self.model.replace(**overrides))
        p = with_thrust_law(with_bulge(plant, float(amplitude), float(apex)), thrust_law)
        u = self.inputs(eq.lam)
        x = eq.x.copy()
        x[R] += 1e3 * float(offset)
        if trim:
            # Trim the plate for the displaced altitude: a probe that drifted off its equilibrium altitude
            # would have pitched to balance there. (The paper's Fig. 10 scenario moves the altitude alone.)
            # High above the equilibrium, in the bulge's thin side, the air may be too thin for any pitch
            # balance: the plate then starts at the equilibrium attitude, as in the paper's scenarios.
            with contextlib.suppress(EquilibriumError):
                x[THETA_P] = trim_attitude(x, u, p)
        trim_change = x[THETA_P] - eq.x[THETA_P]
        x[THETA_T] += d_tt
        x[THETA_P] += d_tp
        x[THETA_P_DOT] += d_rate
        u[LAMBDA] = self.lam_eq
        derivative = np.empty(N_STATE)
        tension = float(core.derivatives(x, u, p, derivative))
        y = segments = None
        if self.flexible:
            # The same start about the flexible plant's own equilibrium, with its thrust; the rod's trim
            # change of the attitude stands for the string's.
            feq = self.flexible_equilibrium
            y = displaced(feq, 1e3 * float(offset), d_tt, trim_change + d_tp, d_rate)
            u[1:] = feq.thrust
            lengths, masses, ea, tau = self.mesh
            segments = np.empty(lengths.size)
            derivative = np.empty(y.size)
            bead.derivatives(y, np.array([0.0, *u[1:]]), p, lengths, masses, ea, tau, derivative, segments)
            bead.to_rigid(y, p, x)
            tension = float(segments[0])
        obs = np.zeros(N_OBS, dtype=np.float32)
        kernels.observe(x, self.lam_eq, p, self.x_eq, OBSERVATION_SCALE, STATE_BOUND, obs)
        q = float(core.dynamic_pressure(x, p))
        if requested:
            _check_physical_start(x, derivative, tension, q, requested)
        return EpisodeStart(x, u, p, obs, tension, q, float(amplitude), y, segments)

    def _draw_randomization(
        self, rng: np.random.Generator, amplitude: float, overrides: dict[str, float]
    ) -> tuple[float, bool, ThrustLaw]:
        """The domain randomisation's draws for one episode: the bulge amplitude, whether the start is to be
        untrimmed and the thrust law; the drawn plant fields go into ``overrides``."""
        c, system = self.config, self.model.system
        if c.bulge_amplitude_range is not None:
            amplitude = rng.uniform(*c.bulge_amplitude_range)
        if c.density_scale_range is not None:
            overrides["density_scale"] = float(rng.uniform(*c.density_scale_range))
        if c.r_cp_scale_range is not None:
            overrides["r_cp"] = float(system.r_cp * rng.uniform(*c.r_cp_scale_range))
        if c.I_p_scale_range is not None:
            overrides["I_p"] = float(system.I_p * rng.uniform(*c.I_p_scale_range))
        untrimmed = c.untrimmed_start_probability > 0 and rng.uniform() < c.untrimmed_start_probability
        law = self.thrust_law
        if c.held_thrust_probability > 0 and rng.uniform() < c.held_thrust_probability:
            law = ThrustLaw.HELD
        return float(amplitude), bool(untrimmed), law

    def altitude_error_km(self, x: NDArray[np.float64]) -> float | NDArray[np.float64]:
        """dh, km, for a state (8,) or states (N, 8)."""
        return (x.T[R] - self._r_eq) / 1e3

    def info(
        self,
        x: NDArray,
        lam: float | NDArray,
        tension: float | NDArray,
        steps: int | NDArray,
        q: float | NDArray,
        bulge_amplitude: float | NDArray,
        code: int | NDArray,
        segments: NDArray | None = None,
        y: NDArray | None = None,
        p: NDArray | None = None,
    ) -> dict[str, Any]:
        """The quantities of ``info`` (the module docstring's table) for one environment (``x`` (8,), the
        rest scalars) or a batch (``x`` (N, 8), the rest (N,)); ``q`` is the dynamic pressure, ``code`` the
        termination code of :mod:`tether_env.physics.termination` (``RUNNING`` after a reset); on the
        flexible plant ``segments`` are the segments' tensions ((n_segments,) or (N, n_segments)), ``y`` the
        bead states and ``p`` their packed parameters. The same keys every step; the values are new objects:
        later steps do not change them."""
        xt = x.T
        info = {
            "time_s": steps * self.control_period_s,
            "altitude_km": (xt[R] - self._r_planet) / 1e3,
            "altitude_error_km": self.altitude_error_km(x),
            "lambda_applied": lam,
            "tension_N": tension,
            "theta_t_rad": xt[THETA_T],
            "theta_p_rad": xt[THETA_P],
            "dynamic_pressure_Pa": q,
            "bulge_amplitude": bulge_amplitude,
            "termination": _REASON_NAMES[code] if x.ndim > 1 else kernels.REASONS[code],
        }
        if self.flexible:  # the flexible plant's segment tensions (N,) or (B, N), its bead states y
            top = segments[..., -1]
            info["tension_orbiter_N"] = float(top) if x.ndim == 1 else top
            slack = np.any(segments <= 0.0, axis=-1)
            info["slack"] = bool(slack) if x.ndim == 1 else slack
            if x.ndim == 1:
                info["bow_km"] = float(bead.bow(y, p)) / 1e3
            else:
                bows = np.empty(len(y))
                bead.bows(y, p, bows)
                info["bow_km"] = bows / 1e3
        if x.ndim > 1:  # a batch: its columns are views of arrays that the next step changes
            return {key: np.array(value) for key, value in info.items()}
        return info


class AtmoTetherEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """The AtmoTether-v0 environment; the module docstring documents spaces, reward, termination and
    keywords."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 30}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r} is not one of {self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        self.task = AtmoTetherTask(AtmoTetherConfig.from_keywords(kwargs, "AtmoTetherEnv.__init__"))
        self.config = self.task.config
        self.model = self.task.model
        self.equilibrium = self.task.equilibrium
        self.control_period_s = self.task.control_period_s
        self.max_steps = self.task.max_steps
        self.action_space = self.task.action_space
        self.observation_space = self.task.observation_space
        self.reward_range = self.task.reward_range

        self._x = self.equilibrium.x.copy()
        self._u = self.task.inputs(self.equilibrium.lam)
        self._p = pack_params(self.model)
        self._bulge_amplitude = 0.0
        self._obs = np.zeros(N_OBS, dtype=np.float32)
        self._work = np.empty((5, N_STATE))
        self._y: NDArray[np.float64] | None = None  # the flexible plant's bead state
        self._segments: NDArray[np.float64] | None = None
        if self.task.flexible:
            self._y = self.task.flexible_equilibrium.y.copy()
            self._segments = self.task.flexible_equilibrium.tensions.copy()
            self._work = np.empty((5, self._y.size))
        self._tension = 0.0
        self._q = 0.0
        self._steps = 0
        self._code = kernels.RUNNING
        #: Why ``step`` needs a ``reset`` first, or None while an episode runs.
        self._reset_needed: str | None = "reset() has not been called yet"
        self._history: deque[tuple[float, float]] = deque(maxlen=RENDER_HISTORY_STEPS)
        self._renderer = None

    state_deviation = staticmethod(state_deviation)

    # ------------------------------------------------------------------ Gymnasium API

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=None if seed is None else check_seed(seed))
        self._reset_needed = "the last reset() raised an error"
        start = self.task.start(self.np_random, options)
        self._x, self._u, self._p, self._obs = start.x, start.u, start.p, start.observation
        self._y, self._segments = start.y, start.segment_tension_N
        self._tension, self._q = start.tension_N, start.dynamic_pressure_Pa
        self._bulge_amplitude = start.bulge_amplitude
        self._steps = 0
        self._code = kernels.RUNNING
        self._reset_needed = None
        info = self._info()
        self._history.clear()
        self._history.append((info["time_s"], info["altitude_error_km"]))
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), info

    def step(self, action: NDArray) -> tuple[NDArray[np.float32], float, bool, bool, dict[str, Any]]:
        if self._reset_needed is not None:
            raise ResetNeeded(f"AtmoTether-v0: {self._reset_needed}; call reset() before step()")
        t = self.task
        self._u[LAMBDA] = t.applied_lambda(validated_action(action), self._u[LAMBDA])
        shared = (t.x_eq, OBSERVATION_SCALE, STATE_BOUND, t.lam_eq, t.max_error_m, self._obs)
        if t.flexible:
            tension, reward, code, q = kernels.step_flexible(
                self._y, self._x, self._u, self._p, t.mesh, t.tether_substep_s, t.tether_substeps, self._work,
                self._segments, *shared,
            )  # fmt: skip
        else:
            tension, reward, code, q = kernels.step_single(
                self._x, self._u, self._p, t.substep_s, t.substeps, self._work, *shared
            )
        self._tension = float(tension)
        self._q = float(q)
        self._steps += 1
        self._code = int(code)
        terminated = code != kernels.RUNNING
        truncated = not terminated and self._steps >= self.max_steps
        info = self._info()
        self._history.append((info["time_s"], info["altitude_error_km"]))
        if terminated:
            self._reset_needed = f"the episode has terminated ({info['termination']})"
        elif truncated:
            self._reset_needed = f"the episode has been truncated at its time limit ({t.episode_duration_s:g} s)"
        if self.render_mode == "human":
            self.render()
        return self._obs.copy(), float(reward), terminated, truncated, info

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        if not self._history:
            raise ResetNeeded("AtmoTether-v0: call reset() before render()")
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

    def _info(self) -> dict[str, Any]:
        return self.task.info(
            self._x,
            self._u[LAMBDA],
            self._tension,
            self._steps,
            self._q,
            self._bulge_amplitude,
            self._code,
            self._segments,
            self._y,
            self._p,
        )

    def _render_view(self) -> dict[str, Any]:
        info = self._info()
        pos, _ = packed_point_positions(self._x, float(info["lambda_applied"]), self._p)
        return {
            "positions_m": pos,
            "theta_p": float(info["theta_p_rad"]),
            "R_planet_m": self.model.mars.R_planet,
            "H_m": self.model.mars.H,
            "r_ref_m": self.model.mars.r_ref,
            "history": np.array(self._history),
            "time_s": info["time_s"],
            "lambda": float(info["lambda_applied"]),
            "tension_N": info["tension_N"],
            "altitude_error_km": info["altitude_error_km"],
            "max_altitude_error_km": self.config.max_altitude_error_km,
        }

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # matplotlib figures do not pickle; a new one is made on demand
        return state
