"""Training configs in the rl-baselines3-zoo format, read with ``yaml.safe_load`` and validated.

A config maps the environment id to its hyperparameters::

    AtmoTether-v0:
      n_timesteps: !!float 2e6
      policy: MlpPolicy
      n_envs: 16
      normalize: {norm_obs: true, norm_reward: true}
      env_kwargs: {}
      policy_kwargs: {net_arch: [64, 64], activation_fn: tanh}
      learning_rate: lin_3e-4
      altitude_potential: 100  # this project's additions: reward shaping in training (agents/shaping.py)
      plate_potential: 50
      ...                      # any keyword of the algorithm's constructor

Nothing is ever evaluated: ``policy_kwargs`` is a mapping (``activation_fn`` is a name from
:data:`ACTIVATIONS`), ``lin_<x>`` is a linear schedule from ``x`` to 0, and every key is checked against the
algorithm's constructor, the VecNormalize options and the environment's keywords. An unknown key or a bad
value raises ``ValueError`` naming it.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from tether_env import ENV_ID
from tether_env.envs.atmotether import AtmoTetherConfig

ALGORITHMS = ("ppo", "sac")
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")
NORMALIZE_KEYS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon")
POLICY_KWARGS = ("net_arch", "activation_fn", "log_std_init", "ortho_init", "squash_output")
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")
_ZOO_KEYS = ("n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "policy_kwargs")
_PROJECT_KEYS = ("altitude_potential", "plate_potential")  # keys of this project beyond the zoo's
_CONFIG_KEYS = (*_ZOO_KEYS, *_PROJECT_KEYS)
_RESERVED = ("env", "seed", "verbose", "tensorboard_log", "device", "_init_setup_model")


def algorithm_class(name: str) -> type:
    from stable_baselines3 import PPO, SAC

    classes = {"ppo": PPO, "sac": SAC}
    if name not in classes:
        raise ValueError(f"algorithm = {name!r} is not one of {ALGORITHMS}")
    return classes[name]


def linear_schedule(initial: float) -> Callable[[float], float]:
    """SB3 schedule: ``initial`` at the start, 0 at the end (SB3 passes the progress remaining)."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


@dataclass(frozen=True)
class TrainConfig:
    """A validated training config.

    Attributes
    ----------
    algorithm: "ppo" or "sac".
    n_timesteps: total environment steps.
    n_envs: environments in the batched VecEnv.
    normalize: VecNormalize keywords, or None for no normalisation.
    env_kwargs: keywords of ``gym.make("AtmoTether-v0", ...)``.
    policy_kwargs: policy keywords as given (``activation_fn`` still a name).
    hyperparams: the algorithm's other keywords as given (schedules still strings).
    altitude_potential, plate_potential: weights of the training-only reward shaping
        (:mod:`agents.shaping`); 0: none.
    raw: the config mapping as read, for saving beside a run.
    """

    algorithm: str
    n_timesteps: int
    n_envs: int
    normalize: dict[str, Any] | None
    env_kwargs: dict[str, Any]
    policy_kwargs: dict[str, Any]
    hyperparams: dict[str, Any]
    altitude_potential: float
    plate_potential: float
    raw: dict[str, Any] = field(repr=False)

    @property
    def gamma(self) -> float:
        """The discount factor the algorithm will use (its constructor's default unless set)."""
        if "gamma" in self.hyperparams:
            return float(self.hyperparams["gamma"])
        return float(inspect.signature(algorithm_class(self.algorithm).__init__).parameters["gamma"].default)

    def algorithm_kwargs(self) -> dict[str, Any]:
        """Keywords for the SB3 constructor: schedules and activation functions resolved."""
        import torch.nn as nn

        out: dict[str, Any] = {}
        for key, value in self.hyperparams.items():
            if key in SCHEDULE_KEYS and isinstance(value, str):
                out[key] = linear_schedule(float(value[4:]))
            else:
                out[key] = value
        policy_kwargs = dict(self.policy_kwargs)
        if "activation_fn" in policy_kwargs:
            names = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU}
            policy_kwargs["activation_fn"] = names[policy_kwargs["activation_fn"]]
        out["policy_kwargs"] = policy_kwargs
        return out


def _check_schedule(key: str, value: Any) -> None:
    if isinstance(value, str):
        if not value.startswith("lin_"):
            raise ValueError(f"{key} = {value!r}: a string must be a linear schedule 'lin_<initial value>'")
        try:
            initial = float(value[4:])
        except ValueError:
            raise ValueError(f"{key} = {value!r}: 'lin_' must be followed by a number") from None
        if not (math.isfinite(initial) and initial > 0):
            raise ValueError(f"{key} = {value!r}: the schedule's initial value must be positive")
    elif isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise ValueError(f"{key} = {value!r} must be a positive number or 'lin_<initial value>'")


def _check_policy_kwargs(value: Any) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ValueError(f"policy_kwargs = {value!r} must be a mapping (it is never evaluated as a string)")
    unknown = sorted(set(value) - set(POLICY_KWARGS))
    if unknown:
        raise ValueError(f"unknown policy_kwargs key(s) {unknown}; known: {list(POLICY_KWARGS)}")
    if "activation_fn" in value and value["activation_fn"] not in ACTIVATIONS:
        raise ValueError(f"policy_kwargs.activation_fn = {value['activation_fn']!r} is not one of {ACTIVATIONS}")
    if "net_arch" in value:
        arch = value["net_arch"]
        layers = list(arch.values()) if isinstance(arch, dict) else [arch]
        if not all(isinstance(a, list) and all(isinstance(n, int) and n > 0 for n in a) for a in layers):
            raise ValueError(f"policy_kwargs.net_arch = {arch!r} must be a list of layer sizes or a mapping of them")
    return dict(value)


def parse_config(raw: Any, algorithm: str) -> TrainConfig:
    """Validate a config mapping (as read from YAML) for ``algorithm``."""
    if not isinstance(raw, dict) or set(raw) != {ENV_ID}:
        keys = sorted(raw) if isinstance(raw, dict) else type(raw).__name__
        raise ValueError(f"a config must map exactly {ENV_ID!r} to its hyperparameters, got {keys}")
    params = raw[ENV_ID]
    if not isinstance(params, dict):
        raise ValueError(f"{ENV_ID}: hyperparameters must be a mapping, got {type(params).__name__}")
    cls = algorithm_class(algorithm)
    reserved = sorted(set(params) & set(_RESERVED))
    if reserved:
        raise ValueError(f"{reserved} are set by the training script (--seed, --out), not by the config")
    accepted = set(inspect.signature(cls.__init__).parameters) - {"self", "policy", *_RESERVED}
    unknown = sorted(set(params) - set(_CONFIG_KEYS) - accepted)
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} for {algorithm}; known: {sorted(set(_CONFIG_KEYS) | accepted)}")

    n_timesteps = params.get("n_timesteps")
    if isinstance(n_timesteps, bool) or not isinstance(n_timesteps, (int, float)) or not n_timesteps >= 1:
        raise ValueError(f"n_timesteps = {n_timesteps!r} must be a number >= 1")
    policy = params.get("policy", "MlpPolicy")
    if policy != "MlpPolicy":
        raise ValueError(f"policy = {policy!r}: only 'MlpPolicy' suits this environment's vector observation")
    n_envs = params.get("n_envs", 1)
    if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
        raise ValueError(f"n_envs = {n_envs!r} must be an integer >= 1")
    normalize = params.get("normalize", False)
    if normalize is True:
        normalize = {}
    elif normalize is False:
        normalize = None
    elif isinstance(normalize, dict):
        unknown = sorted(set(normalize) - set(NORMALIZE_KEYS))
        if unknown:
            raise ValueError(f"unknown normalize key(s) {unknown}; known: {list(NORMALIZE_KEYS)}")
    else:
        raise ValueError(f"normalize = {normalize!r} must be true, false or a mapping of VecNormalize options")
    env_kwargs = params.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise ValueError(f"env_kwargs = {env_kwargs!r} must be a mapping")
    try:
        AtmoTetherConfig.from_kwargs(**env_kwargs)
    except TypeError as err:
        raise ValueError(f"env_kwargs: {err}") from None
    policy_kwargs = _check_policy_kwargs(params.get("policy_kwargs") or {})
    potentials = {}
    for key in _PROJECT_KEYS:
        value = params.get(key, 0.0)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{key} = {value!r} must be a number >= 0")
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{key} = {value!r} is outside the allowed range [0, inf)")
        potentials[key] = float(value)
    hyperparams = {k: v for k, v in params.items() if k not in _CONFIG_KEYS}
    for key in SCHEDULE_KEYS:
        if key in hyperparams:
            _check_schedule(key, hyperparams[key])
    for key, value in hyperparams.items():
        if isinstance(value, str) and key not in SCHEDULE_KEYS and key not in ("ent_coef", "target_entropy"):
            raise ValueError(f"{key} = {value!r}: strings are only allowed for schedules and SAC's 'auto' entropy")
    return TrainConfig(
        algorithm=algorithm,
        n_timesteps=int(n_timesteps),
        n_envs=n_envs,
        normalize=normalize,
        env_kwargs=dict(env_kwargs),
        policy_kwargs=policy_kwargs,
        hyperparams=hyperparams,
        **potentials,
        raw=raw,
    )


def load_config(path: str | Path, algorithm: str | None = None) -> TrainConfig:
    """Read and validate a YAML config; the algorithm defaults to the file's stem (``ppo.yaml`` -> ppo)."""
    path = Path(path)
    algorithm = algorithm or path.stem.lower()
    if algorithm not in ALGORITHMS:
        raise ValueError(f"cannot tell the algorithm of {path}: name it ppo.yaml or sac.yaml, or pass it")
    with path.open() as fh:
        raw = yaml.safe_load(fh)
    return parse_config(raw, algorithm)
