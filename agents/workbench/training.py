"""Training Stable-Baselines3 agents on AtmoTether-v0 from a validated config, into a run folder.

:func:`start_run` trains a new run, :func:`resume_run` continues one from its newest intact checkpoint; the
folder's format is :mod:`agents.workbench.runs`. Training uses the batched
:class:`~tether_env.envs.sb3.AtmoTetherSB3VecEnv` with ``VecMonitor`` (the task's own returns), the
training-only reward shaping if the config asks (:mod:`agents.workbench.shaping`) and ``VecNormalize`` if the config
asks; evaluation a separate batch on seeds of its own; torch one thread (faster on this CPU: see the
benchmark).

* The budget: training stops at a whole rollout (``n_steps * n_envs`` for PPO, ``train_freq * n_envs`` for
  SAC) as near ``n_timesteps`` as there is one, within half a rollout (:meth:`TrainConfig.timesteps_to_train`).
* Evaluations every ``eval_freq`` steps (on the grid ``k * (eval_freq // n_envs) * n_envs``, kept across
  resumes) and one at the end if the last step is not on the grid, so every run has a learning curve.
* Checkpoints every ``checkpoint_freq`` steps, at the start of a rollout (the policy then has learned from
  every step counted), at the end, and on Ctrl-C.
* A resume extends the run to a new budget if given one, keeps its settings, the best model unless a new
  evaluation beats it, and the evaluation history up to the checkpoint it resumes from.
* The run folder is locked while training; a new run's folder is created only once the config, the
  arguments and the model have been checked, so a failed start leaves nothing behind.
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize, sync_envs_normalization

from agents import errors
from agents.config import POLICIES, SHAPING, ConfigError, TrainConfig, algorithm_class, wrapper_class
from agents.controllers import model_folder
from agents.controllers.residual import zero_initial_correction
from agents.errors import MissingFileError
from agents.workbench import runs
from agents.workbench.settings import TrainSettings
from tether_env.envs.sb3 import AtmoTetherSB3VecEnv, check_seed
from tether_env.provenance import git_commit, package_versions

log = logging.getLogger(__name__)

EVAL_ENVS = 4
EVAL_SEED_OFFSET = 1_000_003  # evaluation episodes never share seeds with training ones
TORCH_THREADS = 1


def make_env(cfg: TrainConfig, n_envs: int, seed: int, training: bool, normalize: bool = True) -> VecEnv:
    """The batched VecEnv with VecMonitor, the reward shaping if the config asks, and (if ``normalize``)
    a fresh VecNormalize if the config asks; seeded with ``seed``.

    :param training: False for an evaluation env: no shaping term (the wrapper stays, with weight 0, since
        SB3 syncs the statistics by walking both wrapper chains side by side) and no reward normalisation.
    """
    venv: VecEnv = VecMonitor(AtmoTetherSB3VecEnv(n_envs, **cfg.env_kwargs))
    for path, kwargs in cfg.wrappers:  # in the config's order, below VecNormalize, as the zoo does
        if path == SHAPING and not training:
            kwargs = {**kwargs, "altitude": 0.0, "plate": 0.0}
        venv = wrapper_class(path)(venv, **kwargs)
    venv.seed(seed)
    if normalize and cfg.normalize is not None:
        options = dict(cfg.normalize)
        if not training:
            options["norm_reward"] = False
        venv = VecNormalize(venv, training=training, **options)
    return venv


@dataclass
class _Clock:
    """Training wall-clock seconds: those of earlier segments plus this one's."""

    offset: float = 0.0
    start: float = field(default_factory=time.perf_counter)

    def elapsed(self) -> float:
        return self.offset + time.perf_counter() - self.start


def evaluate_model(model: Any, eval_env: VecEnv, episodes: int) -> tuple[list[float], list[int]]:
    """The returns and lengths of ``episodes`` deterministic episodes of ``model`` on ``eval_env``, with the
    training's observation statistics (the same calls as SB3's ``EvalCallback``)."""
    if model.get_vec_normalize_env() is not None:
        sync_envs_normalization(model.get_env(), eval_env)
    return evaluate_policy(model, eval_env, n_eval_episodes=episodes, deterministic=True, return_episode_rewards=True)


class _Evaluation(BaseCallback):
    """Evaluates every ``every`` calls (``n_calls`` continues from the steps already done), records the
    history, saves a new best model and calls ``on_evaluation(timesteps, mean return)`` if given;
    :meth:`evaluate` can also be called after ``learn``."""

    def __init__(
        self,
        run: Path,
        eval_env: VecEnv,
        every: int,
        episodes: int,
        history: runs.EvaluationHistory,
        best: float,
        clock: _Clock,
        on_evaluation: Callable[[int, float], None] | None = None,
    ) -> None:
        super().__init__()
        self.run, self.eval_env, self.every, self.episodes = run, eval_env, every, episodes
        self.history, self.best, self.clock = history, best, clock
        self.on_evaluation = on_evaluation

    def _init_callback(self) -> None:
        self.n_calls = self.model.num_timesteps // self.training_env.num_envs

    def _on_step(self) -> bool:
        if self.n_calls % self.every == 0:
            self.evaluate()
        return True

    def evaluate(self) -> None:
        """One evaluation of the current policy (:func:`evaluate_model`)."""
        rewards, lengths = evaluate_model(self.model, self.eval_env, self.episodes)
        steps = self.model.num_timesteps
        self.history.append(steps, self.clock.elapsed(), rewards, lengths)
        self.history.save(self.run)
        mean = float(np.mean(rewards))
        self.logger.record("eval/mean_reward", mean)
        self.logger.record("eval/mean_ep_length", float(np.mean(lengths)))
        self.logger.record("time/total_timesteps", steps, exclude="tensorboard")
        self.logger.dump(steps)
        if mean > self.best:
            self.best = mean
            runs.save_best(self.model, self.run, steps, mean)
        if self.on_evaluation is not None:
            self.on_evaluation(steps, mean)


class _Checkpoints(BaseCallback):
    """A checkpoint when a rollout starts past the next multiple of ``every`` steps."""

    def __init__(self, run: Path, every: int, clock: _Clock) -> None:
        super().__init__()
        self.run, self.every, self.clock = run, every, clock

    def _init_callback(self) -> None:
        self._saved = self.model.num_timesteps // self.every

    def _on_rollout_start(self) -> None:
        if self.model.num_timesteps // self.every > self._saved:
            runs.save_checkpoint(self.model, self.run, self.clock.elapsed())
            self._saved = self.model.num_timesteps // self.every

    def _on_step(self) -> bool:
        return True


def _learn(
    model: Any,
    cfg: TrainConfig,
    run: Path,
    settings: TrainSettings,
    eval_env: VecEnv,
    history: runs.EvaluationHistory,
    clock: _Clock,
    steps: int,
    progress: bool,
    on_evaluation: Callable[[int, float], None] | None = None,
) -> Any:
    """Learn ``steps`` more, evaluate at the end if needed, and save the model; Ctrl-C checkpoints and re-raises."""
    new = model.num_timesteps == 0
    evaluation = _Evaluation(
        run,
        eval_env,
        max(1, settings.eval_freq // cfg.n_envs),
        settings.eval_episodes,
        history,
        runs.best_return(run),
        clock,
        on_evaluation,
    )
    callbacks = CallbackList([evaluation, _Checkpoints(run, settings.checkpoint_freq, clock)])

    def record() -> None:
        info = model_folder.read_info(run)
        info["wall_s"] = clock.elapsed()
        info["timesteps_done"] = int(model.num_timesteps)
        runs.write_info(run, info)

    try:
        model.learn(
            steps, callback=callbacks, progress_bar=progress, reset_num_timesteps=new, tb_log_name=cfg.algorithm
        )
        if not history.timesteps or history.timesteps[-1] != model.num_timesteps:
            evaluation.evaluate()
    except KeyboardInterrupt:
        log.warning("interrupted: saving a checkpoint at %d timesteps", model.num_timesteps)
        runs.save_checkpoint(model, run, clock.elapsed())
        record()
        raise
    runs.save_checkpoint(model, run, clock.elapsed())
    runs.save_final(model, run)
    record()
    log.info("trained %s to %d timesteps in %s", cfg.algorithm, model.num_timesteps, run)
    return model


def build_model(cfg: TrainConfig, venv: VecEnv, seed: int, tensorboard_log: str | None = None) -> Any:
    """A new, untrained model of ``cfg`` on ``venv`` (a residual policy's correction starts at exactly 0).

    :param cfg: the validated config.
    :param venv: the training environments (:func:`make_env`).
    :param seed: the model's seed.
    :param tensorboard_log: where SB3 writes its TensorBoard logs (None: nowhere).
    """
    cls = algorithm_class(cfg.algorithm)
    model = cls(
        POLICIES[cfg.algorithm],
        venv,
        seed=seed,
        device="cpu",
        verbose=0,
        tensorboard_log=tensorboard_log,
        **cfg.algorithm_kwargs(),
    )
    if cfg.residual_scale is not None:
        zero_initial_correction(model)  # the untrained residual policy is the LQR agent exactly
    return model


def start_run(
    cfg: TrainConfig,
    run: str | Path,
    seed: int,
    settings: TrainSettings | None = None,
    command: str = "",
    config_path: str | None = None,
    progress: bool = True,
    on_evaluation: Callable[[int, float], None] | None = None,
) -> Any:
    """Train a new run in the folder ``run``, which must not exist.

    :param cfg: the validated config.
    :param run: the run folder to create.
    :param seed: the training seed (>= 0); evaluation uses ``seed + EVAL_SEED_OFFSET``.
    :param settings: evaluation and checkpoint frequencies.
    :param command: the command line, for ``run.json``.
    :param config_path: the config file it came from, for ``run.json``.
    :param progress: show a progress bar.
    :param on_evaluation: called after each evaluation with the timesteps and the mean return (the hyperparameter
        study's report, :mod:`agents.workbench.tuning`); what it raises stops the training and propagates from here.
    :return: the trained model.
    """
    run = Path(run)
    settings = settings or TrainSettings()
    try:
        check_seed(seed)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if run.exists():
        raise errors.RunFolderError(f"{run} exists: continue it with --resume {run}, or choose another --out or --seed")
    torch.set_num_threads(TORCH_THREADS)
    venv = make_env(cfg, cfg.n_envs, seed, training=True)
    eval_env = make_env(cfg, EVAL_ENVS, seed + EVAL_SEED_OFFSET, training=False)
    model = build_model(cfg, venv, seed, str(run / runs.TENSORBOARD))
    try:
        run.mkdir(parents=True)  # only now: everything above has been checked
    except FileExistsError:
        raise errors.RunFolderError(
            f"{run} was just created by another process; choose another --out or --seed"
        ) from None
    try:
        with runs.locked(run):
            runs.write_config(run, cfg)
            info = {
                "algorithm": cfg.algorithm,
                "seed": seed,
                "config": config_path,
                "command": command,
                "git_commit": git_commit(),
                "versions": package_versions(),
                "torch_threads": TORCH_THREADS,
                "n_timesteps": cfg.n_timesteps,
                **asdict(settings),
            }
            runs.write_info(run, info)
            return _learn(
                model,
                cfg,
                run,
                settings,
                eval_env,
                runs.EvaluationHistory(),
                _Clock(),
                cfg.timesteps_to_train(0),
                progress,
                on_evaluation,
            )
    except BaseException:
        if not runs.checkpoints(run):  # nothing worth keeping
            shutil.rmtree(run, ignore_errors=True)
        raise


def resume_run(
    run: str | Path,
    n_timesteps: int | None = None,
    command: str = "",
    progress: bool = True,
    **settings: int,
) -> Any:
    """Continue the run in ``run`` from its newest checkpoint that loads.

    :param run: the run folder.
    :param n_timesteps: a new budget (total steps) to extend the run to; by default its own.
    :param command: the command line, for ``run.json``.
    :param progress: show a progress bar.
    :param settings: fields of :class:`TrainSettings`; each must equal the run's own (a run keeps them).
    :return: the trained model.
    """
    run = Path(run)
    if not run.is_dir():
        raise MissingFileError(f"run folder {run} does not exist")
    with runs.locked(run):
        info = model_folder.read_info(run)
        cfg = model_folder.read_config(run, info["algorithm"])
        saved = {key: info.get(key) for key in asdict(TrainSettings())}
        if None in saved.values():
            raise errors.RunFolderError(
                f"{run}/run.json lacks the run's settings {sorted(saved)}: it cannot be resumed"
            )
        own = TrainSettings(**saved)
        for name, value in settings.items():
            if name not in saved:
                raise TypeError(f"resume_run() got an unexpected keyword argument {name!r}")
            if value != saved[name]:
                raise errors.RunFolderError(
                    f"{name} = {value!r} differs from the run's own {saved[name]!r} (run.json): a resumed run "
                    "keeps its settings"
                )
        if n_timesteps is not None:
            cfg = cfg.with_timesteps(n_timesteps)
        torch.set_num_threads(TORCH_THREADS)
        venv = make_env(cfg, cfg.n_envs, info["seed"], training=True, normalize=False)
        eval_env = make_env(cfg, EVAL_ENVS, info["seed"] + EVAL_SEED_OFFSET, training=False)
        cls = algorithm_class(cfg.algorithm)
        tb = str(run / runs.TENSORBOARD)
        model, ckpt = runs.load_checkpoint(run, cls, venv, cfg.normalize is not None, tensorboard_log=tb)
        steps = cfg.timesteps_to_train(ckpt.timesteps)
        if steps == 0:
            raise errors.RunFolderError(
                f"{run} has trained {ckpt.timesteps} steps of its n_timesteps = {cfg.n_timesteps}: nothing to "
                f"resume; extend it with --timesteps N, N > {ckpt.timesteps}"
            )
        log.info("resuming %s at %d timesteps, to %d", run, ckpt.timesteps, ckpt.timesteps + steps)
        history = runs.EvaluationHistory.load(run).until(ckpt.timesteps)
        history.save(run)
        runs.write_config(run, cfg)
        info["n_timesteps"] = cfg.n_timesteps
        info.setdefault("resumes", []).append(
            {"command": command, "from_timesteps": ckpt.timesteps, "git_commit": git_commit()}
        )
        runs.write_info(run, info)
        return _learn(model, cfg, run, own, eval_env, history, _Clock(offset=ckpt.wall_s), steps, progress)
