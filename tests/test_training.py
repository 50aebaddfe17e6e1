"""Training from the zoo-format configs: validation, tiny runs, the budget, determinism, resume, save/load/predict,
shipping, and the command lines' handling of mistakes."""

import copy
import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

from agents import errors
from agents.config import (
    ALGORITHMS,
    POLICIES,
    POLICY_KWARGS,
    RESIDUAL,
    RULES,
    SHAPING,
    WRAPPER_RULES,
    WRAPPERS,
    ConfigError,
    algorithm_class,
    config_algorithm,
    load_config,
    parse_config,
    parse_policy_kwargs,
    wrapper_class,
)
from agents.controllers import model_folder
from agents.controllers.registry import shipped_agents
from agents.controllers.sb3 import SB3Agent
from agents.errors import MissingFileError, UserError
from agents.workbench import runs
from agents.workbench.shipping import validation_score
from scripts import ship, train
from tests.helpers import cli_error
from tether_env.envs.atmotether import AtmoTetherConfig
from tether_env.provenance import git_commit, package_versions

ENV = "AtmoTether-v0"
#: The shipped configs (configs/<name>.yaml) and the algorithm each file's name gives.
SHIPPED = {
    "ppo": "ppo",
    "ppo_held": "ppo",
    "ppo_held_mixed": "ppo",
    "ppo_held_mixed_explore": "ppo",
    "ppo_held_mixed_decay": "ppo",
    "ppo_light": "ppo",
    "ppo_residual": "ppo",
    "ppo_scratch": "ppo",
    "ppo_stress": "ppo",
    "ppo_stress_decay": "ppo",
    "ppo_stress_mixed_decay": "ppo",
    "ppo_stress_long": "ppo",
    "ppo_lstm": "ppo_lstm",
    "sac": "sac",
    "sac_expert": "sac",
    "sac_residual": "sac",
    "tqc": "tqc",
}


def _raw(name: str) -> dict:
    """configs/<name>.yaml as read."""
    return yaml.safe_load(open(f"configs/{name}.yaml"))


def _tiny_config(tmp_path, name: str, **changes) -> str:
    """configs/<name>.yaml with ``changes``, written to ``tmp_path/<name>.yaml`` (its algorithm from the name),
    without its expert initialisation and curriculum (tests/test_expert.py and test_curriculum.py test them)."""
    raw = _raw(name)
    raw.pop("expert_init", None)
    raw.pop("curriculum", None)
    raw[ENV].update(changes)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return str(path)


_TINY_ON_POLICY = {"n_envs": 4, "n_steps": 128, "batch_size": 256, "n_epochs": 2}
_TINY_OFF_POLICY = {"n_envs": 2, "learning_starts": 200, "buffer_size": 5000, "batch_size": 64}
_SHORT = {"env_kwargs": {"episode_duration_s": 100.0}}
TINY = {
    "ppo": {**_TINY_ON_POLICY, **_SHORT},
    "ppo_lstm": {**_TINY_ON_POLICY, **_SHORT},
    "sac": {**_TINY_OFF_POLICY, **_SHORT},
    "tqc": {**_TINY_OFF_POLICY, "gradient_steps": 1, **_SHORT},
}
FREQUENCIES = ["--eval-freq", "512", "--eval-episodes", "2", "--checkpoint-freq", "512", "--no-progress"]


def _train(tmp_path, name: str, out: str = "runs", timesteps: int = 1024, seed: int = 0, extra=FREQUENCIES):
    cfg = _tiny_config(tmp_path, name, **TINY[name])
    argv = ["--config", cfg, "--out", str(tmp_path / out), "--timesteps", str(timesteps), "--seed", str(seed)]
    return train.main([*argv, *extra])


def _curve(run):
    with (run / "learning_curve.csv").open() as fh:
        return [(int(r["timesteps"]), r["wall_s"], r["mean_eval_return"]) for r in csv.DictReader(fh)]


def _info(run):
    return json.loads((run / "run.json").read_text())


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    """One tiny finished PPO run (1024 steps, evaluations and checkpoints every 512); copy it to change it."""
    return _train(tmp_path_factory.mktemp("ppo_run"), "ppo")


def _copy(run, tmp_path):
    return shutil.copytree(run, tmp_path / run.name)


# --- configs ---------------------------------------------------------------------------------------------


def test_the_shipped_configs_are_these():
    assert sorted(p.stem for p in Path("configs").glob("*.yaml")) == sorted(SHIPPED)
    assert sorted(p.name for p in Path("configs").iterdir() if p.suffix != ".yaml") == ["ablation"]


#: The ablation of configs/ppo_light.yaml's expert initialisation (docs/training.md): each file's changes from it.
ABLATION = {
    "ppo_bc": {"n_timesteps": 8192, "dagger_rounds": 0, "critic_warmup_steps": 8192, "bc_weight": 0.0},
    "ppo_dagger": {"n_timesteps": 8192, "critic_warmup_steps": 8192, "bc_weight": 0.0},
    "ppo_finetune_running": {"freeze_normalization": False, "critic_warmup_steps": 0, "bc_weight": 0.0},
    "ppo_finetune_frozen": {"critic_warmup_steps": 0, "bc_weight": 0.0},
    "ppo_finetune_warmup": {"bc_weight": 0.0},
}


@pytest.mark.parametrize("name", sorted(ABLATION))
def test_each_ablation_config_is_the_light_config_less_what_it_says(name):
    assert sorted(p.stem for p in Path("configs/ablation").glob("*.yaml")) == sorted(ABLATION)
    full, variant = load_config("configs/ppo_light.yaml"), load_config(f"configs/ablation/{name}.yaml")
    changed = {"n_timesteps": variant.n_timesteps} if variant.n_timesteps != full.n_timesteps else {}
    changed.update({key: value for key, value in vars(variant.expert).items() if value != getattr(full.expert, key)})
    assert changed == ABLATION[name]
    assert (variant.env_kwargs, variant.hyperparams, variant.policy_kwargs) == (
        full.env_kwargs,
        full.hyperparams,
        full.policy_kwargs,
    )


#: What the fine-tuning configs change of configs/ppo.yaml's recipe (docs/training.md, "Fine-tuning that beats
#: the expert"): a longer discount, a longer critic warm-up and a slower fading of the cloning term.
FINE_TUNING_CHANGES = {
    "expert": {"critic_warmup_steps": 983040, "bc_anneal_steps": 3000000},
    "hyperparams": {"gamma": 0.9995, "gae_lambda": 0.99},
}


#: Each fine-tuning config and its sibling: the config whose environments it shares (itself where none does).
FINE_TUNING_SIBLINGS = {
    "ppo_held": "ppo_held",
    "ppo_stress": "ppo_stress",
    "ppo_held_mixed": "ppo_held",
    "ppo_held_mixed_explore": "ppo_held",
    "ppo_held_mixed_decay": "ppo_held",
    "ppo_stress_decay": "ppo_stress",
    "ppo_stress_mixed_decay": "ppo_stress",
    "ppo_stress_long": "ppo_stress",
}
#: The configs cloned where configs/ppo.yaml is (its distribution, its expert).
CLONED_AS_PPO = ("ppo_held_mixed", "ppo_held_mixed_explore", "ppo_held_mixed_decay", "ppo_stress_mixed_decay")
#: The AtmoTether-v0 defaults that a cloning distribution writes out to undo a fine-tuning one, as the env has them.
ENV_DEFAULTS = {key: AtmoTetherConfig().resolved(key) for key in ("thrust_law", "altitude_offset_km")}
#: The configs that explore more after cloning (sigma 0.1), and those whose noise then falls to 0.018 at 4M steps.
EXPLORING = (
    "ppo_held_mixed_explore",
    "ppo_held_mixed_decay",
    "ppo_stress_decay",
    "ppo_stress_mixed_decay",
    "ppo_stress_long",
)
DECAYING = ("ppo_held_mixed_decay", "ppo_stress_decay", "ppo_stress_mixed_decay", "ppo_stress_long")
#: The configs whose discount is longer still: their hyperparameters over the fine-tuning ones.
LONGER_DISCOUNT = {"ppo_stress_long": {"gamma": 0.9999, "gae_lambda": 0.995}}


@pytest.mark.parametrize("name", FINE_TUNING_SIBLINGS)
def test_each_fine_tuning_config_is_the_ppo_recipe_with_a_longer_horizon(name):
    base, variant = load_config("configs/ppo.yaml"), load_config(f"configs/{name}.yaml")
    expert = {key: value for key, value in vars(variant.expert).items() if value != getattr(base.expert, key)}
    if name in CLONED_AS_PPO:
        cloned_on = {**variant.env_kwargs, **expert.pop("env_kwargs")}
        written = {key: value for key, value in cloned_on.items() if value not in (None, ENV_DEFAULTS.get(key))}
        assert written == base.env_kwargs
    assert variant.env_kwargs == load_config(f"configs/{FINE_TUNING_SIBLINGS[name]}.yaml").env_kwargs
    if name in EXPLORING:
        assert expert.pop("log_std") == -2.3
    if name in DECAYING:  # not learned
        assert (expert.pop("log_std_final"), expert.pop("log_std_anneal_steps")) == (-4.0, 4_000_000)
    hyperparams = {key: value for key, value in variant.hyperparams.items() if value != base.hyperparams.get(key)}
    assert expert == FINE_TUNING_CHANGES["expert"]
    assert hyperparams == {**FINE_TUNING_CHANGES["hyperparams"], **LONGER_DISCOUNT.get(name, {})}
    assert set(variant.hyperparams) == set(base.hyperparams) and variant.policy_kwargs == base.policy_kwargs
    assert variant.normalize == {**base.normalize, "gamma": variant.gamma}  # the reward normaliser's discount too


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_every_shipped_config_loads(name):
    import torch.nn as nn

    cfg = load_config(f"configs/{name}.yaml")
    assert cfg.algorithm == SHIPPED[name] and cfg.n_timesteps > 0
    assert cfg.raw[ENV]["policy"] == POLICIES[cfg.algorithm]
    kwargs = cfg.algorithm_kwargs()
    assert callable(kwargs["learning_rate"])  # lin_ schedule resolved
    assert kwargs["policy_kwargs"].get("activation_fn", nn.Tanh) in (nn.Tanh, nn.ReLU)  # the zoo's string, read
    given = cfg.raw[ENV].get("policy_kwargs", {})
    assert isinstance(given, str) or "activation_fn" not in given  # the zoo evaluates strings only: nn.X in one
    paths = [path for path, _ in cfg.wrappers]
    if SHAPING in paths:
        assert dict(cfg.wrappers)[SHAPING]["gamma"] == cfg.gamma
    assert (cfg.residual_scale is not None) == name.endswith("_residual") == (RESIDUAL in paths)
    assert cfg.rollout_steps == cfg.n_envs * (cfg.raw[ENV]["n_steps"] if cfg.algorithm.startswith("ppo") else 1)


@pytest.mark.parametrize(
    ("algorithm", "change", "pattern"),
    [
        ("ppo", {"n_stepz": 128}, r"unknown key\(s\) \['n_stepz'\]"),
        ("ppo", {"policy_kwargs": [64]}, r"policy_kwargs = \[64\] must be a mapping or the zoo's string"),
        ("ppo", {"policy_kwargs": "dict(net_arch=[64, 0])"}, r"net_arch = \[64, 0\] must be a list of layer"),
        ("ppo", {"policy_kwargs": "dict(activation_fn=nn.Softmax)"}, "not a literal or an allowed name"),
        ("ppo", {"policy_kwargs": "dict(lstm_hidden_size=64)"}, r"unknown policy_kwargs key\(s\) \['lstm_hidden"),
        ("ppo", {"policy_kwargs": {"activation_fn": "swish"}}, "activation_fn = 'swish'"),
        ("ppo", {"policy_kwargs": {"features": 3}}, r"unknown policy_kwargs key\(s\) \['features'\]"),
        ("ppo", {"policy_kwargs": {"net_arch": [64, 0]}}, r"net_arch = \[64, 0\] must be a list of layer sizes"),
        ("ppo", {"learning_rate": "cos_3e-4"}, "learning_rate = 'cos_3e-4'"),
        ("ppo", {"learning_rate": "lin_x"}, "'lin_' must be followed by a number"),
        ("ppo", {"learning_rate": 0}, r"learning_rate = 0 must be a number in \(0, inf\)"),
        ("ppo", {"learning_rate": -3e-4}, r"learning_rate = -0.0003 must be a number in \(0, inf\)"),
        ("ppo", {"seed": 3}, "set by the training script"),
        ("ppo", {"env_kwargs": {"tether_len": 3}}, "env_kwargs: .*unexpected keyword argument .tether_len."),
        ("ppo", {"env_kwargs": {"tether_length_km": 10.0}}, "tether_length_km = 10.0"),
        ("ppo", {"normalize": {"norm_obsv": True}}, r"unknown normalize key\(s\)"),
        ("ppo", {"normalize": {"gamma": 1.5}}, r"normalize.gamma = 1.5 must be a number in \(0, 1\]"),
        ("ppo", {"normalize": {"gamma": 0}}, r"normalize.gamma = 0 must be a number in \(0, 1\]"),
        ("ppo", {"normalize": {"clip_obs": 0}}, r"normalize.clip_obs = 0 must be a number in \(0, inf\)"),
        ("ppo", {"normalize": {"clip_reward": -1.0}}, r"normalize.clip_reward = -1.0 must be a number in \(0, inf\)"),
        ("ppo", {"normalize": {"norm_obs": "yes"}}, "normalize.norm_obs = 'yes' must be true or false"),
        ("ppo", {"gamma": 1.5}, r"gamma = 1.5 must be a number in \(0, 1\]"),
        ("ppo", {"gamma": 0.0}, r"gamma = 0.0 must be a number in \(0, 1\]"),
        ("ppo", {"gae_lambda": 1.1}, r"gae_lambda = 1.1 must be a number in \[0, 1\]"),
        ("ppo", {"n_envs": 0}, "n_envs = 0 must be an integer >= 1"),
        ("ppo", {"n_envs": 4.5}, "n_envs = 4.5 must be an integer >= 1"),
        ("ppo", {"n_steps": True}, "n_steps = True must be an integer >= 1"),
        ("ppo", {"batch_size": 0}, "batch_size = 0 must be an integer >= 1"),
        ("ppo", {"batch_size": 1}, "batch_size = 1 must be >= 2 for ppo's advantage normalisation"),
        ("ppo", {"n_epochs": "10"}, "n_epochs = '10' must be an integer >= 1"),
        ("ppo", {"n_timesteps": float("inf")}, r"n_timesteps = inf must be a whole number of steps in \[1, inf\)"),
        ("ppo", {"n_timesteps": float("nan")}, "n_timesteps = nan must be a whole number"),
        ("ppo", {"n_timesteps": 0}, "n_timesteps = 0 must be a whole number"),
        ("ppo", {"n_timesteps": 1000.5}, "n_timesteps = 1000.5 must be a whole number"),
        ("ppo", {"ent_coef": "auto"}, "ent_coef = 'auto': a learned entropy coefficient .* is SAC's and TQC's only"),
        ("ppo", {"ent_coef": -0.1}, r"ent_coef = -0.1 must be a number in \[0, inf\)"),
        ("ppo", {"max_grad_norm": 0}, r"max_grad_norm = 0 must be a number in \(0, inf\)"),
        ("ppo", {"target_kl": 0}, r"target_kl = 0 must be a number in \(0, inf\) or null"),
        ("ppo", {"rollout_buffer_class": "RolloutBuffer"}, "only null is allowed"),
        ("ppo", {"policy": "CnnPolicy"}, "policy = 'CnnPolicy'"),
        ("ppo", {"policy": "MlpLstmPolicy"}, "policy = 'MlpLstmPolicy': ppo takes 'MlpPolicy'"),
        ("ppo", {"altitude_potential": 100.0}, r"\['altitude_potential'\]: .* keywords of a vec_env_wrapper entry"),
        ("ppo_lstm", {"policy": "MlpPolicy"}, "policy = 'MlpPolicy': ppo_lstm takes 'MlpLstmPolicy'"),
        ("ppo_lstm", {"rollout_buffer_kwargs": {}}, r"unknown key\(s\) \['rollout_buffer_kwargs'\] for ppo_lstm"),
        ("ppo_lstm", {"batch_size": 1}, "batch_size = 1 must be >= 2 for ppo_lstm"),
        ("ppo_lstm", {"n_steps": 1, "n_envs": 1}, "n_steps \\* n_envs = 1 must be >= 2 for ppo_lstm"),
        ("ppo_lstm", {"ent_coef": "auto"}, "is SAC's and TQC's only; ppo_lstm takes a number"),
        ("ppo_lstm", {"policy_kwargs": "dict(lstm_hidden_size=0)"}, "policy_kwargs.lstm_hidden_size = 0 must be an"),
        ("ppo_lstm", {"policy_kwargs": "dict(shared_lstm=1)"}, "policy_kwargs.shared_lstm = 1 must be true or false"),
        ("ppo_lstm", {"policy_kwargs": "dict(net_arch=dict(pi=[64], qf=[64]))"}, "with keys in \\('pi', 'vf'\\)"),
        ("sac", {"buffer_size": 0}, "buffer_size = 0 must be an integer >= 1"),
        ("sac", {"buffer_size": "3e5"}, "buffer_size = '3e5' must be an integer >= 1"),
        ("sac", {"learning_starts": -1}, "learning_starts = -1 must be an integer >= 0"),
        ("sac", {"tau": 0}, r"tau = 0 must be a number in \(0, 1\]"),
        ("sac", {"gradient_steps": 0}, "gradient_steps = 0 must be an integer >= 1 or -1"),
        ("sac", {"train_freq": [1, "episode"]}, "a frequency in episodes is not accepted"),
        ("sac", {"ent_coef": "auto_x"}, r"ent_coef = 'auto_x' must be a number in \[0, inf\), 'auto'"),
        ("sac", {"action_noise": "normal"}, "action_noise = 'normal': only null is allowed"),
        ("sac", {"policy_kwargs": {"ortho_init": True}}, r"unknown policy_kwargs key\(s\) \['ortho_init'\] for sac"),
        ("sac", {"n_epochs": 3}, r"unknown key\(s\) \['n_epochs'\] for sac"),
        ("sac", {"policy_kwargs": "dict(n_quantiles=25)"}, r"unknown policy_kwargs key\(s\) \['n_quantiles'\] for sac"),
        ("tqc", {"top_quantiles_to_drop_per_net": -1}, "top_quantiles_to_drop_per_net = -1 must be an integer >= 0"),
        ("tqc", {"n_steps": 0}, "n_steps = 0 must be an integer >= 1"),
        ("tqc", {"policy_kwargs": "dict(n_quantiles=0)"}, "policy_kwargs.n_quantiles = 0 must be an integer >= 1"),
        ("tqc", {"policy_kwargs": "dict(n_critics=2.5)"}, "policy_kwargs.n_critics = 2.5 must be an integer >= 1"),
        ("tqc", {"policy_kwargs": "dict(net_arch=dict(pi=[64], vf=[64]))"}, "with keys in \\('pi', 'qf'\\)"),
        ("tqc", {"train_freq": [1, "episode"]}, "a frequency in episodes is not accepted"),
    ],
)
def test_config_errors_name_the_key_the_value_and_the_range(algorithm, change, pattern):
    raw = _raw(algorithm)
    raw[ENV].update(change)
    with pytest.raises(ConfigError, match=pattern):
        parse_config(raw, algorithm)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_every_constructor_keyword_has_a_rule(algorithm):
    """A keyword SB3 or sb3-contrib adds in a new version is an error until it has a rule, never passed on
    unchecked; and no rule lets through a keyword the constructor does not take."""
    import inspect

    params = set(inspect.signature(algorithm_class(algorithm).__init__).parameters)
    reserved = {"self", "policy", "env", "seed", "verbose", "tensorboard_log", "device", "_init_setup_model"}
    assert set(RULES[algorithm]) == params - reserved - {"policy_kwargs"}  # policy_kwargs: its own checks


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_every_policy_keyword_is_one_of_the_policy_classes(algorithm):
    import inspect

    policy = algorithm_class(algorithm).policy_aliases[POLICIES[algorithm]]
    assert set(POLICY_KWARGS[algorithm]) <= set(inspect.signature(policy.__init__).parameters)


@pytest.mark.parametrize("path", WRAPPERS)
def test_every_wrapper_keyword_has_a_rule_and_the_zoo_finds_the_wrapper(path):
    import importlib
    import inspect

    cls = wrapper_class(path)
    assert set(WRAPPER_RULES[path]) == set(inspect.signature(cls).parameters) - {"venv"}
    module, name = path.rsplit(".", 1)
    assert getattr(importlib.import_module(module), name) is cls  # the zoo imports it by this path


@pytest.mark.parametrize("algorithm", ["sac", "tqc"])
def test_sac_and_tqc_accept_their_entropy_settings(algorithm):
    raw = _raw(algorithm)
    raw[ENV].update(ent_coef="auto_0.1", target_entropy="auto", train_freq=[2, "step"], gradient_steps=-1)
    cfg = parse_config(raw, algorithm)
    assert cfg.rollout_steps == 2 * cfg.n_envs and cfg.algorithm_kwargs()["train_freq"] == (2, "step")


@pytest.mark.parametrize(("name", "steps"), [("ppo", 32 * 256), ("ppo_lstm", 32 * 256), ("sac", 8), ("tqc", 8)])
def test_rollout_steps_of_each_algorithm(name, steps):
    cfg = load_config(f"configs/{name}.yaml")
    assert cfg.rollout_steps == steps
    assert cfg.timesteps_to_train(0) % steps == 0


@pytest.mark.parametrize("algorithm", ["ppo", "ppo_lstm"])
def test_on_policy_defaults_are_the_constructors(algorithm):
    """n_steps and batch_size left out: the rollout is the algorithm's own default (RecurrentPPO: 128)."""
    import inspect

    raw = _raw(algorithm)
    del raw[ENV]["n_steps"], raw[ENV]["batch_size"]
    cfg = parse_config(raw, algorithm)
    default = inspect.signature(algorithm_class(algorithm).__init__).parameters["n_steps"].default
    assert cfg.rollout_steps == default * cfg.n_envs


# --- policy_kwargs: the zoo's string, read and never evaluated ------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (
            "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-2.5)",
            {"net_arch": [64, 64], "activation_fn": "nn.Tanh", "log_std_init": -2.5},
        ),
        ("{'net_arch': [128, 128], 'activation_fn': nn.ReLU}", {"net_arch": [128, 128], "activation_fn": "nn.ReLU"}),
        ("dict(net_arch=dict(pi=[64], vf=[32, 32]))", {"net_arch": {"pi": [64], "vf": [32, 32]}}),
        ("{'net_arch': {'pi': [64], 'qf': [400, 300]}}", {"net_arch": {"pi": [64], "qf": [400, 300]}}),
        ("dict(activation_fn=th.nn.Tanh)", {"activation_fn": "nn.Tanh"}),
        ("dict(activation_fn=torch.nn.ReLU)", {"activation_fn": "nn.ReLU"}),
        ("dict(activation_fn='tanh')", {"activation_fn": "tanh"}),
        (
            "dict(log_std_init=-1e-3, ortho_init=False, x=None, y=1.5e2, z=-3, t=(1, 2))",
            {"log_std_init": -1e-3, "ortho_init": False, "x": None, "y": 150.0, "z": -3, "t": [1, 2]},
        ),
        ("  dict()  ", {}),
        ("{}", {}),
    ],
)
def test_policy_kwargs_strings_are_read(text, expected):
    assert parse_policy_kwargs(text) == expected


@pytest.mark.parametrize(
    ("text", "why"),
    [
        ("__import__('os')", "not a literal or an allowed name"),
        ("dict(a=__import__('os').system('true'))", "not a literal or an allowed name"),
        ("os.system('true')", "not a literal or an allowed name"),
        ("dict(activation_fn=os.system)", "not a literal or an allowed name"),
        ("dict(activation_fn=nn.Linear)", "not a literal or an allowed name"),
        ("dict(activation_fn=nn.Tanh.__class__)", "not a literal or an allowed name"),
        ("dict(activation_fn=np.nn.Tanh)", "not a literal or an allowed name"),
        ("dict(activation_fn=nn.Tanh())", "not a literal or an allowed name"),
        ("dict(activation_fn=Tanh)", "not a literal or an allowed name"),
        ("list([1])", "not a literal or an allowed name"),
        ("dict([('net_arch', [64])])", "not a literal or an allowed name"),
        ("dict(net_arch=list(range(3)))", "not a literal or an allowed name"),
        ("dict(**kw)", r"\*\* is not allowed"),
        ("{**kw}", r"\*\* is not allowed"),
        ("dict(f=lambda: 0)", "not a literal or an allowed name"),
        ("dict(s=f'{0}')", "not a literal or an allowed name"),
        ("dict(n=1 + 2)", "not a literal or an allowed name"),
        ("dict(n=-True)", "not a literal or an allowed name"),
        ("dict(s={1, 2})", "not a literal or an allowed name"),
        ("{1: 2}", "a key must be a string"),
        ("{'a': 1, 'a': 2}", "a key is given twice"),
        ("dict(a=1, a=2)", "a key is given twice"),
        ("[64, 64]", "must be a mapping"),
        ("dict(net_arch=[64, 64]", "is not a Python expression"),
        ("import os", "is not a Python expression"),
        ("dict(a=1)\x00", "is not a Python expression"),
    ],
)
def test_policy_kwargs_strings_refuse_anything_but_literals(text, why):
    with pytest.raises(ConfigError, match=f"^policy_kwargs = .*{why}"):
        parse_policy_kwargs(text)


def test_a_config_refuses_a_policy_kwargs_string_that_is_not_literal():
    raw = _raw("ppo")
    raw[ENV]["policy_kwargs"] = "dict(net_arch=[64], activation_fn=__import__('os').system('true'))"
    with pytest.raises(ConfigError, match=r"^policy_kwargs = .*not a literal"):
        parse_config(raw, "ppo")


def test_policy_kwargs_string_and_mapping_give_the_same_policy():
    import torch.nn as nn

    string, mapping = _raw("ppo_scratch"), _raw("ppo_scratch")
    mapping[ENV]["policy_kwargs"] = {"net_arch": [64, 64], "activation_fn": "tanh", "log_std_init": -2.5}
    kwargs = [parse_config(raw, "ppo").algorithm_kwargs()["policy_kwargs"] for raw in (string, mapping)]
    assert kwargs[0] == kwargs[1] == {"net_arch": [64, 64], "activation_fn": nn.Tanh, "log_std_init": -2.5}


# --- vec_env_wrapper: the reward shaping and the residual action -----------------------------------------


def _with_wrappers(name: str, wrappers) -> dict:
    raw = _raw(name)
    raw.pop("expert_init", None)  # clones a pure policy: refused with a residual wrapper
    raw[ENV]["vec_env_wrapper"] = wrappers
    return raw


@pytest.mark.parametrize(
    ("wrappers", "pattern"),
    [
        (
            ["agents.workbench.shaping.Nope"],
            r"vec_env_wrapper 'agents.workbench.shaping.Nope' is not one of \['agents.workbench.shaping",
        ),
        ([{"stable_baselines3.common.vec_env.VecFrameStack": {"n_stack": 2}}], "VecFrameStack' is not one of"),
        ([{"os.system": {"command": "true"}}], "vec_env_wrapper 'os.system' is not one of"),
        ([{SHAPING: {"altitude": 1, "gamma": 0.999, "weight": 1}}], rf"{SHAPING}: unknown keyword\(s\) \['weight'\]"),
        ([{RESIDUAL: {"scale": 0.2, "gain": 1}}], rf"{RESIDUAL}: unknown keyword\(s\) \['gain'\]"),
        ([{SHAPING: {"altitude": "100", "gamma": 0.999}}], f"{SHAPING}: altitude = '100' must be a number"),
        ([{SHAPING: {"altitude": True, "gamma": 0.999}}], f"{SHAPING}: altitude = True must be a number"),
        ([{SHAPING: {"altitude": -1.0, "gamma": 0.999}}], rf"{SHAPING}: altitude = -1.0 must be a number in \[0, in"),
        ([{SHAPING: {"plate": -5, "gamma": 0.999}}], rf"{SHAPING}: plate = -5 must be a number in \[0, inf\)"),
        ([{SHAPING: {"gamma": [0.999]}}], rf"{SHAPING}: gamma = \[0.999\] must be a number"),
        ([{SHAPING: {"gamma": 0.999, "max_error_km": 0}}], rf"{SHAPING}: max_error_km = 0 must be a number in \(0"),
        ([{RESIDUAL: {"scale": 0}}], rf"{RESIDUAL}: scale = 0 must be a number in \(0, 2\]"),
        ([{RESIDUAL: {"scale": 3.0}}], rf"{RESIDUAL}: scale = 3.0 must be a number in \(0, 2\]"),
        ([{RESIDUAL: {"scale": "0.2"}}], rf"{RESIDUAL}: scale = '0.2' must be a number"),
        ([{RESIDUAL: [0.2]}], rf"{RESIDUAL}: keywords \[0.2\] must be a mapping"),
        ([{SHAPING: {"gamma": 0.99}}], rf"{SHAPING}: gamma = 0.99 must equal the algorithm's gamma \(0.999\)"),
        ([{SHAPING: {"altitude": 100}}], rf"{SHAPING}: gamma = 0.99 must equal the algorithm's gamma \(0.999\)"),
        ([SHAPING], rf"{SHAPING}: gamma = 0.99 must equal the algorithm's gamma"),
        ([{SHAPING: {"gamma": 0.999}}, {SHAPING: {"gamma": 0.999}}], "names a wrapper twice"),
        ([RESIDUAL, {RESIDUAL: {"scale": 0.1}}], "names a wrapper twice"),
        ([{SHAPING: {"gamma": 0.999}, RESIDUAL: {}}], "must be a wrapper's name or a mapping of one name"),
        ([3], "vec_env_wrapper entry 3 must be"),
    ],
)
def test_vec_env_wrapper_errors_name_the_wrapper_and_the_keyword(wrappers, pattern):
    with pytest.raises(ConfigError, match=pattern):
        parse_config(_with_wrappers("ppo", wrappers), "ppo")


def test_vec_env_wrapper_forms_the_zoo_reads():
    """A list of names or {name: keywords}, or one entry on its own; keywords left out take the defaults."""
    cfg = parse_config(_with_wrappers("ppo", RESIDUAL), "ppo")
    assert cfg.wrappers == ((RESIDUAL, {}),) and cfg.residual_scale == 0.2
    cfg = parse_config(_with_wrappers("ppo", {RESIDUAL: None}), "ppo")
    assert cfg.wrappers == ((RESIDUAL, {}),)
    order = [{SHAPING: {"plate": 50, "gamma": 0.999, "max_error_km": None}}, {RESIDUAL: {"scale": 0.5}}]
    cfg = parse_config(_with_wrappers("ppo", order), "ppo")
    assert [p for p, _ in cfg.wrappers] == [SHAPING, RESIDUAL] and cfg.residual_scale == 0.5
    assert parse_config(_with_wrappers("ppo", []), "ppo").wrappers == ()
    raw = _with_wrappers("ppo", [SHAPING])
    del raw[ENV]["gamma"], raw[ENV]["normalize"]["gamma"]
    assert parse_config(raw, "ppo").gamma == 0.99  # the shaping's default gamma is PPO's


def test_shaping_reads_its_bound_from_the_environment():
    from agents.workbench.shaping import PotentialShaping
    from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

    venv = PotentialShaping(AtmoTetherSB3VecEnv(2, max_altitude_error_km=25.0), altitude=1.0)
    assert venv.max_error_m == 25e3 and venv.gamma == 0.99 and venv.plate == 0.0


# --- the algorithm of a config file ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("file", "algorithm"),
    [
        ("ppo.yaml", "ppo"),
        ("ppo_residual.yaml", "ppo"),
        ("ppo_lstm.yaml", "ppo_lstm"),
        ("ppo_lstm_residual.yaml", "ppo_lstm"),
        ("sac.yaml", "sac"),
        ("sac_residual.yaml", "sac"),
        ("tqc.yaml", "tqc"),
        ("tqc_big.yml", "tqc"),
        ("some/dir/PPO.yaml", "ppo"),
    ],
)
def test_config_algorithm_from_the_file_stem(file, algorithm):
    assert config_algorithm(file) == algorithm


@pytest.mark.parametrize("file", ["a2c.yaml", "ppo2.yaml", "sacx.yaml", "my_ppo.yaml", "lstm.yaml", "config.yaml"])
def test_config_algorithm_refuses_a_stem_that_names_none(file):
    with pytest.raises(ConfigError, match=rf"cannot tell the algorithm of {file}: .*--algo"):
        config_algorithm(file)


def test_config_algorithm_given_wins_and_is_checked():
    assert config_algorithm("ppo.yaml", "sac") == "sac"
    with pytest.raises(ConfigError, match="algorithm = 'a2c' is not one of"):
        config_algorithm("ppo.yaml", "a2c")


def test_config_needs_the_env_id_at_the_top():
    with pytest.raises(ConfigError, match="must map 'AtmoTether-v0' to its hyperparameters"):
        parse_config({"CartPole-v1": {}}, "ppo")


@pytest.mark.parametrize(
    "text",
    [
        "AtmoTether-v0:\n  n_timesteps: 1000\n  n_envs: 2\n  n_envs: 4\n",
        "AtmoTether-v0:\n  n_timesteps: 1000\nAtmoTether-v0:\n  n_timesteps: 2000\n",
        "AtmoTether-v0:\n  n_timesteps: 1000\n  normalize: {gamma: 0.99, gamma: 0.9}\n",
    ],
)
def test_a_key_given_twice_is_refused(tmp_path, text):
    path = tmp_path / "ppo.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"is given twice in one mapping \(line \d\)"):
        load_config(path)


def test_yaml_is_never_evaluated(tmp_path):
    path = tmp_path / "ppo.yaml"
    path.write_text("AtmoTether-v0:\n  n_timesteps: !!python/object/apply:os.getpid []\n")
    with pytest.raises(ConfigError, match="is not valid YAML"):
        load_config(path)


def test_any_file_name_with_the_algorithm_given(tmp_path):
    path = tmp_path / "my experiment.yml"
    shutil.copy("configs/sac.yaml", path)
    assert load_config(path, "sac").algorithm == "sac"
    with pytest.raises(
        ConfigError, match=r"cannot tell the algorithm .*pass it \(--algo, one of \['ppo', 'sac', 'tqc', 'ppo_lstm'\]\)"
    ):
        load_config(path)
    named_ppo = tmp_path / "ppo.yaml"
    shutil.copy("configs/sac.yaml", named_ppo)
    assert load_config(named_ppo, "sac").algorithm == "sac"  # the given algorithm wins over the file's name
    with pytest.raises(ConfigError, match="algorithm = 'a2c' is not one of"):
        load_config(path, "a2c")


def test_a_missing_config_says_that_it_is_missing(tmp_path):
    with pytest.raises(MissingFileError, match=r"config file .*nonexistent\.yaml does not exist"):
        load_config(tmp_path / "nonexistent.yaml")


# --- training --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("algorithm", ["ppo", "sac", "tqc", "ppo_lstm"])
def test_tiny_training_run_saves_loads_and_predicts(tmp_path, algorithm):
    run = _train(tmp_path, algorithm)
    for name in ("model.zip", "normalization.npz", "config.yaml", "run.json", "learning_curve.csv"):
        assert (run / name).exists(), name
    assert not (run / "vecnormalize.pkl").exists()
    info = _info(run)
    assert info["seed"] == 0 and info["algorithm"] == algorithm and "git_commit" in info and info["wall_s"] > 0
    assert (info["eval_freq"], info["eval_episodes"], info["checkpoint_freq"]) == (512, 2, 512)
    assert runs.checkpoints(run)[0].timesteps == info["timesteps_done"] == 1024
    assert any((run / "tb").iterdir())
    agent = SB3Agent(run)
    from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

    venv = AtmoTetherSB3VecEnv(3)
    obs = venv.reset()
    action, _ = agent.predict(obs)
    assert action.shape == (3, 1) and np.all(np.abs(action) <= 1.0)
    direct, _ = agent.model.predict(agent.normalize(obs), deterministic=True)
    assert np.array_equal(action, direct)


def test_the_best_model_is_a_model_folder_of_its_own(ppo_run):
    best = ppo_run / "best"
    folder = model_folder.read_model_folder(best)  # its manifest vouches for its files
    assert folder.algorithm == "ppo" and folder.config.raw == model_folder.read_model_folder(ppo_run).config.raw
    scored = json.loads((best / "best.json").read_text())
    returns = {t: float(mean) for t, _, mean in _curve(ppo_run)}
    assert scored["mean_return"] == pytest.approx(max(returns.values()))
    assert returns[scored["timesteps"]] == pytest.approx(scored["mean_return"])
    agent = SB3Agent(best)
    obs, _ = gym.make("AtmoTether-v0").reset(seed=0)
    action, _ = agent.predict(obs)
    assert action.shape == (1,) and abs(float(action[0])) <= 1.0


def test_the_budget_is_kept_to_within_a_rollout_and_the_curve_always_written(tmp_path):
    """1100 steps of 512-step rollouts: 1024 (SB3 alone would go on to 1536); an evaluation frequency beyond
    the budget still gives one evaluation, at the end."""
    extra = ["--eval-freq", "100000", "--eval-episodes", "2", "--no-progress"]
    run = _train(tmp_path, "ppo", timesteps=1100, extra=extra)
    done = _info(run)["timesteps_done"]
    assert done == 1024 and abs(done - 1100) <= 512 / 2
    assert [t for t, _, _ in _curve(run)] == [0, 1024]  # where the curve starts, and the end


def test_same_seed_same_learning_curve(tmp_path, ppo_run):
    b = _train(tmp_path, "ppo", out="b")
    c = _train(tmp_path, "ppo", out="c", seed=1)
    returns = [[r for _, _, r in _curve(run)] for run in (ppo_run, b, c)]
    assert returns[0] == returns[1] and len(returns[0]) >= 2
    assert returns[0] != returns[2]


def test_resume_extends_the_run_to_the_new_budget(tmp_path, ppo_run):
    run = _copy(ppo_run, tmp_path)
    before = _curve(run)
    train.main(["--resume", str(run), "--timesteps", "2048", "--no-progress"])
    assert _info(run)["timesteps_done"] == 2048 and _info(run)["n_timesteps"] == 2048
    assert yaml.safe_load((run / "config.yaml").read_text())[ENV]["n_timesteps"] == 2048
    after = _curve(run)
    assert after[: len(before)] == before  # the history is kept, with its wall-clock times
    assert [t for t, _, _ in after] == [0, 512, 1024, 1536, 2048]  # the start, then the run's own frequency
    evaluations = np.load(run / "eval" / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [0, 512, 1024, 1536, 2048] and evaluations["results"].shape == (5, 2)
    assert [c.timesteps for c in runs.checkpoints(run)] == [2048, 1536, 1024, 512]  # and checkpoint frequency
    resume = _info(run)["resumes"][0]
    assert resume["from_timesteps"] == 1024
    # What the resumed part was made with, as the start records it (the code may have changed in between).
    assert resume["versions"] == package_versions() and resume["git_commit"] == git_commit()
    with pytest.raises(errors.RunFolderError, match="nothing to resume; extend it with --timesteps N, N >= 2560"):
        train.main(["--resume", str(run), "--no-progress"])


@pytest.mark.parametrize("stored", [1e9, -1e9])
def test_resume_keeps_the_best_model_unless_a_new_evaluation_beats_it(tmp_path, ppo_run, stored):
    run = _copy(ppo_run, tmp_path)
    best = run / "best" / "best.json"
    best.write_text(json.dumps({"timesteps": 1024, "mean_return": stored}))
    model = (run / "best" / "model.zip").read_bytes()
    train.main(["--resume", str(run), "--timesteps", "2048", "--no-progress"])
    if stored > 0:
        assert json.loads(best.read_text())["mean_return"] == stored
        assert (run / "best" / "model.zip").read_bytes() == model
    else:
        assert json.loads(best.read_text())["timesteps"] > 1024


def test_resume_drops_the_evaluations_after_its_checkpoint(tmp_path, ppo_run):
    """As after a kill: the curve has evaluations up to 1024 but the newest checkpoint is at 512."""
    run = _copy(ppo_run, tmp_path)
    runs.checkpoints(run)[0].marker.unlink()
    first = _curve(run)[0]
    train.main(["--resume", str(run), "--timesteps", "1536", "--no-progress"])
    curve = _curve(run)
    assert curve[0] == first and [t for t, _, _ in curve] == [0, 512, 1024, 1536]
    assert np.load(run / "eval" / "evaluations.npz")["timesteps"].tolist() == [0, 512, 1024, 1536]


def test_a_corrupt_checkpoint_falls_back_to_the_one_before(tmp_path, ppo_run, caplog):
    run = _copy(ppo_run, tmp_path)
    newest = runs.checkpoints(run)[0]
    newest.model.write_bytes(newest.model.read_bytes()[:1000])
    with caplog.at_level("WARNING"):
        train.main(["--resume", str(run), "--timesteps", "1536", "--no-progress"])
    assert "checkpoint 1024 does not load" in caplog.text and "trying the one before" in caplog.text
    assert _info(run)["resumes"][0]["from_timesteps"] == 512 and _info(run)["timesteps_done"] == 1536
    for ckpt in runs.checkpoints(run):
        ckpt.model.write_bytes(b"")
    with pytest.raises(errors.RunFolderError, match="no checkpoint loads"):
        train.main(["--resume", str(run), "--timesteps", "4096", "--no-progress"])


def test_resume_keeps_the_runs_settings(tmp_path, ppo_run, capsys):
    run = _copy(ppo_run, tmp_path)
    before = (run / "run.json").read_text()
    message = cli_error(train.main, ["--resume", str(run), "--timesteps", "2048", "--eval-freq", "1000"], capsys)
    assert "eval_freq = 1000 differs from the run's own 512" in message
    assert (run / "run.json").read_text() == before


def test_a_run_folder_in_use_is_refused(tmp_path, ppo_run, capsys):
    run = _copy(ppo_run, tmp_path)
    with runs.locked(run):
        message = cli_error(train.main, ["--resume", str(run), "--timesteps", "2048", "--no-progress"], capsys)
    assert f"{run} is in use by process" in message
    train.main(["--resume", str(run), "--timesteps", "1536", "--no-progress"])  # free again


def test_existing_run_is_not_overwritten(tmp_path, ppo_run):
    with pytest.raises(errors.RunFolderError, match="exists: continue it with --resume"):
        train.main(["--config", _tiny_config(tmp_path, "ppo"), "--out", str(ppo_run.parent), "--no-progress"])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--config", "nonexistent.yaml"], "config file nonexistent.yaml does not exist"),
        (["--config", "{config}", "--seed", "-1"], "--seed -1 must be an integer >= 0"),
        (["--config", "{config}", "--timesteps", "0"], "--timesteps 0 must be at least 1"),
        (["--config", "{config}", "--eval-freq", "0"], "--eval-freq 0 must be at least 1"),
        (["--config", "{bad}"], "gamma = 2.0 must be a number in"),
        (["--config", "{config}", "--seed", "x"], "argument --seed: invalid int value: 'x'"),
        (["--config", "{config}", "--algo", "a2c"], "argument --algo: invalid choice: 'a2c'"),
        (["--resume", "{out}/nowhere"], "run folder .*nowhere does not exist"),
        (
            ["--resume", "{out}/nowhere", "--seed", "2"],
            "continues a run with its own config, seed and folder: leave out --seed",
        ),
        ([], "give --config CONFIG"),
    ],
)
def test_training_mistakes_are_one_line_and_leave_nothing_behind(tmp_path, capsys, argv, message):
    import re

    (tmp_path / "bad").mkdir()
    paths = {
        "config": _tiny_config(tmp_path, "ppo"),
        "bad": _tiny_config(tmp_path / "bad", "ppo", gamma=2.0),
        "out": str(tmp_path / "out"),
    }
    argv = [a.format(**paths) for a in argv]
    if "--resume" not in argv:
        argv += ["--out", paths["out"]]
    assert re.search(message, cli_error(train.main, argv, capsys))
    assert not (tmp_path / "out").exists()


def test_the_installed_command_reports_a_missing_config_in_one_line(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "scripts.train", "--config", str(tmp_path / "nonexistent.yaml")],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"train: error: config file {tmp_path}/nonexistent.yaml does not exist"
    ]


def test_config_saved_in_the_run_is_the_resolved_one(tmp_path):
    run = _train(tmp_path, "ppo", timesteps=777)
    saved = yaml.safe_load((run / "config.yaml").read_text())
    expected = copy.deepcopy(_raw("ppo"))
    expected.pop("expert_init")
    expected[ENV].update(TINY["ppo"], n_timesteps=777)
    assert saved == expected


def test_sb3_logs_go_to_pytests_temporary_directory(tmp_path_factory):
    from stable_baselines3.common.logger import configure

    logger = configure(None, [])
    assert str(tmp_path_factory.getbasetemp()) in logger.get_dir()


# --- model folders and shipping --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("remove", "message"),
    [
        ("config.yaml", "config.yaml is missing"),
        ("normalization.npz", "normalization.npz is missing"),
        ("model.zip", "model.zip is missing"),
        ("run.json", "run.json is missing"),
    ],
)
def test_an_incomplete_model_folder_is_refused_naming_the_file(tmp_path, monkeypatch, ppo_run, capsys, remove, message):
    import agents
    from agents import make_agent

    run = _copy(ppo_run, tmp_path)
    (run / remove).unlink()
    with pytest.raises(MissingFileError, match=message):
        SB3Agent(run)
    with pytest.raises(MissingFileError, match=message):
        make_agent(f"mine={run}", None)
    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    assert message in cli_error(ship.main, [str(run)], capsys)
    assert not (tmp_path / "models").exists()


def test_an_old_pickled_statistics_file_is_not_loaded(tmp_path, ppo_run):
    run = _copy(ppo_run, tmp_path)
    (run / "normalization.npz").unlink()
    (run / "vecnormalize.pkl").write_bytes(b"not read")
    with pytest.raises(MissingFileError, match=r"vecnormalize\.pkl .* is not loaded: convert it once"):
        SB3Agent(run)


def test_ship_and_compare_a_trained_policy(tmp_path, monkeypatch, ppo_run):
    import gymnasium as gym

    import agents
    from agents import make_agent
    from scripts import compare

    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    target = ship.main([str(ppo_run)])
    assert sorted(p.name for p in target.iterdir()) == sorted(model_folder.read_model_folder(ppo_run).files)
    env = gym.make(ENV)
    agent = make_agent("ppo", env)
    obs, _ = env.reset(seed=0)
    assert env.action_space.contains(agent.predict(obs)[0])
    report = compare.main(["--out", str(tmp_path / "cmp"), "--agents", "ppo", "--lqr-episodes", "2"])
    assert len(report["gains"]["ppo"]["K"]) == 7 and len(report["gains"]["ppo"]["closed_loop_eigenvalues"]) <= 8
    assert report["gains"]["lqr"]["closed_loop_stable"]
    assert (tmp_path / "cmp" / "learning_curves.png").exists()


def test_ship_refuses_a_model_that_does_not_load_and_replaces_nothing(tmp_path, monkeypatch, ppo_run, capsys):
    import agents

    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    shipped = ship.main([str(ppo_run)])
    before = {p.name: p.read_bytes() for p in shipped.iterdir()}
    broken = _copy(ppo_run, tmp_path / "broken")
    (broken / "model.zip").write_bytes((broken / "model.zip").read_bytes()[:1000])
    model_folder.write_manifest(broken)  # trusted as it is: the check that loads it must refuse it
    message = cli_error(ship.main, [str(broken), "--force"], capsys)
    assert "the model does not load or act" in message and "nothing shipped" in message
    assert {p.name: p.read_bytes() for p in shipped.iterdir()} == before
    assert sorted(p.name for p in shipped.parent.iterdir()) == ["ppo"]  # no staging folder left


def test_ship_chooses_among_seeds_by_their_last_training_evaluations(tmp_path, monkeypatch, ppo_run):
    import agents

    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    runs_ = [ppo_run, _train(tmp_path, "ppo", seed=1)]
    scores = [validation_score(run, 2) for run in runs_]
    target = ship.main([*map(str, runs_), "--last", "2"])
    best = runs_[int(np.argmax(scores))]
    assert (target / "run.json").read_text() == (best / "run.json").read_text()
    with pytest.raises(UserError, match="mix algorithms"):
        ship.main([str(ppo_run), str(_train(tmp_path, "sac"))])  # one algorithm at a time


def test_evaluate_a_run_directory_beside_the_lqr(tmp_path, ppo_run):
    from scripts import evaluate

    out = tmp_path / "eval"
    argv = ["--agents", f"lqr,mine={ppo_run}", "--suite", "nominal", "--episodes", "2", "--workers", "1", "--out"]
    results = evaluate.main([*argv, str(out)])
    assert set(results["nominal"]) == {"lqr", "mine", "trim"}
    assert "paired_return_difference_vs_lqr" in results["nominal"]["mine"]
    with pytest.raises(UserError, match="a label other than"):
        evaluate.main(["--agents", f"ppo={ppo_run}", "--out", str(out)])  # a label must not hide a shipped agent


@pytest.mark.parametrize("name", shipped_agents())
def test_shipped_models_load_and_act(name):
    import gymnasium as gym

    import agents
    from agents import make_agent

    folder = agents.MODELS_DIR / name
    for file in ("model.zip", "normalization.npz", "config.yaml", "run.json", "learning_curve.csv"):
        assert (folder / file).exists(), file
    assert not (folder / "vecnormalize.pkl").exists()  # no pickle of ours is shipped
    env = gym.make(ENV)
    agent = make_agent(name, env)
    obs, _ = env.reset(seed=0)
    actions = []
    for _ in range(20):
        action, _ = agent.predict(obs)
        assert env.action_space.contains(action)
        actions.append(float(action[0]))
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
    assert np.std(actions) > 0.0  # it reacts to what it observes
    cfg = model_folder.read_model_folder(folder).config  # the config it was trained with, in today's format
    done = json.loads((folder / "run.json").read_text())["timesteps_done"]
    assert abs(done - cfg.n_timesteps) <= cfg.rollout_steps / 2  # its budget, to within the rollout it stops at
    if (folder / "best.json").exists():  # a best checkpoint of that run, chosen on held-out episodes
        assert 0 < json.loads((folder / "best.json").read_text())["timesteps"] <= done
        choice = json.loads((folder / "shipping.json").read_text())
        assert choice["checkpoint"] == "best" and choice["validation"]["episodes"] >= 2


@pytest.mark.parametrize("name", shipped_agents())
def test_shipped_models_were_trained_from_the_configs_as_they_are(name):
    import agents

    folder = agents.MODELS_DIR / name
    saved = yaml.safe_load((folder / "config.yaml").read_text())
    info = json.loads((folder / "run.json").read_text())
    budget = saved[ENV].pop("n_timesteps")
    config = _raw(name)
    config[ENV].pop("n_timesteps")
    assert saved == config  # everything but the budget, which a run records and docs/training.md states
    assert info["n_timesteps"] == budget and info["config"] == f"configs/{name}.yaml"
    if not info.get("resumes"):  # trained in one go: exactly the config's budget
        assert budget == load_config(f"configs/{name}.yaml").n_timesteps
        assert info["timesteps_done"] == load_config(f"configs/{name}.yaml").timesteps_to_train(0)
    else:  # stopped and resumed to a stated budget: from its last resume, the whole rollouts nearest that budget
        resumed = info["resumes"][-1]["from_timesteps"]
        rest = load_config(f"configs/{name}.yaml").with_timesteps(budget).timesteps_to_train(resumed)
        assert info["timesteps_done"] == resumed + rest


# --- shaping and the slew limit --------------------------------------------------------------------------


@pytest.mark.parametrize("weight", [0.0, 50.0])
def test_shaping_adds_a_telescoping_potential(weight):
    """With gamma = 1 the shaped minus the task's rewards of an episode sum to Phi(s_T) - Phi(s_0) when the
    time limit cuts it and to -Phi(s_0) when it terminates: the shaping cannot change which policy is best."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    from agents.workbench.shaping import PotentialShaping
    from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

    class Recorder(VecEnvWrapper):
        def reset(self):
            return self.venv.reset()

        def step_wait(self):
            obs, self.rewards, dones, infos = self.venv.step_wait()
            return obs, self.rewards.copy(), dones, infos

    n = 6
    base = Recorder(
        AtmoTetherSB3VecEnv(n, episode_duration_s=20.0, altitude_offset_km=30.0, max_altitude_error_km=25.0)
    )
    venv = PotentialShaping(base, weight, weight, gamma=1.0, max_error_km=25.0)
    venv.seed(3)
    obs = venv.reset()
    start = venv.potential(obs)
    added = np.zeros(n)
    rng = np.random.default_rng(0)
    ended = {"truncated": 0, "terminated": 0}
    for _ in range(200):
        venv.step_async(rng.uniform(0.45, 0.55, size=(n, 1)).astype(np.float32))
        obs, shaped, dones, infos = venv.step_wait()
        added += shaped.astype(np.float64) - base.rewards
        for i in np.flatnonzero(dones):
            truncated = infos[i]["TimeLimit.truncated"]
            end = venv.potential(infos[i]["terminal_observation"][None])[0] if truncated else 0.0
            np.testing.assert_allclose(added[i], end - start[i], atol=1e-3 * max(weight, 1.0))
            ended["truncated" if truncated else "terminated"] += 1
            added[i], start[i] = 0.0, venv.potential(obs[i][None])[0]
    assert ended["truncated"] > 0 and ended["terminated"] > 0
    if weight == 0.0:
        assert np.all(added == 0.0)


def test_sb3_agent_applies_the_slew_limit_it_was_trained_with(tmp_path, ppo_run):
    limited = _copy(ppo_run, tmp_path)
    raw = yaml.safe_load((limited / "config.yaml").read_text())
    raw[ENV]["env_kwargs"] = {"action_rate_limit_per_s": 0.02}
    (limited / "config.yaml").write_text(yaml.safe_dump(raw))
    model_folder.write_manifest(limited)
    free, slewed = SB3Agent(ppo_run), SB3Agent(limited)
    assert free.max_step is None and slewed.max_step == pytest.approx(0.01)
    obs = np.zeros((64, 10), dtype=np.float32)
    obs[:, 0] = np.linspace(-5, 5, 64)  # altitude errors from -50 to +50 km
    obs[:, 9] = 0.5
    a_free, _ = free.predict(obs)
    a_slewed, _ = slewed.predict(obs)
    assert np.all(np.abs(a_slewed - 0.5) <= 0.01 + 1e-6)
    np.testing.assert_allclose(a_slewed, np.clip(a_free, 0.49, 0.51), atol=1e-6)
