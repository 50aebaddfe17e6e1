"""What libraries built on Gymnasium expect of AtmoTether-v0: refused plants at reset, the same info keys on
every step (tianshou), Python's own error for an unknown keyword (torchrl), a registered episode length."""

import math
import re

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecEnv

import tether_env
from tether_env.envs.atmotether import PLANT_OVERRIDE_RANGES, AtmoTetherConfig, AtmoTetherEnv, AtmoTetherTask
from tether_env.envs.sb3 import AtmoTetherSB3VecEnv
from tether_env.envs.vector import AtmoTetherVectorEnv

# ---------------------------------------------------------------------------------------------- plant overrides


@pytest.mark.parametrize(
    ("override", "value", "allowed"),
    [("H", 1.0, r"\[4000, 16000\]"), ("m_p", 1e300, r"\[250, 1000\]"), ("r_cp", 1e300, r"\[2.22565, 8.9026\]")],
)
def test_a_plant_override_outside_its_range_is_refused_at_reset(override, value, allowed):
    """Before: the reset returned a NaN tension or an infinite dynamic pressure, and the first step ended it."""
    env = gym.make("AtmoTether-v0")
    shown = re.escape(repr(value))
    pattern = rf"options\['plant_overrides'\]\['{override}'\] = {shown} is outside the allowed range {allowed}"
    with pytest.raises(ValueError, match=pattern):
        env.reset(seed=0, options={"plant_overrides": {override: value}})
    with pytest.raises(ValueError, match=rf"^plant_overrides\['{override}'\] = {shown} is outside"):
        AtmoTetherEnv(plant_overrides={override: value})
    with pytest.raises(ValueError, match=pattern):
        AtmoTetherVectorEnv(num_envs=2).reset(seed=0, options={"plant_overrides": {override: value}})


def test_a_finite_start_with_a_slack_tether_is_an_episode_that_ends_at_once():
    # Each override allowed, together the tether goes slack: the start is finite, so it is an episode (the
    # stress suite has such starts, which no controller can save), and it terminates at its first step.
    env = gym.make("AtmoTether-v0")
    slack = {"H": 4e3, "rho0": 5.5e-7, "density_scale": 4.0}
    _, info = env.reset(seed=0, options={"plant_overrides": slack})
    assert all(np.isfinite(v) for k, v in info.items() if k != "termination") and info["tension_N"] < 0.0
    _, _, terminated, _, info = env.step(np.array([0.5], np.float32))
    assert terminated and info["termination"] in ("slack_tether", "non_finite")


def test_a_start_the_model_cannot_integrate_is_refused_naming_the_overrides():
    from tether_env.envs import atmotether

    x = np.zeros(8)
    with pytest.raises(ValueError, match=r"plant_overrides \{H = 4000.0\} give no physical start: tension nan N"):
        atmotether._check_physical_start(x, np.full(8, np.nan), math.nan, math.inf, {"H": 4000.0})
    atmotether._check_physical_start(x, x, -5.0, 10.0, {"H": 4000.0})  # finite and slack: an episode


@pytest.mark.parametrize("key", sorted(PLANT_OVERRIDE_RANGES))
def test_every_override_at_either_end_of_its_range_starts_physically_or_is_refused(key):
    """No reset returns a non-finite info: an override either gives a physical first state or raises."""
    env = gym.make("AtmoTether-v0")
    for value in PLANT_OVERRIDE_RANGES[key]:
        try:
            _, info = env.reset(seed=1, options={"plant_overrides": {key: value}})
        except ValueError as err:
            assert "give no physical start" in str(err) and key in str(err)
            continue
        assert all(np.isfinite(v) for k, v in info.items() if k != "termination"), (key, value, info)
        assert info["termination"] == ""


def test_the_overrides_the_tests_and_suites_use_are_allowed():
    env = gym.make("AtmoTether-v0")
    for overrides in (
        {"density_scale": 1.3, "r_cp": 4.4513 * 1.15, "I_p": 385.47 * 0.85},
        {"l_t": 250e3},
        {"H": 7.5e3},
    ):
        _, info = env.reset(seed=0, options={"plant_overrides": overrides})
        assert info["tension_N"] > 0.0


# ---------------------------------------------------------------------------------------------- info keys


def _run(env, action: float) -> list[dict]:
    """The infos of an episode: the reset's, then five steps at lambda_eq, then ``action`` until it ends."""
    _, info = env.reset(seed=0)
    infos = [info]
    for k in range(3000):
        _, _, terminated, truncated, info = env.step(np.array([0.5 if k < 5 else action], np.float32))
        infos.append(info)
        if terminated or truncated:
            return infos
    raise AssertionError("the episode did not end")


@pytest.mark.parametrize(
    ("kwargs", "action", "ending"),
    [
        ({"scenario": "paper-fig10"}, -1.0, "slack_tether"),  # terminated
        ({"episode_duration_s": 5.0}, 0.5, ""),  # truncated
    ],
)
def test_every_info_has_the_same_keys_terminal_or_not(kwargs, action, ending):
    """tianshou stacks the infos of consecutive steps and failed when ``termination`` came only at the end."""
    infos = _run(gym.make("AtmoTether-v0", **kwargs), action)
    assert len(infos) > 6 and all(set(info) == set(infos[0]) for info in infos) and "termination" in infos[0]
    assert [info["termination"] for info in infos] == [""] * (len(infos) - 1) + [ending]
    stacked = {key: np.array([info[key] for info in infos]) for key in infos[0]}  # as a Batch of infos does
    assert all(len(column) == len(infos) for column in stacked.values())


def test_vector_infos_have_the_same_keys_and_full_masks_every_step():
    venv = AtmoTetherVectorEnv(num_envs=2, scenario="paper-fig10")
    _, infos = venv.reset(seed=0)
    keys = set(infos)
    seen_termination = False
    for _ in range(40):  # the first sub-environment slackens within a few steps and is autoreset
        _, _, terminated, _, infos = venv.step(np.array([[-1.0], [0.5]], np.float32))
        assert set(infos) == keys
        assert all(infos[k].all() for k in keys if k.startswith("_"))
        assert infos["termination"].tolist() == ["slack_tether" if t else "" for t in terminated]
        seen_termination |= bool(terminated[0])
    assert seen_termination


def test_sb3_infos_have_the_same_keys_every_step():
    venv = AtmoTetherSB3VecEnv(2, scenario="paper-fig10")
    assert isinstance(venv, VecEnv)
    venv.reset()
    for _ in range(40):
        _, _, dones, infos = venv.step(np.array([[-1.0], [0.5]], np.float32))
        for done, info in zip(dones, infos, strict=True):
            base = set(info) - {"terminal_observation", "TimeLimit.truncated"}  # SB3's own, at an episode's end
            assert base == {"altitude_error_km", "lambda_applied", "termination"}
            assert (info["termination"] != "") <= bool(done)


# ---------------------------------------------------------------------------------------------- keywords


def test_an_unknown_keyword_raises_python_s_own_type_error():
    """torchrl's GymEnv passes ``frameskip`` and falls back when the TypeError says "unexpected keyword
    argument 'frameskip'"; other keywords are listed after Python's message."""
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'frameskip'") as err:
        gym.make("AtmoTether-v0", frameskip=4)
    assert "AtmoTetherEnv.__init__() got an unexpected keyword argument 'frameskip'; AtmoTether-v0's keywords: [" in (
        str(err.value)
    )
    assert "'tether_length_km'" in str(err.value) and "'render_mode'" in str(err.value)
    for make, owner in (
        (lambda: AtmoTetherEnv(frameskip=4), "AtmoTetherEnv.__init__"),
        (lambda: AtmoTetherVectorEnv(num_envs=2, frameskip=4), "AtmoTetherVectorEnv.__init__"),
        (lambda: AtmoTetherSB3VecEnv(2, frameskip=4), "AtmoTetherSB3VecEnv.__init__"),
        (lambda: AtmoTetherConfig.from_kwargs(frameskip=4), "AtmoTetherConfig.from_kwargs"),
    ):
        with pytest.raises(TypeError, match=rf"^{owner}\(\) got an unexpected keyword argument 'frameskip'"):
            make()
    with pytest.raises(TypeError, match=r"argument 'frameskip' \(and \['fps'\]\)"):
        AtmoTetherEnv(frameskip=4, fps=2)


def test_torchrl_s_frameskip_fallback_works():
    """torchrl's logic (``torchrl.envs.libs.gym.GymEnv._build_env``), written out."""

    def build(frame_skip: int):
        try:
            return gym.make("AtmoTether-v0", frameskip=frame_skip), 1
        except TypeError as err:
            if "unexpected keyword argument 'frameskip'" not in str(err):
                raise
            return gym.make("AtmoTether-v0"), frame_skip

    env, wrapper_frame_skip = build(4)
    assert wrapper_frame_skip == 4 and isinstance(env.unwrapped, AtmoTetherEnv)


# ---------------------------------------------------------------------------------------------- episode length


def test_the_registered_episode_length_is_the_default_episode_s():
    spec = gym.spec("AtmoTether-v0")
    default = AtmoTetherTask(AtmoTetherConfig())
    assert spec.max_episode_steps == tether_env.DEFAULT_EPISODE_STEPS == default.max_steps == 16_218
    assert math.ceil(default.episode_duration_s / default.control_period_s - 1e-9) == spec.max_episode_steps
    env = gym.make("AtmoTether-v0")
    assert env.spec.max_episode_steps == env.unwrapped.max_steps  # TimeLimit and the env end on the same step
    venv = gym.make_vec("AtmoTether-v0", num_envs=2)
    assert venv.max_episode_steps == 16_218  # make_vec hands the registered length to the vector env


@pytest.mark.parametrize("limit", [None, 4])
def test_single_and_vector_envs_truncate_on_the_same_step(limit):
    """The env's own limit (6 steps) or a shorter max_episode_steps, whichever comes first, in both."""
    kwargs = {"episode_duration_s": 3.0} if limit is None else {"episode_duration_s": 3.0, "max_episode_steps": limit}
    env = gym.make("AtmoTether-v0", **kwargs)
    venv = gym.make_vec("AtmoTether-v0", num_envs=2, **kwargs)
    env.reset(seed=0)
    venv.reset(seed=0)
    expected = 6 if limit is None else limit
    for step in range(1, expected + 1):
        _, _, terminated, truncated, _ = env.step(np.array([0.5], np.float32))
        _, _, v_terminated, v_truncated, _ = venv.step(np.full((2, 1), 0.5, np.float32))
        assert not terminated and not v_terminated.any()
        assert truncated == (step == expected) and v_truncated.tolist() == [step == expected] * 2


def test_the_vector_env_s_max_episode_steps_is_checked():
    for bad, pattern in (
        (0, r"max_episode_steps = 0(\.0)? is outside"),
        (2.5, "must be an integer"),
        (True, "integer"),
    ):
        with pytest.raises(ValueError, match=pattern):
            AtmoTetherVectorEnv(num_envs=2, max_episode_steps=bad)
    assert AtmoTetherVectorEnv(num_envs=2, episode_duration_s=3.0).max_episode_steps == 6
    assert AtmoTetherVectorEnv(num_envs=2, episode_duration_s=3.0, max_episode_steps=100).max_episode_steps == 6
