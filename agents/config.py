"""Training configs in the rl-baselines3-zoo format, read with ``yaml.safe_load`` semantics and validated.

A config maps the environment id to its hyperparameters, exactly as rl-baselines3-zoo reads them (the
shipped configs train unchanged with ``python -m rl_zoo3.train --algo ppo --env AtmoTether-v0
--gym-packages tether_env --conf-file configs/ppo.yaml``)::

    AtmoTether-v0:
      n_timesteps: !!float 2e6
      policy: MlpPolicy
      n_envs: 16
      normalize: {norm_obs: true, norm_reward: true}
      env_kwargs: {density_scale_range: [0.7, 1.3]}
      policy_kwargs: "dict(net_arch=[64, 64], activation_fn=nn.Tanh)"
      learning_rate: lin_3e-4
      vec_env_wrapper:         # applied in order, below VecNormalize, as the zoo does
        - agents.controllers.residual.ResidualLQR: {scale: 0.2}
        - agents.workbench.shaping.PotentialShaping: {altitude: 100, gamma: 0.999}
      ...                      # any keyword of the algorithm's constructor

The file does not name its algorithm (the zoo keeps one file per algorithm): it is given with the config
(``--algo`` on the command line, ``algorithm=`` here), or taken from the file's stem when that is an
algorithm's name or starts with one and an underscore (``ppo.yaml``, ``ppo_residual.yaml``, ``tqc.yaml``).

Nothing is ever evaluated. ``policy_kwargs`` is a mapping, or the zoo's string ``"dict(key=value, ...)"``
read by :func:`parse_policy_kwargs` (Python's ``ast``: literals, lists, dicts and the names of
:data:`ACTIVATIONS` only); ``lin_<x>`` is a linear schedule from ``x`` to 0; ``vec_env_wrapper`` names only
the wrappers of :data:`WRAPPERS`. Every key has a rule here (its type and allowed range) checked against the
algorithm's constructor, the VecNormalize options, the wrappers' keywords and the environment's keywords. A
key given twice in one mapping, an unknown key or a bad value raises :class:`ConfigError` (a ``ValueError``)
naming the key, the value and what is allowed.
"""

from __future__ import annotations

import ast
import copy
import inspect
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from importlib import import_module
from pathlib import Path
from types import MappingProxyType
from typing import Any

import yaml

from agents.errors import ConfigError, MissingFileError
from tether_env import ENV_ID
from tether_env.envs.atmotether import START_KEYWORDS, AtmoTetherConfig

#: The algorithms, by their rl-baselines3-zoo names: SB3's PPO and SAC, sb3-contrib's TQC and RecurrentPPO.
ALGORITHMS = ("ppo", "sac", "tqc", "ppo_lstm")
#: The policy class each algorithm's config names (the zoo's ``policy`` key).
POLICIES = MappingProxyType({"ppo": "MlpPolicy", "sac": "MlpPolicy", "tqc": "MlpPolicy", "ppo_lstm": "MlpLstmPolicy"})
#: Activation functions, by the names a config may use: ours, or the zoo's ``nn.<Class>``.
ACTIVATIONS = MappingProxyType(
    {"tanh": "Tanh", "relu": "ReLU", "elu": "ELU", "leaky_relu": "LeakyReLU", "silu": "SiLU", "gelu": "GELU"}
)
NORMALIZE_KEYS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward", "gamma", "epsilon")
_PPO_POLICY = ("net_arch", "activation_fn", "log_std_init", "ortho_init", "squash_output")
_OFF_POLICY = ("net_arch", "activation_fn", "log_std_init")
#: The policy keywords a config may set, per algorithm (those of the policy class that suit a YAML file).
POLICY_KWARGS = MappingProxyType(
    {
        "ppo": _PPO_POLICY,
        "sac": _OFF_POLICY,
        "tqc": (*_OFF_POLICY, "n_quantiles", "n_critics"),
        "ppo_lstm": (*_PPO_POLICY, "lstm_hidden_size", "n_lstm_layers", "shared_lstm", "enable_critic_lstm"),
    }
)
_NET_ARCH_KEYS = MappingProxyType(
    {"ppo": ("pi", "vf"), "sac": ("pi", "qf"), "tqc": ("pi", "qf"), "ppo_lstm": ("pi", "vf")}
)
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf")
_CONFIG_KEYS = ("n_timesteps", "policy", "n_envs", "normalize", "env_kwargs", "policy_kwargs", "vec_env_wrapper")
#: The ``vec_env_wrapper`` entries a config may name (import path: class); nothing else is imported.
SHAPING = "agents.workbench.shaping.PotentialShaping"
RESIDUAL = "agents.controllers.residual.ResidualLQR"
WRAPPERS = MappingProxyType({SHAPING: "PotentialShaping", RESIDUAL: "ResidualLQR"})
_MOVED_KEYS = ("altitude_potential", "plate_potential")  # this project's keys before the zoo's vec_env_wrapper
_RESERVED = ("env", "seed", "verbose", "tensorboard_log", "device", "_init_setup_model")


def algorithm_class(name: str) -> type:
    """The SB3 or sb3-contrib class of ``name`` (one of :data:`ALGORITHMS`)."""
    from sb3_contrib import TQC, RecurrentPPO
    from stable_baselines3 import PPO, SAC

    classes = {"ppo": PPO, "sac": SAC, "tqc": TQC, "ppo_lstm": RecurrentPPO}
    if name not in classes:
        raise ConfigError(f"algorithm = {name!r} is not one of {ALGORITHMS}")
    return classes[name]


def wrapper_class(path: str) -> type:
    """The class of a :data:`WRAPPERS` entry (imported by its whitelisted path, nothing else)."""
    if path not in WRAPPERS:
        raise ConfigError(f"vec_env_wrapper {path!r} is not one of {list(WRAPPERS)}")
    module, _, name = path.rpartition(".")
    return getattr(import_module(module), name)


class _PolicyKwargsReader(ast.NodeVisitor):
    """Reads the zoo's ``policy_kwargs`` string: ``dict(...)`` of literals, lists, dicts and activation names."""

    def __init__(self, text: str) -> None:
        self.text = text

    def fail(self, node: ast.AST, why: str) -> ConfigError:
        where = ast.get_source_segment(self.text, node) or type(node).__name__
        return ConfigError(
            f"policy_kwargs = {self.text!r}: {why} ({where!r}); allowed: dict(...) or {{...}} of numbers, "
            f"strings, booleans, lists and the activations {[f'nn.{c}' for c in ACTIVATIONS.values()]}"
        )

    def value(self, node: ast.AST) -> Any:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str, bool, type(None))):
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            inner = self.value(node.operand)
            if _is_number(inner):
                return -inner
        if isinstance(node, (ast.List, ast.Tuple)):
            return [self.value(e) for e in node.elts]
        if isinstance(node, ast.Dict):
            if any(k is None for k in node.keys):
                raise self.fail(node, "** is not allowed")
            seen: set[str] = set()
            for key in node.keys:
                if not (isinstance(key, ast.Constant) and isinstance(key.value, str)):
                    raise self.fail(key, "a key must be a string")
                if key.value in seen:
                    raise self.fail(key, "a key is given twice")
                seen.add(key.value)
            return {self.value(k): self.value(v) for k, v in zip(node.keys, node.values, strict=True)}
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args:
            if any(k.arg is None for k in node.keywords):
                raise self.fail(node, "** is not allowed")
            names = [k.arg for k in node.keywords]
            for keyword in node.keywords:
                if names.count(keyword.arg) > 1:
                    raise self.fail(keyword, "a key is given twice")
            return {k.arg: self.value(k.value) for k in node.keywords}
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "nn":
            if node.attr in ACTIVATIONS.values():
                return f"nn.{node.attr}"
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Attribute)
            and isinstance(node.value.value, ast.Name)
            and (node.value.value.id, node.value.attr) in (("th", "nn"), ("torch", "nn"))
            and node.attr in ACTIVATIONS.values()
        ):
            return f"nn.{node.attr}"
        raise self.fail(node, "not a literal or an allowed name")


def parse_policy_kwargs(text: str) -> dict[str, Any]:
    """The mapping of a zoo ``policy_kwargs`` string such as ``"dict(net_arch=[64, 64], activation_fn=nn.Tanh)"``,
    read with :mod:`ast` (never evaluated); activations come back as ``"nn.<Class>"`` names.

    :raises ConfigError: for anything but literals, lists, dicts and the names of :data:`ACTIVATIONS`.
    """
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except (SyntaxError, ValueError) as err:  # ValueError: a null byte
        reason = err.msg if isinstance(err, SyntaxError) else str(err)
        raise ConfigError(f"policy_kwargs = {text!r} is not a Python expression: {reason}") from None
    reader = _PolicyKwargsReader(text.strip())
    value = reader.value(tree.body)
    if not isinstance(value, dict):
        raise reader.fail(tree.body, "must be a mapping")
    return value


def _activation(name: str) -> str | None:
    """The torch class name of an activation given as ``tanh`` or ``nn.Tanh``, or None if unknown."""
    if name in ACTIVATIONS:
        return ACTIVATIONS[name]
    if isinstance(name, str) and name.startswith("nn.") and name[3:] in ACTIVATIONS.values():
        return name[3:]
    return None


def linear_schedule(initial: float) -> Callable[[float], float]:
    """SB3 schedule: ``initial`` at the start, 0 at the end (SB3 passes the progress remaining)."""

    def schedule(progress_remaining: float) -> float:
        return progress_remaining * initial

    return schedule


# ---------------------------------------------------------------------------------------------------------
# Rules: one per key, each raising ConfigError naming the key, the value and what is allowed.

Rule = Callable[[str, Any, str], None]


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _allowed(low: float, high: float, low_open: bool) -> str:
    lo = "(" if low_open or math.isinf(low) else "["
    hi = ")" if math.isinf(high) else "]"
    return f"{lo}{low:g}, {high:g}{hi}"


def _number(low: float = -math.inf, high: float = math.inf, *, low_open: bool = False, optional: bool = False) -> Rule:
    def rule(key: str, value: Any, algorithm: str) -> None:
        if optional and value is None:
            return
        ok = _is_number(value) and math.isfinite(value) and value <= high
        if not (ok and (value > low if low_open else value >= low)):
            none = " or null" if optional else ""
            raise ConfigError(f"{key} = {value!r} must be a number in {_allowed(low, high, low_open)}{none}")

    return rule


def _integer(low: int, *, also: tuple[int, ...] = ()) -> Rule:
    def rule(key: str, value: Any, algorithm: str) -> None:
        if value in also and isinstance(value, int) and not isinstance(value, bool):
            return
        if not (isinstance(value, int) and not isinstance(value, bool) and value >= low):
            extra = "".join(f" or {a}" for a in also)
            raise ConfigError(f"{key} = {value!r} must be an integer >= {low}{extra}")

    return rule


def _boolean(key: str, value: Any, algorithm: str) -> None:
    if not isinstance(value, bool):
        raise ConfigError(f"{key} = {value!r} must be true or false")


def _null(key: str, value: Any, algorithm: str) -> None:
    if value is not None:
        raise ConfigError(f"{key} = {value!r}: only null is allowed (a YAML config cannot name a Python class)")


def _mapping(key: str, value: Any, algorithm: str) -> None:
    if value is not None and not isinstance(value, dict):
        raise ConfigError(f"{key} = {value!r} must be a mapping or null")


def _schedule(optional: bool = False) -> Rule:
    def rule(key: str, value: Any, algorithm: str) -> None:
        if optional and value is None:
            return
        if isinstance(value, str):
            if not value.startswith("lin_"):
                raise ConfigError(f"{key} = {value!r}: a string must be a linear schedule 'lin_<initial value>'")
            try:
                initial = float(value[4:])
            except ValueError:
                raise ConfigError(f"{key} = {value!r}: 'lin_' must be followed by a number") from None
            if not (math.isfinite(initial) and initial > 0):
                raise ConfigError(f"{key} = {value!r}: the schedule's initial value must be in (0, inf)")
        elif not (_is_number(value) and math.isfinite(value) and value > 0):
            none = ", null" if optional else ""
            raise ConfigError(f"{key} = {value!r} must be a number in (0, inf), 'lin_<initial value>'{none}")

    return rule


def _positive_float(text: str) -> bool:
    try:
        return math.isfinite(float(text)) and float(text) > 0
    except ValueError:
        return False


_LEARNED_ENTROPY = ("sac", "tqc")
_ON_POLICY = ("ppo", "ppo_lstm")


def _ent_coef(key: str, value: Any, algorithm: str) -> None:
    learned = ", 'auto' or 'auto_<initial value>'" if algorithm in _LEARNED_ENTROPY else ""
    if isinstance(value, str):
        if algorithm not in _LEARNED_ENTROPY:
            raise ConfigError(
                f"{key} = {value!r}: a learned entropy coefficient ('auto') is SAC's and TQC's only; {algorithm} "
                "takes a number in [0, inf)"
            )
        if value == "auto" or (value.startswith("auto_") and _positive_float(value[5:])):
            return
    elif _is_number(value) and math.isfinite(value) and value >= 0:
        return
    raise ConfigError(f"{key} = {value!r} must be a number in [0, inf){learned}")


def _target_entropy(key: str, value: Any, algorithm: str) -> None:
    if value != "auto":
        _number()(key, value, algorithm)


def _train_freq(key: str, value: Any, algorithm: str) -> None:
    if isinstance(value, list) and len(value) == 2 and value[1] == "step":
        value = value[0]
    if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
        raise ConfigError(
            f"{key} = {value!r} must be an integer >= 1 or [n, 'step'] (a frequency in episodes is not "
            "accepted: the training budget could not be kept to within a rollout)"
        )


_COMMON = MappingProxyType(
    {
        "learning_rate": _schedule(),
        "batch_size": _integer(1),
        "gamma": _number(0.0, 1.0, low_open=True),
        "use_sde": _boolean,
        "sde_sample_freq": _integer(1, also=(-1,)),
        "stats_window_size": _integer(1),
        "ent_coef": _ent_coef,
    }
)
_PPO_RULES = MappingProxyType(
    {
        **_COMMON,
        "n_steps": _integer(1),
        "n_epochs": _integer(1),
        "gae_lambda": _number(0.0, 1.0),
        "clip_range": _schedule(),
        "clip_range_vf": _schedule(optional=True),
        "normalize_advantage": _boolean,
        "vf_coef": _number(0.0),
        "max_grad_norm": _number(0.0, low_open=True),
        "rollout_buffer_class": _null,
        "rollout_buffer_kwargs": _mapping,
        "target_kl": _number(0.0, low_open=True, optional=True),
    }
)
_SAC_RULES = MappingProxyType(
    {
        **_COMMON,
        "buffer_size": _integer(1),
        "learning_starts": _integer(0),
        "tau": _number(0.0, 1.0, low_open=True),
        "train_freq": _train_freq,
        "gradient_steps": _integer(1, also=(-1,)),
        "action_noise": _null,
        "replay_buffer_class": _null,
        "replay_buffer_kwargs": _mapping,
        "optimize_memory_usage": _boolean,
        "n_steps": _integer(1),
        "target_update_interval": _integer(1),
        "target_entropy": _target_entropy,
        "use_sde_at_warmup": _boolean,
    }
)
#: The rule of every constructor keyword, per algorithm (a test checks that none is missing).
RULES: Mapping[str, Mapping[str, Rule]] = MappingProxyType(
    {
        "ppo": _PPO_RULES,
        "sac": _SAC_RULES,
        "tqc": MappingProxyType({**_SAC_RULES, "top_quantiles_to_drop_per_net": _integer(0)}),
        "ppo_lstm": MappingProxyType(
            {k: v for k, v in _PPO_RULES.items() if k not in ("rollout_buffer_class", "rollout_buffer_kwargs")}
        ),
    }
)
#: The rule of every keyword of each :data:`WRAPPERS` entry (a test checks that none is missing).
WRAPPER_RULES: Mapping[str, Mapping[str, Rule]] = MappingProxyType(
    {
        SHAPING: MappingProxyType(
            {
                "altitude": _number(0.0),
                "plate": _number(0.0),
                "gamma": _number(0.0, 1.0, low_open=True),
                "max_error_km": _number(0.0, low_open=True, optional=True),
            }
        ),
        RESIDUAL: MappingProxyType({"scale": _number(0.0, 2.0, low_open=True)}),
    }
)
_NORMALIZE_RULES = MappingProxyType(
    {
        "norm_obs": _boolean,
        "norm_reward": _boolean,
        "clip_obs": _number(0.0, low_open=True),
        "clip_reward": _number(0.0, low_open=True),
        "gamma": _number(0.0, 1.0, low_open=True),
        "epsilon": _number(0.0, low_open=True),
    }
)


#: The top-level key of this project's own training options in a config file. rl-baselines3-zoo reads only the
#: environment id's entry and ignores this one, so a config with it still trains unchanged with the zoo (without
#: the expert initialisation).
EXPERT_KEY = "expert_init"
#: The registered agents a config can clone (``expert_init.expert``): the LQR designs, whose command is a
#: function of the observation alone and so labels any batch of states (``lqr_adaptive`` keeps an estimate).
EXPERT_AGENTS = ("lqr", "lqr_held")


@dataclass(frozen=True)
class ExpertConfig:
    """Expert initialisation of a training run on the reference LQR (:mod:`agents.workbench.expert`).

    A config turns it on with a top-level ``expert_init`` mapping beside the ``AtmoTether-v0`` entry; every key
    is optional and defaults to the value below.

    Parameters
    ----------
    expert
        The registered agent that is cloned, one of :data:`EXPERT_AGENTS`: the reference ``lqr``, or
        ``lqr_held`` (the LQR weighted for the held thrust). A residual policy's base is always ``lqr``.
    expert_steps
        Environment steps of the LQR, with command noise, on the training distribution: the states that fit
        the observation statistics and the first behaviour-cloning dataset (>= 1).
    command_noise
        Standard deviation of the Gaussian noise on the LQR's command while collecting, units of lambda, [0, 1]:
        the expert visits the states around its own path that the learner will reach.
    behaviour_cloning
        Fit the policy's deterministic action to the LQR's command (pure policies only; a residual policy starts
        as the LQR already).
    bc_epochs, bc_batch_size, bc_learning_rate
        The regression: passes over the dataset per fit (>= 1), mini-batch size (>= 1), Adam's step (> 0).
    dagger_rounds, dagger_steps
        DAgger (Ross et al. 2011): rounds (>= 0) in which the cloned policy drives ``dagger_steps`` steps
        (>= 1) itself, its states are labelled with the LQR's command and the policy is fitted again on all.
    log_std
        The policy's log standard deviation after cloning (exploration that keeps the expert's behaviour):
        PPO's is set to it, SAC's and TQC's state-dependent one is cloned towards it; None leaves the policy's
        own.
    log_std_final, log_std_anneal_steps
        PPO: a decaying exploration noise instead of a learned one. The policy's log standard deviation is
        held on a schedule, not learned: it falls linearly from ``log_std`` at step 0 to ``log_std_final``
        (-20 to 2) over ``log_std_anneal_steps`` (>= 1) environment steps, then stays. None: the log standard
        deviation is a trained parameter, as in SB3.
    freeze_normalization
        Fit the observation statistics on the expert's states and never update them while training, so that
        a fitted policy keeps its gains (VecNormalize's running statistics drift as the policy changes).
    critic_warmup_steps
        Environment steps trained with the actor frozen, so that only the critic learns, before any policy
        update (>= 0).
    bc_weight, bc_anneal_steps
        A behaviour-cloning term towards the expert's labels while fine-tuning: after each rollout the actor
        takes gradient steps on the cloning loss with Adam's step ``bc_learning_rate * w``, ``w`` falling
        linearly from ``bc_weight`` (>= 0; 0 turns it off) to 0 over ``bc_anneal_steps`` (>= 1) steps.
    bc_steps_per_rollout
        The gradient steps of that term after each rollout (>= 1).
    prefill_buffer
        SAC, TQC: put the expert's transitions in the replay buffer before training.
    env_kwargs
        AtmoTether-v0 keywords over the training entry's ``env_kwargs`` for the environments the expert and
        DAgger drive: the distribution the policy is cloned on, when it is not the one it is fine-tuned on. The
        expert is the LQR designed on that distribution's task (its thrust law, for instance). Empty: the
        training distribution.
    """

    expert: str = "lqr"
    expert_steps: int = 49_152
    command_noise: float = 0.05
    behaviour_cloning: bool = True
    bc_epochs: int = 30
    bc_batch_size: int = 256
    bc_learning_rate: float = 1e-3
    dagger_rounds: int = 0
    dagger_steps: int = 16_384
    log_std: float | None = None
    log_std_final: float | None = None
    log_std_anneal_steps: int = 1_000_000
    freeze_normalization: bool = True
    critic_warmup_steps: int = 0
    bc_weight: float = 0.0
    bc_anneal_steps: int = 1_000_000
    bc_steps_per_rollout: int = 10
    prefill_buffer: bool = False
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.expert not in EXPERT_AGENTS:
            raise ConfigError(f"{EXPERT_KEY}.expert = {self.expert!r} must be one of {EXPERT_AGENTS}")
        rules: dict[str, Rule] = {
            "expert_steps": _integer(1),
            "command_noise": _number(0.0, 1.0),
            "behaviour_cloning": _boolean,
            "bc_epochs": _integer(1),
            "bc_batch_size": _integer(1),
            "bc_learning_rate": _number(0.0, low_open=True),
            "dagger_rounds": _integer(0),
            "dagger_steps": _integer(1),
            "log_std": _number(-20.0, 2.0, optional=True),
            "log_std_final": _number(-20.0, 2.0, optional=True),
            "log_std_anneal_steps": _integer(1),
            "freeze_normalization": _boolean,
            "critic_warmup_steps": _integer(0),
            "bc_weight": _number(0.0),
            "bc_anneal_steps": _integer(1),
            "bc_steps_per_rollout": _integer(1),
            "prefill_buffer": _boolean,
        }
        for key, rule in rules.items():
            rule(f"{EXPERT_KEY}.{key}", getattr(self, key), "")

    @classmethod
    def from_mapping(
        cls, value: Any, algorithm: str, residual: bool, normalizes: bool, env_kwargs: Mapping[str, Any]
    ) -> ExpertConfig:
        """The validated ``expert_init`` mapping of a config for ``algorithm`` whose training environments are
        made with ``env_kwargs``.

        Raises
        ------
        ConfigError
            For an unknown key, a bad value, or an option the algorithm or the policy cannot take (cloning a
            residual policy, a buffer for PPO, freezing statistics that the config does not keep), or
            ``env_kwargs`` that make no AtmoTether-v0 environment over the training ones.
        """
        if value is None:
            value = {}
        if not isinstance(value, dict):
            raise ConfigError(f"{EXPERT_KEY} = {value!r} must be a mapping of its options")
        known = [f.name for f in fields(cls)]
        unknown = sorted(set(value) - set(known))
        if unknown:
            raise ConfigError(f"unknown key(s) {unknown} in {EXPERT_KEY}; known: {known}")
        collect = value.get("env_kwargs", {})
        if not isinstance(collect, dict):
            raise ConfigError(f"{EXPERT_KEY}.env_kwargs = {collect!r} must be a mapping of AtmoTether-v0 keywords")
        try:
            AtmoTetherConfig.from_kwargs(**{**env_kwargs, **collect})
        except (TypeError, ValueError) as err:
            raise ConfigError(f"{EXPERT_KEY}.env_kwargs: {err}") from None
        try:
            out = cls(**{**value, "env_kwargs": MappingProxyType(dict(collect))})
        except TypeError as err:  # a key that is not a string
            raise ConfigError(f"{EXPERT_KEY}: {err}") from None
        cloning = out.behaviour_cloning or out.dagger_rounds > 0 or out.bc_weight > 0
        if residual and cloning:
            raise ConfigError(
                f"{EXPERT_KEY}: behaviour_cloning, dagger_rounds and bc_weight clone the LQR into a pure policy; "
                "a residual policy starts as the LQR already (set behaviour_cloning: false, dagger_rounds: 0, "
                "bc_weight: 0)"
            )
        if residual and out.expert != "lqr":
            raise ConfigError(
                f"{EXPERT_KEY}.expert = {out.expert!r}: a residual policy corrects the reference lqr at run time, "
                "so its expert is lqr"
            )
        if (out.dagger_rounds > 0 or out.bc_weight > 0) and not out.behaviour_cloning:
            raise ConfigError(
                f"{EXPERT_KEY}: dagger_rounds and bc_weight refine a cloned policy: set behaviour_cloning: true"
            )
        if out.log_std_final is not None and algorithm != "ppo":
            raise ConfigError(
                f"{EXPERT_KEY}.log_std_final = {out.log_std_final}: only ppo has a state-independent log standard "
                f"deviation to schedule, not {algorithm!r}"
            )
        if out.log_std_final is not None and out.log_std is None:
            raise ConfigError(
                f"{EXPERT_KEY}.log_std_final = {out.log_std_final} ends a schedule that starts at "
                f"{EXPERT_KEY}.log_std: set log_std too"
            )
        if out.prefill_buffer and algorithm in _ON_POLICY:
            raise ConfigError(f"{EXPERT_KEY}.prefill_buffer = true: {algorithm} has no replay buffer")
        if algorithm == "ppo_lstm":
            raise ConfigError(f"{EXPERT_KEY}: not available for ppo_lstm (a recurrent policy)")
        if out.freeze_normalization and not normalizes:
            raise ConfigError(
                f"{EXPERT_KEY}.freeze_normalization = true needs observation statistics: set normalize: "
                "{norm_obs: true, ...} or freeze_normalization: false"
            )
        return out


#: The top-level key of a training curriculum (:mod:`agents.workbench.curriculum`); rl-baselines3-zoo ignores it
#: too, and trains on the config's own distribution from the start.
CURRICULUM_KEY = "curriculum"

#: The ``env_kwargs`` a curriculum stage may set: where episodes start and how long they last. The plant, the
#: thrust law and the timing stay the config's, so an episode running when the stage changes goes on unchanged.
STAGE_KEYS = START_KEYWORDS


@dataclass(frozen=True)
class CurriculumConfig:
    """A training curriculum: the start distribution widened in stages as the agent learns.

    Training begins on ``stages[0]``; the agent moves to the next stage when at least ``promote_at`` of the
    last ``window`` training episodes of its stage held (reached the stage's time limit, and with
    ``settled_km`` ended within that distance of the target altitude), and from the last listed stage to the
    config's own ``env_kwargs``, where it stays. Evaluations always use the config's own distribution, so the
    learning curve measures the task, not the stage.

    Parameters
    ----------
    stages
        Each a mapping of :data:`STAGE_KEYS` to values, applied over the config's ``env_kwargs`` (>= 1 stage).
    promote_at
        The share of held episodes that promotes, (0, 1].
    window
        How many of the stage's latest training episodes are counted (>= 1); a stage lasts at least that many.
    settled_km
        None: an episode holds when it reaches its time limit. A distance > 0, km: it must also end within it
        of the target altitude (the evaluation's success counts 1 km), so that a policy which only survives
        a short stage, drifting off the target, is not promoted to a longer one.
    """

    stages: tuple[dict[str, Any], ...]
    promote_at: float = 0.8
    window: int = 64
    settled_km: float | None = None

    @classmethod
    def from_mapping(cls, value: Any, env_kwargs: Mapping[str, Any]) -> CurriculumConfig:
        """The validated ``curriculum`` mapping of a config whose environments are ``env_kwargs``.

        Raises
        ------
        ConfigError
            For an unknown key, a bad value, a stage keyword outside :data:`STAGE_KEYS` or a stage the
            environment refuses.
        """
        if not isinstance(value, dict):
            raise ConfigError(f"{CURRICULUM_KEY} = {value!r} must be a mapping with the key 'stages'")
        known = [f.name for f in fields(cls)]
        unknown = sorted(map(str, set(value) - set(known)))
        if unknown:
            raise ConfigError(f"unknown key(s) {unknown} in {CURRICULUM_KEY}; known: {known}")
        stages = value.get("stages")
        if not isinstance(stages, list) or not stages:
            raise ConfigError(f"{CURRICULUM_KEY}.stages = {stages!r} must be a non-empty list of env_kwargs mappings")
        for k, stage in enumerate(stages):
            where = f"{CURRICULUM_KEY}.stages[{k}]"
            if not isinstance(stage, dict):
                raise ConfigError(f"{where} = {stage!r} must be a mapping of env_kwargs")
            outside = sorted(map(str, set(stage) - set(STAGE_KEYS)))
            if outside:
                raise ConfigError(
                    f"{where}: {outside} cannot change during training; a stage may set {list(STAGE_KEYS)}"
                )
            try:
                AtmoTetherConfig.from_kwargs(**{**env_kwargs, **stage})
            except (TypeError, ValueError) as err:
                raise ConfigError(f"{where}: {err}") from None
        promote_at = value.get("promote_at", cls.promote_at)
        _number(0.0, 1.0, low_open=True)(f"{CURRICULUM_KEY}.promote_at", promote_at, "")
        window = value.get("window", cls.window)
        _integer(1)(f"{CURRICULUM_KEY}.window", window, "")
        settled_km = value.get("settled_km", cls.settled_km)
        _number(0.0, low_open=True, optional=True)(f"{CURRICULUM_KEY}.settled_km", settled_km, "")
        settled = None if settled_km is None else float(settled_km)
        return cls(tuple(dict(stage) for stage in stages), float(promote_at), int(window), settled)


@dataclass(frozen=True)
class TrainConfig:
    """A validated training config.

    Attributes
    ----------
    algorithm: one of :data:`ALGORITHMS`.
    n_timesteps: the training budget, environment steps.
    n_envs: environments in the batched VecEnv.
    normalize: VecNormalize keywords, or None for no normalisation.
    env_kwargs: keywords of ``gym.make("AtmoTether-v0", ...)``.
    policy_kwargs: policy keywords, read (``activation_fn`` the torch class's name, e.g. ``"Tanh"``).
    hyperparams: the algorithm's other keywords as given (schedules still strings).
    wrappers: the ``vec_env_wrapper`` entries in order, ``(import path, keywords)``.
    raw: the config mapping as read, for saving beside a run.
    expert: the expert initialisation (the file's ``expert_init``), or None for none.
    curriculum: the training curriculum (the file's ``curriculum``), or None for none.
    """

    algorithm: str
    n_timesteps: int
    n_envs: int
    normalize: dict[str, Any] | None
    env_kwargs: dict[str, Any]
    policy_kwargs: dict[str, Any]
    hyperparams: dict[str, Any]
    wrappers: tuple[tuple[str, dict[str, Any]], ...]
    raw: dict[str, Any] = field(repr=False)
    expert: ExpertConfig | None = None
    curriculum: CurriculumConfig | None = None

    @property
    def residual_scale(self) -> float | None:
        """The correction bound of a residual policy (:mod:`agents.controllers.residual`), or None for a pure one."""
        for path, kwargs in self.wrappers:
            if path == RESIDUAL:
                return float(kwargs.get("scale", _parameter_default(wrapper_class(RESIDUAL), "scale")))
        return None

    def _default(self, key: str) -> Any:
        if key in self.hyperparams:
            return self.hyperparams[key]
        return inspect.signature(algorithm_class(self.algorithm).__init__).parameters[key].default

    @property
    def gamma(self) -> float:
        """The discount factor the algorithm will use (its constructor's default unless set)."""
        return float(self._default("gamma"))

    @property
    def rollout_steps(self) -> int:
        """Environment steps between two updates: ``n_steps * n_envs`` (PPO, RecurrentPPO), ``train_freq *
        n_envs`` (SAC, TQC). Training stops only at their boundaries."""
        if self.algorithm in _ON_POLICY:
            return int(self._default("n_steps")) * self.n_envs
        freq = self._default("train_freq")
        return int(freq[0] if isinstance(freq, (list, tuple)) else freq) * self.n_envs

    @property
    def rollout_text(self) -> str:
        """:attr:`rollout_steps` as a person reads it: ``"n_steps 256 x n_envs 32 = 8192 steps"``."""
        if self.algorithm in _ON_POLICY:
            per_env = f"n_steps {self._default('n_steps')}"
        else:
            freq = self._default("train_freq")
            per_env = f"train_freq {freq[0] if isinstance(freq, (list, tuple)) else freq}"
        return f"{per_env} x n_envs {self.n_envs} = {self.rollout_steps} steps"

    def check_budget(self, given: str | None = None) -> None:
        """A :class:`ConfigError` if the budget is less than one rollout: training stops only at whole rollouts,
        so it would train a whole one, more than asked.

        Parameters
        ----------
        given
            What set the budget, for the message: ``"--timesteps 100"``; by default ``"n_timesteps = N"``.
        """
        if self.n_timesteps < self.rollout_steps:
            given = given or f"n_timesteps = {self.n_timesteps}"
            raise ConfigError(
                f"{given} is less than one rollout ({self.rollout_text}): training stops only at whole rollouts, "
                f"so it would train {self.rollout_steps} steps; give at least {self.rollout_steps}, or lower n_steps "
                "or n_envs"
            )

    def timesteps_to_train(self, done: int) -> int:
        """The steps to learn after ``done`` so that training ends at the whole rollout nearest
        ``n_timesteps`` (within half a rollout); a new run (``done = 0``) learns at least one rollout."""
        rollouts = math.floor(max(0, self.n_timesteps - done) / self.rollout_steps + 0.5)
        return (max(1, rollouts) if done == 0 else rollouts) * self.rollout_steps

    def with_timesteps(self, n_timesteps: int) -> TrainConfig:
        """The same config with another budget (``raw`` updated too, for saving beside the run)."""
        raw = copy.deepcopy(self.raw)
        raw[ENV_ID]["n_timesteps"] = n_timesteps
        return parse_config(raw, self.algorithm)

    def algorithm_kwargs(self) -> dict[str, Any]:
        """Keywords for the SB3 constructor: schedules and activation functions resolved."""
        import torch.nn as nn

        out: dict[str, Any] = {}
        for key, value in self.hyperparams.items():
            if key in SCHEDULE_KEYS and isinstance(value, str):
                out[key] = linear_schedule(float(value[4:]))
            elif key == "train_freq" and isinstance(value, list):
                out[key] = tuple(value)
            else:
                out[key] = value
        policy_kwargs = dict(self.policy_kwargs)
        if "activation_fn" in policy_kwargs:
            policy_kwargs["activation_fn"] = getattr(nn, policy_kwargs["activation_fn"])
        out["policy_kwargs"] = policy_kwargs
        return out


def _parameter_default(function: Callable[..., Any], name: str) -> Any:
    parameter = inspect.signature(function).parameters.get(name)
    return None if parameter is None else parameter.default


def _check_wrappers(value: Any, gamma: float) -> tuple[tuple[str, dict[str, Any]], ...]:
    """The zoo's ``vec_env_wrapper``: a name or ``{name: {keyword: value}}``, or a list of them."""
    entries = value if isinstance(value, list) else [value]
    out = []
    for entry in entries:
        if isinstance(entry, str):
            path, kwargs = entry, {}
        elif isinstance(entry, dict) and len(entry) == 1:
            path, kwargs = next(iter(entry.items()))
            kwargs = {} if kwargs is None else kwargs
        else:
            raise ConfigError(
                f"vec_env_wrapper entry {entry!r} must be a wrapper's name or a mapping of one name to its keywords"
            )
        if path not in WRAPPERS:
            raise ConfigError(f"vec_env_wrapper {path!r} is not one of {list(WRAPPERS)}")
        if not isinstance(kwargs, dict):
            raise ConfigError(f"vec_env_wrapper {path}: keywords {kwargs!r} must be a mapping")
        known = [n for n in inspect.signature(wrapper_class(path)).parameters if n != "venv"]
        unknown = sorted(set(kwargs) - set(known))
        if unknown:
            raise ConfigError(f"vec_env_wrapper {path}: unknown keyword(s) {unknown}; known: {known}")
        for key, option in kwargs.items():
            WRAPPER_RULES[path][key](f"vec_env_wrapper {path}: {key}", option, "")
        shaping_gamma = kwargs.get("gamma", _parameter_default(wrapper_class(SHAPING), "gamma"))
        if path == SHAPING and shaping_gamma != gamma:
            raise ConfigError(
                f"vec_env_wrapper {path}: gamma = {shaping_gamma!r} must equal the algorithm's gamma "
                f"({gamma!r}): potential-based shaping keeps the optimal policy only with the learner's discount"
            )
        out.append((path, dict(kwargs)))
    paths = [p for p, _ in out]
    if len(set(paths)) != len(paths):
        raise ConfigError(f"vec_env_wrapper names a wrapper twice: {paths}")
    return tuple(out)


def _check_policy_kwargs(value: Any, algorithm: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"policy_kwargs = {value!r} must be a mapping or the zoo's string 'dict(key=value, ...)'")
    known = POLICY_KWARGS[algorithm]
    unknown = sorted(set(value) - set(known))
    if unknown:
        raise ConfigError(f"unknown policy_kwargs key(s) {unknown} for {algorithm}; known: {list(known)}")
    value = dict(value)
    if "activation_fn" in value:
        name = _activation(value["activation_fn"])
        if name is None:
            allowed = [*ACTIVATIONS, *(f"nn.{c}" for c in ACTIVATIONS.values())]
            raise ConfigError(f"policy_kwargs.activation_fn = {value['activation_fn']!r} is not one of {allowed}")
        value["activation_fn"] = name
    if "net_arch" in value:
        arch = value["net_arch"]
        keys = _NET_ARCH_KEYS[algorithm]
        layers = list(arch.values()) if isinstance(arch, dict) else [arch]
        sizes_ok = all(
            isinstance(a, list) and all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in a)
            for a in layers
        )
        if not sizes_ok or (isinstance(arch, dict) and not set(arch) <= set(keys)):
            raise ConfigError(
                f"policy_kwargs.net_arch = {arch!r} must be a list of layer sizes (integers >= 1) or a mapping "
                f"of such lists with keys in {keys}"
            )
    if "log_std_init" in value:
        _number()("policy_kwargs.log_std_init", value["log_std_init"], algorithm)
    for key in ("ortho_init", "squash_output", "shared_lstm", "enable_critic_lstm"):
        if key in value:
            _boolean(f"policy_kwargs.{key}", value[key], algorithm)
    for key in ("n_quantiles", "n_critics", "lstm_hidden_size", "n_lstm_layers"):
        if key in value:
            _integer(1)(f"policy_kwargs.{key}", value[key], algorithm)
    return value


def _check_normalize(value: Any, algorithm: str) -> dict[str, Any] | None:
    if value is True:
        return {}
    if value is False or value is None:
        return None
    if not isinstance(value, dict):
        raise ConfigError(f"normalize = {value!r} must be true, false or a mapping of VecNormalize options")
    unknown = sorted(set(value) - set(NORMALIZE_KEYS))
    if unknown:
        raise ConfigError(f"unknown normalize key(s) {unknown}; known: {list(NORMALIZE_KEYS)}")
    for key, option in value.items():
        _NORMALIZE_RULES[key](f"normalize.{key}", option, algorithm)
    return dict(value)


def _check_n_timesteps(value: Any) -> int:
    if not (_is_number(value) and math.isfinite(value) and value >= 1 and float(value).is_integer()):
        raise ConfigError(f"n_timesteps = {value!r} must be a whole number of steps in [1, inf)")
    return int(value)


def _check_cross(params: dict[str, Any], n_envs: int, algorithm: str) -> None:
    """What SB3 would otherwise assert with a traceback (PPO), turn into NaNs (RecurrentPPO) or do silently (a
    mini-batch larger than the rollout is the whole rollout)."""
    if algorithm not in _ON_POLICY:
        return
    init = algorithm_class(algorithm).__init__
    batch_size = params.get("batch_size", _parameter_default(init, "batch_size"))
    n_steps = params.get("n_steps", _parameter_default(init, "n_steps"))
    rollout = n_steps * n_envs
    normalized = params.get("normalize_advantage", True)
    if normalized and rollout < 2:
        raise ConfigError(f"n_steps * n_envs = {rollout} must be >= 2 for {algorithm}")
    if batch_size > rollout:
        raise ConfigError(
            f"batch_size = {batch_size!r} must be at most the rollout, n_steps * n_envs = {n_steps} * {n_envs} = "
            f"{rollout} ({algorithm} would train on mini-batches of {rollout}): the allowed range is "
            f"[{2 if normalized else 1}, {rollout}]"
        )
    if normalized and batch_size < 2:
        raise ConfigError(f"batch_size = {batch_size!r} must be >= 2 for {algorithm}'s advantage normalisation")


def parse_config(raw: Any, algorithm: str) -> TrainConfig:
    """Validate a config mapping (as read from YAML) for ``algorithm``.

    :param raw: ``{"AtmoTether-v0": {key: value, ...}}``.
    :param algorithm: one of :data:`ALGORITHMS`.
    :return: the validated config.
    """
    if algorithm not in ALGORITHMS:
        raise ConfigError(f"algorithm = {algorithm!r} is not one of {ALGORITHMS}")
    if not isinstance(raw, dict) or ENV_ID not in raw or not set(raw) <= {ENV_ID, EXPERT_KEY, CURRICULUM_KEY}:
        keys = sorted(map(str, raw)) if isinstance(raw, dict) else type(raw).__name__
        raise ConfigError(
            f"a config must map {ENV_ID!r} to its hyperparameters (and may add {EXPERT_KEY!r} and "
            f"{CURRICULUM_KEY!r}), got {keys}"
        )
    params = raw[ENV_ID]
    if not isinstance(params, dict):
        raise ConfigError(f"{ENV_ID}: hyperparameters must be a mapping, got {type(params).__name__}")
    reserved = sorted(set(params) & set(_RESERVED))
    if reserved:
        raise ConfigError(f"{reserved} are set by the training script (--seed, --out), not by the config")
    rules = RULES[algorithm]
    moved = sorted(set(params) & set(_MOVED_KEYS))
    if moved:
        raise ConfigError(
            f"{moved}: the reward shaping's weights are keywords of a vec_env_wrapper entry now (the zoo's "
            f"format): vec_env_wrapper: [{{{SHAPING}: {{altitude: 100, plate: 0, gamma: <the algorithm's gamma>}}}}]"
        )
    unknown = sorted(set(params) - set(_CONFIG_KEYS) - set(rules))
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} for {algorithm}; known: {sorted({*_CONFIG_KEYS, *rules})}")

    n_timesteps = _check_n_timesteps(params.get("n_timesteps"))
    policy = params.get("policy", POLICIES[algorithm])
    if policy != POLICIES[algorithm]:
        raise ConfigError(
            f"policy = {policy!r}: {algorithm} takes {POLICIES[algorithm]!r} (this environment's observation is a "
            "vector)"
        )
    n_envs = params.get("n_envs", 1)
    _integer(1)("n_envs", n_envs, algorithm)
    normalize = _check_normalize(params.get("normalize", False), algorithm)
    env_kwargs = params.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise ConfigError(f"env_kwargs = {env_kwargs!r} must be a mapping")
    try:
        AtmoTetherConfig.from_kwargs(**env_kwargs)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"env_kwargs: {err}") from None
    policy_kwargs = params.get("policy_kwargs") or {}
    if isinstance(policy_kwargs, str):
        policy_kwargs = parse_policy_kwargs(policy_kwargs)
    policy_kwargs = _check_policy_kwargs(policy_kwargs, algorithm)
    hyperparams = {k: v for k, v in params.items() if k not in _CONFIG_KEYS}
    for key, value in hyperparams.items():
        rules[key](key, value, algorithm)
    _check_cross(hyperparams, n_envs, algorithm)
    gamma = hyperparams.get("gamma", _parameter_default(algorithm_class(algorithm).__init__, "gamma"))
    wrappers = _check_wrappers(params["vec_env_wrapper"], gamma) if params.get("vec_env_wrapper") else ()
    expert = None
    if EXPERT_KEY in raw:
        normalizes = normalize is not None and bool(normalize.get("norm_obs", True))
        residual = any(path == RESIDUAL for path, _ in wrappers)
        expert = ExpertConfig.from_mapping(raw[EXPERT_KEY], algorithm, residual, normalizes, env_kwargs)
    curriculum = CurriculumConfig.from_mapping(raw[CURRICULUM_KEY], env_kwargs) if CURRICULUM_KEY in raw else None
    return TrainConfig(
        algorithm=algorithm,
        n_timesteps=n_timesteps,
        n_envs=n_envs,
        normalize=normalize,
        env_kwargs=dict(env_kwargs),
        policy_kwargs=policy_kwargs,
        hyperparams=hyperparams,
        wrappers=wrappers,
        raw=raw,
        expert=expert,
        curriculum=curriculum,
    )


class _UniqueKeyLoader(yaml.SafeLoader):
    """``yaml.safe_load``'s loader, except that a key given twice in one mapping is an error (YAML itself
    keeps the last one silently)."""

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                duplicate = key in seen
            except TypeError:  # an unhashable key: SafeLoader's own error below names it
                continue
            if duplicate:
                raise ConfigError(f"key {key!r} is given twice in one mapping (line {key_node.start_mark.line + 1})")
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def read_yaml(path: str | Path) -> Any:
    """Read a YAML file with ``yaml.safe_load`` semantics, refusing repeated keys.

    :raises MissingFileError: if there is no such file.
    :raises ConfigError: if it is a folder, cannot be read, is not UTF-8 text (a binary file), is not valid YAML
        or repeats a key (the message names the file).
    """
    path = Path(path)
    loader = _UniqueKeyLoader(_read_text(path))  # a SafeLoader: safe_load semantics
    loader.name = str(path)  # for the line marks of its errors
    try:
        return loader.get_single_data()
    except ConfigError as err:
        raise ConfigError(f"{path}: {err}") from None
    except yaml.YAMLError as err:
        raise ConfigError(f"{path} is not valid YAML: {' '.join(str(err).split())}") from None
    finally:
        loader.dispose()


def _read_text(path: Path) -> str:
    """The UTF-8 text of the config file ``path``; anything else is a :class:`ConfigError` naming it."""
    if path.is_dir():
        raise ConfigError(f"config file {path} is a folder, not a file")
    if not path.is_file():
        raise MissingFileError(f"config file {path} does not exist")
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ConfigError(f"config file {path} cannot be read: {err.strerror or err}") from None
    try:
        return data.decode("utf-8-sig")  # a byte-order mark, as some editors write, is not part of the YAML
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"config file {path} is not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start}): a config "
            "is a YAML text file"
        ) from None


def config_algorithm(path: str | Path, algorithm: str | None = None) -> str:
    """The algorithm of the config at ``path``: ``algorithm`` if given, else the file's stem if it names one."""
    if algorithm is not None:
        if algorithm not in ALGORITHMS:
            raise ConfigError(f"algorithm = {algorithm!r} is not one of {ALGORITHMS}")
        return algorithm
    stem = Path(path).stem.lower()
    matches = [a for a in ALGORITHMS if stem == a or stem.startswith(a + "_")]
    if matches:
        return max(matches, key=len)  # ppo_lstm_x is ppo_lstm's, not ppo's
    raise ConfigError(
        f"cannot tell the algorithm of {path}: the zoo format does not say it, so pass it (--algo, one of "
        f"{list(ALGORITHMS)}) or name the file after it (ppo.yaml, ppo_residual.yaml, ...)"
    )


def load_config(path: str | Path, algorithm: str | None = None) -> TrainConfig:
    """Read and validate a YAML config.

    :param path: the config file.
    :param algorithm: one of :data:`ALGORITHMS`; by default the file's stem if it names one (``ppo.yaml``).
    :raises MissingFileError: if the file does not exist.
    :raises ConfigError: for anything else wrong with it, or if the algorithm cannot be told.
    """
    path = Path(path)
    _read_text(path)  # a missing, unreadable or binary file is said as such, before its name is read
    algorithm = config_algorithm(path, algorithm)
    return parse_config(read_yaml(path), algorithm)
