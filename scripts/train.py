"""Train a Stable-Baselines3 agent on AtmoTether-v0 from a zoo-format config.

    python -m scripts.train --config configs/ppo.yaml [--seed N] [--timesteps N] [--out runs/]
    python -m scripts.train --resume runs/ppo_s0            # continue from the last checkpoint

The run directory (``OUT/<algo>_s<seed>``) holds the resolved ``config.yaml``, ``run.json`` (seed, git
commit, package versions, command, wall time), TensorBoard logs (``tb/``), checkpoints written atomically
(``checkpoints/``: the model, the VecNormalize statistics and, for SAC, the replay buffer),
``learning_curve.csv`` (timesteps, wall-clock seconds, mean evaluation return), the best model by
evaluation with its statistics (``best/``) and the final ``model.zip`` with ``vecnormalize.pkl``.
Ctrl-C saves a checkpoint before exiting. Training uses the batched
:class:`~tether_env.envs.sb3.AtmoTetherSB3VecEnv`, evaluation a separate one on its own seeds, and torch on
one thread (faster on this CPU: see the benchmark).
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, VecNormalize

from agents.config import TrainConfig, algorithm_class, load_config, parse_config
from agents.shaping import PotentialShaping
from scripts.provenance import git_commit, package_versions
from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

log = logging.getLogger("train")

EVAL_ENVS = 4
EVAL_SEED_OFFSET = 1_000_003  # evaluation episodes never share seeds with training ones


def make_env(cfg: TrainConfig, n_envs: int, seed: int, training: bool) -> VecEnv:
    """The batched VecEnv with VecMonitor (the task's own returns), for training the reward shaping if the
    config asks, and VecNormalize if the config asks."""
    base = AtmoTetherSB3VecEnv(n_envs, **cfg.env_kwargs)
    venv: VecEnv = VecMonitor(base)
    if cfg.altitude_potential > 0 or cfg.plate_potential > 0:
        # The evaluation env gets the wrapper too, with no potential: SB3 syncs the VecNormalize statistics
        # by walking both wrapper chains side by side, so they must have the same layers.
        scale = 1.0 if training else 0.0
        venv = PotentialShaping(
            venv,
            scale * cfg.altitude_potential,
            scale * cfg.plate_potential,
            cfg.gamma,
            base.task.config.max_altitude_error_km,
        )
    venv.seed(seed)
    if cfg.normalize is not None:
        options = dict(cfg.normalize)
        if not training:
            options["norm_reward"] = False
        venv = VecNormalize(venv, training=training, **options)
    return venv


def _atomic(save: Any, path: Path) -> None:
    """Write with ``save(tmp)`` then rename over ``path``: a reader never sees a half-written file."""
    tmp = path.with_name(path.name + ".tmp")
    save(tmp)
    if not tmp.exists() and Path(str(tmp) + ".zip").exists():  # SB3 appends .zip to model paths
        tmp = Path(str(tmp) + ".zip")
    os.replace(tmp, path)


def save_checkpoint(model: Any, run: Path) -> Path:
    """Model, normalisation statistics and (off-policy) replay buffer, each written atomically."""
    folder = run / "checkpoints"
    folder.mkdir(parents=True, exist_ok=True)
    steps = model.num_timesteps
    _atomic(model.save, folder / f"model_{steps}.zip")
    venv = model.get_env()
    if isinstance(venv, VecNormalize):
        _atomic(venv.save, folder / f"vecnormalize_{steps}.pkl")
    if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
        _atomic(model.save_replay_buffer, folder / f"replay_buffer_{steps}.pkl")
    _atomic(lambda p: p.write_text(json.dumps({"timesteps": steps})), folder / "latest.json")
    return folder / f"model_{steps}.zip"


class CheckpointEvery(BaseCallback):
    """Atomic checkpoints every ``every`` environment steps."""

    def __init__(self, run: Path, every: int) -> None:
        super().__init__()
        self.run, self.every, self._next = run, every, every

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            save_checkpoint(self.model, self.run)
            self._next = self.num_timesteps + self.every
        return True


class SaveNormalizationWithBest(BaseCallback):
    """Saves the VecNormalize statistics beside each new best model, so that ``best/`` is usable alone."""

    def __init__(self, run: Path) -> None:
        super().__init__()
        self.run = run

    def _on_step(self) -> bool:
        venv = self.model.get_env()
        if isinstance(venv, VecNormalize):
            (self.run / "best").mkdir(parents=True, exist_ok=True)
            _atomic(venv.save, self.run / "best" / "vecnormalize.pkl")
        return True


class LearningCurve(BaseCallback):
    """Appends (timesteps, wall-clock s, mean evaluation return) after each evaluation."""

    def __init__(self, path: Path, wall_offset_s: float) -> None:
        super().__init__()
        self.path, self.offset = path, wall_offset_s
        self.start = time.perf_counter()

    def _on_step(self) -> bool:
        parent = self.parent
        new = not self.path.exists()
        with self.path.open("a", newline="") as fh:
            w = csv.writer(fh)
            if new:
                w.writerow(["timesteps", "wall_s", "mean_eval_return", "std_eval_return"])
            results = parent.evaluations_results[-1]
            w.writerow(
                [
                    self.num_timesteps,
                    f"{self.offset + time.perf_counter() - self.start:.2f}",
                    f"{np.mean(results):.6g}",
                    f"{np.std(results):.6g}",
                ]
            )
        return True


def _latest_checkpoint(run: Path) -> int:
    latest = run / "checkpoints" / "latest.json"
    if not latest.exists():
        raise FileNotFoundError(f"--resume {run}: no checkpoint found (expected {latest})")
    return int(json.loads(latest.read_text())["timesteps"])


def train(
    cfg: TrainConfig,
    run: Path,
    seed: int,
    resume: bool = False,
    eval_freq: int = 50_000,
    eval_episodes: int = 8,
    checkpoint_freq: int = 500_000,
    progress: bool = True,
) -> Any:
    """Train (or continue) the run in ``run``; returns the model."""
    torch.set_num_threads(1)
    cls = algorithm_class(cfg.algorithm)
    venv = make_env(cfg, cfg.n_envs, seed, training=True)
    eval_env = make_env(cfg, EVAL_ENVS, seed + EVAL_SEED_OFFSET, training=False)
    info_path = run / "run.json"
    if resume:
        steps = _latest_checkpoint(run)
        ckpt = run / "checkpoints"
        if isinstance(venv, VecNormalize):
            venv = VecNormalize.load(str(ckpt / f"vecnormalize_{steps}.pkl"), venv.venv)
        model = cls.load(ckpt / f"model_{steps}.zip", env=venv, device="cpu")
        buffer = ckpt / f"replay_buffer_{steps}.pkl"
        if buffer.exists():
            model.load_replay_buffer(buffer)
        wall_offset = json.loads(info_path.read_text()).get("wall_s", 0.0)
        log.info("resuming %s at %d of %d timesteps", run, steps, cfg.n_timesteps)
    else:
        model = cls(
            "MlpPolicy",
            venv,
            seed=seed,
            device="cpu",
            verbose=0,
            tensorboard_log=str(run / "tb"),
            **cfg.algorithm_kwargs(),
        )
        wall_offset = 0.0
    n_envs = cfg.n_envs
    evaluation = EvalCallback(
        eval_env,
        n_eval_episodes=eval_episodes,
        eval_freq=max(1, eval_freq // n_envs),
        best_model_save_path=str(run / "best"),
        log_path=str(run / "eval"),
        deterministic=True,
        callback_on_new_best=SaveNormalizationWithBest(run),
        callback_after_eval=LearningCurve(run / "learning_curve.csv", wall_offset),
        verbose=0,
    )
    callbacks = CallbackList([evaluation, CheckpointEvery(run, checkpoint_freq)])
    start = time.perf_counter()
    remaining = cfg.n_timesteps - model.num_timesteps
    interrupted = False
    try:
        if remaining > 0:
            model.learn(
                remaining,
                callback=callbacks,
                progress_bar=progress,
                reset_num_timesteps=not resume,
                tb_log_name=cfg.algorithm,
            )
    except KeyboardInterrupt:
        interrupted = True
        log.warning("interrupted: saving a checkpoint at %d timesteps", model.num_timesteps)
    finally:
        save_checkpoint(model, run)
        info = json.loads(info_path.read_text())
        info["wall_s"] = wall_offset + time.perf_counter() - start
        info["timesteps_done"] = int(model.num_timesteps)
        _atomic(lambda p: p.write_text(json.dumps(info, indent=1)), info_path)
    if interrupted:
        sys.exit(130)
    _atomic(model.save, run / "model.zip")
    if isinstance(model.get_env(), VecNormalize):
        _atomic(model.get_env().save, run / "vecnormalize.pkl")
    log.info("trained %s to %d timesteps in %s", cfg.algorithm, model.num_timesteps, run)
    return model


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", type=Path, help="configs/ppo.yaml or configs/sac.yaml")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timesteps", type=int, default=None, help="override the config's n_timesteps")
    parser.add_argument("--out", type=Path, default=Path("runs"))
    parser.add_argument("--resume", type=Path, default=None, help="a run directory to continue")
    parser.add_argument("--eval-freq", type=int, default=50_000, help="environment steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=8)
    parser.add_argument("--checkpoint-freq", type=int, default=500_000)
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    for name in ("eval_freq", "eval_episodes", "checkpoint_freq"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} {getattr(args, name)} must be at least 1")
    if args.resume is not None:
        run = args.resume
        info = json.loads((run / "run.json").read_text())
        cfg = parse_config(yaml.safe_load((run / "config.yaml").read_text()), info["algorithm"])
        train(
            cfg,
            run,
            info["seed"],
            resume=True,
            eval_freq=args.eval_freq,
            eval_episodes=args.eval_episodes,
            checkpoint_freq=args.checkpoint_freq,
            progress=not args.no_progress,
        )
        return run
    if args.config is None:
        parser.error("give --config (or --resume RUN_DIR)")
    cfg = load_config(args.config)
    if args.timesteps is not None:
        if args.timesteps < 1:
            parser.error(f"--timesteps {args.timesteps} must be at least 1")
        raw = {k: dict(v) for k, v in cfg.raw.items()}
        raw[next(iter(raw))]["n_timesteps"] = args.timesteps
        cfg = parse_config(raw, cfg.algorithm)
    run = args.out / f"{cfg.algorithm}_s{args.seed}"
    if run.exists():
        parser.error(f"{run} exists: continue it with --resume {run}, or choose another --out or --seed")
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(cfg.raw, sort_keys=False))
    info = {
        "algorithm": cfg.algorithm,
        "seed": args.seed,
        "config": str(args.config),
        "command": "python -m scripts.train " + " ".join(argv if argv is not None else sys.argv[1:]),
        "git_commit": git_commit(),
        "versions": package_versions(),
        "torch_threads": 1,
    }
    (run / "run.json").write_text(json.dumps(info, indent=1))
    train(
        cfg,
        run,
        args.seed,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq,
        progress=not args.no_progress,
    )
    return run


if __name__ == "__main__":
    main()
