"""The training curriculum: its config, the batch's start distribution, promotions and resume."""

import json
import logging
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from agents.config import STAGE_KEYS, ConfigError, load_config, parse_config
from agents.workbench import runs
from scripts import train
from tether_env.envs.atmotether import START_KEYWORDS
from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

ENV = "AtmoTether-v0"


def _raw(curriculum, **env_kwargs) -> dict:
    raw = yaml.safe_load(Path("configs/ppo_scratch.yaml").read_text())
    raw[ENV]["env_kwargs"] = {**raw[ENV]["env_kwargs"], **env_kwargs}
    raw["curriculum"] = curriculum
    return raw


def test_the_scratch_config_has_a_curriculum_the_zoo_does_not_read() -> None:
    cfg = load_config("configs/ppo_scratch.yaml")
    assert cfg.curriculum is not None and len(cfg.curriculum.stages) >= 2
    assert cfg.curriculum.stages[0]["altitude_offset_km"] == 0.0
    raw = yaml.safe_load(Path("configs/ppo_scratch.yaml").read_text())
    assert parse_config({ENV: raw[ENV]}, "ppo").curriculum is None  # the zoo's reading: the env id's entry only


@pytest.mark.parametrize(
    ("curriculum", "pattern"),
    [
        ({"stages": []}, r"curriculum.stages = \[\] must be a non-empty list"),
        ([1, 2], r"curriculum = \[1, 2\] must be a mapping"),
        ({"stages": [{}], "patience": 3}, r"unknown key\(s\) \['patience'\] in curriculum"),
        ({"stages": [{"thrust_law": "held"}]}, r"curriculum.stages\[0\]: \['thrust_law'\] cannot change"),
        ({"stages": [{"altitude_offset_km": 99.0}]}, r"curriculum.stages\[0\]: .*altitude_offset_km"),
        ({"stages": [3]}, r"curriculum.stages\[0\] = 3 must be a mapping"),
        ({"stages": [{}], "promote_at": 0.0}, r"curriculum.promote_at = 0.0 must be a number in \(0, 1\]"),
        ({"stages": [{}], "window": 0}, r"curriculum.window = 0 must be an integer >= 1"),
        ({"stages": [{}], "settled_km": 0.0}, r"curriculum.settled_km = 0.0 must be a number in \(0, inf\)"),
        ({"stages": [{}], "settled_km": "1"}, r"curriculum.settled_km = '1' must be a number"),
    ],
)
def test_curriculum_errors_name_the_key_and_the_value(curriculum, pattern) -> None:
    with pytest.raises(ConfigError, match=pattern):
        parse_config(_raw(curriculum), "ppo")


def test_stage_keys_are_the_environments_start_keywords() -> None:
    assert STAGE_KEYS == START_KEYWORDS
    assert "thrust_law" not in START_KEYWORDS and "plant_overrides" not in START_KEYWORDS


def test_set_start_distribution_changes_only_the_episodes_that_start() -> None:
    venv = AtmoTetherSB3VecEnv(3, altitude_offset_km=10.0)
    venv.seed(0)
    venv.reset()
    assert venv.batch.max_steps == 16_218
    x_before = venv.batch.X.copy()
    venv.set_start_distribution(
        altitude_offset_km=0.0, attitude_perturbation_rad=0.0, pitch_rate_perturbation_rad_s=0.0, episode_duration_s=2.0
    )
    np.testing.assert_array_equal(venv.batch.X, x_before)  # the running episodes are untouched
    assert venv.batch.max_steps == 4
    for _ in range(4):
        _, _, dones, infos = venv.step(np.full((3, 1), venv.task.lam_eq, dtype=np.float32))
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
    np.testing.assert_array_equal(venv.task.altitude_error_km(venv.batch.X), 0.0)  # new starts: at the equilibrium
    np.testing.assert_array_equal(venv.batch.steps, 0)
    venv.set_start_distribution()  # the batch's own keywords again
    assert venv.batch.max_steps == 16_218 and venv.task.config.altitude_offset_km == 10.0
    with pytest.raises(ValueError, match=r"\['thrust_law'\] change the plant or the step"):
        venv.set_start_distribution(thrust_law="held")
    with pytest.raises(ValueError, match="episode_duration_s"):
        venv.set_start_distribution(episode_duration_s=-1.0)


def _tiny_curriculum_run(tmp_path, timesteps: int):
    raw = yaml.safe_load(Path("configs/ppo_scratch.yaml").read_text())
    raw[ENV].update(n_envs=4, n_steps=128, batch_size=256, n_epochs=1, env_kwargs={"episode_duration_s": 100.0})
    raw[ENV]["vec_env_wrapper"] = []
    # Episodes of 2 and 4 steps end at their time limit whatever the policy does: both stages promote.
    raw["curriculum"] = {
        "promote_at": 0.5,
        "window": 8,
        "stages": [{"episode_duration_s": 1.0}, {"episode_duration_s": 2.0}],
    }
    path = tmp_path / "ppo_curriculum.yaml"
    path.write_text(yaml.safe_dump(raw))
    argv = ["--config", str(path), "--out", str(tmp_path / "runs"), "--timesteps", str(timesteps)]
    return train.main(
        [*argv, "--eval-freq", "512", "--eval-episodes", "2", "--checkpoint-freq", "512", "--no-progress"]
    )


def test_the_curriculum_promotes_and_a_resume_returns_to_the_checkpoints_stage(tmp_path) -> None:
    run = _tiny_curriculum_run(tmp_path, 1024)
    promotions = runs.read_promotions(run)
    assert [p["stage"] for p in promotions] == [1, 2]
    # Stage 0's episodes last 2 steps: the 4 environments have ended 8 after 4 steps (16 timesteps); then 8 of
    # stage 1's 4 steps each after 8 more.
    assert [p["timesteps"] for p in promotions] == [16, 48]
    # A promotion after the checkpoint a resume starts from is forgotten: the run goes back to that stage.
    late = {"stage": 3, "timesteps": 10**9, "wall_s": 0.0}
    runs.write_promotions(run, [*promotions, late])
    train.main(["--resume", str(run), "--timesteps", "1536", "--no-progress"])
    assert runs.read_promotions(run) == promotions
    assert json.loads((run / "run.json").read_text())["resumes"][0]["from_timesteps"] == 1024


def test_a_stage_that_does_not_promote_reports_its_progress(tmp_path, caplog) -> None:
    # The window outlasts the run, so stage 0 never promotes; its 2-step episodes all hold to the time limit.
    raw = yaml.safe_load(Path("configs/ppo_scratch.yaml").read_text())
    raw[ENV].update(n_envs=4, n_steps=128, batch_size=256, n_epochs=1, env_kwargs={"episode_duration_s": 100.0})
    raw[ENV]["vec_env_wrapper"] = []
    raw["curriculum"] = {"promote_at": 0.5, "window": 10**6, "stages": [{"episode_duration_s": 1.0}]}
    path = tmp_path / "ppo_curriculum.yaml"
    path.write_text(yaml.safe_dump(raw))
    argv = ["--config", str(path), "--out", str(tmp_path / "runs"), "--timesteps", "512", "--no-progress"]
    with caplog.at_level(logging.INFO, logger="agents.workbench.curriculum"):
        run = train.main([*argv, "--eval-freq", "512", "--eval-episodes", "2", "--checkpoint-freq", "512"])
    assert runs.read_promotions(run) == []
    reports = [r.getMessage() for r in caplog.records if "episodes held" in r.getMessage()]
    # One line in 512 steps (a line per REPORT_EVERY), after the first rollout's 4 x 128 steps.
    assert len(reports) == 1
    assert re.fullmatch(
        r"curriculum stage 0 of 1 at 512 steps: \d+% of the last \d+ episodes held \(promotion at 50% of 1000000\)",
        reports[0],
    )


@pytest.mark.parametrize("offset_km, promoted", [(0.0, True), (10.0, False)])
def test_with_settled_km_only_episodes_that_end_near_the_target_promote(tmp_path, offset_km, promoted) -> None:
    # 2-step episodes all reach their time limit; from the equilibrium they end on the target, from starts
    # drawn in +/-10 km 2 steps cannot bring them within 0.5 km (but for the few drawn there).
    raw = yaml.safe_load(Path("configs/ppo_scratch.yaml").read_text())
    raw[ENV].update(n_envs=4, n_steps=128, batch_size=256, n_epochs=1, env_kwargs={"episode_duration_s": 100.0})
    raw[ENV]["vec_env_wrapper"] = []
    stage = {"episode_duration_s": 1.0, "altitude_offset_km": offset_km}
    raw["curriculum"] = {"promote_at": 0.5, "window": 8, "settled_km": 0.5, "stages": [stage]}
    path = tmp_path / "ppo_curriculum.yaml"
    path.write_text(yaml.safe_dump(raw))
    argv = ["--config", str(path), "--out", str(tmp_path / "runs"), "--timesteps", "512", "--no-progress"]
    run = train.main([*argv, "--eval-freq", "512", "--eval-episodes", "2", "--checkpoint-freq", "512"])
    assert [p["stage"] for p in runs.read_promotions(run)] == ([1] if promoted else [])
