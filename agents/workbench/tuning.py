"""Hyperparameter studies on Optuna: a config's search space, trials trained by :mod:`agents.workbench.training`,
pruning,
storages that several workers share, and the best trial written back as a zoo-format config.

:func:`run_study` runs ``trials`` trials of one worker on the study ``name`` (created if it does not exist, joined
if it does: every worker runs the same command). A trial:

* samples the search space of the config's family (:func:`sample_overrides`): PPO and RecurrentPPO tune
  ``learning_rate``, ``n_steps``, ``batch_size``, ``gamma``, ``gae_lambda``, ``ent_coef``, ``clip_range``,
  ``log_std_init`` and the width of ``net_arch`` (its depth is the config's); SAC and TQC ``learning_rate``,
  ``batch_size``, ``gamma``, ``tau``, ``gradient_steps`` and the width; a residual config
  (``agents.controllers.residual.ResidualLQR`` in ``vec_env_wrapper``) also its ``scale``. The shaping
  wrapper's ``gamma`` and ``normalize.gamma`` (when the config sets it) follow the sampled ``gamma``; a
  linear schedule stays one (``lin_<value>``); continuous values are rounded to 3 significant digits, so
  that the config written is exactly the one trained.
* trains the config so changed for ``trial_timesteps`` steps with :func:`agents.workbench.training.start_run` (into a
  temporary run folder, deleted afterwards), every trial with the same training seed so that trials differ by
  their hyperparameters only; in whole rollouts, the nearest to ``trial_timesteps`` and at least one, so a trial
  whose sampled rollout is longer trains one whole rollout (:func:`check_trial_timesteps` says which);
* reports each evaluation of the run (every ``trial_timesteps // evaluations`` steps) to Optuna and is pruned
  (``optuna.TrialPruned``) when the pruner says so (the k-th evaluation of every trial runs the same episodes,
  so the pruner compares like with like);
* is then judged by :func:`fixed_evaluation`, the trial's value.

**The objective** (:func:`fixed_evaluation`): the final policy's mean return on ``eval_episodes`` episodes of
the config's own ``env_kwargs`` (the training distribution), without the training-only shaping, from an
evaluation environment seeded afresh with ``seed + EVAL_SEED_OFFSET`` (:mod:`agents.workbench.training`), so that every
trial is judged on the same episodes whatever its rollout size made of its evaluation schedule (the training
run's own evaluations continue one stream of episodes: a run whose last step fell on the schedule has one
evaluation fewer, and its last one ran other episodes). Those seeds are neither training seeds nor those of the
evaluation suites of :mod:`agents.workbench.evaluation`. Tuning on the suites would make the numbers they report
optimistic: they are kept for the final comparison.

**Storage** (:func:`open_storage`): by default Optuna's ``JournalStorage`` on a local file
``tune/<study>.log`` (nothing to start, and safe for several processes on one machine; SQLite is not); a URL
(``postgresql://...``, ``mysql://...``, ``sqlite:///...``) is an ``RDBStorage``, which workers on many machines
share by running the same command.

**Sampling** (:class:`TrialSeededSampler`): TPE (with the constant liar, so that running trials are not
sampled again) whose random numbers for trial ``k`` come from ``(seed, k)``. Trial numbers are unique in a
study, so workers started with the same ``--seed`` still sample distinct trials, and one worker's study is
reproducible from its seed; with several workers the order in which trials finish (which TPE learns from) is
not reproducible anyway.

Each trial's ``user_attrs`` hold ``config`` (the config keys it changed, as they were trained), ``git_commit``,
``wall_s``, ``timesteps`` (steps trained), ``worker`` (host and process) and, for a failed one, ``error``.
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import math
import os
import re
import socket
import tempfile
import textwrap
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import optuna
import yaml
from optuna.distributions import BaseDistribution
from optuna.samplers import BaseSampler, TPESampler
from optuna.storages import BaseStorage
from optuna.study import Study
from optuna.trial import FrozenTrial, Trial, TrialState

from agents.config import ACTIVATIONS, RESIDUAL, SHAPING, TrainConfig, parse_config, parse_policy_kwargs, read_yaml
from agents.errors import UserError, one_line
from tether_env import ENV_ID

log = logging.getLogger(__name__)

#: The default steps per trial: short enough for a 2-core machine (see docs/tuning.md for the times measured).
DEFAULT_TRIAL_TIMESTEPS = MappingProxyType({"ppo": 300_000, "ppo_lstm": 300_000, "sac": 30_000, "tqc": 30_000})
#: Pruning starts after this fraction of a trial's steps (early learning curves say little).
PRUNE_AFTER = 1 / 3
#: The pruners ``--pruner`` names.
PRUNERS = ("median", "none")
#: The URL schemes of an ``RDBStorage`` (SQLAlchemy's, with or without a driver: ``postgresql+psycopg2``).
RDB_SCHEMES = ("postgresql", "mysql", "sqlite")
#: Tries at creating an RDBStorage's tables (see :func:`open_storage`).
SCHEMA_ATTEMPTS = 5
STUDY_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")

_ON_POLICY = ("ppo", "ppo_lstm")
_PPO_SPACE = MappingProxyType(
    {
        "n_steps": (64, 128, 256, 512, 1024),
        "batch_size": (128, 256, 512, 1024, 2048, 4096),
        "gamma": (0.98, 0.99, 0.995, 0.998, 0.999, 0.9995),
        "gae_lambda": (0.9, 0.95, 0.98, 0.99, 1.0),
        "clip_range": (0.1, 0.2, 0.3),
        "net_width": (32, 64, 128, 256),
    }
)
_SAC_SPACE = MappingProxyType(
    {
        "batch_size": (64, 128, 256, 512),
        "gamma": (0.98, 0.99, 0.995, 0.998, 0.999),
        "tau": (0.002, 0.005, 0.01, 0.02, 0.05),
        "gradient_steps": (1, 2, 4),
        "net_width": (64, 128, 256),
    }
)
_DEFAULT_NET_ARCH = MappingProxyType({"ppo": [64, 64], "ppo_lstm": [64, 64], "sac": [256, 256], "tqc": [256, 256]})


@dataclass(frozen=True)
class TuneSettings:
    """How each trial trains and is judged; the workers of a study must agree on all but the last two (checked).

    Attributes
    ----------
    trial_timesteps
        Steps per trial (training stops at the whole rollout nearest it, at least one).
    evaluations
        Evaluations per trial, every ``trial_timesteps // evaluations`` steps (the last at the end).
    eval_episodes
        Episodes per evaluation.
    seed
        The training seed of every trial and the sampler's seed.
    startup_trials
        Trials sampled at random before TPE, and trials completed before pruning starts.
    pruner
        One of :data:`PRUNERS`.
    """

    trial_timesteps: int
    evaluations: int = 5
    eval_episodes: int = 8
    seed: int = 0
    startup_trials: int = 5
    pruner: str = "median"

    @property
    def eval_freq(self) -> int:
        """Steps between two evaluations of a trial."""
        return self.trial_timesteps // self.evaluations


# ---------------------------------------------------------------------------------------------------------
# The search space and the configs it makes


def _round(value: float) -> float:
    return float(f"{value:.3g}")


def _like(original: Any, value: float) -> float | str:
    """``value`` in the form of the config's ``original``: a linear schedule ``lin_<value>`` if it was one."""
    return f"lin_{value:.3g}" if isinstance(original, str) and original.startswith("lin_") else value


def _net_arch(arch: Any, width: int) -> list[int] | dict[str, list[int]]:
    """``arch`` (a list of layer sizes or a mapping of such lists) with every layer ``width`` wide."""
    if isinstance(arch, dict):
        return {key: [width] * len(layers) for key, layers in arch.items()}
    return [width] * len(arch)


def sample_overrides(trial: Trial, cfg: TrainConfig) -> dict[str, Any]:
    """Sample the search space of ``cfg``'s family; the config keys to change, as :func:`apply_overrides` takes them.

    Parameters
    ----------
    trial
        The Optuna trial that samples.
    cfg
        The study's config (its schedules' forms, its ``net_arch`` depth, its wrappers).

    Returns
    -------
    dict[str, Any]
        Top-level keys with their new values; ``policy_kwargs``, ``normalize`` and ``vec_env_wrapper``
        (``{wrapper: {keyword: value}}``) as mappings of the keys to change in them.
    """
    own = cfg.hyperparams
    width_choices = (_PPO_SPACE if cfg.algorithm in _ON_POLICY else _SAC_SPACE)["net_width"]
    if cfg.algorithm in _ON_POLICY:
        n_steps = trial.suggest_categorical("n_steps", _PPO_SPACE["n_steps"])
        batch_size = trial.suggest_categorical("batch_size", _PPO_SPACE["batch_size"])
        out: dict[str, Any] = {
            "learning_rate": _like(
                own.get("learning_rate"), _round(trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True))
            ),
            "n_steps": n_steps,
            "batch_size": min(batch_size, n_steps * cfg.n_envs),  # a mini-batch is at most the rollout
            "gamma": trial.suggest_categorical("gamma", _PPO_SPACE["gamma"]),
            "gae_lambda": trial.suggest_categorical("gae_lambda", _PPO_SPACE["gae_lambda"]),
            "ent_coef": _round(trial.suggest_float("ent_coef", 1e-8, 1e-2, log=True)),
            "clip_range": _like(
                own.get("clip_range"), trial.suggest_categorical("clip_range", _PPO_SPACE["clip_range"])
            ),
        }
        policy = {"log_std_init": _round(trial.suggest_float("log_std_init", -3.0, -0.5))}
    else:
        out = {
            "learning_rate": _like(
                own.get("learning_rate"), _round(trial.suggest_float("learning_rate", 1e-4, 3e-3, log=True))
            ),
            "batch_size": trial.suggest_categorical("batch_size", _SAC_SPACE["batch_size"]),
            "gamma": trial.suggest_categorical("gamma", _SAC_SPACE["gamma"]),
            "tau": trial.suggest_categorical("tau", _SAC_SPACE["tau"]),
            "gradient_steps": trial.suggest_categorical("gradient_steps", _SAC_SPACE["gradient_steps"]),
        }
        policy = {}
    width = trial.suggest_categorical("net_width", width_choices)
    policy["net_arch"] = _net_arch(cfg.policy_kwargs.get("net_arch", _DEFAULT_NET_ARCH[cfg.algorithm]), width)
    out["policy_kwargs"] = policy
    normalize = cfg.raw[ENV_ID].get("normalize")
    if isinstance(normalize, dict) and "gamma" in normalize:
        out["normalize"] = {"gamma": out["gamma"]}
    wrappers: dict[str, dict[str, Any]] = {}
    for path, _ in cfg.wrappers:
        if path == RESIDUAL:
            wrappers[path] = {"scale": _round(trial.suggest_float("residual_scale", 0.05, 0.5, log=True))}
        elif path == SHAPING:
            wrappers[path] = {"gamma": out["gamma"]}  # potential-based shaping needs the learner's discount
    if wrappers:
        out["vec_env_wrapper"] = wrappers
    return out


def _literal(key: str, value: Any) -> str:
    if key == "activation_fn" and isinstance(value, str):
        name = value[3:] if value.startswith("nn.") else ACTIVATIONS.get(value, value)
        return f"nn.{name}"
    return repr(value)


def changed_keys(overrides: Mapping[str, Any]) -> list[str]:
    """The keys :func:`apply_overrides` changes, as a person reads them (``policy_kwargs.net_arch``,
    ``agents.controllers.residual.ResidualLQR: scale``)."""
    out = []
    for key, value in overrides.items():
        if key == "vec_env_wrapper":
            out += [f"{path}: {name}" for path, keywords in value.items() for name in keywords]
        elif isinstance(value, dict):
            out += [f"{key}.{name}" for name in value]
        else:
            out.append(key)
    return out


def format_policy_kwargs(policy_kwargs: Mapping[str, Any]) -> str:
    """A ``policy_kwargs`` mapping as the zoo's string ``"dict(key=value, ...)"``, which
    :func:`agents.config.parse_policy_kwargs` reads back (activations as ``nn.<Class>``)."""
    return "dict(" + ", ".join(f"{key}={_literal(key, value)}" for key, value in policy_kwargs.items()) + ")"


def apply_overrides(raw: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of the config mapping ``raw`` (``{"AtmoTether-v0": {...}, ...}``) with the keys of ``overrides``
    (:func:`sample_overrides`) replaced; ``policy_kwargs`` stays a zoo string if it was one (or was absent)."""
    params = copy.deepcopy(dict(raw[ENV_ID]))
    for key, value in overrides.items():
        if key == "policy_kwargs":
            given = params.get("policy_kwargs") or ""
            merged = {
                **(parse_policy_kwargs(given) if isinstance(given, str) and given else dict(given or {})),
                **value,
            }
            params[key] = format_policy_kwargs(merged) if isinstance(given, str) else merged
        elif key == "normalize":
            params[key] = {**params[key], **value}
        elif key == "vec_env_wrapper":
            entries = params[key] if isinstance(params[key], list) else [params[key]]
            changed = []
            for entry in entries:
                path, kwargs = (entry, {}) if isinstance(entry, str) else next(iter(entry.items()))
                changed.append({path: {**(kwargs or {}), **value.get(path, {})}})
            params[key] = changed
        else:
            params[key] = value
    return {**copy.deepcopy(dict(raw)), ENV_ID: params}  # the config's other sections (expert_init) as they are


def trial_config(raw: Mapping[str, Any], algorithm: str, overrides: Mapping[str, Any], timesteps: int) -> TrainConfig:
    """The validated config of a trial: ``raw`` with ``overrides`` applied, trained for ``timesteps`` steps."""
    changed = apply_overrides(raw, overrides)
    changed[ENV_ID]["n_timesteps"] = timesteps
    return parse_config(changed, algorithm)


def trial_budgets(cfg: TrainConfig, trial_timesteps: int) -> dict[int, tuple[int, int]]:
    """What a trial of ``cfg``'s study trains for ``trial_timesteps`` steps, by the ``n_steps`` it samples: its
    rollout and the steps it trains (whole rollouts, the nearest to ``trial_timesteps``, at least one:
    :meth:`agents.config.TrainConfig.timesteps_to_train`).

    Parameters
    ----------
    cfg
        The study's config.
    trial_timesteps
        The steps per trial asked for (``--trial-timesteps``).

    Returns
    -------
    dict
        ``{n_steps: (rollout, steps trained)}``: one entry per ``n_steps`` of the search space for PPO and
        RecurrentPPO, one (keyed by the config's ``train_freq``) for SAC and TQC, whose rollout is not sampled.
    """
    if cfg.algorithm in _ON_POLICY:
        per_env = {n: n * cfg.n_envs for n in _PPO_SPACE["n_steps"]}
    else:
        per_env = {cfg.rollout_steps // cfg.n_envs: cfg.rollout_steps}
    return {
        n: (rollout, max(1, math.floor(trial_timesteps / rollout + 0.5)) * rollout) for n, rollout in per_env.items()
    }


def check_trial_timesteps(cfg: TrainConfig, trial_timesteps: int) -> tuple[str, bool]:
    """The line that says how many steps the trials of ``cfg`` train for ``--trial-timesteps trial_timesteps``;
    a :class:`UserError` if that is less than every rollout a trial can sample (every trial would train more).

    Parameters
    ----------
    cfg
        The study's config.
    trial_timesteps
        ``--trial-timesteps``.

    Returns
    -------
    tuple
        The line to log: the range of steps trained and, when ``trial_timesteps`` is less than some rollouts,
        which ``n_steps`` those are; and whether it is (those trials train more than asked).
    """
    budgets = trial_budgets(cfg, trial_timesteps)
    name = "n_steps" if cfg.algorithm in _ON_POLICY else "train_freq"
    smallest = min(budgets)
    if budgets[smallest][0] > trial_timesteps:
        rollout = budgets[smallest][0]
        raise UserError(
            f"--trial-timesteps {trial_timesteps} is less than the smallest rollout a trial can have ({name} "
            f"{smallest} x n_envs {cfg.n_envs} = {rollout} steps; training stops only at whole rollouts, so every "
            f"trial would train more): give at least {rollout}"
        )
    steps = sorted({trained for _, trained in budgets.values()})
    line = (
        f"a trial trains {steps[0]}" + (f" to {steps[-1]}" if len(steps) > 1 else "") + f" steps: whole rollouts of "
        f"{name} x n_envs {cfg.n_envs}, the nearest to --trial-timesteps {trial_timesteps}"
    )
    over = [n for n, (rollout, _) in budgets.items() if rollout > trial_timesteps]
    if over:
        line += (
            f"; it is less than one rollout for {name} {', '.join(map(str, over))}, whose trials train one whole "
            f"rollout ({', '.join(str(budgets[n][1]) for n in over)} steps)"
        )
    return line, bool(over)


# ---------------------------------------------------------------------------------------------------------
# Storage, sampler, pruner


def _hide_password(url: str) -> str:
    """``url`` with its password, if any, as ``***``."""
    return re.sub(r"(://[^/:@]*:)[^/@]*@", r"\1***@", url)


def _importable(module: str) -> bool:
    import importlib.util

    return importlib.util.find_spec(module) is not None


def database_url(url: str) -> str:
    """``url`` with a PostgreSQL driver named if it names none: SQLAlchemy 2.1 takes ``postgresql://`` for
    ``psycopg`` (version 3), the project installs ``psycopg2-binary``; the one installed is used."""
    scheme, rest = url.split("://", 1)
    if scheme == "postgresql" and not _importable("psycopg") and _importable("psycopg2"):
        return f"postgresql+psycopg2://{rest}"
    return url


def open_storage(storage: str | None, study: str) -> BaseStorage:
    """The storage of ``--storage``: a database URL (an ``RDBStorage``), or a journal file (``JournalStorage``;
    by default ``tune/<study>.log``, its folder created).

    Parameters
    ----------
    storage
        The flag's value: a URL with a scheme of :data:`RDB_SCHEMES`, a journal file, or None.
    study
        The study's name, for the default journal file.

    Returns
    -------
    BaseStorage
        The storage.

    Raises
    ------
    UserError
        Naming the flag and its value, for an unknown scheme, a folder, a journal file or a database that cannot
        be opened.
    """
    from optuna.storages import JournalStorage, RDBStorage
    from optuna.storages.journal import JournalFileBackend

    if storage is None or "://" not in storage:
        path = Path(storage) if storage is not None else Path("tune") / f"{study}.log"
        if path.is_dir():
            raise UserError(f"--storage {path} is a folder: give a journal file (e.g. {path / study}.log) or a URL")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            return JournalStorage(JournalFileBackend(str(path)))
        except OSError as err:
            raise UserError(f"--storage {path}: cannot open the journal file: {err}") from None
    scheme = storage.split("://", 1)[0]
    shown = _hide_password(storage)
    if scheme.split("+", 1)[0] not in RDB_SCHEMES:
        raise UserError(
            f"--storage {shown}: the scheme {scheme!r} is not one of {list(RDB_SCHEMES)} (a database URL such as "
            "postgresql://USER@HOST/DB), nor is it a journal file path"
        )
    from sqlalchemy.exc import IntegrityError, ProgrammingError

    for attempt in range(SCHEMA_ATTEMPTS):
        try:
            return RDBStorage(database_url(storage), engine_kwargs={"pool_pre_ping": True})
        except (IntegrityError, ProgrammingError):
            # Workers that start at once on an empty database race to create Optuna's tables: the loser's
            # transaction is rolled back, and the tables are there when it tries again.
            if attempt == SCHEMA_ATTEMPTS - 1:
                raise
            time.sleep(0.2 * (attempt + 1))
        except Exception as err:  # SQLAlchemy's errors, a missing driver: the user's to fix
            reason = getattr(err, "orig", None) or err
            raise UserError(f"--storage {shown}: cannot open the database: {type(reason).__name__}: {reason}") from None
    raise AssertionError("unreachable")


def trial_seed(seed: int, number: int) -> int:
    """The sampler seed of trial ``number`` of a study sampled with ``seed``."""
    return int(np.random.SeedSequence([seed, number]).generate_state(1)[0])


class TrialSeededSampler(BaseSampler):
    """Optuna's ``TPESampler`` whose random numbers for each trial come from ``(seed, trial number)``: a fresh TPE
    sampler per trial (it keeps no state between trials but its random generator), seeded by :func:`trial_seed`.

    Parameters
    ----------
    seed
        The study's seed.
    **tpe_kwargs
        Keywords of ``TPESampler`` (not ``seed``).
    """

    def __init__(self, seed: int, **tpe_kwargs: Any) -> None:
        self._seed, self._kwargs = seed, tpe_kwargs
        self._tpe = TPESampler(seed=seed, **tpe_kwargs)

    def before_trial(self, study: Study, trial: FrozenTrial) -> None:
        self._tpe = TPESampler(seed=trial_seed(self._seed, trial.number), **self._kwargs)
        self._tpe.before_trial(study, trial)

    def infer_relative_search_space(self, study: Study, trial: FrozenTrial) -> dict[str, BaseDistribution]:
        return self._tpe.infer_relative_search_space(study, trial)

    def sample_relative(
        self, study: Study, trial: FrozenTrial, search_space: dict[str, BaseDistribution]
    ) -> dict[str, Any]:
        return self._tpe.sample_relative(study, trial, search_space)

    def sample_independent(
        self, study: Study, trial: FrozenTrial, param_name: str, param_distribution: BaseDistribution
    ) -> Any:
        return self._tpe.sample_independent(study, trial, param_name, param_distribution)

    def after_trial(self, study: Study, trial: FrozenTrial, state: TrialState, values: list[float] | None) -> None:
        self._tpe.after_trial(study, trial, state, values)

    def reseed_rng(self) -> None:
        self._tpe.reseed_rng()


def make_sampler(seed: int, startup_trials: int) -> BaseSampler:
    """The study's sampler: :class:`TrialSeededSampler` with ``startup_trials`` random trials first."""
    return TrialSeededSampler(seed, n_startup_trials=startup_trials, constant_liar=True)


def make_pruner(pruner: str, startup_trials: int, warmup_steps: int) -> optuna.pruners.BasePruner:
    """The study's pruner: ``"median"`` prunes a trial whose best evaluation so far is below the median of the
    completed trials' at the same step, once ``startup_trials`` trials have completed and past ``warmup_steps``
    steps; ``"none"`` never prunes."""
    if pruner == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=startup_trials, n_warmup_steps=warmup_steps)
    if pruner == "none":
        return optuna.pruners.NopPruner()
    raise UserError(f"--pruner {pruner!r} is not one of {list(PRUNERS)}")


def fixed_evaluation(model: Any, cfg: TrainConfig, seed: int, episodes: int) -> float:
    """The mean return of ``model`` on the same ``episodes`` episodes of ``cfg``'s training distribution for every
    trial: a fresh evaluation environment seeded with ``seed + EVAL_SEED_OFFSET``, the task's own reward, the
    training's observation statistics, deterministic actions."""
    from agents.workbench.training import EVAL_ENVS, evaluate_model, make_env
    from agents.workbench.training_evaluation import EVAL_SEED_OFFSET

    rewards, _ = evaluate_model(model, make_env(cfg, EVAL_ENVS, seed + EVAL_SEED_OFFSET, training=False), episodes)
    return float(np.mean(rewards))


def reporter(trial: Trial, final_step: int, values: list[float]) -> Callable[[int, float], None]:
    """The ``on_evaluation`` hook of a trial's training: report each evaluation, append its mean to ``values``, and
    raise ``optuna.TrialPruned`` if the pruner says so, except at ``final_step`` (the trial is then complete)."""

    def report(steps: int, mean: float) -> None:
        values.append(mean)
        trial.report(mean, steps)
        if steps < final_step and trial.should_prune():
            raise optuna.TrialPruned(f"pruned at {steps} steps with an evaluation mean of {mean:.1f}")

    return report


# ---------------------------------------------------------------------------------------------------------
# Trials and the study


def make_objective(
    raw: Mapping[str, Any], algorithm: str, settings: TuneSettings, command: str = "", config_path: str | None = None
) -> Callable[[Trial], float]:
    """The objective of a study: sample, train with :func:`agents.workbench.training.start_run`, report, return
    :func:`fixed_evaluation` (NaN, which Optuna records as a failed trial, if training fails with a ``ValueError``).

    Parameters
    ----------
    raw
        The study's config mapping (as read).
    algorithm
        Its algorithm.
    settings
        How trials train and are judged.
    command
        The command line, for each run's ``run.json``.
    config_path
        The config file, for each run's ``run.json``.

    Returns
    -------
    Callable[[Trial], float]
        The objective, for ``Study.optimize``.
    """
    from agents.workbench.settings import TrainSettings
    from agents.workbench.training import start_run
    from tether_env.provenance import git_commit

    base = parse_config(copy.deepcopy(dict(raw)), algorithm)
    train_settings = TrainSettings(
        eval_freq=settings.eval_freq, eval_episodes=settings.eval_episodes, checkpoint_freq=2**62
    )

    def objective(trial: Trial) -> float:
        start = time.perf_counter()
        overrides = sample_overrides(trial, base)
        trial.set_user_attr("config", overrides)
        trial.set_user_attr("git_commit", git_commit())
        trial.set_user_attr("worker", f"{socket.gethostname()}:{os.getpid()}")
        cfg = trial_config(raw, algorithm, overrides, settings.trial_timesteps)
        final_step = cfg.timesteps_to_train(0)
        trial.set_user_attr("timesteps", final_step)
        values: list[float] = []
        try:
            with tempfile.TemporaryDirectory(prefix=f"tune-trial{trial.number}-") as tmp:
                model = start_run(
                    cfg,
                    Path(tmp) / "run",
                    settings.seed,
                    train_settings,
                    command,
                    config_path,
                    progress=False,
                    on_evaluation=reporter(trial, final_step, values),
                )
                value = fixed_evaluation(model, cfg, settings.seed, settings.eval_episodes)
        except ValueError as err:
            if isinstance(err, UserError):
                raise
            trial.set_user_attr("error", f"{type(err).__name__}: {one_line(err)}")
            return math.nan
        finally:
            trial.set_user_attr("wall_s", round(time.perf_counter() - start, 1))
        trial.set_user_attr("last_training_evaluation", values[-1])
        return value

    return objective


def _short(value: Any) -> str:
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def trial_line(trial: FrozenTrial) -> str:
    """One line on a finished trial: its number, state, value, steps, wall seconds and parameters."""
    wall = trial.user_attrs.get("wall_s")
    took = f" in {wall:.0f} s" if isinstance(wall, (int, float)) else ""
    params = " ".join(f"{key}={_short(value)}" for key, value in trial.params.items())
    if trial.state == TrialState.COMPLETE:
        what = f"value {trial.value:.1f} after {trial.user_attrs.get('timesteps', '?')} steps"
    elif trial.state == TrialState.PRUNED:
        step = trial.last_step
        what = (
            f"pruned at {step} steps (best evaluation {max(trial.intermediate_values.values()):.1f})"
            if step
            else "pruned"
        )
    else:
        what = f"{trial.state.name.lower()}" + (
            f" ({trial.user_attrs['error']})" if "error" in trial.user_attrs else ""
        )
    return f"trial {trial.number} {what}{took}: {params}"


#: The settings that make trials comparable: the workers of a study must agree on them.
_COMPARABLE = ("trial_timesteps", "evaluations", "eval_episodes", "seed")


def _setup(raw: Mapping[str, Any], algorithm: str, settings: TuneSettings) -> dict[str, Any]:
    digest = hashlib.sha256(json.dumps(raw, sort_keys=True, default=str).encode()).hexdigest()[:16]
    return {"algorithm": algorithm, "config_sha256": digest, **{key: getattr(settings, key) for key in _COMPARABLE}}


def open_study(
    name: str, storage: BaseStorage, raw: Mapping[str, Any], algorithm: str, settings: TuneSettings
) -> Study:
    """Create the study ``name`` in ``storage``, or join it; one made from another config or settings is a
    :class:`UserError` (its trials would not be comparable)."""
    warmup = int(settings.trial_timesteps * PRUNE_AFTER)
    study = optuna.create_study(
        storage=storage,
        study_name=name,
        direction="maximize",
        load_if_exists=True,
        sampler=make_sampler(settings.seed, settings.startup_trials),
        pruner=make_pruner(settings.pruner, settings.startup_trials, warmup),
    )
    if study.direction != optuna.study.StudyDirection.MAXIMIZE:
        raise UserError(f"--study {name} exists and minimises: it is not a study of this command")
    setup = _setup(raw, algorithm, settings)
    own = study.user_attrs.get("setup")
    if own is None:
        study.set_user_attr("setup", setup)
    elif own != setup:
        differ = sorted(key for key in {*own, *setup} if own.get(key) != setup.get(key))
        raise UserError(
            f"--study {name} was made with other settings ({', '.join(f'{k} = {own.get(k)!r}' for k in differ)}; "
            f"here {', '.join(f'{k} = {setup.get(k)!r}' for k in differ)}): join it with the same config and "
            "flags, or choose another --study"
        )
    return study


def best_config(study: Study, raw: Mapping[str, Any]) -> tuple[FrozenTrial, dict[str, Any]]:
    """The best completed trial of ``study`` and ``raw`` with its config keys replaced (its full ``n_timesteps``
    kept); a study with no completed trial is a :class:`UserError`."""
    completed = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    if not completed:
        raise UserError(f"study {study.study_name} has no completed trial yet: no best config to write")
    best = max(completed, key=lambda t: t.value if t.value is not None else -math.inf)
    return best, apply_overrides(raw, best.user_attrs["config"])


def write_best_config(study: Study, raw: Mapping[str, Any], algorithm: str, path: Path, source: str) -> FrozenTrial:
    """Write the best trial's config to ``path`` (atomically, with a header saying where it came from); the trial.

    Parameters
    ----------
    study
        The study.
    raw
        The study's config mapping (as read), to which the best trial's overrides are applied.
    algorithm
        Its algorithm; the config written is checked to be a valid config of it.
    path
        Where the config goes (its folder created).
    source
        The config file the study was made from.

    Returns
    -------
    FrozenTrial
        The best trial.

    Raises
    ------
    UserError
        If the study has no completed trial.
    """
    best, config = best_config(study, raw)
    parse_config(copy.deepcopy(config), algorithm)  # what is written is a config that trains
    n_trials = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)))
    about = (
        f"The best trial of the Optuna study {study.study_name!r} (atmotether tune, agents/workbench/tuning.py): trial "
        f"{best.number} of {n_trials} finished, objective {best.value:.1f} (the mean evaluation return on the "
        f"training distribution after {best.user_attrs.get('timesteps')} steps), git "
        f"{best.user_attrs.get('git_commit')}. It is {source} with "
        f"{', '.join(changed_keys(best.user_attrs['config']))} replaced. Algorithm {algorithm}:"
    )
    header = "".join(f"# {line}\n" for line in textwrap.wrap(about, 110))
    header += f"#   atmotether train --config {path} --algo {algorithm} --seed 0\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    staging.write_text(header + yaml.safe_dump(config, sort_keys=False, default_flow_style=None, width=120))
    os.replace(staging, path)
    return best


def run_study(
    config_path: str | Path,
    algorithm: str,
    trials: int,
    study_name: str,
    settings: TuneSettings,
    storage: str | None = None,
    best_path: Path | None = None,
    command: str = "",
    progress: bool = True,
) -> Study:
    """Run ``trials`` trials of this worker on the study ``study_name`` and write the best config.

    Parameters
    ----------
    config_path
        The zoo-format config whose hyperparameters are tuned (validated first).
    algorithm
        Its algorithm (:func:`agents.config.config_algorithm`).
    trials
        Trials this worker runs (0: only write the best config of a study that exists; a study that does not is
        a :class:`UserError`, and nothing is created).
    study_name
        The study to create or join.
    settings
        How trials train and are judged.
    storage
        A database URL or a journal file; by default ``tune/<study>.log``.
    best_path
        Where the best config goes; by default ``tune/<study>_best.yaml``.
    command
        The command line, for the runs' ``run.json``.
    progress
        Show a progress bar over the trials (on a terminal).

    Returns
    -------
    Study
        The study.
    """
    import torch
    from tqdm import tqdm
    from tqdm.contrib.logging import logging_redirect_tqdm

    raw = read_yaml(config_path)
    parse_config(copy.deepcopy(raw), algorithm)  # the config itself must be valid
    shown = _hide_password(storage) if storage is not None else str(Path("tune") / f"{study_name}.log")
    if trials == 0 and "://" not in shown and not Path(shown).exists():  # nothing to read: create nothing
        raise UserError(
            f"--trials 0 writes the best config of an existing study, and there is no study {study_name}: the "
            f"journal file {shown} does not exist (--storage, --study)"
        )
    opened = open_storage(storage, study_name)
    if trials == 0 and study_name not in {summary.study_name for summary in opened.get_all_studies()}:
        raise UserError(
            f"--trials 0 writes the best config of an existing study, and {shown} holds no study {study_name} "
            "(--storage, --study)"
        )
    study = open_study(study_name, opened, raw, algorithm, settings)
    torch.set_num_threads(1)
    with tqdm(
        total=trials, desc=f"study {study_name}", unit="trial", disable=None if progress and trials else True
    ) as bar:

        def finished(study: Study, trial: FrozenTrial) -> None:
            log.info(trial_line(trial))
            bar.update(1)

        with logging_redirect_tqdm():
            study.optimize(
                make_objective(raw, algorithm, settings, command, str(config_path)),
                n_trials=trials,
                callbacks=[finished],
                gc_after_trial=True,
            )
    best_path = best_path or Path("tune") / f"{study_name}_best.yaml"
    try:
        best = write_best_config(study, raw, algorithm, best_path, str(config_path))
    except UserError as err:
        if trials == 0:  # writing it was all that was asked
            raise
        log.warning("%s", err)
        return study
    log.info("best: trial %d, value %.1f; its config: %s", best.number, best.value, best_path)
    return study
