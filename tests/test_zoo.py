"""rl-baselines3-zoo trains every shipped config unchanged: ``python -m rl_zoo3.train --algo ALGO --env
AtmoTether-v0 --gym-packages tether_env --conf-file configs/NAME.yaml``, run from a folder outside the
repository, for a budget of one PPO rollout or a few SAC/TQC updates past ``learning_starts``.

It checks what the zoo writes (the model, the VecNormalize statistics, the config it used), that the model
learned (updates done) and that model and statistics load back and act. When the zoo fails, the test fails
with the tail of its output: a key the zoo cannot read, a ``vec_env_wrapper`` it cannot build, a keyword the
algorithm refuses.
"""

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import tether_env  # noqa: F401  (registers AtmoTether-v0 in this process too)
from agents.config import algorithm_class, config_algorithm

ROOT = Path(__file__).resolve().parents[1]
ENV = "AtmoTether-v0"
CONFIGS = sorted((ROOT / "configs").glob("*.yaml"))
#: The configs the default run trains through the zoo (one on-policy, one off-policy); the others are marked
#: slow (`python -m pytest -m slow`), so that the default run stays within CI's time.
ZOO_DEFAULT = ("ppo", "sac")
OFF_POLICY_STEPS = 50  # vectorised steps past learning_starts: with gradient_steps 2, 100 updates


class _ZooLoader(yaml.SafeLoader):
    """Reads the zoo's ``config.yml``, an OrderedDict of (key, value) pairs, as a dict; nothing is constructed."""


_ZooLoader.add_constructor(
    "tag:yaml.org,2002:python/object/apply:collections.OrderedDict",
    lambda loader, node: dict(loader.construct_sequence(node.value[0], deep=True)),
)


def _params(conf: Path) -> dict:
    return yaml.safe_load(conf.read_text())[ENV]


def _budget(conf: Path, algo: str) -> int:
    """One rollout for PPO and RecurrentPPO; ``learning_starts`` and a few vectorised steps for SAC and TQC."""
    params = _params(conf)
    if algo in ("ppo", "ppo_lstm"):
        return params["n_steps"] * params["n_envs"]
    return params.get("learning_starts", 100) + OFF_POLICY_STEPS * params["n_envs"]


def _tail(text: str, lines: int = 30) -> str:
    return "\n".join(text.strip().splitlines()[-lines:])


def run_zoo(cwd: Path, algo: str, conf: Path, n_timesteps: int) -> tuple[list[str], Path]:
    """Run the zoo's trainer as a user would, from ``cwd``; fail with its output's tail unless it exits 0.

    Parameters
    ----------
    cwd
        The folder it runs in; the logs go to ``cwd / "logs"``.
    algo
        The zoo's algorithm name.
    conf
        The zoo-format config file.
    n_timesteps
        Steps to train.

    Returns
    -------
    tuple[list[str], Path]
        The command line (without the interpreter) and the log folder.
    """
    logs = cwd / "logs"
    command = [
        *("-m", "rl_zoo3.train", "--algo", algo, "--env", ENV, "--gym-packages", "tether_env"),
        *("--conf-file", str(conf), "-n", str(n_timesteps), "--log-folder", str(logs)),
        *("--seed", "0", "--eval-freq", "-1", "--num-threads", "1"),
    ]
    done = subprocess.run([sys.executable, *command], cwd=cwd, capture_output=True, text=True, timeout=300)
    if done.returncode != 0:
        pytest.fail(
            f"python {' '.join(command)} exited {done.returncode}\n--- stderr (tail) ---\n{_tail(done.stderr)}\n"
            f"--- stdout (tail) ---\n{_tail(done.stdout, 10)}",
            pytrace=False,
        )
    return command, logs


@pytest.mark.parametrize(
    "conf",
    [pytest.param(c, id=c.stem, marks=() if c.stem in ZOO_DEFAULT else pytest.mark.slow) for c in CONFIGS],
)
def test_the_zoo_trains_the_shipped_config_unchanged(tmp_path, conf):
    algo = config_algorithm(conf)
    n_timesteps = _budget(conf, algo)
    _, logs = run_zoo(tmp_path, algo, conf, n_timesteps)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["logs"]  # nothing written beside the log folder

    run = logs / algo / f"{ENV}_1"
    model_file, stats_file = run / f"{ENV}.zip", run / ENV / "vecnormalize.pkl"
    for path in (model_file, stats_file, run / ENV / "config.yml", run / ENV / "args.yml"):
        assert path.is_file(), f"the zoo did not write {path.relative_to(tmp_path)}"
    saved = yaml.load((run / ENV / "config.yml").read_text(), Loader=_ZooLoader)
    for key in ("vec_env_wrapper", "n_envs", "policy_kwargs"):  # the hyperparameters it trained with
        assert saved.get(key) == _params(conf).get(key), key

    model = algorithm_class(algo).load(model_file, device="cpu")
    assert n_timesteps <= model.num_timesteps < n_timesteps + _params(conf)["n_envs"]
    assert model._n_updates > 0  # it learned, not only collected
    venv = VecNormalize.load(str(stats_file), DummyVecEnv([lambda: gym.make(ENV)]))
    assert venv.obs_rms.mean.shape == (10,) and venv.obs_rms.count >= n_timesteps
    obs = venv.reset()
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (1, 1) and np.all(np.abs(action) <= 1.0)


def test_a_zoo_failure_shows_the_zoos_error(tmp_path):
    """A key the algorithm does not take: the zoo raises, and the failure shows the zoo's own message."""
    raw = yaml.safe_load((ROOT / "configs" / "ppo.yaml").read_text())
    raw[ENV]["n_stepz"] = 128
    conf = tmp_path / "ppo.yaml"
    conf.write_text(yaml.safe_dump(raw))
    (tmp_path / "cwd").mkdir()
    with pytest.raises(pytest.fail.Exception) as failure:
        run_zoo(tmp_path / "cwd", "ppo", conf, 256)
    message = str(failure.value)
    assert "exited 1" in message and "n_stepz" in message and "Traceback" in message, message
