"""The run-folder format (agents/workbench/runs.py): normalisation statistics as plain arrays, the evaluation history,
the lock, and the command-line helper."""

import numpy as np
import pytest
from stable_baselines3.common.vec_env import VecNormalize

from agents import errors
from agents.cli.common import ArgumentParser, run_cli
from agents.controllers import model_folder
from agents.errors import UserError
from agents.workbench import runs
from tether_env.envs.sb3 import AtmoTetherSB3VecEnv


def _trained_vecnormalize(**options) -> VecNormalize:
    """A VecNormalize whose statistics have moved away from their initial values."""
    venv = VecNormalize(AtmoTetherSB3VecEnv(3, episode_duration_s=5.0), gamma=0.97, clip_obs=7.0, **options)
    venv.seed(4)
    venv.reset()
    rng = np.random.default_rng(0)
    for _ in range(25):  # through episode ends too
        venv.step(rng.uniform(-1, 1, (3, 1)).astype(np.float32))
    return venv


def _state(venv: VecNormalize) -> dict:
    return {
        "obs": (venv.obs_rms.mean.tobytes(), venv.obs_rms.var.tobytes(), venv.obs_rms.count),
        "ret": (np.asarray(venv.ret_rms.mean).tobytes(), np.asarray(venv.ret_rms.var).tobytes(), venv.ret_rms.count),
        "options": tuple(getattr(venv, k) for k in ("clip_obs", "clip_reward", "gamma", "epsilon", "norm_obs")),
        "norm_reward": venv.norm_reward,
    }


@pytest.mark.parametrize("norm_reward", [True, False])
def test_normalization_npz_round_trips_a_vecnormalize_exactly(tmp_path, norm_reward):
    source = _trained_vecnormalize(norm_reward=norm_reward)
    path = tmp_path / "normalization.npz"
    model_folder.NormalizationStats.from_vecnormalize(source).save(path)
    with np.load(path, allow_pickle=False) as npz:  # plain arrays: no pickle needed, none possible
        assert all(npz[key].dtype != object for key in npz.files)
    loaded = model_folder.NormalizationStats.load(path)
    rebuilt = loaded.wrap(AtmoTetherSB3VecEnv(3), training=False)
    assert _state(rebuilt) == _state(source)
    obs = np.random.default_rng(1).normal(0.0, 3.0, (200, 10)).astype(np.float32)
    rewards = np.linspace(-1.0, 1.0, 200)
    assert np.array_equal(rebuilt.normalize_obs(obs), source.normalize_obs(obs))
    assert np.array_equal(rebuilt.normalize_reward(rewards), source.normalize_reward(rewards))
    assert np.array_equal(loaded.normalize_obs(obs), source.normalize_obs(obs))  # the agent's path, no VecEnv


def test_a_pickled_vecnormalize_converts_exactly(tmp_path):
    source = _trained_vecnormalize()
    source.save(str(tmp_path / model_folder.LEGACY_NORMALIZATION))
    model_folder.convert_vecnormalize_pickle(tmp_path)
    loaded = model_folder.NormalizationStats.load(tmp_path / model_folder.NORMALIZATION)
    assert _state(loaded.wrap(AtmoTetherSB3VecEnv(3), training=False)) == _state(source)


def test_a_broken_statistics_file_is_an_error_naming_it(tmp_path):
    path = tmp_path / "normalization.npz"
    path.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(errors.RunFolderError, match=r"normalization\.npz is not a readable npz file"):
        model_folder.NormalizationStats.load(path)
    np.savez(path, obs_mean=np.zeros(10))
    with pytest.raises(errors.RunFolderError, match="is not a normalisation file of format 1"):
        model_folder.NormalizationStats.load(path)
    stats = model_folder.NormalizationStats.from_vecnormalize(_trained_vecnormalize())
    with pytest.raises(errors.RunFolderError, match=r"shape \(10,\) do not fit observations of shape \(3,\)"):
        import gymnasium as gym
        from stable_baselines3.common.vec_env import DummyVecEnv

        stats.wrap(DummyVecEnv([lambda: gym.make("Pendulum-v1")]), training=False)


def test_the_evaluation_history_is_one_record_for_both_files(tmp_path):
    history = runs.EvaluationHistory()
    for t in (100, 200, 300):
        history.append(t, t / 100, [t, t + 2.0], [10, 12])
    history.save(tmp_path)
    loaded = runs.EvaluationHistory.load(tmp_path)
    assert loaded == history
    assert (tmp_path / "learning_curve.csv").read_text().splitlines() == [
        "timesteps,wall_s,mean_eval_return,std_eval_return",
        "100,1.00,101,1",
        "200,2.00,201,1",
        "300,3.00,301,1",
    ]
    assert runs.learning_curve_returns(tmp_path) == [101.0, 201.0, 301.0]
    assert loaded.until(250).timesteps == [100, 200] and loaded.until(50) == runs.EvaluationHistory()


def test_the_lock_is_exclusive_and_released(tmp_path):
    with runs.locked(tmp_path):
        with pytest.raises(errors.RunLockedError, match=r"is in use by process \d+"):
            with runs.locked(tmp_path):
                pass
    with runs.locked(tmp_path):  # released
        pass


def test_atomic_write_leaves_the_old_file_if_writing_fails(tmp_path):
    path = tmp_path / "run.json"
    path.write_text("old")

    def failing(tmp):
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        runs.atomic_write(path, failing)
    assert path.read_text() == "old"


def test_run_cli_prints_one_line_and_exits_2(capsys):
    def main(argv):
        args = ArgumentParser(prog="x").parse_args(argv)
        raise UserError(f"the value\n{args}\nis bad")

    with pytest.raises(SystemExit) as exc:
        run_cli(main, [], prog="tool")
    assert exc.value.code == 2
    assert capsys.readouterr().err == "tool: error: the value Namespace() is bad\n"
    with pytest.raises(SystemExit) as exc:
        run_cli(main, ["--nope"], prog="tool")
    assert exc.value.code == 2
    assert capsys.readouterr().err == "tool: error: unrecognized arguments: --nope (see --help)\n"

    def bug(argv):
        raise KeyError("a bug keeps its traceback")

    with pytest.raises(KeyError):
        run_cli(bug, [], prog="tool")
