"""Expert initialisation (agents/workbench/expert.py) and the paired training-time evaluation
(agents/workbench/training_evaluation.py): each piece does what it says, and a broken one fails a test."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from agents.config import ConfigError, parse_config
from agents.controllers.lqr import HELD_THRUST_Q_SLOW, LQRAgent
from agents.workbench import expert, training
from agents.workbench.settings import TrainSettings
from agents.workbench.training import build_model, make_env, start_run
from agents.workbench.training_evaluation import PairedEvaluator, training_episodes
from tether_env.physics.thrust import ThrustLaw

ENV = {"untrimmed_start_probability": 0.25, "held_thrust_probability": 0.3, "action_rate_limit_per_s": 0.1}


def _raw(algorithm: str = "ppo", **expert_init: object) -> dict:
    params: dict = {
        "n_timesteps": 1024,
        "n_envs": 4,
        "normalize": {"norm_obs": True, "norm_reward": True, "gamma": 0.999},
        "env_kwargs": dict(ENV),
        "policy_kwargs": "dict(net_arch=[32, 32], activation_fn=nn.Tanh)",
    }
    if algorithm == "ppo":
        params |= {"n_steps": 128, "batch_size": 256, "n_epochs": 2, "learning_rate": 3e-4}
    else:
        params |= {"learning_starts": 0, "batch_size": 64, "buffer_size": 4096}
    return {"AtmoTether-v0": params, "expert_init": dict(expert_init)}


def _cfg(algorithm: str = "ppo", **expert_init: object):
    return parse_config(_raw(algorithm, **expert_init), algorithm)


def _model(cfg, seed: int = 0):
    torch.set_num_threads(1)
    return build_model(cfg, make_env(cfg, cfg.n_envs, seed, training=True), seed)


def _collect_env(cfg, seed: int = 0):
    return make_env(cfg, cfg.n_envs, seed + expert.EXPERT_SEED_OFFSET, training=True, normalize=False)


@pytest.fixture(scope="module")
def held_out():
    """States the LQR visits with command noise, apart from any training data, and its labels on them."""
    cfg = _cfg()
    env = _collect_env(cfg, seed=99)
    lqr = LQRAgent(env.get_attr("task", indices=[0])[0])
    policy = expert.ExpertPolicy(lqr, 0.05, np.random.default_rng(99), None)
    obs = expert.rollout(env, policy, 2048)
    return obs, policy.label(obs)


def _action_error(model, obs: np.ndarray, labels: np.ndarray) -> float:
    """RMS of (policy's deterministic action - LQR's command) on raw observations, units of lambda."""
    venv = model.get_vec_normalize_env()
    actions, _ = model.predict(venv.normalize_obs(obs).astype(np.float32), deterministic=True)
    return float(np.sqrt(np.mean((np.asarray(actions).reshape(-1, 1) - labels) ** 2)))


# --- config -------------------------------------------------------------------------------------------------


def test_expert_init_section_is_validated() -> None:
    assert _cfg().expert is not None and parse_config({"AtmoTether-v0": _raw()["AtmoTether-v0"]}, "ppo").expert is None
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['dagger'\] in expert_init"):
        _cfg(dagger=3)
    with pytest.raises(ConfigError, match=r"expert_init.command_noise = 2"):
        _cfg(command_noise=2)
    with pytest.raises(ConfigError, match="has no replay buffer"):
        _cfg(prefill_buffer=True)
    raw = _raw()
    raw["AtmoTether-v0"]["vec_env_wrapper"] = [{"agents.controllers.residual.ResidualLQR": {"scale": 0.2}}]
    with pytest.raises(ConfigError, match="residual policy starts as the LQR"):
        parse_config(raw, "ppo")
    raw["expert_init"] = {"behaviour_cloning": False, "critic_warmup_steps": 256}
    assert parse_config(raw, "ppo").expert.critic_warmup_steps == 256
    raw = _raw()
    raw["AtmoTether-v0"]["normalize"] = False
    with pytest.raises(ConfigError, match="freeze_normalization = true needs observation statistics"):
        parse_config(raw, "ppo")
    with pytest.raises(ConfigError, match="may add 'expert_init'"):
        parse_config({**_raw(), "extra": {}}, "ppo")
    with pytest.raises(ConfigError, match=r"expert_init.log_std_final = -4.0 ends a schedule .* set log_std too"):
        _cfg(log_std_final=-4.0)
    with pytest.raises(ConfigError, match=r"expert_init.log_std_final = -4.0: only ppo .* not 'sac'"):
        _cfg("sac", log_std=-2.0, log_std_final=-4.0)
    with pytest.raises(ConfigError, match=r"expert_init.log_std_anneal_steps = 0"):
        _cfg(log_std=-2.0, log_std_final=-4.0, log_std_anneal_steps=0)
    with pytest.raises(ConfigError, match=r"expert_init.expert = 'lqr_adaptive' must be one of \('lqr', 'lqr_held'\)"):
        _cfg(expert="lqr_adaptive")
    raw = _raw(behaviour_cloning=False, expert="lqr_held")
    raw["AtmoTether-v0"]["vec_env_wrapper"] = [{"agents.controllers.residual.ResidualLQR": {"scale": 0.2}}]
    with pytest.raises(ConfigError, match=r"expert_init.expert = 'lqr_held': a residual policy corrects"):
        parse_config(raw, "ppo")
    with pytest.raises(ConfigError, match=r"expert_init.env_kwargs = \[1\] must be a mapping"):
        _cfg(env_kwargs=[1])
    with pytest.raises(ConfigError, match=r"expert_init.env_kwargs: .*unexpected keyword argument .tether_len."):
        _cfg(env_kwargs={"tether_len": 3})
    with pytest.raises(ConfigError, match=r"expert_init.env_kwargs: held_thrust_probability = 0\.3 needs thrust_law"):
        _cfg(env_kwargs={"thrust_law": "held"})  # over the training entry's held_thrust_probability 0.3


def test_the_zoo_reads_only_the_environment_entry() -> None:
    """rl-baselines3-zoo picks the env id's entry of the file and ignores the rest (its documented reading), so a
    config with ``expert_init`` is still a zoo config: the shipped ones have it."""
    for name in ("ppo", "ppo_residual"):
        raw = yaml.safe_load((Path(__file__).parents[1] / "configs" / f"{name}.yaml").read_text())
        assert set(raw) == {"AtmoTether-v0", "expert_init"}
        assert parse_config(raw, "ppo").expert is not None
        assert parse_config({"AtmoTether-v0": raw["AtmoTether-v0"]}, "ppo").expert is None


# --- behaviour cloning, DAgger, normalisation ------------------------------------------------------------


def test_cloned_actor_acts_as_the_lqr_on_held_out_states(tmp_path: Path, held_out) -> None:
    obs, labels = held_out
    cfg = _cfg(expert_steps=8192, bc_epochs=15, bc_batch_size=256, log_std=-4.0)
    model = _model(cfg)
    venv = model.get_vec_normalize_env()
    expert.freeze_observation_statistics(venv, obs)  # a fair before: the same input scaling
    untrained = _action_error(model, obs, labels)
    report = expert.initialize(model, cfg, _collect_env(cfg), 0, tmp_path)
    cloned = _action_error(model, obs, labels)
    assert untrained > 0.2, untrained  # the untrained actor is not the LQR
    assert cloned < min(0.1, untrained / 4), (cloned, untrained)  # within 0.1 of lambda (RMS) on unseen states
    assert report["fits"][0]["validation_mse"] < 0.1**2
    assert np.allclose(model.policy.log_std.detach().numpy(), -4.0)
    assert (tmp_path / expert.DATASET).is_file()


def test_dagger_labels_the_learners_states_with_the_lqr(tmp_path: Path) -> None:
    cfg = _cfg(expert_steps=1024, bc_epochs=1, dagger_rounds=2, dagger_steps=512)
    model = _model(cfg)
    env = _collect_env(cfg)
    report = expert.initialize(model, cfg, env, 0, tmp_path)
    data = expert.ExpertDataset.load(tmp_path / expert.DATASET)
    assert len(data) == report["dataset_states"] == 1024 + 2 * 512
    lqr = LQRAgent(env.get_attr("task", indices=[0])[0])
    np.testing.assert_array_equal(data.labels, lqr.command(data.observations).reshape(-1, 1))
    assert len(report["fits"]) == 3
    # the DAgger states are the learner's own, not the expert's: they continue where the expert's rollout stopped
    assert not np.isin(data.observations[1024:, 0], data.observations[:1024, 0]).all()


def test_the_expert_option_clones_the_named_lqr_design(tmp_path: Path) -> None:
    """expert_init.expert = lqr_held: the labels are lqr_held's commands (the registry's design), which differ
    from the reference's on the same states."""
    cfg = _cfg(expert_steps=512, bc_epochs=1, expert="lqr_held")
    model = _model(cfg)
    env = _collect_env(cfg)
    expert.initialize(model, cfg, env, 0, tmp_path)
    data = expert.ExpertDataset.load(tmp_path / expert.DATASET)
    task = env.get_attr("task", indices=[0])[0]
    held = LQRAgent(task, Q_slow=HELD_THRUST_Q_SLOW)
    np.testing.assert_array_equal(data.labels, held.command(data.observations).reshape(-1, 1))
    assert np.abs(data.labels - LQRAgent(task).command(data.observations).reshape(-1, 1)).max() > 0.01


def test_the_expert_clones_on_its_own_distribution_with_the_lqr_designed_for_it(tmp_path: Path) -> None:
    """expert_init.env_kwargs: a policy fine-tuned with the thrust held is cloned on the mixed distribution, from
    the LQR designed for the tracking thrust (configs/ppo_held_mixed.yaml)."""
    raw = _raw(
        expert_steps=512, bc_epochs=1, env_kwargs={"thrust_law": "bulge_tracking", "held_thrust_probability": 0.3}
    )
    raw["AtmoTether-v0"]["env_kwargs"] = {"thrust_law": "held", "action_rate_limit_per_s": 0.1}
    cfg = parse_config(raw, "ppo")
    model = _model(cfg)
    training._initialize(model, cfg, tmp_path, 0, {})
    data = expert.ExpertDataset.load(tmp_path / expert.DATASET)
    held = model.get_env().get_attr("task", indices=[0])[0]
    assert held.thrust_law is ThrustLaw.HELD
    tracking = make_env(cfg, 1, 0, training=False, env_kwargs=cfg.expert.env_kwargs).get_attr("task", indices=[0])[0]
    assert tracking.thrust_law is ThrustLaw.BULGE_TRACKING
    np.testing.assert_array_equal(data.labels, LQRAgent(tracking).command(data.observations).reshape(-1, 1))
    assert np.abs(data.labels - LQRAgent(held).command(data.observations).reshape(-1, 1)).max() > 0.01


def test_frozen_statistics_do_not_move_while_training(tmp_path: Path) -> None:
    cfg = _cfg(expert_steps=1024, bc_epochs=1)
    run = tmp_path / "run"
    model = start_run(
        cfg, run, 0, TrainSettings(eval_freq=10**6, eval_episodes=1, checkpoint_freq=10**6), progress=False
    )
    venv = model.get_vec_normalize_env()
    assert expert.observation_statistics_frozen(venv)
    import json

    info = json.loads((run / "run.json").read_text())
    np.testing.assert_allclose(venv.obs_rms.mean, info["expert_init"]["frozen_obs_mean"])
    np.testing.assert_allclose(np.sqrt(venv.obs_rms.var), info["expert_init"]["frozen_obs_std"])
    assert venv.ret_rms.count > 1  # the reward statistics still learn


def test_unfrozen_statistics_do_move() -> None:
    """The contrast: VecNormalize's own statistics change as it steps (what freezing prevents)."""
    cfg = _cfg()
    venv = make_env(cfg, cfg.n_envs, 0, training=True)
    venv.reset()
    before = venv.obs_rms.mean.copy()
    for _ in range(20):
        venv.step(np.full((cfg.n_envs, 1), 0.5, dtype=np.float32))
    assert not np.allclose(venv.obs_rms.mean, before)
    expert.freeze_observation_statistics(venv)
    frozen = venv.obs_rms.mean.copy()
    for _ in range(20):
        venv.step(np.full((cfg.n_envs, 1), 0.5, dtype=np.float32))
    np.testing.assert_array_equal(venv.obs_rms.mean, frozen)


# --- critic warm-up, cloning term, buffer prefill ----------------------------------------------------------


def _snapshot(params) -> list[torch.Tensor]:
    return [p.detach().clone() for p in params]


def _changed(before, params) -> bool:
    return any(not torch.equal(b, p.detach()) for b, p in zip(before, params, strict=True))


@pytest.mark.parametrize("algorithm", ["ppo", "sac"])
def test_warmup_updates_only_the_critic(algorithm: str) -> None:
    cfg = _cfg(algorithm, behaviour_cloning=False, critic_warmup_steps=10**6)
    model = _model(cfg)
    actor, critic = expert.actor_parameters(model), expert.critic_parameters(model)
    a0, c0 = _snapshot(actor), _snapshot(critic)
    model.learn(512, callback=expert.CriticWarmup(10**6))
    assert not _changed(a0, actor)
    assert _changed(c0, critic)
    assert all(p.requires_grad for p in actor)  # trainable again once learn returns
    model.learn(512, callback=expert.CriticWarmup(0), reset_num_timesteps=False)  # warm-up over: the actor learns
    assert _changed(a0, actor)


def test_exploration_schedule_holds_the_log_std_on_its_line_and_the_mean_still_learns() -> None:
    """PPO's updates do not move a scheduled log std (it would drift without the schedule, as the control run
    shows), each rollout starts at the schedule's value, and the rest of the actor trains."""
    cfg = _cfg(log_std=-2.0, log_std_final=-4.0, log_std_anneal_steps=1024)
    [schedule] = expert.callbacks(cfg, Path("unused"), 0)
    assert isinstance(schedule, expert.ExplorationSchedule)
    assert [schedule.value(t) for t in (0, 512, 1024, 4096)] == [-2.0, -3.0, -4.0, -4.0]
    drift = {}
    for scheduled in (False, True):
        model = _model(cfg)
        expert.set_log_std(model, -2.0)
        mean = [p for p in expert.actor_parameters(model) if p is not model.policy.log_std]
        before = _snapshot(mean)
        model.learn(1024, callback=schedule if scheduled else None)  # two rollouts of 4 x 128
        drift[scheduled] = float(model.policy.log_std.detach().max())
        assert _changed(before, mean)
        assert model.policy.log_std.requires_grad  # trainable again once learn returns
    # Set to -3.0 before the second rollout; PPO's update after it leaves it there.
    assert drift[True] == pytest.approx(-3.0)
    assert drift[False] != pytest.approx(-2.0) and drift[False] != pytest.approx(-3.0)


@pytest.mark.parametrize("algorithm", ["ppo", "sac"])
def test_cloning_term_pulls_towards_the_expert_and_fades(tmp_path: Path, held_out, algorithm: str) -> None:
    """The same model trained with and without the term (same seed): with it, the actor ends nearer the
    expert. PPO takes the term's steps after each of its rollouts of n_steps; SAC after each of its rollouts of
    train_freq (here 1) steps of every environment, between its own gradient steps."""
    obs, labels = held_out
    data = expert.ExpertDataset(obs, labels)
    steps = 50 if algorithm == "ppo" else 1
    errors = {}
    for weight in (0.0, 1.0):
        model = _model(_cfg(algorithm))
        expert.freeze_observation_statistics(model.get_vec_normalize_env(), obs)
        term = expert.CloningTerm(
            data, weight, anneal_steps=4096, steps=steps, batch_size=256, learning_rate=1e-3, seed=0
        )
        model.learn(1024, callback=term)  # PPO: two rollouts, the term between them
        errors[weight] = _action_error(model, obs, labels)
    assert errors[1.0] < 0.5 * errors[0.0]
    assert term.current_weight() == pytest.approx(1.0 - model.num_timesteps / 4096)
    model.learn(4096, callback=term, reset_num_timesteps=False)
    assert term.current_weight() == 0.0


def test_cloning_term_waits_for_the_critic_warmup(held_out) -> None:
    """While the warm-up holds the actor the term takes no step (the actor stays as it was); once the warm-up
    is over, the same term moves it."""
    obs, labels = held_out
    model = _model(_cfg("ppo"))
    expert.freeze_observation_statistics(model.get_vec_normalize_env(), obs)
    actor = expert.actor_parameters(model)
    before = _snapshot(actor)
    for until, moves in ((10**6, False), (0, True)):
        warmup = expert.CriticWarmup(until)
        term = expert.CloningTerm(expert.ExpertDataset(obs, labels), 1.0, 10**6, 50, 256, 1e-3, seed=0, warmup=warmup)
        model.learn(1024, callback=[warmup, term], reset_num_timesteps=False)
        assert _changed(before, actor) is moves


def test_sac_buffer_is_prefilled_with_expert_transitions(tmp_path: Path) -> None:
    cfg = _cfg("sac", expert_steps=256, bc_epochs=300, prefill_buffer=True, log_std=-3.0)
    model = _model(cfg)
    report = expert.initialize(model, cfg, _collect_env(cfg), 0, tmp_path)
    buffer = model.replay_buffer
    assert report["buffer_prefilled"] == buffer.size() * buffer.n_envs // buffer.n_envs == 256 // cfg.n_envs
    stored = buffer.observations[: buffer.size()].reshape(-1, 10)
    assert np.all(np.abs(stored).max(axis=0) > 0)  # raw observations, as SB3 stores them below VecNormalize
    x = torch.as_tensor(model.get_vec_normalize_env().normalize_obs(stored).astype(np.float32))
    _, log_std, _ = model.policy.actor.get_action_dist_params(x)
    assert abs(float(log_std.mean().detach()) + 3.0) < 0.5  # the actor's exploration cloned towards exp(-3)


# --- paired training-time evaluation -----------------------------------------------------------------------


def test_training_evaluation_replays_the_same_episodes_paired_with_the_lqr() -> None:
    cfg = _cfg()
    a, b = training_episodes(cfg, 3, 4), training_episodes(cfg, 3, 4)
    assert [s.seed for s in a] == [s.seed for s in b] and len({s.seed for s in a}) == 4
    assert [s.seed for s in training_episodes(cfg, 4, 4)] != [s.seed for s in a]
    evaluator = PairedEvaluator(parse_config(copy.deepcopy(_raw()), "ppo"), 3, 2)
    model = _model(cfg)
    first, second = evaluator.evaluate(model), evaluator.evaluate(model)
    assert [r.episode_return for r in first] == [r.episode_return for r in second]
    summary = evaluator.summary(first)
    lqr = np.array([r.episode_return for r in evaluator.reference])
    assert summary.paired_difference == pytest.approx(np.mean([r.episode_return for r in first]) - lqr.mean())
    assert summary.lqr_mean_return > summary.mean_return  # an untrained policy is below the reference
