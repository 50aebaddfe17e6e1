"""The run folder of a training run: written and read here only (a finished run folder is also a model
folder, :mod:`agents.controllers.model_folder`).

A run folder (``runs/ppo_s1``, made by :mod:`agents.workbench.training`)::

    .lock                   held (fcntl.flock) by the process training in the folder; holds its pid
    config.yaml             the resolved config (agents/config.py)
    run.json                algorithm, seed, settings, budget, steps done, wall time, git commit, versions,
                            command (and one entry per resume)
    model.zip               the final SB3 model
    normalization.npz       its VecNormalize statistics, as plain arrays (when the config normalises)
    manifest.json           written with the final model: the algorithm, the config's hash, each file's SHA-256
                            (agents/controllers/manifest.py)
    learning_curve.csv      timesteps, wall_s, mean_eval_return, std_eval_return: one row per evaluation
    eval/evaluations.npz    every evaluation: SB3's keys (timesteps, results, ep_lengths) and wall_s
    best/                   the best evaluation's model as a model folder (model.zip, normalization.npz,
                            config.yaml, run.json, manifest.json) and best.json (its timesteps, mean return);
                            runs of earlier versions kept best_model.zip there instead
    checkpoints/            model_<N>.zip, normalization_<N>.npz, replay_buffer_<N>.pkl (off-policy), and
                            checkpoint_<N>.json, written last, which marks checkpoint N complete
    tb/                     TensorBoard logs

Every file is replaced atomically (written beside, then renamed), so a reader never sees half of one.

Resuming trusts the run folder: :func:`load_checkpoint` loads a checkpoint with SB3's own ``load``, which
unpickles parts of ``model_<N>.zip`` (the training state: the last observations, the schedules), and a
checkpoint's replay buffer is a pickle (SB3's format), so resume only your own runs. Loading a finished run as
a model folder to act (``atmotether evaluate``, ``ship``) unpickles nothing (:mod:`agents.controllers.sb3`).
"""

from __future__ import annotations

import csv
import fcntl
import io
import json
import logging
import os
import re
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from agents.config import ALGORITHMS, TrainConfig, algorithm_class
from agents.controllers.model_folder import (
    CONFIG,
    INFO,
    LEARNING_CURVE,
    MODEL,
    NORMALIZATION,
    NormalizationStats,
    write_manifest,
)
from agents.errors import MissingFileError, RunFolderError, RunLockedError
from agents.files import atomic_write, write_text

log = logging.getLogger(__name__)

LOCK = ".lock"
EVALUATIONS = Path("eval") / "evaluations.npz"
BEST = "best"
BEST_INFO = "best.json"
CHECKPOINTS = "checkpoints"
TENSORBOARD = "tb"
CURVE_COLUMNS = ("timesteps", "wall_s", "mean_eval_return", "std_eval_return")
_CHECKPOINT = re.compile(r"checkpoint_(\d+)\.json")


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
        write_text(run / LEARNING_CURVE, text.getvalue())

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
    try:
        with path.open() as fh:
            rows = list(csv.DictReader(fh))
        return {key: np.array([float(row[key]) for row in rows], dtype=np.float64) for key in CURVE_COLUMNS}
    except (KeyError, TypeError, ValueError, csv.Error) as err:  # UnicodeDecodeError is a ValueError
        raise RunFolderError(f"{path} is not a learning curve with the columns {CURVE_COLUMNS} ({err!r})") from None


def learning_curve_returns(run: str | Path) -> list[float]:
    """The mean evaluation returns of ``run``'s ``learning_curve.csv``, in order."""
    return read_learning_curve(run)["mean_eval_return"].tolist()


# ---------------------------------------------------------------------------------------------------------
# run.json, config.yaml, the lock


def write_info(run: Path, info: dict[str, Any]) -> None:
    """Replace ``run.json``."""
    write_text(run / INFO, json.dumps(info, indent=1))


def write_config(run: Path, cfg: TrainConfig) -> None:
    """Replace ``config.yaml`` with the resolved config."""
    write_text(run / CONFIG, yaml.safe_dump(cfg.raw, sort_keys=False))


@contextmanager
def locked(run: Path) -> Iterator[None]:
    """Hold the run folder's lock (``fcntl.flock`` on ``.lock``) for the ``with`` block.

    Parameters
    ----------
    run
        A run folder: one that holds ``run.json`` (or a ``.lock`` already), or an empty one that a new run is
        about to fill.

    Raises
    ------
    RunLockedError
        If another process holds the lock.
    RunFolderError
        If ``run`` is not a folder, or holds files but no ``run.json``: it is not a run, and it is left as it was
        (no ``.lock`` is made in it).
    """
    path = run / LOCK
    if not run.is_dir():
        what = "is a file" if run.exists() else "does not exist"
        raise RunFolderError(f"{run} is not a run folder: it {what}")
    if not path.exists() and not (run / INFO).exists() and any(run.iterdir()):
        raise RunFolderError(f"{run} is not a run folder: it holds no {INFO}")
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


def _algorithm_name(model: Any) -> str:
    """The name (:data:`agents.config.ALGORITHMS`) of ``model``'s algorithm."""
    for name in ALGORITHMS:
        if type(model) is algorithm_class(name):
            return name
    raise TypeError(f"model = {type(model).__name__} is not a model of one of {ALGORITHMS}")


def _save_model(model: Any, folder: Path, model_name: str, stats_name: str) -> None:
    atomic_write(folder / model_name, model.save)
    venv = model.get_env()
    if isinstance(venv, VecNormalize):
        NormalizationStats.from_vecnormalize(venv).save(folder / stats_name)


def save_final(model: Any, run: Path) -> None:
    """``model.zip`` and ``normalization.npz`` of the finished run, then its ``manifest.json``
    (:func:`agents.controllers.model_folder.write_manifest`: the run folder is now a model folder)."""
    _save_model(model, run, MODEL, NORMALIZATION)
    write_manifest(run, _algorithm_name(model))


def save_best(model: Any, run: Path, timesteps: int, mean_return: float) -> None:
    """``best/``: the model, its statistics, the run's config and ``run.json``, its manifest, and ``best.json``
    (written last) with its score: a model folder of its own, which ``atmotether evaluate --agents
    best=RUN/best`` plays as the final model is played."""
    folder = run / BEST
    _save_model(model, folder, MODEL, NORMALIZATION)
    for name in (CONFIG, INFO):
        write_text(folder / name, (run / name).read_text())
    write_manifest(folder, _algorithm_name(model))
    write_text(folder / BEST_INFO, json.dumps({"timesteps": int(timesteps), "mean_return": float(mean_return)}))


def _read_json(path: Path, key: str) -> Any:
    """``key`` of the JSON object in ``path``; a file that is not one is a :class:`RunFolderError` naming it."""
    try:
        return json.loads(path.read_text())[key]
    except (ValueError, KeyError, TypeError) as err:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise RunFolderError(f"{path} is not a JSON object with {key!r} ({type(err).__name__}: {err})") from None


#: The curriculum's promotions (:mod:`agents.workbench.curriculum`): ``{"promotions": [{"stage", "timesteps",
#: "wall_s"}, ...]}``, one entry per stage reached after the first.
CURRICULUM = "curriculum.json"


def read_promotions(run: Path) -> list[dict[str, Any]]:
    """The curriculum's promotions recorded in ``run`` (none if it has no curriculum file yet)."""
    path = run / CURRICULUM
    if not path.exists():
        return []
    promotions = _read_json(path, "promotions")
    if not isinstance(promotions, list) or not all(isinstance(p, dict) and "timesteps" in p for p in promotions):
        raise RunFolderError(f"{path}: 'promotions' must be a list of objects with 'timesteps'")
    return promotions


def write_promotions(run: Path, promotions: list[dict[str, Any]]) -> None:
    """Replace the curriculum file of ``run``."""
    write_text(run / CURRICULUM, json.dumps({"promotions": promotions}, indent=1))


def best_timesteps(run: Path) -> int:
    """The training step at which the model in ``best/`` was saved (``best/best.json``)."""
    return int(_read_json(run / BEST / BEST_INFO, "timesteps"))


def best_return(run: Path) -> float:
    """The mean evaluation return of the model in ``best/`` (``-inf`` if there is none)."""
    path = run / BEST / BEST_INFO
    if not path.exists():
        return -np.inf
    return float(_read_json(path, "mean_return"))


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
        return float(_read_json(self.marker, "wall_s"))


def save_checkpoint(model: Any, run: Path, wall_s: float) -> Checkpoint:
    """The model, its statistics and (off-policy) its replay buffer, then the marker that completes them."""
    ckpt = Checkpoint(run / CHECKPOINTS, int(model.num_timesteps))
    _save_model(model, ckpt.folder, ckpt.model.name, ckpt.normalization.name)
    if getattr(model, "replay_buffer", None) is not None:
        atomic_write(ckpt.replay_buffer, model.save_replay_buffer)
    write_text(ckpt.marker, json.dumps({"timesteps": ckpt.timesteps, "wall_s": float(wall_s)}))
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

    Parameters
    ----------
    run
        The run folder.
    algorithm
        The SB3 class.
    venv
        The training environments, not yet normalised.
    normalize
        Whether the run normalises (its checkpoints then hold statistics).
    **load_kwargs
        Passed to ``algorithm.load``.

    Returns
    -------
    tuple[Any, Checkpoint]
        The model and the checkpoint it came from.

    Raises
    ------
    RunFolderError
        If ``run`` has no checkpoint, or none of them loads (naming each and why).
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
