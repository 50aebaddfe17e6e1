"""Trained Stable-Baselines3 policies behind the same ``predict`` as the LQR agent.

A model folder (:mod:`agents.controllers.model_folder`) holds ``model.zip`` (the SB3 policy), ``config.yaml``
(the config it was trained with), ``normalization.npz`` if that config normalises (the frozen observation
statistics, plain arrays) and ``manifest.json`` (what the folder is); ``agents/models/ppo`` and
``agents/models/sac`` are the shipped ones, and every finished run folder of ``atmotether train`` is one too. A
folder that lacks one of them, or whose files are not the ones its manifest records, is refused with an error
naming the file: without them the policy would act as a different controller. The agent normalises
observations with the statistics, then asks the policy for its deterministic action.

If the policy was trained with a slew limit (``action_rate_limit_per_s`` in its config's ``env_kwargs``),
the agent applies the same limit to its own commands, against the previous lambda in the observation, as
the LQR agent does: the limit is part of the controller the policy learned to be, so it goes wherever the
policy goes, whatever environment evaluates it.

Loading runs no code of the folder's. SB3's own ``load`` unpickles (with ``cloudpickle``) every entry of the
archive's ``data`` that it stored so (the policy class, the spaces, the schedules, ...), so a crafted
``model.zip`` could run anything. :func:`load_sb3_model` reads the archive itself: every such entry must be one
it knows (:func:`supplied_objects`), and is rebuilt from the algorithm, the validated config and the
environment's observation contract and handed to SB3 as ``custom_objects``, which SB3 then never unpickles; an
entry it does not know (a newer SB3, or a file that is not a plain SB3 model) is refused, naming it. The weights
are tensors read with ``torch.load(weights_only=True)``. Resuming training is another matter: it loads your own
checkpoints with SB3's ``load`` and their replay buffers are pickles (:mod:`agents.workbench.runs`).
"""

from __future__ import annotations

import inspect
import io
import json
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.config import POLICIES, TrainConfig, algorithm_class
from agents.controllers.manifest import bytes_sha256
from agents.controllers.model_folder import MODEL, read_model_folder
from agents.errors import RunFolderError
from tether_env.envs.atmotether import AtmoTetherConfig
from tether_env.envs.observation import action_space, observation_space, slew_limited

#: The key SB3 marks a cloudpickled entry of ``data`` with (``stable_baselines3.common.save_util``).
SERIALIZED = ":serialized:"
#: Entries of SB3's ``data`` that only training uses, and that ``_setup_model`` or ``learn`` rebuild when None.
_TRAINING_STATE = (
    "_last_obs",
    "_last_episode_starts",
    "_last_original_obs",
    "_last_lstm_states",
    "ep_info_buffer",
    "ep_success_buffer",
    "action_noise",
    "rollout_buffer_class",
    "replay_buffer_class",
)
_OFF_POLICY = ("sac", "tqc")


def _constructor_value(config: TrainConfig, key: str) -> Any:
    """The config's value of the algorithm's keyword ``key``, or the constructor's default."""
    if key in config.hyperparams:
        return config.hyperparams[key]
    parameter = inspect.signature(algorithm_class(config.algorithm).__init__).parameters.get(key)
    return None if parameter is None else parameter.default


def _initial_value(value: Any) -> float | None:
    """A schedule of the config (a number or ``lin_<x>``) as its initial value; None stays None."""
    if value is None:
        return None
    return float(value[4:]) if isinstance(value, str) else float(value)


def _constant(value: float) -> Callable[[float], float]:
    def schedule(progress_remaining: float) -> float:
        return value

    return schedule


def policy_kwargs(config: TrainConfig) -> dict[str, Any]:
    """The policy keywords a model of ``config`` was built with: the config's (activations as torch classes),
    and ``use_sde`` where the algorithm adds it (SAC, TQC)."""
    kwargs = dict(config.algorithm_kwargs()["policy_kwargs"])
    if config.algorithm in _OFF_POLICY:
        kwargs["use_sde"] = bool(_constructor_value(config, "use_sde"))
    return kwargs


def supplied_objects(config: TrainConfig) -> dict[str, Any]:
    """What :func:`load_sb3_model` hands SB3 as ``custom_objects`` in place of every entry of ``data`` that SB3
    would unpickle: the policy class from the algorithm and the config's policy name, the keywords from the
    config, the spaces from the observation contract, the schedules as constants (their initial values: a loaded
    model acts; training goes on from checkpoints), SAC's and TQC's ``train_freq`` and ``target_entropy`` from
    the config, and the training-only state as None."""
    cls = algorithm_class(config.algorithm)
    learning_rate = _initial_value(_constructor_value(config, "learning_rate"))
    out: dict[str, Any] = {
        "policy_class": cls.policy_aliases[POLICIES[config.algorithm]],
        "policy_kwargs": policy_kwargs(config),
        "observation_space": observation_space(),
        "action_space": action_space(),
        "learning_rate": learning_rate,
        "lr_schedule": _constant(learning_rate),
        **dict.fromkeys(_TRAINING_STATE),
    }
    for key in ("clip_range", "clip_range_vf"):  # PPO's and RecurrentPPO's
        if key in inspect.signature(cls.__init__).parameters:
            out[key] = _initial_value(_constructor_value(config, key))
    if config.algorithm in _OFF_POLICY:
        freq = _constructor_value(config, "train_freq")
        out["train_freq"] = tuple(freq) if isinstance(freq, (list, tuple)) else int(freq)
        entropy = _constructor_value(config, "target_entropy")  # "auto": -(action dimensions), as SAC and TQC set it
        out["target_entropy"] = -float(np.prod(action_space().shape)) if entropy == "auto" else float(entropy)
    return out


def _described(entry: Any) -> dict[str, Any] | None:
    """What SB3 wrote beside a pickled entry for humans (its first-level attributes), or a plain entry itself."""
    if isinstance(entry, dict):
        return {k: v for k, v in entry.items() if not k.startswith(":") and k != "device"}
    return None


def _description(value: Any) -> Any:
    """``value`` as SB3's ``data_to_json`` describes it: itself if it is JSON, else its ``str``."""
    try:
        json.dumps(value)
    except TypeError:
        return str(value)
    return value


def _check_space(source: Path, key: str, entry: Any, space: Any) -> None:
    described = _described(entry) or {}
    shape, dtype = described.get("_shape"), described.get("dtype")
    if shape is None or dtype is None:
        raise RunFolderError(f"{source}: data.{key} does not say its shape and dtype: not a model of AtmoTether-v0")
    if tuple(shape) != space.shape or str(dtype) != str(space.dtype):
        raise RunFolderError(
            f"{source}: data.{key} is of shape {tuple(shape)} and dtype {dtype}; AtmoTether-v0's is of shape "
            f"{space.shape} and dtype {space.dtype}"
        )
    for bound in ("low", "high"):
        text = described.get(bound)
        try:
            values = np.array(str(text).strip("[]").split(), dtype=np.float64)
        except ValueError:
            continue  # an abbreviated or unusual print: the shape and the weights' shapes still have to fit
        if values.shape == space.shape and not np.array_equal(values, getattr(space, bound)):
            raise RunFolderError(f"{source}: data.{key}.{bound} = {text}; AtmoTether-v0's is {getattr(space, bound)}")


def load_sb3_model(blob: bytes, source: Path, config: TrainConfig) -> Any:
    """The SB3 model in the bytes ``blob`` of ``source`` (a ``model.zip``) of ``config``'s algorithm, loaded
    without unpickling anything (see the module's notes).

    Parameters
    ----------
    blob
        The archive's bytes (read once, so that what is checked is what is loaded).
    source
        Where they came from, for the messages.
    config
        The validated config the model was trained with.

    Returns
    -------
    Any
        The model, an instance of ``config``'s SB3 algorithm class, on the CPU.

    Raises
    ------
    RunFolderError
        Naming the file and the entry that is not what a model of ``config`` holds.
    """
    import torch

    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as archive:
            names = archive.namelist()
            if "data" not in names:
                raise RunFolderError(f"{source} has no 'data' entry: not a Stable-Baselines3 model")
            data = json.loads(archive.read("data").decode())
            for name in names:
                if name.endswith(".pth"):
                    try:
                        torch.load(io.BytesIO(archive.read(name)), map_location="cpu", weights_only=True)
                    except Exception as err:  # an entry that is not plain tensors: whatever torch raises
                        raise RunFolderError(
                            f"{source}: entry {name} is not plain tensors ({type(err).__name__}: {err})"
                        ) from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError) as err:
        raise RunFolderError(f"{source} is not a readable zip archive ({err})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise RunFolderError(f"{source}: its 'data' entry is not JSON ({err})") from None
    if not isinstance(data, dict):
        raise RunFolderError(f"{source}: its 'data' entry is a {type(data).__name__}, not a mapping")
    supplied = supplied_objects(config)
    pickled = sorted(k for k, v in data.items() if isinstance(v, dict) and SERIALIZED in v)
    unknown = [k for k in pickled if k not in supplied]
    if unknown:
        raise RunFolderError(
            f"{source}: data entries {unknown} are pickled objects that this loader does not rebuild, and it "
            f"never unpickles (a Stable-Baselines3 version newer than the loader, or not a plain model); known: "
            f"{sorted(supplied)}"
        )
    for key in ("observation_space", "action_space"):
        _check_space(source, key, data.get(key), supplied[key])
    stored = _described(data.get("policy_kwargs"))
    expected = {k: _description(v) for k, v in supplied["policy_kwargs"].items()}
    if stored is not None and stored != expected:
        raise RunFolderError(
            f"{source}: the model was built with policy_kwargs {stored}, but its config.yaml gives {expected}: "
            "not the config it was trained with"
        )
    try:
        model = algorithm_class(config.algorithm).load(io.BytesIO(blob), device="cpu", custom_objects=supplied)
    except Exception as err:  # a truncated or foreign file: whatever SB3 raises, name the file
        reason = " ".join(f"{type(err).__name__}: {err}".split())
        raise RunFolderError(f"{source} does not load as a {config.algorithm} model ({reason})") from err
    policy, space = supplied["policy_class"], supplied["observation_space"]
    if not isinstance(model.policy, policy) or model.observation_space != space:
        raise RunFolderError(f"{source}: the loaded model is not a {config.algorithm} policy of AtmoTether-v0")
    return model


def policy_max_step(config: TrainConfig) -> float | None:
    """The largest change of lambda per control period that a policy trained with ``config`` keeps (its
    ``env_kwargs``' slew limit times the control period), or None if it was trained without one."""
    rate = config.env_kwargs.get("action_rate_limit_per_s")
    if rate is None:
        return None
    period = config.env_kwargs.get("control_period_s", AtmoTetherConfig.control_period_s)
    return float(rate) * float(period)


def model_inputs(model: Any, observation: NDArray) -> NDArray[np.float32]:
    """Raw observations (..., 10) as the policy of ``model`` sees them: normalised with the current statistics
    of its VecNormalize, if it has one."""
    venv = model.get_vec_normalize_env()
    if venv is None:
        return np.asarray(observation, dtype=np.float32)
    return np.asarray(venv.normalize_obs(np.asarray(observation, dtype=np.float64)), dtype=np.float32)


class LivePolicyAgent:
    """A model in memory (one being trained) behind the same ``predict`` as :class:`SB3Agent`: the observations
    normalised with the model's current VecNormalize statistics, the slew limit of its config kept.

    Parameters
    ----------
    model
        An SB3 model; its ``get_vec_normalize_env()`` (or None) normalises the observations.
    config
        The config it is trained with.
    """

    def __init__(self, model: Any, config: TrainConfig) -> None:
        self.model, self.config = model, config
        self.max_step = policy_max_step(config)
        self.observation_space = observation_space()
        self.action_space = action_space()

    def normalize(self, observation: NDArray) -> NDArray[np.float32]:
        """The observation as the policy sees it now."""
        return model_inputs(self.model, observation)

    def predict_raw(
        self, observation: NDArray, state: Any = None, episode_start: NDArray | None = None, deterministic: bool = True
    ) -> tuple[NDArray[np.float32], Any]:
        """The policy's own actions on raw observations, before any slew limit."""
        action, state = self.model.predict(
            self.normalize(observation), state=state, episode_start=episode_start, deterministic=deterministic
        )
        return np.asarray(action, dtype=np.float32), state

    def predict(
        self,
        observation: NDArray,
        state: Any = None,
        episode_start: NDArray | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float32], Any]:
        """SB3's ``predict`` on raw observations, slew-limited if the config is."""
        action, state = self.predict_raw(observation, state, episode_start, deterministic)
        if self.max_step is not None:
            return slew_limited(action, observation, self.max_step), state
        return action, state

    def command(self, observation: NDArray) -> NDArray[np.float32]:
        """The policy's deterministic lambda command before any slew limit, (..., 1)."""
        return self.predict_raw(observation, deterministic=True)[0]


class SB3Agent(LivePolicyAgent):
    """A trained policy and its observation normalisation.

    Parameters
    ----------
    model_dir
        A model folder: ``model.zip``, ``config.yaml``, ``normalization.npz`` if the config normalises,
        ``manifest.json``, and ``run.json`` unless ``algorithm`` is given.
    algorithm
        One of :data:`agents.config.ALGORITHMS`; read from the folder's ``run.json`` when not given.

    Raises
    ------
    MissingFileError
        Naming the file of the folder that is missing (:func:`agents.controllers.model_folder.read_model_folder`).
    RunFolderError
        Naming the file that is invalid, not the one its manifest records, or changed while it was loaded.
    """

    def __init__(self, model_dir: str | Path, algorithm: str | None = None) -> None:
        folder = read_model_folder(model_dir, algorithm)
        self.algorithm = folder.algorithm
        self.config = folder.config
        self.stats = folder.normalization
        blob = folder.model.read_bytes()
        if bytes_sha256(blob) != folder.manifest.files[MODEL]:  # changed since read_model_folder checked it
            raise RunFolderError(f"{folder.model} changed while it was being loaded; load it again")
        self.model = load_sb3_model(blob, folder.model, folder.config)
        self.observation_space = self.model.observation_space
        self.action_space = self.model.action_space
        if self.stats is not None and self.stats.obs_mean.shape != self.observation_space.shape:
            raise RunFolderError(
                f"{folder.path}: the statistics' shape {self.stats.obs_mean.shape} does not fit the policy's "
                f"observations {self.observation_space.shape}"
            )
        self.max_step = policy_max_step(folder.config)

    def normalize(self, observation: NDArray) -> NDArray[np.float32]:
        """The observation as the policy saw it in training."""
        if self.stats is None:
            return np.asarray(observation, dtype=np.float32)
        return self.stats.normalize_obs(observation)


def load_policy_agent(model_dir: str | Path, env: Any, algorithm: str | None = None) -> Any:
    """The agent of a model folder on ``env``: an :class:`SB3Agent`, or for a residual policy (its config
    wraps :class:`agents.controllers.residual.ResidualLQR`) a :class:`agents.controllers.residual.ResidualAgent` on
    the LQR agent
    designed from ``env``."""
    agent = SB3Agent(model_dir, algorithm)
    scale = agent.config.residual_scale
    if scale is None:
        return agent
    from agents.controllers.residual import ResidualAgent

    return ResidualAgent(agent, env, scale)
