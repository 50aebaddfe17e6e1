"""AtmoTether-v0 on the flexible plant (plant="flexible"): a Gymnasium env like the rigid one, its start at
the flexible equilibrium, its keywords checked, and the single, vector and batched environments alike."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tether_env  # noqa: F401  (registers the env)
from tether_env.envs.vector import AtmoTetherVectorEnv

QUIET = {"altitude_offset_km": 0.0, "attitude_perturbation_rad": 0.0, "pitch_rate_perturbation_rad_s": 0.0}


def test_the_flexible_env_passes_gymnasiums_checker():
    env = gym.make("AtmoTether-v0", plant="flexible", tether_segments=8).unwrapped
    check_env(env, skip_render_check=True)


def test_at_its_equilibrium_with_lambda_held_the_flexible_plant_stays_put():
    env = gym.make("AtmoTether-v0", plant="flexible", bulge_amplitude=0.0, **QUIET)
    task = env.unwrapped.task
    _obs, info = env.reset(seed=0)
    start = info["altitude_error_km"]
    assert start == pytest.approx((task.flexible_equilibrium.rigid_state[0] - task.x_eq[0]) / 1e3)
    for _ in range(400):
        _, _, terminated, _, info = env.step(np.array([task.lam_eq], dtype=np.float32))
        assert not terminated
    assert abs(info["altitude_error_km"] - start) < 1e-3  # km, after 200 s
    assert info["tension_N"] == pytest.approx(task.flexible_equilibrium.tensions[0], rel=1e-4)
    assert not info["slack"] and info["tension_orbiter_N"] > info["tension_N"]
    assert info["bow_km"] == pytest.approx(task.flexible_equilibrium.bow_m / 1e3, rel=1e-3)  # about 3.9 km


def test_the_flexible_start_is_the_rigid_starts_offsets_about_the_flexible_equilibrium():
    rigid = gym.make("AtmoTether-v0")
    flexible = gym.make("AtmoTether-v0", plant="flexible")
    _, a = rigid.reset(seed=7)
    _, b = flexible.reset(seed=7)
    feq = flexible.unwrapped.task.flexible_equilibrium
    offset = (feq.rigid_state[0] - flexible.unwrapped.task.x_eq[0]) / 1e3
    assert b["altitude_error_km"] == pytest.approx(a["altitude_error_km"] + offset, abs=1e-9)
    assert b["bulge_amplitude"] == a["bulge_amplitude"]


def test_the_vector_env_steps_as_the_single_one():
    kwargs = {"plant": "flexible", "tether_segments": 6}
    single = gym.make("AtmoTether-v0", **kwargs)
    vector = AtmoTetherVectorEnv(num_envs=2, **kwargs)
    obs_v, _ = vector.reset(seed=3)
    obs_s, _ = single.reset(seed=4)
    np.testing.assert_array_equal(obs_v[1], obs_s)
    rng = np.random.default_rng(0)
    for _ in range(50):
        action = rng.uniform(0.3, 0.7, size=(2, 1)).astype(np.float32)
        obs_v, r_v, *_ = vector.step(action)
        obs_s, r_s, *_ = single.step(action[1])
        np.testing.assert_array_equal(obs_v[1], obs_s)
        assert r_v[1] == r_s


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"tether_EA_N": 5e4}, r"\['tether_EA_N'\] describe the flexible tether: pass them with plant='flexible'"),
        ({"plant": "elastic"}, r"plant = 'elastic' is not one of \['rigid', 'flexible'\]"),
        ({"plant": "flexible", "tether_EA_N": 10.0}, r"EA = 10.0 is outside the allowed range"),
        ({"plant": "flexible", "tether_segments": 0}, r"n_segments = 0 must be an integer"),
        ({"plant": "flexible", "tether_substeps": 2.5}, r"tether_substeps = 2.5 must be an integer in \[1, 1000\]"),
        (
            {"plant": "flexible", "thrust_law": "station_keeping"},
            r"'station_keeping' is not built for plant='flexible'",
        ),
        ({"plant": "flexible", "plant_overrides": {"l_t": 280e3}}, r"plant_overrides\['l_t'\] with plant='flexible'"),
        ({"plant": "flexible", "tether_damping_s": 2.0}, r"tether_substeps = 25 is too few .* at least 72 substeps"),
    ],
)
def test_bad_flexible_keywords_name_themselves(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym.make("AtmoTether-v0", **kwargs)


def test_the_rigid_plant_reports_no_flexible_keys():
    _, info = gym.make("AtmoTether-v0").reset(seed=0)
    assert not {"slack", "tension_orbiter_N", "bow_km"} & set(info)


def test_the_sb3_vecenv_runs_the_flexible_plant():
    from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

    venv = AtmoTetherSB3VecEnv(3, plant="flexible", tether_segments=6)
    obs = venv.reset()
    assert obs.shape == (3, 10)
    for _ in range(10):
        obs, rewards, dones, _ = venv.step(np.full((3, 1), 0.5, dtype=np.float32))
    assert np.all(np.isfinite(obs)) and rewards.shape == (3,) and not dones.any()
    assert venv.batch.Y.shape == (3, 7 + 4 * 6)


def test_evaluate_on_both_plants_pairs_each_agent_with_itself_on_the_rod(tmp_path):
    import csv
    import json

    from scripts import evaluate

    # The orbit suite reports its named scenario (paper-fig11) apart, on both plants.
    results = evaluate.main(
        ["--suite", "orbit", "--episodes", "2", "--plant", "both", "--workers", "1", "--out", str(tmp_path)]
    )
    assert set(results) == {"orbit", "orbit@flexible"}
    assert "paper-fig11" in results["orbit@flexible"]["lqr"]
    rows = list(csv.DictReader((tmp_path / "episodes.csv").open()))
    for agent in ("lqr", "trim"):
        returns = {
            suite: [
                float(r["return"]) for r in rows if r["suite"] == suite and r["agent"] == agent and not r["scenario"]
            ]
            for suite in results
        }
        gap = results["orbit@flexible"][agent]["paired_return_difference_vs_rigid"]["mean"]
        assert gap == pytest.approx(np.mean(np.subtract(returns["orbit@flexible"], returns["orbit"])))
        assert "paired_return_difference_vs_rigid" not in results["orbit"][agent]
    assert json.loads((tmp_path / "run.json").read_text())["plant"] == "both"
    assert "| return - the rigid plant's, paired" in (tmp_path / "results.md").read_text()
