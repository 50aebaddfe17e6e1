"""The run folder of a training run and the model folder of a trained policy: written and read here only.

A run folder (``runs/ppo_s1``, made by :mod:`agents.training`)::

    .lock                   held (fcntl.flock) by the process training in the folder; holds its pid
    config.yaml             the resolved config (agents/config.py)
    run.json                algorithm, seed, settings, budget, steps done, wall time, git commit, versions,
                            command (and one entry per resume)
    model.zip               the final SB3 model
    normalization.npz       its VecNormalize statistics, as plain arrays (when the config normalises)
    learning_curve.csv      timesteps, wall_s, mean_eval_return, std_eval_return: one row per evaluation
    eval/evaluations.npz    every evaluation: SB3's keys (timesteps, results, ep_lengths) and wall_s
    best/                   best_model.zip, normalization.npz and best.json (its timesteps, mean return)
    checkpoints/            model_<N>.zip, normalization_<N>.npz, replay_buffer_<N>.pkl (off-policy), and
                            checkpoint_<N>.json, written last, which marks checkpoint N complete
    tb/                     TensorBoard logs

A model folder (``agents/models/ppo``, or any finished run folder) is ``model.zip``, ``config.yaml``,
``normalization.npz`` when the config normalises, and, when the algorithm is not given, ``run.json``;
:func:`read_model_folder` refuses one that lacks any of them, naming the file. Every file is replaced
atomically (written beside, then renamed), so a reader never sees half of one.

What loading trusts: ``normalization.npz`` is read with ``allow_pickle=False`` and ``config.yaml`` with
``yaml.safe_load`` semantics, so neither can run code. ``model.zip`` is loaded by SB3's ``load``, which reads
the weights with ``torch.load(weights_only=True)`` but restores some entries of the archive's ``data``
(the policy class, the spaces, the schedules, ``policy_kwargs`` holding a class) with ``cloudpickle``: a
``model.zip`` can run code when loaded, so load only models you trust (the shipped ones are in git). A
checkpoint's replay buffer is a pickle too (SB3's format); it is read only to resume your own run.
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import logging
import os
import re
import shutil
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from agents.cli import MissingFileError, UserError
from agents.config import TrainConfig, parse_config, read_yaml

log = logging.getLogger(__name__)

LOCK = ".lock"
CONFIG = "config.yaml"
INFO = "run.json"
MODEL = "model.zip"
NORMALIZATION = "normalization.npz"
LEARNING_CURVE = "learning_curve.csv"
EVALUATIONS = Path("eval") / "evaluations.npz"
BEST = "best"
BEST_MODEL = "best_model.zip"
BEST_INFO = "best.json"
CHECKPOINTS = "checkpoints"
TENSORBOARD = "tb"
LEGACY_NORMALIZATION = "vecnormalize.pkl"  # the pickle of earlier versions: never loaded, only converted
CURVE_COLUMNS = ("timesteps", "wall_s", "mean_eval_return", "std_eval_return")
_STATS_VERSION = 1
_CHECKPOINT = re.compile(r"checkpoint_(\d+)\.json")


class RunFolderError(UserError, ValueError):
    """A run or model folder that cannot be used as asked; the message names the folder and the file."""


class RunLockedError(RunFolderError):
    """Another process is training in the run folder."""


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """``write(tmp)`` beside ``path``, then rename it over ``path``: a reader never sees a half-written file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    if not tmp.exists() and tmp.with_name(tmp.name + ".zip").exists():  # SB3 appends .zip to model paths
        tmp = tmp.with_name(tmp.name + ".zip")
    os.replace(tmp, path)


def _write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(text))


# ---------------------------------------------------------------------------------------------------------
# Normalisation statistics


@dataclass(frozen=True)
class NormalizationStats:
    """The state of a ``VecNormalize`` that matters once training is over, as plain arrays.

    Attributes
    ----------
    obs_mean, obs_var, obs_count: the observations' running statistics (float64).
    ret_mean, ret_var, ret_count: the discounted returns' running statistics (0-d float64).
    clip_obs, clip_reward, gamma, epsilon, norm_obs, norm_reward: the ``VecNormalize`` options.
    """

    obs_mean: NDArray[np.float64]
    obs_var: NDArray[np.float64]
    obs_count: float
    ret_mean: NDArray[np.float64]
    ret_var: NDArray[np.float64]
    ret_count: float
    clip_obs: float
    clip_reward: float
    gamma: float
    epsilon: float
    norm_obs: bool
    norm_reward: bool

    @classmethod
    def from_vecnormalize(cls, venv: VecNormalize) -> NormalizationStats:
        """The statistics and options of ``venv`` (a Box observation space's)."""
        obs, ret = venv.obs_rms, venv.ret_rms
        return cls(
            obs_mean=np.array(obs.mean, dtype=np.float64),
            obs_var=np.array(obs.var, dtype=np.float64),
            obs_count=float(obs.count),
            ret_mean=np.array(ret.mean, dtype=np.float64),
            ret_var=np.array(ret.var, dtype=np.float64),
            ret_count=float(ret.count),
            clip_obs=float(venv.clip_obs),
            clip_reward=float(venv.clip_reward),
            gamma=float(venv.gamma),
            epsilon=float(venv.epsilon),
            norm_obs=bool(venv.norm_obs),
            norm_reward=bool(venv.norm_reward),
        )

    def wrap(self, venv: VecEnv, training: bool) -> VecNormalize:
        """A ``VecNormalize`` around ``venv`` in exactly this state."""
        if venv.observation_space.shape != self.obs_mean.shape:
            raise RunFolderError(
                f"normalisation statistics of shape {self.obs_mean.shape} do not fit observations of shape "
                f"{venv.observation_space.shape}"
            )
        out = VecNormalize(
            venv,
            training=training,
            norm_obs=self.norm_obs,
            norm_reward=self.norm_reward,
            clip_obs=self.clip_obs,
            clip_reward=self.clip_reward,
            gamma=self.gamma,
            epsilon=self.epsilon,
        )
        out.obs_rms.mean, out.obs_rms.var, out.obs_rms.count = self.obs_mean.copy(), self.obs_var.copy(), self.obs_count
        out.ret_rms.mean, out.ret_rms.var, out.ret_rms.count = self.ret_mean.copy(), self.ret_var.copy(), self.ret_count
        return out

    def normalize_obs(self, observations: NDArray) -> NDArray[np.float32]:
        """Observations as ``VecNormalize.normalize_obs`` gives them with these statistics, float32."""
        obs = np.asarray(observations, dtype=np.float64)
        if not self.norm_obs:
            return obs.astype(np.float32)
        scaled = (obs - self.obs_mean) / np.sqrt(self.obs_var + self.epsilon)
        return np.clip(scaled, -self.clip_obs, self.clip_obs).astype(np.float32)

    def save(self, path: Path) -> None:
        """Write ``path`` (npz of plain arrays, no pickle), atomically."""
        arrays = {name: np.asarray(getattr(self, name)) for name in self.__dataclass_fields__}
        arrays["format_version"] = np.asarray(_STATS_VERSION)

        def write(tmp: Path) -> None:
            with tmp.open("wb") as fh:
                np.savez(fh, **arrays)

        atomic_write(path, write)

    @classmethod
    def load(cls, path: Path) -> NormalizationStats:
        """Read a file of :meth:`save` (with ``allow_pickle=False``); an unreadable one is a RunFolderError."""
        names = list(cls.__dataclass_fields__)
        try:
            with np.load(path, allow_pickle=False) as npz:
                data = {key: npz[key] for key in npz.files}
        except FileNotFoundError:
            raise MissingFileError(f"{path} does not exist") from None
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
            raise RunFolderError(f"{path} is not a readable npz file ({err})") from None
        missing = sorted(set(names) - set(data))
        if missing or int(data.get("format_version", -1)) != _STATS_VERSION:
            raise RunFolderError(f"{path} is not a normalisation file of format {_STATS_VERSION} (missing {missing})")
        mean, var = data["obs_mean"], data["obs_var"]
        if mean.ndim != 1 or var.shape != mean.shape or data["ret_mean"].shape != () or data["ret_var"].shape != ():
            raise RunFolderError(f"{path}: the statistics' shapes do not fit together")
        floats = ("obs_count", "ret_count", "clip_obs", "clip_reward", "gamma", "epsilon")
        return cls(
            obs_mean=mean.astype(np.float64),
            obs_var=var.astype(np.float64),
            ret_mean=data["ret_mean"].astype(np.float64),
            ret_var=data["ret_var"].astype(np.float64),
            norm_obs=bool(data["norm_obs"]),
            norm_reward=bool(data["norm_reward"]),
            **{key: float(data[key]) for key in floats},
        )


def convert_vecnormalize_pickle(folder: str | Path) -> Path:
    """Write ``normalization.npz`` beside the ``vecnormalize.pkl`` of an earlier version, in ``folder``.

    This unpickles the file, so it can run code: use it only on files you made. The pickle is left in place.

    :return: the path written.
    """
    import pickle

    folder = Path(folder)
    source = folder / LEGACY_NORMALIZATION
    if not source.exists():
        raise MissingFileError(f"{source} does not exist")
    with source.open("rb") as fh:
        venv = pickle.load(fh)
    if not isinstance(venv, VecNormalize):
        raise RunFolderError(f"{source} holds a {type(venv).__name__}, not a VecNormalize")
    target = folder / NORMALIZATION
    NormalizationStats.from_vecnormalize(venv).save(target)
    return target


# ---------------------------------------------------------------------------------------------------------
# Evaluation history: eval/evaluations.npz and learning_curve.csv, both from one record


@dataclass
class EvaluationHistory:
    """Every evaluation of a run: when (steps and wall-clock seconds) and each episode's return and length."""

    timesteps: list[int] = field(default_factory=list)
    wall_s: list[float] = field(default_factory=list)
    results: list[list[float]] = field(default_factory=list)
    lengths: list[list[int]] = field(default_factory=list)

    def append(self, timesteps: int, wall_s: float, results: list[float], lengths: list[int]) -> None:
        """Record one evaluation."""
        self.timesteps.append(int(timesteps))
        self.wall_s.append(float(wall_s))
        self.results.append([float(r) for r in results])
        self.lengths.append([int(n) for n in lengths])

    def until(self, timesteps: int) -> EvaluationHistory:
        """The evaluations made at ``timesteps`` or before."""
        keep = [i for i, t in enumerate(self.timesteps) if t <= timesteps]
        return EvaluationHistory(
            [self.timesteps[i] for i in keep],
            [self.wall_s[i] for i in keep],
            [self.results[i] for i in keep],
            [self.lengths[i] for i in keep],
        )

    def save(self, run: Path) -> None:
        """Write ``eval/evaluations.npz`` and ``learning_curve.csv`` (atomically each)."""

        def write_npz(tmp: Path) -> None:
            with tmp.open("wb") as fh:
                np.savez(
                    fh,
                    timesteps=np.array(self.timesteps, dtype=np.int64),
                    results=np.array(self.results, dtype=np.float64),
                    ep_lengths=np.array(self.lengths, dtype=np.int64),
                    wall_s=np.array(self.wall_s, dtype=np.float64),
                )

        atomic_write(run / EVALUATIONS, write_npz)
        text = io.StringIO()
        writer = csv.writer(text, lineterminator="\n")
        writer.writerow(CURVE_COLUMNS)
        for t, wall, results in zip(self.timesteps, self.wall_s, self.results, strict=True):
            writer.writerow([t, f"{wall:.2f}", f"{np.mean(results):.6g}", f"{np.std(results):.6g}"])
        _write_text(run / LEARNING_CURVE, text.getvalue())

    @classmethod
    def load(cls, run: Path) -> EvaluationHistory:
        """The history in ``run`` (empty if it has none yet)."""
        path = run / EVALUATIONS
        if not path.exists():
            return cls()
        try:
            with np.load(path, allow_pickle=False) as npz:
                columns = [npz[key].tolist() for key in ("timesteps", "wall_s", "results", "ep_lengths")]
            return cls(*columns)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as err:
            raise RunFolderError(f"{path} is not a readable evaluation history ({err})") from None


def read_learning_curve(run: str | Path) -> dict[str, NDArray[np.float64]]:
    """The columns of ``run``'s ``learning_curve.csv`` (:data:`CURVE_COLUMNS`), each an array in row order."""
    path = Path(run) / LEARNING_CURVE
    if not path.exists():
        raise MissingFileError(f"{run}: {LEARNING_CURVE} is missing")
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    try:
        return {key: np.array([float(row[key]) for row in rows], dtype=np.float64) for key in CURVE_COLUMNS}
    except (KeyError, TypeError, ValueError) as err:
        raise RunFolderError(f"{path} is not a learning curve with the columns {CURVE_COLUMNS} ({err!r})") from None


def learning_curve_returns(run: str | Path) -> list[float]:
    """The mean evaluation returns of ``run``'s ``learning_curve.csv``, in order."""
    return read_learning_curve(run)["mean_eval_return"].tolist()


# ---------------------------------------------------------------------------------------------------------
# run.json, config.yaml, the lock


def read_info(run: Path) -> dict[str, Any]:
    """``run.json`` of a run or model folder."""
    path = run / INFO
    if not path.exists():
        raise MissingFileError(f"{run}: {INFO} is missing")
    try:
        info = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise RunFolderError(f"{path} is not valid JSON ({err})") from None
    if not isinstance(info, dict) or "algorithm" not in info:
        raise RunFolderError(f"{path} does not say the run's algorithm")
    return info


def write_info(run: Path, info: dict[str, Any]) -> None:
    """Replace ``run.json``."""
    _write_text(run / INFO, json.dumps(info, indent=1))


def write_config(run: Path, cfg: TrainConfig) -> None:
    """Replace ``config.yaml`` with the resolved config."""
    _write_text(run / CONFIG, yaml.safe_dump(cfg.raw, sort_keys=False))


def read_config(folder: Path, algorithm: str) -> TrainConfig:
    """The validated ``config.yaml`` of a run or model folder."""
    path = folder / CONFIG
    if not path.exists():
        raise MissingFileError(f"{folder}: {CONFIG} is missing (the config the policy was trained with)")
    return parse_config(read_yaml(path), algorithm)


@contextmanager
def locked(run: Path) -> Iterator[None]:
    """Hold the run folder's lock (``fcntl.flock`` on ``.lock``) for the ``with`` block; another process
    holding it is a :class:`RunLockedError`."""
    path = run / LOCK
    fh = path.open("a+")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.seek(0)
        holder = fh.read().strip() or "another process"
        fh.close()
        raise RunLockedError(f"{run} is in use by process {holder} (it holds {path}); wait for it or stop it") from None
    try:
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        yield
    finally:
        fcntl.flock(fh, fcntl.LOCK_UN)
        fh.close()


# ---------------------------------------------------------------------------------------------------------
# Models: final, best, checkpoints


def _save_model(model: Any, folder: Path, model_name: str, stats_name: str) -> None:
    atomic_write(folder / model_name, model.save)
    venv = model.get_env()
    if isinstance(venv, VecNormalize):
        NormalizationStats.from_vecnormalize(venv).save(folder / stats_name)


def save_final(model: Any, run: Path) -> None:
    """``model.zip`` and ``normalization.npz`` of the finished run."""
    _save_model(model, run, MODEL, NORMALIZATION)


def save_best(model: Any, run: Path, timesteps: int, mean_return: float) -> None:
    """``best/``: the model, its statistics, and ``best.json`` (written last) with its score."""
    folder = run / BEST
    _save_model(model, folder, BEST_MODEL, NORMALIZATION)
    _write_text(folder / BEST_INFO, json.dumps({"timesteps": int(timesteps), "mean_return": float(mean_return)}))


def best_return(run: Path) -> float:
    """The mean evaluation return of the model in ``best/`` (``-inf`` if there is none)."""
    path = run / BEST / BEST_INFO
    if not path.exists():
        return -np.inf
    return float(json.loads(path.read_text())["mean_return"])


@dataclass(frozen=True)
class Checkpoint:
    """Checkpoint ``timesteps`` in ``folder`` (``RUN/checkpoints``)."""

    folder: Path
    timesteps: int

    @property
    def model(self) -> Path:
        return self.folder / f"model_{self.timesteps}.zip"

    @property
    def normalization(self) -> Path:
        return self.folder / f"normalization_{self.timesteps}.npz"

    @property
    def replay_buffer(self) -> Path:
        return self.folder / f"replay_buffer_{self.timesteps}.pkl"

    @property
    def marker(self) -> Path:
        return self.folder / f"checkpoint_{self.timesteps}.json"

    @property
    def wall_s(self) -> float:
        """Training wall-clock seconds when it was written."""
        return float(json.loads(self.marker.read_text())["wall_s"])


def save_checkpoint(model: Any, run: Path, wall_s: float) -> Checkpoint:
    """The model, its statistics and (off-policy) its replay buffer, then the marker that completes them."""
    ckpt = Checkpoint(run / CHECKPOINTS, int(model.num_timesteps))
    _save_model(model, ckpt.folder, ckpt.model.name, ckpt.normalization.name)
    if getattr(model, "replay_buffer", None) is not None:
        atomic_write(ckpt.replay_buffer, model.save_replay_buffer)
    _write_text(ckpt.marker, json.dumps({"timesteps": ckpt.timesteps, "wall_s": float(wall_s)}))
    return ckpt


def checkpoints(run: Path) -> list[Checkpoint]:
    """The complete checkpoints of ``run`` (those with a marker), newest first."""
    folder = run / CHECKPOINTS
    found = [int(m.group(1)) for p in folder.glob("checkpoint_*.json") if (m := _CHECKPOINT.fullmatch(p.name))]
    return [Checkpoint(folder, steps) for steps in sorted(found, reverse=True)]


def load_checkpoint(
    run: Path, algorithm: type, venv: VecEnv, normalize: bool, **load_kwargs: Any
) -> tuple[Any, Checkpoint]:
    """The newest checkpoint of ``run`` that loads, with ``venv`` (wrapped in its statistics if ``normalize``).

    A checkpoint that does not load (a truncated or corrupt file) is logged, its marker renamed to
    ``checkpoint_<N>.json.unreadable`` so that it is not tried again, and the one before it is tried.

    :param algorithm: the SB3 class.
    :param venv: the training environments, not yet normalised.
    :param normalize: whether the run normalises (its checkpoints then hold statistics).
    :param load_kwargs: passed to ``algorithm.load``.
    :return: the model and the checkpoint it came from.
    """
    failures = []
    for ckpt in checkpoints(run):
        try:
            env = NormalizationStats.load(ckpt.normalization).wrap(venv, training=True) if normalize else venv
            model = algorithm.load(ckpt.model, env=env, device="cpu", **load_kwargs)
            if hasattr(model, "replay_buffer"):
                if not ckpt.replay_buffer.exists():
                    raise MissingFileError(f"{ckpt.replay_buffer.name} is missing")
                model.load_replay_buffer(ckpt.replay_buffer)
            if model.num_timesteps != ckpt.timesteps:
                raise RunFolderError(f"the model has {model.num_timesteps} timesteps, not {ckpt.timesteps}")
            return model, ckpt
        except Exception as err:  # any unreadable file: fall back to the checkpoint before
            reason = " ".join(f"{type(err).__name__}: {err}".split())
            failures.append(f"{ckpt.timesteps}: {reason}")
            log.warning("%s: checkpoint %d does not load (%s); trying the one before", run, ckpt.timesteps, reason)
            os.replace(ckpt.marker, ckpt.marker.with_name(ckpt.marker.name + ".unreadable"))
    if not failures:
        raise RunFolderError(f"{run}: no checkpoint to resume from in {run / CHECKPOINTS}")
    raise RunFolderError(f"{run}: no checkpoint loads ({'; '.join(failures)})")


# ---------------------------------------------------------------------------------------------------------
# Model folders


@dataclass(frozen=True)
class ModelFolder:
    """A validated model folder: its algorithm, config and (if it normalises) statistics."""

    path: Path
    algorithm: str
    config: TrainConfig
    normalization: NormalizationStats | None

    @property
    def model(self) -> Path:
        return self.path / MODEL

    @property
    def files(self) -> list[str]:
        """The files that make it up, as :func:`copy_model_folder` copies them."""
        names = [MODEL, CONFIG, INFO, LEARNING_CURVE]
        return names + ([NORMALIZATION] if self.normalization is not None else [])


def read_model_folder(folder: str | Path, algorithm: str | None = None) -> ModelFolder:
    """Check a model folder and read its config and statistics (never its model; see the module's notes).

    :param folder: the folder.
    :param algorithm: "ppo" or "sac"; read from ``run.json`` when not given.
    :raises MissingFileError: naming the file that is missing.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise MissingFileError(f"model folder {folder} does not exist")
    if not (folder / MODEL).exists():
        raise MissingFileError(f"{folder}: {MODEL} is missing (the trained policy)")
    if algorithm is None:
        algorithm = str(read_info(folder)["algorithm"])
    config = read_config(folder, algorithm)
    stats = None
    if config.normalize is not None:
        path = folder / NORMALIZATION
        if not path.exists():
            legacy = folder / LEGACY_NORMALIZATION
            hint = (
                f"; its {LEGACY_NORMALIZATION} (a pickle of an earlier version) is not loaded: convert it once with "
                "agents.runs.convert_vecnormalize_pickle if you trust it"
                if legacy.exists()
                else ""
            )
            raise MissingFileError(
                f"{folder}: {NORMALIZATION} is missing (config.yaml trains with normalize, so the policy "
                f"expects normalised observations){hint}"
            )
        stats = NormalizationStats.load(path)
    return ModelFolder(folder, algorithm, config, stats)


def copy_model_folder(source: ModelFolder, target: Path) -> None:
    """Copy the files of ``source`` into the new folder ``target`` (which must not exist)."""
    target.mkdir(parents=True)
    for name in source.files:
        if not (source.path / name).exists():
            raise MissingFileError(f"{source.path}: {name} is missing")
        shutil.copy2(source.path / name, target / name)
