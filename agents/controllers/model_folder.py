"""The model folder of a trained policy: what it holds, and reading it without running any of its code.

A model folder (``agents/models/ppo``, or any finished run folder of :mod:`agents.workbench.runs`) is
``model.zip`` (the SB3 policy), ``config.yaml`` (the config it was trained with), ``normalization.npz`` when
the config normalises (the frozen observation statistics, plain arrays) and, when the algorithm is not given,
``run.json``; :func:`read_model_folder` refuses one that lacks any of them, naming the file.

What loading trusts: ``normalization.npz`` is read with ``allow_pickle=False`` and ``config.yaml`` with
``yaml.safe_load`` semantics, so neither can run code. ``model.zip`` is loaded by :mod:`agents.controllers.sb3`.
"""

from __future__ import annotations

import json
import shutil
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from agents.config import TrainConfig, parse_config, read_yaml
from agents.errors import MissingFileError, RunFolderError
from agents.files import atomic_write

CONFIG = "config.yaml"
INFO = "run.json"
MODEL = "model.zip"
NORMALIZATION = "normalization.npz"
LEARNING_CURVE = "learning_curve.csv"
LEGACY_NORMALIZATION = "vecnormalize.pkl"  # the pickle of earlier versions: never loaded, only converted
_STATS_VERSION = 1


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


def read_config(folder: Path, algorithm: str) -> TrainConfig:
    """The validated ``config.yaml`` of a run or model folder."""
    path = folder / CONFIG
    if not path.exists():
        raise MissingFileError(f"{folder}: {CONFIG} is missing (the config the policy was trained with)")
    return parse_config(read_yaml(path), algorithm)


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
                "agents.workbench.runs.convert_vecnormalize_pickle if you trust it"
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
