"""Training Stable-Baselines3 agents on AtmoTether-v0 from a validated config, into a run folder.

:func:`start_run` trains a new run, :func:`resume_run` continues one from its newest intact checkpoint; the
folder's format is :mod:`agents.workbench.runs`. Training uses the batched
:class:`~tether_env.envs.sb3.AtmoTetherSB3VecEnv` with ``VecMonitor`` (the task's own returns), the
training-only reward shaping if the config asks (:mod:`agents.workbench.shaping`) and ``VecNormalize`` if the config
asks; evaluation a separate batch on seeds of its own; torch and numba one thread each (one core per run, so that
two runs share this machine's two cores; torch is faster on one thread here anyway: see the benchmark).

* The budget: training stops at a whole rollout (``n_steps * n_envs`` for PPO, ``train_freq * n_envs`` for
  SAC) as near ``n_timesteps`` as there is one, within half a rollout (:meth:`TrainConfig.timesteps_to_train`).
* Evaluations every ``eval_freq`` steps (on the grid ``k * (eval_freq // n_envs) * n_envs``, kept across
  resumes) and one at the end if the last step is not on the grid, so every run has a learning curve.
* Checkpoints every ``checkpoint_freq`` steps, at the start of a rollout (the policy then has learned from
  every step counted), at the end, and on Ctrl-C or SIGTERM (a scheduler's stop, ``kill``: the command line
  turns it into Ctrl-C, :func:`agents.cli.common.run_cli`). While a checkpoint is written a further Ctrl-C or
  SIGTERM waits for it to be complete.
* A resume extends the run to a new budget if given one, keeps its settings, the best model unless a new
  evaluation beats it, and the evaluation history up to the checkpoint it resumes from. A run stopped before
  its first checkpoint (killed with SIGKILL, out of memory, a power cut: Ctrl-C and SIGTERM always checkpoint)
  is restarted by a resume from step 0 with its own config, seed and settings, as it first started, so it
  learns exactly what it would have.
* The run folder is locked while training; a new run's folder is created only once the config, the
  arguments and the model have been checked, so a failed start leaves nothing behind.
"""

from __future__ import annotations

import logging
import operator
import shutil
import signal
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize, sync_envs_normalization

from agents import errors
from agents.config import POLICIES, SHAPING, ConfigError, TrainConfig, algorithm_class, wrapper_class
from agents.controllers import model_folder
from agents.controllers.residual import zero_initial_correction
from agents.errors import MissingFileError
from agents.workbench import curriculum, expert, runs
from agents.workbench.runner import share_cores
from agents.workbench.settings import TrainSettings
from agents.workbench.training_evaluation import PairedEvaluator
from tether_env.envs.sb3 import AtmoTetherSB3VecEnv, check_seed
from tether_env.provenance import run_provenance

log = logging.getLogger(__name__)

EVAL_ENVS = 4  # the hyperparameter study's objective (agents.workbench.tuning) evaluates on a VecEnv of these
#: Threads of a training run, for torch and for numba's batch step: one core per run, so that two runs share the
#: two cores of this machine (the default, a thread per core each, oversubscribes them: runner.share_cores).
TRAINING_THREADS = 1


def make_env(
    cfg: TrainConfig,
    n_envs: int,
    seed: int,
    training: bool,
    normalize: bool = True,
    env_kwargs: Mapping[str, Any] | None = None,
) -> VecEnv:
    """The batched VecEnv with VecMonitor, the reward shaping if the config asks, and (if ``normalize``)
    a fresh VecNormalize if the config asks; seeded with ``seed``.

    :param training: False for an evaluation env: no shaping term (the wrapper stays, with weight 0, since
        SB3 syncs the statistics by walking both wrapper chains side by side) and no reward normalisation.
    :param env_kwargs: keywords over the config's ``env_kwargs`` (the expert's cloning distribution).
    """
    venv: VecEnv = VecMonitor(AtmoTetherSB3VecEnv(n_envs, **{**cfg.env_kwargs, **(env_kwargs or {})}))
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
    """Evaluates every ``every`` calls (``n_calls`` continues from the steps already done) on the run's fixed
    episodes paired with the LQR (:class:`~agents.workbench.training_evaluation.PairedEvaluator`), records the
    history, saves a new best model and calls ``on_evaluation(timesteps, mean return)`` if given;
    :meth:`evaluate` can also be called after ``learn``."""

    def __init__(
        self,
        run: Path,
        evaluator: PairedEvaluator,
        every: int,
        history: runs.EvaluationHistory,
        best: float,
        clock: _Clock,
        on_evaluation: Callable[[int, float], None] | None = None,
    ) -> None:
        super().__init__()
        self.run, self.evaluator, self.every = run, evaluator, every
        self.history, self.best, self.clock = history, best, clock
        self.on_evaluation = on_evaluation

    def _init_callback(self) -> None:
        self.n_calls = self.model.num_timesteps // self.training_env.num_envs

    def _on_training_start(self) -> None:
        if self.model.num_timesteps == 0:  # where the curve starts: the untrained (or expert-initialised) policy
            self.evaluate()

    def _on_step(self) -> bool:
        if self.n_calls % self.every == 0:
            self.evaluate()
        return True

    def evaluate(self) -> None:
        """One evaluation of the current policy."""
        results = self.evaluator.evaluate(self.model)
        paired = self.evaluator.summary(results)
        steps = self.model.num_timesteps
        returns, lengths = [r.episode_return for r in results], [r.steps for r in results]
        self.history.append(steps, self.clock.elapsed(), returns, lengths)
        self.history.save(self.run)
        if steps > 0:  # SB3's logger has nothing of its own before the first rollout (the curve has the start)
            self.logger.record("eval/mean_reward", paired.mean_return)
            self.logger.record("eval/success_rate", paired.success_rate)
            self.logger.record("eval/paired_vs_lqr", paired.paired_difference)
            self.logger.record("eval/mean_ep_length", float(np.mean(lengths)))
            self.logger.record("time/total_timesteps", steps, exclude="tensorboard")
            self.logger.dump(steps)
        log.info(
            "evaluation at %d steps (%.0f s): return %.0f, success %.0f%%; paired vs the LQR %+.0f [%+.0f, %+.0f]",
            steps,
            self.clock.elapsed(),
            paired.mean_return,
            100 * paired.success_rate,
            paired.paired_difference,
            *paired.paired_ci95,
        )
        if paired.mean_return > self.best:  # the same episodes every time: the best paired difference too
            self.best = paired.mean_return
            runs.save_best(self.model, self.run, steps, paired.mean_return)
        if self.on_evaluation is not None:
            self.on_evaluation(steps, paired.mean_return)


_HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def _signals_held() -> Iterator[None]:
    """Hold Ctrl-C and SIGTERM for the ``with`` block (a checkpoint being written is completed first), then
    deliver the first that came meanwhile to the handler it would have met (Ctrl-C's raises KeyboardInterrupt).

    Only the main thread sets signal handlers: elsewhere the block runs with the signals as they are.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []

    def hold(signum: int, frame: object) -> None:
        caught.append(signum)

    previous = {sig: signal.signal(sig, hold) for sig in _HELD_SIGNALS}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, signal.SIG_DFL if handler is None else handler)
        if caught:
            log.warning("%s came while a checkpoint was written: it is complete", signal.Signals(caught[0]).name)
            signal.raise_signal(caught[0])


class _Checkpoints(BaseCallback):
    """A checkpoint when a rollout starts past the next multiple of ``every`` steps."""

    def __init__(self, run: Path, every: int, clock: _Clock) -> None:
        super().__init__()
        self.run, self.every, self.clock = run, every, clock

    def _init_callback(self) -> None:
        self._saved = self.model.num_timesteps // self.every

    def _on_rollout_start(self) -> None:
        if self.model.num_timesteps // self.every > self._saved:
            self._saved = self.model.num_timesteps // self.every
            with _signals_held():
                runs.save_checkpoint(self.model, self.run, self.clock.elapsed())

    def _on_step(self) -> bool:
        return True


def drop_partial_optimizer_state(model: Any) -> int:
    """Forget the optimizer state of any parameter whose state has fewer entries than the others': what an
    interrupt inside the optimizer's first step leaves (Adam initialises ``step``, ``exp_avg`` and
    ``exp_avg_sq`` one after the other), which a resumed run would fail on. The optimizer initialises a
    forgotten state again at its next step. Returns how many were dropped.
    """
    state_dicts, _ = model._get_torch_save_params()
    dropped = 0
    for name in state_dicts:
        if not name.endswith("optimizer"):
            continue
        optimizer = operator.attrgetter(name)(model)
        full = max((set(entry) for entry in optimizer.state.values()), key=len, default=set())
        for parameter, entry in list(optimizer.state.items()):
            if set(entry) != full:
                del optimizer.state[parameter]
                dropped += 1
    return dropped


def _learn(
    model: Any,
    cfg: TrainConfig,
    run: Path,
    seed: int,
    settings: TrainSettings,
    evaluator: PairedEvaluator,
    history: runs.EvaluationHistory,
    clock: _Clock,
    steps: int,
    progress: bool,
    on_evaluation: Callable[[int, float], None] | None = None,
) -> Any:
    """Learn ``steps`` more, evaluate at the end if needed, and save the model; Ctrl-C (and SIGTERM, which the
    command line makes one) checkpoints and re-raises."""
    new = model.num_timesteps == 0
    evaluation = _Evaluation(
        run,
        evaluator,
        max(1, settings.eval_freq // cfg.n_envs),
        history,
        runs.best_return(run),
        clock,
        on_evaluation,
    )
    callbacks = CallbackList(
        [
            *curriculum.callbacks(cfg, run, clock.elapsed),
            *expert.callbacks(cfg, run, seed),
            evaluation,
            _Checkpoints(run, settings.checkpoint_freq, clock),
        ]
    )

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
        with _signals_held():
            drop_partial_optimizer_state(model)
            runs.save_checkpoint(model, run, clock.elapsed())
            record()
        raise
    with _signals_held():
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


def _new_model(cfg: TrainConfig, run: Path, seed: int) -> Any:
    """An untrained model of ``cfg`` on fresh training environments seeded with ``seed``, logging into ``run``'s
    TensorBoard folder: the same calls in the same order for a new run and a restarted one, so that both learn
    the same."""
    share_cores(TRAINING_THREADS)
    venv = make_env(cfg, cfg.n_envs, seed, training=True)
    return build_model(cfg, venv, seed, str(run / runs.TENSORBOARD))


def _initialize(model: Any, cfg: TrainConfig, run: Path, seed: int, info: dict[str, Any]) -> None:
    """The config's expert initialisation of the new ``model`` (:mod:`agents.workbench.expert`), recorded in
    ``info``; nothing without one."""
    if cfg.expert is None:
        return
    offset = seed + expert.EXPERT_SEED_OFFSET
    collect = make_env(cfg, cfg.n_envs, offset, training=True, normalize=False, env_kwargs=cfg.expert.env_kwargs)
    info["expert_init"] = expert.initialize(model, cfg, collect, seed, run)
    runs.write_info(run, info)


def _log_budget(cfg: TrainConfig, done: int, steps: int) -> None:
    log.info(
        "training %s from %d to %d timesteps: %d whole rollouts of %s, the nearest to n_timesteps = %d",
        cfg.algorithm,
        done,
        done + steps,
        steps // cfg.rollout_steps,
        cfg.rollout_text,
        cfg.n_timesteps,
    )


def _evaluator(
    cfg: TrainConfig, seed: int, settings: TrainSettings, run: Path, info: dict[str, Any]
) -> PairedEvaluator:
    """The run's paired evaluator, the LQR's results on its episodes recorded in ``info`` (``run.json``)."""
    evaluator = PairedEvaluator(cfg, seed, settings.eval_episodes)
    info["evaluation_reference"] = evaluator.reference_record()
    runs.write_info(run, info)
    log.info(
        "evaluations: %d fixed episodes of the training distribution; the LQR on them: return %.0f, success %.0f%%",
        settings.eval_episodes,
        info["evaluation_reference"]["lqr_mean_return"],
        100 * info["evaluation_reference"]["lqr_success_rate"],
    )
    return evaluator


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
        if run.is_dir() and restartable(run):
            raise errors.RunFolderError(
                f"{run} exists, stopped before its first checkpoint: restart it with --resume {run} (from step 0, "
                "with its own config and seed), or choose another --out or --seed"
            )
        raise errors.RunFolderError(f"{run} exists: continue it with --resume {run}, or choose another --out or --seed")
    model = _new_model(cfg, run, seed)
    try:
        run.mkdir(parents=True)  # only now: everything above has been checked
    except FileExistsError:
        raise errors.RunFolderError(
            f"{run} was just created by another process; choose another --out or --seed"
        ) from None
    except OSError as err:  # a file in the way (NotADirectoryError), no permission
        raise errors.RunFolderError(f"{run} cannot be created: {err.strerror or err}") from None
    try:
        with runs.locked(run):
            runs.write_config(run, cfg)
            info = {
                "algorithm": cfg.algorithm,
                "seed": seed,
                "config": config_path,
                **run_provenance(command),
                "torch_threads": TRAINING_THREADS,
                "numba_threads": TRAINING_THREADS,
                "n_timesteps": cfg.n_timesteps,
                **asdict(settings),
            }
            runs.write_info(run, info)
            clock = _Clock()  # the expert initialisation's time is part of the run's
            evaluator = _evaluator(cfg, seed, settings, run, info)
            _initialize(model, cfg, run, seed, info)
            steps = cfg.timesteps_to_train(0)
            _log_budget(cfg, 0, steps)
            return _learn(
                model,
                cfg,
                run,
                seed,
                settings,
                evaluator,
                runs.EvaluationHistory(),
                clock,
                steps,
                progress,
                on_evaluation,
            )
    except BaseException:
        if not runs.checkpoints(run):  # nothing worth keeping
            shutil.rmtree(run, ignore_errors=True)
        raise


#: What a run writes while it trains, removed when a run stopped before its first checkpoint is restarted.
_PARTIAL_OUTPUTS = (
    runs.TENSORBOARD,
    str(runs.EVALUATIONS.parent),
    runs.BEST,
    runs.CHECKPOINTS,
    model_folder.LEARNING_CURVE,
    runs.CURRICULUM,
)


def restartable(run: Path) -> bool:
    """Whether the run folder ``run`` was stopped before its first checkpoint: it has its ``run.json`` but no
    complete checkpoint, no unreadable one (a checkpoint that failed to load is kept for a person to look at)
    and no final model (a finished run, or a model folder, is never restarted)."""
    folder = run / runs.CHECKPOINTS
    return (
        (run / model_folder.INFO).is_file()
        and not (run / model_folder.MODEL).exists()
        and not runs.checkpoints(run)
        and not any(folder.glob("checkpoint_*.json.unreadable"))
    )


def _read_run(run: Path) -> tuple[dict[str, Any], TrainConfig]:
    """``run.json`` and the config of the run folder ``run``, each file named if it cannot be read."""
    try:
        info = model_folder.read_info(run)
    except UnicodeDecodeError as err:
        raise errors.RunFolderError(
            f"{run / model_folder.INFO} is not UTF-8 text (byte 0x{err.object[err.start]:02x} at offset "
            f"{err.start}): it is not a run's run.json"
        ) from None
    return info, model_folder.read_config(run, info["algorithm"])


def resume_run(
    run: str | Path,
    n_timesteps: int | None = None,
    command: str = "",
    progress: bool = True,
    **settings: int,
) -> Any:
    """Continue the run in ``run`` from its newest checkpoint that loads; a run stopped before its first
    checkpoint (:func:`restartable`) starts again from step 0 with its own config, seed and settings.

    :param run: the run folder.
    :param n_timesteps: a new budget (total steps) to extend the run to; by default its own. It must add at least
        one rollout to the steps done (``--timesteps``).
    :param command: the command line, for ``run.json``.
    :param progress: show a progress bar.
    :param settings: fields of :class:`TrainSettings`; each must equal the run's own (a run keeps them).
    :return: the trained model.
    """
    run = Path(run)
    if not run.exists():
        raise MissingFileError(f"run folder {run} does not exist")
    if not run.is_dir():
        raise errors.RunFolderError(f"{run} is a file, not a run folder")
    if not (run / model_folder.INFO).is_file():  # checked before the lock: a folder that is not a run is left alone
        raise MissingFileError(f"{run}: {model_folder.INFO} is missing: it is not a run folder of atmotether train")
    with runs.locked(run):
        info, cfg = _read_run(run)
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
        if restartable(run):
            cfg.check_budget(None if n_timesteps is None else f"--timesteps {n_timesteps}")
            return _restart(run, cfg, info, own, command, progress)
        share_cores(TRAINING_THREADS)
        venv = make_env(cfg, cfg.n_envs, info["seed"], training=True, normalize=False)
        cls = algorithm_class(cfg.algorithm)
        tb = str(run / runs.TENSORBOARD)
        model, ckpt = runs.load_checkpoint(run, cls, venv, cfg.normalize is not None, tensorboard_log=tb)
        expert.refreeze(model, cfg)
        steps = cfg.timesteps_to_train(ckpt.timesteps)
        more = cfg.n_timesteps - ckpt.timesteps
        if n_timesteps is not None and 0 < more < cfg.rollout_steps:
            raise errors.RunFolderError(
                f"--timesteps {n_timesteps} adds {more} steps to the {ckpt.timesteps} that {run} has trained, less "
                f"than one rollout ({cfg.rollout_text}; training stops only at whole rollouts): give --timesteps "
                f"{ckpt.timesteps + cfg.rollout_steps} or more"
            )
        if steps == 0:
            raise errors.RunFolderError(
                f"{run} has trained {ckpt.timesteps} steps of its n_timesteps = {cfg.n_timesteps}: nothing to "
                f"resume; extend it with --timesteps N, N >= {ckpt.timesteps + cfg.rollout_steps} (one more rollout)"
            )
        log.info("resuming %s at %d timesteps", run, ckpt.timesteps)
        _log_budget(cfg, ckpt.timesteps, steps)
        history = runs.EvaluationHistory.load(run).until(ckpt.timesteps)
        history.save(run)
        runs.write_config(run, cfg)
        info["n_timesteps"] = cfg.n_timesteps
        info.setdefault("resumes", []).append(
            {"from_timesteps": ckpt.timesteps, **run_provenance(command)}  # the code may differ from the start's
        )
        runs.write_info(run, info)
        evaluator = _evaluator(cfg, info["seed"], own, run, info)
        clock = _Clock(offset=ckpt.wall_s)
        return _learn(model, cfg, run, info["seed"], own, evaluator, history, clock, steps, progress)


def _restart(
    run: Path, cfg: TrainConfig, info: dict[str, Any], settings: TrainSettings, command: str, progress: bool
) -> Any:
    """Train the locked run folder ``run``, stopped before its first checkpoint, again from step 0: what it wrote
    so far is removed, its ``run.json`` keeps its history with this restart added."""
    log.warning(
        "%s was stopped before its first checkpoint (checkpoint_freq = %d): restarting it from step 0 with its "
        "own config and seed %d",
        run,
        settings.checkpoint_freq,
        info["seed"],
    )
    model = _new_model(cfg, run, info["seed"])
    for name in _PARTIAL_OUTPUTS:
        path = run / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
    runs.write_config(run, cfg)
    for key in ("timesteps_done", "wall_s"):
        info.pop(key, None)
    info["n_timesteps"] = cfg.n_timesteps
    info.setdefault("resumes", []).append(
        {"from_timesteps": 0, "restarted": "no checkpoint", **run_provenance(command)}
    )
    runs.write_info(run, info)
    clock = _Clock()
    evaluator = _evaluator(cfg, info["seed"], settings, run, info)
    _initialize(model, cfg, run, info["seed"], info)
    steps = cfg.timesteps_to_train(0)
    _log_budget(cfg, 0, steps)
    return _learn(model, cfg, run, info["seed"], settings, evaluator, runs.EvaluationHistory(), clock, steps, progress)
