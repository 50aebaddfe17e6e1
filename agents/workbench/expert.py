"""Expert initialisation of a training run on the reference LQR: the pieces a config's ``expert_init`` turns on.

Learning to hold the tether from scratch takes millions of steps on a plateau (see ``docs/training.md``), yet
the reference controller is known and cheap to query. These pieces start a policy from it and keep it there
until reinforcement learning has found something better (the options are :class:`agents.config.ExpertConfig`):

| piece                     | what it does                                                                 |
|---------------------------|------------------------------------------------------------------------------|
| expert states             | the LQR, with Gaussian noise on its command, drives the training envs         |
| frozen normalisation      | the observation statistics fitted on those states and never updated again     |
| behaviour cloning         | the policy's deterministic action regressed on the LQR's command (MSE)        |
| DAgger                    | the cloned policy drives; its states labelled by the LQR; fitted again on all |
| buffer prefill (SAC, TQC) | the expert's transitions put in the replay buffer                             |
| critic warm-up            | the first steps train with the actor frozen: only the critic learns           |
| cloning term              | after each rollout, steps of the cloning loss with a weight that anneals to 0 |

The labels are always the LQR's *command* (:meth:`~agents.controllers.lqr.LQRAgent.command`, before its slew
limit) on the state the learner saw: the environment applies the config's slew limit to whatever the policy
commands, so a policy whose action equals the command acts as the LQR does. A residual policy is not cloned: its
zero correction is the LQR already (:func:`agents.controllers.residual.zero_initial_correction`).

Everything here is plain torch on the SB3 policy (the ``imitation`` package pins older gymnasium and SB3), on one
thread, seeded from the run's seed.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from agents.config import TrainConfig
from agents.controllers.lqr import LQRAgent
from agents.controllers.registry import agent_spec
from agents.controllers.sb3 import model_inputs
from agents.files import atomic_write

log = logging.getLogger(__name__)

#: The expert's environments never share seeds with the training or the evaluation ones.
EXPERT_SEED_OFFSET = 2_000_003
#: The expert dataset in a run folder (raw observations and the LQR's labels), for the cloning term on resume.
DATASET = "expert/dataset.npz"
#: Share of the cloning dataset held out to measure the fit.
VALIDATION_SHARE = 0.1


@dataclass
class ExpertDataset:
    """States and the expert's labels for them.

    Attributes
    ----------
    observations
        Raw observations, (n, 10), float64.
    labels
        The LQR's command on each, (n, 1), float32, in [-1, 1].
    """

    observations: NDArray[np.float64]
    labels: NDArray[np.float32]

    def __len__(self) -> int:
        return len(self.observations)

    def extended(self, other: ExpertDataset) -> ExpertDataset:
        """This dataset and ``other``'s rows after it (DAgger's aggregation)."""
        return ExpertDataset(
            np.concatenate([self.observations, other.observations]), np.concatenate([self.labels, other.labels])
        )

    def save(self, path: Path) -> None:
        """Write the dataset to ``path`` (``.npz``, atomically)."""

        def write(tmp: Path) -> None:
            with tmp.open("wb") as fh:
                np.savez(fh, observations=self.observations, labels=self.labels)

        atomic_write(path, write)

    @classmethod
    def load(cls, path: Path) -> ExpertDataset:
        """The dataset written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as npz:
            return cls(npz["observations"].astype(np.float64), npz["labels"].astype(np.float32))


class FrozenRunningMeanStd(RunningMeanStd):
    """Observation statistics that ``VecNormalize`` can no longer update: ``update`` leaves them as they are."""

    def update(self, arr: NDArray) -> None:
        return None


def freeze_observation_statistics(venv: VecNormalize, observations: NDArray | None = None) -> None:
    """Replace ``venv``'s observation statistics by frozen ones: fitted on ``observations`` (n, 10) if given,
    else its current ones. The reward statistics keep updating (they scale the critic's targets, not the
    policy's inputs)."""
    shape = venv.observation_space.shape
    current = venv.obs_rms
    if observations is not None:
        current = RunningMeanStd(shape=shape)
        current.update(np.asarray(observations, dtype=np.float64))
    frozen = FrozenRunningMeanStd(shape=shape)
    frozen.mean, frozen.var, frozen.count = current.mean.copy(), current.var.copy(), current.count
    venv.obs_rms = frozen


def observation_statistics_frozen(venv: VecEnv | None) -> bool:
    """Whether ``venv`` is a ``VecNormalize`` whose observation statistics are frozen."""
    return isinstance(venv, VecNormalize) and isinstance(venv.obs_rms, FrozenRunningMeanStd)


def actor_parameters(model: Any) -> list[torch.nn.Parameter]:
    """The parameters of ``model``'s actor: PPO's policy network, action head and log std; SAC's and TQC's
    ``actor``."""
    policy = model.policy
    if hasattr(policy, "actor"):
        return list(policy.actor.parameters())
    params = [*policy.mlp_extractor.policy_net.parameters(), *policy.action_net.parameters()]
    if isinstance(getattr(policy, "log_std", None), torch.nn.Parameter):
        params.append(policy.log_std)
    if not policy.share_features_extractor:
        params += list(policy.pi_features_extractor.parameters())
    return params


def critic_parameters(model: Any) -> list[torch.nn.Parameter]:
    """The parameters of ``model``'s critic: PPO's value network and head; SAC's and TQC's ``critic``."""
    policy = model.policy
    if hasattr(policy, "critic"):
        return list(policy.critic.parameters())
    params = [*policy.mlp_extractor.value_net.parameters(), *policy.value_net.parameters()]
    if not policy.share_features_extractor:
        params += list(policy.vf_features_extractor.parameters())
    return params


def deterministic_action(model: Any, observations: torch.Tensor) -> torch.Tensor:
    """The policy's deterministic action (n, 1) for normalised observations (n, 10), differentiable: PPO's
    Gaussian mean, SAC's and TQC's squashed mean."""
    return model.policy._predict(observations, deterministic=True).reshape(-1, 1)


def rollout(
    venv: VecEnv, act: Callable[[NDArray], NDArray], steps: int, on_step: Callable[..., None] | None = None
) -> NDArray[np.float64]:
    """Drive ``venv`` (raw observations, auto-resetting) for ``steps`` environment steps (rounded up to whole
    steps of all its environments) with ``act(observations) -> actions``, from where it stands.

    Parameters
    ----------
    venv
        The environments; ``venv.expert_obs`` holds their current observations between calls (reset on the
        first).
    act
        Actions (n_envs, 1) for observations (n_envs, 10).
    steps
        Environment steps, >= 1.
    on_step
        Called as ``on_step(obs, next_obs, actions, rewards, dones, infos)`` after each step (a replay buffer's
        ``add``), with ``next_obs`` the terminal observations where an episode ended.

    Returns
    -------
    The observations the actions were taken on, (rounded steps, 10).
    """
    obs = getattr(venv, "expert_obs", None)
    if obs is None:
        obs = venv.reset()
    seen = []
    for _ in range(-(-steps // venv.num_envs)):
        actions = np.asarray(act(obs), dtype=np.float32).reshape(venv.num_envs, -1)
        next_obs, rewards, dones, infos = venv.step(actions)
        seen.append(np.asarray(obs, dtype=np.float64))
        if on_step is not None:
            real_next = np.array(next_obs, copy=True)
            for i, done in enumerate(dones):
                if done:
                    real_next[i] = infos[i]["terminal_observation"]
            on_step(obs, real_next, actions, rewards, dones, infos)
        obs = next_obs
    venv.expert_obs = obs
    return np.concatenate(seen)


def _minibatches(n: int, size: int, rng: np.random.Generator) -> Iterator[NDArray[np.int64]]:
    order = rng.permutation(n)
    for first in range(0, n, size):
        yield order[first : first + size]


def cloning_loss(
    model: Any, observations: torch.Tensor, labels: torch.Tensor, log_std: float | None = None
) -> torch.Tensor:
    """Mean squared error of the policy's deterministic action against the labels; for SAC and TQC with
    ``log_std`` given, plus the mean squared error of the actor's (state-dependent) log standard deviation
    against it, so that the cloned actor also explores as little as asked."""
    loss = torch.mean((deterministic_action(model, observations) - labels) ** 2)
    actor = getattr(model.policy, "actor", None)
    if actor is not None and log_std is not None:
        _, predicted, _ = actor.get_action_dist_params(observations)
        loss = loss + torch.mean((predicted - log_std) ** 2)
    return loss


def clone(
    model: Any,
    data: ExpertDataset,
    epochs: int,
    batch_size: int,
    learning_rate: float,
    rng: np.random.Generator,
    log_std: float | None = None,
) -> dict[str, float]:
    """Fit ``model``'s actor to the labels of ``data`` by mini-batch Adam on :func:`cloning_loss`, the
    observations normalised as the policy sees them.

    Returns
    -------
    ``train_mse`` and ``validation_mse`` of the action (on a held-out :data:`VALIDATION_SHARE`, after the fit),
    units of lambda squared, and ``seconds``.
    """
    start = time.perf_counter()
    x = torch.as_tensor(model_inputs(model, data.observations))
    y = torch.as_tensor(data.labels)
    held_out = rng.permutation(len(data))[: max(1, int(VALIDATION_SHARE * len(data)))]
    train = np.setdiff1d(np.arange(len(data)), held_out)
    optimizer = torch.optim.Adam(actor_parameters(model), lr=learning_rate)
    for _ in range(epochs):
        for rows in _minibatches(len(train), batch_size, rng):
            batch = train[rows]
            loss = cloning_loss(model, x[batch], y[batch], log_std)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
    with torch.no_grad():
        train_mse = float(cloning_loss(model, x[train], y[train]))
        validation_mse = float(cloning_loss(model, x[held_out], y[held_out]))
    return {"train_mse": train_mse, "validation_mse": validation_mse, "seconds": time.perf_counter() - start}


def set_log_std(model: Any, value: float) -> None:
    """Set a PPO policy's state-independent log standard deviation to ``value``."""
    with torch.no_grad():
        model.policy.log_std.fill_(float(value))


class ExpertPolicy:
    """The LQR's command on the training environments' raw observations, with Gaussian command noise, in the
    action space the environments take: lambda for a pure policy, the correction ``(lambda - lambda_LQR) /
    scale`` for a residual one (zero but for the noise)."""

    def __init__(self, lqr: LQRAgent, noise: float, rng: np.random.Generator, residual_scale: float | None) -> None:
        self.lqr, self.noise, self.rng, self.residual_scale = lqr, float(noise), rng, residual_scale

    def label(self, observations: NDArray) -> NDArray[np.float32]:
        """The LQR's command (n, 1) on raw observations (n, 10)."""
        return self.lqr.command(observations).reshape(-1, 1).astype(np.float32)

    def __call__(self, observations: NDArray) -> NDArray[np.float32]:
        n = len(observations)
        noise = self.rng.normal(0.0, self.noise, size=(n, 1)) if self.noise > 0 else np.zeros((n, 1))
        if self.residual_scale is not None:
            return np.clip(noise / self.residual_scale, -1.0, 1.0).astype(np.float32)
        return np.clip(self.label(observations) + noise, -1.0, 1.0).astype(np.float32)


def learner_policy(model: Any, noise: float, rng: np.random.Generator) -> Callable[[NDArray], NDArray[np.float32]]:
    """The model's deterministic action on raw observations, with Gaussian command noise (DAgger's driver)."""

    def act(observations: NDArray) -> NDArray[np.float32]:
        actions, _ = model.predict(model_inputs(model, observations), deterministic=True)
        actions = np.asarray(actions, dtype=np.float64).reshape(-1, 1)
        if noise > 0:
            actions = actions + rng.normal(0.0, noise, size=actions.shape)
        return np.clip(actions, -1.0, 1.0).astype(np.float32)

    return act


def initialize(model: Any, cfg: TrainConfig, collect_env: VecEnv, seed: int, run: Path) -> dict[str, Any]:
    """Run the expert initialisation of ``cfg.expert`` on the untrained ``model``, before any training step.

    Parameters
    ----------
    model
        The untrained SB3 model; its VecNormalize (if any) is the one whose statistics are fitted.
    cfg
        The validated config, with ``cfg.expert`` set.
    collect_env
        The training distribution's environments below VecNormalize (raw observations, the config's
        wrappers), seeded apart from the training ones; the expert and DAgger drive them.
    seed
        Seeds the command noise and the mini-batches.
    run
        The run folder: the dataset is saved in it (:data:`DATASET`) for the cloning term.

    Returns
    -------
    What was done, for ``run.json``: dataset sizes, fits, wall seconds.
    """
    expert = cfg.expert
    assert expert is not None
    torch.manual_seed(seed)
    rng = np.random.default_rng([seed, EXPERT_SEED_OFFSET])
    start = time.perf_counter()
    lqr = agent_spec(expert.expert).build(collect_env.get_attr("task", indices=[0])[0])
    assert isinstance(lqr, LQRAgent)  # ExpertConfig allows only the LQR designs
    policy = ExpertPolicy(lqr, expert.command_noise, rng, cfg.residual_scale)
    buffer = getattr(model, "replay_buffer", None) if expert.prefill_buffer else None
    on_step = buffer.add if buffer is not None else None  # the replay buffer's own signature
    observations = rollout(collect_env, policy, expert.expert_steps, on_step)
    report: dict[str, Any] = {"expert_states": len(observations)}
    venv = model.get_vec_normalize_env()
    if expert.freeze_normalization and venv is not None:
        freeze_observation_statistics(venv, observations)
        report["frozen_obs_mean"] = venv.obs_rms.mean.tolist()
        report["frozen_obs_std"] = np.sqrt(venv.obs_rms.var).tolist()
    if buffer is not None:
        report["buffer_prefilled"] = int(buffer.size())
    if expert.behaviour_cloning:
        data = ExpertDataset(observations, policy.label(observations))
        sac_log_std = expert.log_std if hasattr(model.policy, "actor") else None
        fits = [clone(model, data, expert.bc_epochs, expert.bc_batch_size, expert.bc_learning_rate, rng, sac_log_std)]
        log.info("behaviour cloning on %d LQR states: validation MSE %.3g", len(data), fits[0]["validation_mse"])
        for round_ in range(expert.dagger_rounds):
            visited = rollout(collect_env, learner_policy(model, expert.command_noise, rng), expert.dagger_steps)
            data = data.extended(ExpertDataset(visited, policy.label(visited)))
            fits.append(
                clone(model, data, expert.bc_epochs, expert.bc_batch_size, expert.bc_learning_rate, rng, sac_log_std)
            )
            log.info(
                "DAgger round %d: %d states, validation MSE %.3g", round_ + 1, len(data), fits[-1]["validation_mse"]
            )
        data.save(run / DATASET)
        report["dataset_states"] = len(data)
        report["fits"] = fits
    if expert.log_std is not None and not hasattr(model.policy, "actor"):
        set_log_std(model, expert.log_std)
    report["seconds"] = time.perf_counter() - start
    return report


def _set_trainable(params: list[torch.nn.Parameter], trainable: bool) -> None:
    for p in params:
        p.requires_grad_(trainable)


class CriticWarmup(BaseCallback):
    """Train with the actor frozen until ``until`` environment steps: the updates then move only the critic
    (the actor's parameters get no gradient, so neither the optimiser nor the clipping touches them)."""

    def __init__(self, until: int) -> None:
        super().__init__()
        self.until = int(until)
        self.frozen = False

    def _on_training_start(self) -> None:
        if self.model.num_timesteps < self.until:
            _set_trainable(actor_parameters(self.model), False)
            self.frozen = True
            log.info("critic warm-up: the actor is frozen until %d steps", self.until)

    def _on_rollout_start(self) -> None:
        if self.frozen and self.model.num_timesteps >= self.until:
            _set_trainable(actor_parameters(self.model), True)
            self.frozen = False
            log.info("critic warm-up over at %d steps: the actor learns", self.model.num_timesteps)

    def _on_training_end(self) -> None:
        if self.frozen:  # a model saved mid warm-up is a normal one
            _set_trainable(actor_parameters(self.model), True)
            self.frozen = False

    def _on_step(self) -> bool:
        return True


class ExplorationSchedule(BaseCallback):
    """PPO's log standard deviation held on a schedule instead of learned: ``start`` at step 0, falling linearly
    to ``final`` at ``anneal_steps`` environment steps, then ``final``. Set before each rollout, so that a
    rollout's log-probabilities and the update that follows it see one value; the parameter gets no gradient.
    Runs after :class:`CriticWarmup`, which makes the whole actor trainable again when the warm-up ends."""

    def __init__(self, start: float, final: float, anneal_steps: int) -> None:
        super().__init__()
        self.start, self.final, self.anneal_steps = float(start), float(final), int(anneal_steps)

    def value(self, timesteps: int) -> float:
        """The log standard deviation at ``timesteps`` environment steps."""
        done = min(1.0, timesteps / self.anneal_steps)
        return self.start + (self.final - self.start) * done

    def _on_rollout_start(self) -> None:  # SB3 calls it before the first rollout too
        value = self.value(self.model.num_timesteps)
        self.model.policy.log_std.requires_grad_(False)
        set_log_std(self.model, value)
        self.logger.record("expert/log_std", value)

    def _on_training_end(self) -> None:
        self.model.policy.log_std.requires_grad_(True)  # a saved model is a normal one

    def _on_step(self) -> bool:
        return True


class CloningTerm(BaseCallback):
    """After each policy update, ``steps`` Adam steps of :func:`cloning_loss` on the expert dataset, with the step
    ``learning_rate * w`` and ``w`` falling linearly from ``weight`` to 0 over ``anneal_steps`` environment steps:
    a behaviour-cloning term towards the expert that fades as the policy improves on it. It pauses while
    ``warmup`` (the run's critic warm-up, if any) holds the actor."""

    def __init__(
        self,
        data: ExpertDataset,
        weight: float,
        anneal_steps: int,
        steps: int,
        batch_size: int,
        learning_rate: float,
        seed: int,
        warmup: CriticWarmup | None = None,
    ) -> None:
        super().__init__()
        self.warmup = warmup
        self.data, self.weight, self.anneal_steps = data, float(weight), int(anneal_steps)
        self.steps, self.batch_size, self.learning_rate = int(steps), int(batch_size), float(learning_rate)
        self.rng = np.random.default_rng([seed, EXPERT_SEED_OFFSET, 1])
        self.optimizer: torch.optim.Optimizer | None = None

    def current_weight(self) -> float:
        """The term's weight at the model's current step."""
        return self.weight * max(0.0, 1.0 - self.model.num_timesteps / self.anneal_steps)

    def _on_training_start(self) -> None:
        self.x = torch.as_tensor(model_inputs(self.model, self.data.observations))
        self.y = torch.as_tensor(self.data.labels)
        self.optimizer = torch.optim.Adam(actor_parameters(self.model), lr=self.learning_rate)

    def _on_rollout_start(self) -> None:
        w = self.current_weight()
        if self.model.num_timesteps == 0 or w <= 0 or self.optimizer is None:
            return
        if self.warmup is not None and self.warmup.frozen:
            return
        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate * w
        for _ in range(self.steps):
            rows = self.rng.integers(0, len(self.data), size=self.batch_size)
            loss = cloning_loss(self.model, self.x[rows], self.y[rows])
            self.optimizer.zero_grad()
            loss.backward()
            self.optimizer.step()
        self.logger.record("expert/cloning_weight", w)
        self.logger.record("expert/cloning_mse", float(loss.detach()))

    def _on_step(self) -> bool:
        return True


def callbacks(cfg: TrainConfig, run: Path, seed: int) -> list[BaseCallback]:
    """The training callbacks of ``cfg.expert`` (critic warm-up, exploration schedule, cloning term): none if
    it has none."""
    expert = cfg.expert
    if expert is None:
        return []
    out: list[BaseCallback] = []
    warmup = CriticWarmup(expert.critic_warmup_steps) if expert.critic_warmup_steps > 0 else None
    if warmup is not None:
        out.append(warmup)  # before the cloning term, which reads whether it still holds the actor
    if expert.log_std_final is not None:
        assert expert.log_std is not None  # ExpertConfig.from_mapping refuses one without the other
        out.append(ExplorationSchedule(expert.log_std, expert.log_std_final, expert.log_std_anneal_steps))
    if expert.bc_weight > 0:
        data = ExpertDataset.load(run / DATASET)
        out.append(
            CloningTerm(
                data,
                expert.bc_weight,
                expert.bc_anneal_steps,
                expert.bc_steps_per_rollout,
                expert.bc_batch_size,
                expert.bc_learning_rate,
                seed,
                warmup,
            )
        )
    return out


def refreeze(model: Any, cfg: TrainConfig) -> None:
    """On resume: freeze the loaded observation statistics again if the config froze them."""
    venv = model.get_vec_normalize_env()
    if cfg.expert is not None and cfg.expert.freeze_normalization and venv is not None:
        freeze_observation_statistics(venv)
