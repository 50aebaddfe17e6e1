"""The one contract of what agents see: tether_env.envs.observation, and who uses it."""

import math
import re

import gymnasium as gym
import numpy as np
import pytest

import agents.controllers.lqr
import agents.controllers.sb3
import agents.workbench.shaping
import tether_env
from tether_env.envs import atmotether, kernels, sb3, vector
from tether_env.envs.atmotether import AtmoTetherTask, EpisodeStart
from tether_env.envs.observation import (
    COS_PSI,
    N_OBS,
    OBSERVATION_NAMES,
    OBSERVATION_SCALE,
    PREVIOUS_LAMBDA,
    SIN_PSI,
    STATE_BOUND,
    slew_limit,
    slew_limited,
    state_deviation,
)
from tether_env.physics.state import PHI, R


def test_every_user_imports_the_one_module():
    assert atmotether.OBSERVATION_SCALE is OBSERVATION_SCALE and vector.OBSERVATION_SCALE is OBSERVATION_SCALE
    assert atmotether.state_deviation is state_deviation and agents.workbench.shaping.state_deviation is state_deviation
    assert agents.controllers.lqr.slew_limited is slew_limited and agents.controllers.sb3.slew_limited is slew_limited
    lqr = agents.controllers.lqr
    assert (lqr.SIN_PSI, lqr.COS_PSI, lqr.N_OBS) == (SIN_PSI, COS_PSI, N_OBS)
    assert not hasattr(lqr, "_SIN_PSI") and not hasattr(kernels, "STATE_BOUND")  # no second definitions
    assert sb3.check_seed is tether_env.envs.validation.check_seed
    assert len(OBSERVATION_NAMES) == N_OBS and OBSERVATION_NAMES[PREVIOUS_LAMBDA] == "previous_lambda"
    assert (SIN_PSI, COS_PSI, PREVIOUS_LAMBDA) == (7, 8, 9)
    with pytest.raises(ValueError, match="read-only"):
        OBSERVATION_SCALE[0] = 1.0


def test_the_environment_docstring_shows_the_module_s_layout():
    rows = [line for line in atmotether.__doc__.splitlines() if re.match(r"\| \d+ +\|", line)]
    assert len(rows) == N_OBS
    for i, (row, name) in enumerate(zip(rows, OBSERVATION_NAMES, strict=True)):
        assert row.startswith(f"| {i} ") and f" {name} " in row, (row, name)
    for i, scale in enumerate(("10 km", "0.05 rad", "0.3 rad", "50 m/s", "4e-6 rad/s", "1e-4 rad/s", "0.5 rad/s")):
        assert scale in rows[i]
    np.testing.assert_array_equal(OBSERVATION_SCALE, [10e3, 0.05, 0.3, 50.0, 4e-6, 1e-4, 0.5])
    for name in ("SIN_PSI", "COS_PSI", "PREVIOUS_LAMBDA"):
        assert f"index ``{name}``" in atmotether.__doc__


def test_space_bounds_and_layout_are_what_the_kernel_writes():
    env = gym.make("AtmoTether-v0", bulge_apex_longitude_rad=1.0)
    space = env.observation_space
    assert np.array_equal(space.high, np.r_[np.full(7, STATE_BOUND), np.ones(3)].astype(np.float32))
    obs, info = env.reset(seed=0, options={"altitude_offset_km": 30.0})
    x = env.unwrapped._x
    assert obs[SIN_PSI] == np.float32(math.sin(x[PHI] - 1.0)) and obs[COS_PSI] == np.float32(math.cos(x[PHI] - 1.0))
    assert state_deviation(obs)[R] / 1e3 == pytest.approx(info["altitude_error_km"], rel=1e-6)
    assert obs[PREVIOUS_LAMBDA] == np.float32(0.5)


def test_slew_limit_is_one_function_for_floats_arrays_and_observations():
    assert (
        slew_limit(1.0, 0.5, 0.05) == 0.55
        and slew_limit(-1.0, 0.5, 0.05) == 0.45
        and slew_limit(0.52, 0.5, 0.05) == 0.52
    )
    previous = np.array([0.5, -0.99, 0.2])
    command = np.array([1.0, -5.0, 0.21])
    assert np.array_equal(slew_limit(command, previous, 0.05), [0.55, -1.04, 0.21])
    obs = np.zeros((3, N_OBS), np.float32)
    obs[:, PREVIOUS_LAMBDA] = previous
    limited = slew_limited(command[:, None], obs, 0.05)
    assert limited.dtype == np.float32 and limited.shape == (3, 1)
    assert np.allclose(limited[:, 0], [0.55, -1.0, 0.21])  # then saturated to [-1, 1]


def test_the_environments_apply_the_task_s_one_rate_limit(monkeypatch):
    """Single and batched environments both turn a command into lambda with AtmoTetherTask.applied_lambda."""
    monkeypatch.setattr(AtmoTetherTask, "applied_lambda", lambda self, command, previous: command * 0 + 0.25)
    env = gym.make("AtmoTether-v0")
    env.reset(seed=0)
    assert env.step(np.array([0.9], np.float32))[4]["lambda_applied"] == 0.25
    venv = gym.make_vec("AtmoTether-v0", num_envs=2)
    venv.reset(seed=0)
    assert venv.step(np.full((2, 1), 0.9, np.float32))[4]["lambda_applied"].tolist() == [0.25, 0.25]
    sb3_env = sb3.AtmoTetherSB3VecEnv(2)
    sb3_env.reset()
    assert [i["lambda_applied"] for i in sb3_env.step(np.full((2, 1), 0.9, np.float32))[3]] == [0.25, 0.25]


def test_one_reset_path_and_one_info_builder(monkeypatch):
    """Every environment starts an episode with AtmoTetherTask.start and reports AtmoTetherTask.info."""
    task = gym.make("AtmoTether-v0").unwrapped.task
    start = task.start(np.random.default_rng(3))
    assert isinstance(start, EpisodeStart) and start.observation.shape == (N_OBS,)
    marked = EpisodeStart(start.x, start.u, start.p, start.observation, -1.0, start.dynamic_pressure_Pa, 0.125)
    monkeypatch.setattr(AtmoTetherTask, "start", lambda self, rng, options=None: marked)
    original_info = AtmoTetherTask.info

    def info(self, *args):
        return {**original_info(self, *args), "built_by_task": True}

    monkeypatch.setattr(AtmoTetherTask, "info", info)
    _, single = gym.make("AtmoTether-v0").reset(seed=0)
    assert single["tension_N"] == -1.0 and single["bulge_amplitude"] == 0.125 and single["built_by_task"]
    _, batch = gym.make_vec("AtmoTether-v0", num_envs=2).reset(seed=0)
    assert batch["tension_N"].tolist() == [-1.0, -1.0] and batch["bulge_amplitude"].tolist() == [0.125, 0.125]
    assert "built_by_task" in batch
    sb3_env = sb3.AtmoTetherSB3VecEnv(2)
    assert np.array_equal(sb3_env.reset(), np.stack([start.observation] * 2))
    assert sb3_env.batch.tension.tolist() == [-1.0, -1.0]


def test_info_values_are_not_views_of_the_batch():
    venv = gym.make_vec("AtmoTether-v0", num_envs=2)
    _, infos = venv.reset(seed=0)
    before = {k: np.copy(v) for k, v in infos.items()}
    venv.step(np.full((2, 1), 0.9, np.float32))
    for key, value in before.items():
        assert np.array_equal(infos[key], value), key
