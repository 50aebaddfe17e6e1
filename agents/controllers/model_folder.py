"""The model folder of a trained policy: what it holds, and reading it without running any of its code.

A model folder (``agents/models/ppo``, or any finished run folder of :mod:`agents.workbench.runs`) is
``model.zip`` (the SB3 policy), ``config.yaml`` (the config it was trained with), ``normalization.npz`` when
the config normalises (the frozen observation statistics, plain arrays), ``manifest.json``
(:mod:`agents.controllers.manifest`: the algorithm, the config's hash and every file's SHA-256) and, when the
algorithm is not given, ``run.json``; :func:`read_model_folder` refuses one that lacks any of them, whose files
are not the ones its manifest records, or whose statistics are not valid statistics of its config
(:class:`NormalizationStats`), naming the file.

What loading trusts: nothing. ``normalization.npz`` is read with ``allow_pickle=False``, ``config.yaml`` with
``yaml.safe_load`` semantics and ``manifest.json`` as JSON, so none of them can run code; ``model.zip`` is loaded
by :mod:`agents.controllers.sb3` without unpickling anything.
"""

from __future__ import annotations

import inspect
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
from agents.controllers.manifest import MANIFEST, Manifest
from agents.errors import MissingFileError, RunFolderError
from agents.files import atomic_write

CONFIG = "config.yaml"
INFO = "run.json"
MODEL = "model.zip"
NORMALIZATION = "normalization.npz"
LEARNING_CURVE = "learning_curve.csv"
LEGACY_NORMALIZATION = "vecnormalize.pkl"  # the pickle of earlier versions: never loaded, only converted
#: The files of a model folder that its manifest hashes, in the order they are checked (``run.json`` is the run's
#: journal, rewritten after the final save: see :mod:`agents.controllers.manifest`).
MANIFEST_FILES = (MODEL, CONFIG, NORMALIZATION, LEARNING_CURVE)
_STATS_VERSION = 1
#: The largest observation mean (in observation units; the entries are of order 1 to 10) and variance a
#: statistics file may hold: beyond them the policy would see every observation as about the same.
MAX_ABS_MEAN = 1e6
MAX_VARIANCE = 1e12
#: The ``VecNormalize`` options that change the observations the policy sees: a file must agree with its config.
_ACTING_OPTIONS = ("norm_obs", "clip_obs", "epsilon")


# ---------------------------------------------------------------------------------------------------------
# Normalisation statistics


@dataclass(frozen=True)
class NormalizationStats:
    """The state of a ``VecNormalize`` that matters once training is over, as plain arrays.

    Constructing one (and so :meth:`load`) checks that it can be a ``VecNormalize``'s: finite values, variances in
    (0, :data:`MAX_VARIANCE`], observation means within +/-:data:`MAX_ABS_MEAN`, counts, clips and epsilon > 0,
    gamma in (0, 1]; :func:`read_model_folder` checks ``norm_obs``, ``clip_obs`` and ``epsilon`` against the config.

    Attributes
    ----------
    obs_mean, obs_var, obs_count
        The observations' running statistics (float64).
    ret_mean, ret_var, ret_count
        The discounted returns' running statistics (0-d float64).
    clip_obs, clip_reward, gamma, epsilon, norm_obs, norm_reward
        The ``VecNormalize`` options.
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

    def __post_init__(self) -> None:
        """Refuse statistics that cannot be a ``VecNormalize``'s (:class:`RunFolderError` naming the field, its
        value and what is allowed)."""
        mean, var = np.asarray(self.obs_mean), np.asarray(self.obs_var)
        if mean.ndim != 1 or var.shape != mean.shape or np.shape(self.ret_mean) != () or np.shape(self.ret_var) != ():
            raise RunFolderError(
                f"the statistics' shapes do not fit together: obs_mean {mean.shape}, obs_var {var.shape} (the "
                f"same 1-d shape), ret_mean {np.shape(self.ret_mean)}, ret_var {np.shape(self.ret_var)} (scalars)"
            )
        bound = f"[-{MAX_ABS_MEAN:g}, {MAX_ABS_MEAN:g}]"
        _check_entries("obs_mean", mean, f"a finite number in {bound}", abs(mean) <= MAX_ABS_MEAN)
        _check_entries("obs_var", var, f"a finite number in (0, {MAX_VARIANCE:g}]", (var > 0) & (var <= MAX_VARIANCE))
        ret_mean, ret_var = np.asarray(self.ret_mean), np.asarray(self.ret_var)
        _check_entries("ret_mean", ret_mean, "a finite number", np.ones_like(ret_mean, dtype=bool))
        _check_entries("ret_var", ret_var, "a finite number > 0", ret_var > 0)
        for name in ("obs_count", "ret_count", "clip_obs", "clip_reward", "epsilon"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise RunFolderError(f"{name} = {value!r} must be a finite number > 0")
        if not (isinstance(self.gamma, (int, float)) and 0.0 < self.gamma <= 1.0):
            raise RunFolderError(f"gamma = {self.gamma!r} must be a number in (0, 1]")
        for name in ("norm_obs", "norm_reward"):
            if not isinstance(getattr(self, name), bool):
                raise RunFolderError(f"{name} = {getattr(self, name)!r} must be true or false")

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
        """Read a file of :meth:`save` (with ``allow_pickle=False``); an unreadable or invalid one is a
        :class:`RunFolderError` naming the file and the field."""
        names = list(cls.__dataclass_fields__)
        try:
            with np.load(path, allow_pickle=False) as npz:
                data = {key: npz[key] for key in npz.files}
        except FileNotFoundError:
            raise MissingFileError(f"{path} does not exist") from None
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as err:
            raise RunFolderError(f"{path} is not a readable npz file ({err})") from None
        missing = sorted(set(names) - set(data))
        version = data.get("format_version")
        if missing or version is None or version.shape != () or int(version) != _STATS_VERSION:
            raise RunFolderError(f"{path} is not a normalisation file of format {_STATS_VERSION} (missing {missing})")
        arrays = ("obs_mean", "obs_var", "ret_mean", "ret_var")
        scalars = [name for name in names if name not in arrays]
        for name in names:
            kinds = "b" if name.startswith("norm_") else "biuf"
            if data[name].dtype.kind not in kinds or (name in scalars and data[name].shape != ()):
                what = "a boolean" if name.startswith("norm_") else "a number" if name in scalars else "numbers"
                raise RunFolderError(
                    f"{path}: {name} is an array of dtype {data[name].dtype} and shape {data[name].shape}, not {what}"
                )
        try:
            return cls(
                **{name: data[name].astype(np.float64) for name in arrays},
                **{name: bool(data[name]) if name.startswith("norm_") else float(data[name]) for name in scalars},
            )
        except RunFolderError as err:
            raise RunFolderError(f"{path}: {err}") from None


def _check_entries(name: str, values: NDArray, allowed: str, ok: NDArray[np.bool_]) -> None:
    """A :class:`RunFolderError` naming the first entry of ``values`` that is not finite or not ``ok``."""
    bad = ~(np.isfinite(values) & ok)
    if np.any(bad):
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        where = f"{name}[{', '.join(map(str, index))}]" if index else name
        raise RunFolderError(f"{where} = {float(values[index])!r} must be {allowed}")


def convert_vecnormalize_pickle(folder: str | Path) -> Path:
    """Write ``normalization.npz`` beside the ``vecnormalize.pkl`` of an earlier version, in ``folder``.

    This unpickles the file, so it can run code: use it only on files you made. The pickle is left in place.

    Parameters
    ----------
    folder
        The folder holding ``vecnormalize.pkl``; ``normalization.npz`` is written there.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    MissingFileError
        If ``folder`` holds no ``vecnormalize.pkl``.
    RunFolderError
        If the pickle holds no ``VecNormalize``, or its statistics are not valid ones (:class:`NormalizationStats`).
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
    except UnicodeDecodeError:
        raise RunFolderError(f"{path} is not UTF-8 text") from None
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
    """A validated model folder: its algorithm, config, (if it normalises) statistics and manifest."""

    path: Path
    algorithm: str
    config: TrainConfig
    normalization: NormalizationStats | None
    manifest: Manifest

    @property
    def model(self) -> Path:
        return self.path / MODEL

    @property
    def files(self) -> list[str]:
        """The files that make it up, as :func:`copy_model_folder` copies them."""
        names = [MODEL, CONFIG, INFO, LEARNING_CURVE, MANIFEST]
        return names + ([NORMALIZATION] if self.normalization is not None else [])


def _vecnormalize_default(option: str) -> Any:
    return inspect.signature(VecNormalize.__init__).parameters[option].default


def _read_contents(folder: Path, algorithm: str | None) -> tuple[str, TrainConfig, NormalizationStats | None]:
    """The algorithm, config and statistics of a model folder, each checked (its manifest is not)."""
    if not folder.is_dir():
        raise MissingFileError(f"model folder {folder} does not exist")
    if not (folder / MODEL).exists():
        raise MissingFileError(f"{folder}: {MODEL} is missing (the trained policy)")
    if algorithm is None:
        algorithm = str(read_info(folder)["algorithm"])
    config = read_config(folder, algorithm)
    if config.normalize is None:
        return algorithm, config, None
    path = folder / NORMALIZATION
    if not path.exists():
        legacy = folder / LEGACY_NORMALIZATION
        hint = (
            f"; its {LEGACY_NORMALIZATION} (a pickle of an earlier version) is not loaded: convert it once with "
            "agents.controllers.model_folder.convert_vecnormalize_pickle if you trust it"
            if legacy.exists()
            else ""
        )
        raise MissingFileError(
            f"{folder}: {NORMALIZATION} is missing (config.yaml trains with normalize, so the policy "
            f"expects normalised observations){hint}"
        )
    stats = NormalizationStats.load(path)
    for option in _ACTING_OPTIONS:
        expected = config.normalize.get(option, _vecnormalize_default(option))
        if getattr(stats, option) != expected:
            given = "given" if option in config.normalize else "VecNormalize's default"
            raise RunFolderError(
                f"{path}: {option} = {getattr(stats, option)!r}, but {folder / CONFIG} trains with normalize.{option} "
                f"= {expected!r} ({given}): these are not the statistics the policy was trained with"
            )
    return algorithm, config, stats


def _manifest_names(config: TrainConfig) -> list[str]:
    """The files a manifest must vouch for: the policy, its config and (if it normalises) its statistics."""
    return [MODEL, CONFIG] + ([NORMALIZATION] if config.normalize is not None else [])


def read_model_folder(folder: str | Path, algorithm: str | None = None) -> ModelFolder:
    """Check a model folder and read its config, statistics and manifest (never its model; see the module's notes).

    Parameters
    ----------
    folder
        The folder.
    algorithm
        One of :data:`agents.config.ALGORITHMS`; read from ``run.json`` when not given.

    Returns
    -------
    ModelFolder
        The folder's algorithm, config, statistics (None if it does not normalise) and manifest.

    Raises
    ------
    MissingFileError
        Naming the file that is missing (``manifest.json`` too, with how to write one).
    RunFolderError
        Naming the file that is invalid or not the one its manifest records.
    """
    folder = Path(folder)
    algorithm, config, stats = _read_contents(folder, algorithm)
    manifest = Manifest.read(folder)
    manifest.check(folder, algorithm, config.raw, _manifest_names(config), MANIFEST_FILES)
    return ModelFolder(folder, algorithm, config, stats, manifest)


def write_manifest(folder: str | Path, algorithm: str | None = None) -> Path:
    """Trust the model folder ``folder`` as it is now: (re)write its ``manifest.json``.

    The folder must be complete and its config and statistics valid (as :func:`read_model_folder` checks them);
    its ``model.zip`` is hashed, not loaded. Training's final save and ``atmotether ship`` call this; call it
    yourself only for a folder you trust (one trained before manifests existed, or one you changed on purpose).

    Parameters
    ----------
    folder
        The model folder.
    algorithm
        Its algorithm; read from ``run.json`` when not given.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    MissingFileError
        Naming the file of the folder that is missing.
    RunFolderError
        Naming the file that is invalid.
    """
    folder = Path(folder)
    algorithm, config, _ = _read_contents(folder, algorithm)
    names = [name for name in MANIFEST_FILES if name in _manifest_names(config) or (folder / name).is_file()]
    return Manifest.build(folder, algorithm, config.raw, names).write(folder)


def copy_model_folder(source: ModelFolder, target: Path, skip: tuple[str, ...] = ()) -> None:
    """Copy the files of ``source`` into the new folder ``target`` (which must not exist), but those named in
    ``skip`` (which the caller provides)."""
    target.mkdir(parents=True)
    for name in (name for name in source.files if name not in skip):
        if not (source.path / name).exists():
            raise MissingFileError(f"{source.path}: {name} is missing")
        shutil.copy2(source.path / name, target / name)
