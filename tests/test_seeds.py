"""Many seeds: the across-seed statistics (IQM, bootstrap interval), the seed choice by training-time
evaluations, the tables, ``atmotether seeds`` end to end on tiny runs, ``atmotether ship --as`` and the
residual agent's command in ``atmotether compare``."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from agents.controllers.model_folder import write_manifest
from agents.controllers.registry import TRAINED
from agents.errors import MissingFileError, UserError
from agents.workbench import seeds
from agents.workbench.shipping import choose_run, config_stem, ship_name
from scripts import seeds as seeds_script
from scripts import ship
from tests.helpers import cli_error, record_commit_order

# One test process runs the whole module (pytest-xdist): the tiny training runs, trained once.
pytestmark = pytest.mark.xdist_group("seeds")

ENV = "AtmoTether-v0"


def _fake_run(
    root: Path, stem: str, seed: int, returns, wall_s=None, algorithm: str | None = None, lqr_return=None
) -> Path:
    """A synthetic finished run folder of ``configs/<stem>.yaml`` (without normalisation, so no statistics file)
    whose ``model.zip`` is not a model: enough for everything that reads a folder without loading its policy."""
    raw = yaml.safe_load(Path(f"configs/{stem}.yaml").read_text())
    raw.pop("expert_init", None)  # tests/test_expert.py tests it
    raw[ENV].pop("normalize", None)
    run = root / f"{stem}_s{seed}"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(raw))
    (run / "model.zip").write_bytes(b"not a model")
    wall = np.linspace(60.0, 60.0 * len(returns), len(returns)) if wall_s is None else np.asarray(wall_s)
    steps = 100_000 * np.arange(1, len(returns) + 1)
    info = {
        "algorithm": algorithm or stem.split("_")[0],
        "seed": seed,
        "config": f"configs/{stem}.yaml",
        "wall_s": float(wall[-1]),
        "timesteps_done": int(steps[-1]),
    }
    if lqr_return is not None:  # the paired training-time evaluations' reference (agents/workbench/training.py)
        info["evaluation_reference"] = {"episodes": 32, "lqr_mean_return": float(lqr_return)}
    (run / "run.json").write_text(json.dumps(info))
    with (run / "learning_curve.csv").open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["timesteps", "wall_s", "mean_eval_return", "std_eval_return"])
        writer.writerows([int(t), float(w), float(r), 1.0] for t, w, r in zip(steps, wall, returns, strict=True))
    write_manifest(run)  # a folder is read only with its manifest (agents/controllers/manifest.py)
    return run


# --- statistics across seeds -----------------------------------------------------------------------------


def test_iqm_and_its_bootstrap_interval_on_known_numbers():
    x = [1.0, 2.0, 3.0, 4.0, 100.0]
    assert seeds.iqm(x) == pytest.approx(3.0)  # the middle three of five
    lo, hi = seeds.iqm_interval(x)
    assert lo <= 3.0 <= hi and hi < 100.0  # one diverged seed widens the interval but does not own it
    assert seeds.iqm_interval(x) == (lo, hi)  # a fixed generator: reproducible
    assert seeds.iqm([10.0, 11.0, 12.0, 30.0]) == pytest.approx(11.5)  # the middle two of four
    assert seeds.iqm([1.0, 2.0, 6.0]) == pytest.approx(3.0)  # three: trims nothing, the mean
    assert seeds.iqm_interval([5.0, 5.0, 5.0]) == (5.0, 5.0)  # percentile is defined where BCa is NaN
    assert all(math.isnan(v) for v in seeds.iqm_interval([7.0]))  # one seed has no interval
    assert math.isnan(seeds.iqm([]))


def test_minutes_to_reach_a_level():
    curve = {"wall_s": 60.0 * np.arange(1, 6), "mean_eval_return": np.array([1.0, 9.0, 2.0, 3.0, 11.0])}
    assert seeds.minutes_to_reach(curve, 5.0, window=1) == pytest.approx(2.0)  # one lucky evaluation
    assert seeds.minutes_to_reach(curve, 5.0) == pytest.approx(5.0)  # the mean of three: (2 + 3 + 11) / 3
    assert seeds.minutes_to_reach(curve, 6.0) is None
    assert seeds.minutes_to_reach(curve, math.nan) is None
    assert seeds.minutes_to_reach({k: v[:2] for k, v in curve.items()}, 0.0) is None  # fewer than three


def test_seed_runs_are_read_grouped_and_the_ship_choice_uses_training_evaluations_only(tmp_path):
    root = tmp_path / "runs"
    paths = [
        _fake_run(root, "ppo_residual", 0, [1.0, 2.0, 9.0, 9.0]),
        _fake_run(root, "ppo_residual", 1, [8.0, 8.0, 3.0, 4.0]),  # better early, worse at the end
        _fake_run(root, "ppo", 0, [0.0, 1.0]),
    ]
    runs = seeds.read_seed_runs(paths, last=2)
    expected = [("ppo_residual", 0, "ppo"), ("ppo_residual", 1, "ppo"), ("ppo", 0, "ppo")]
    assert [(r.config, r.seed, r.algorithm) for r in runs] == expected
    assert [r.validation_score for r in runs] == [9.0, 3.5, 0.5]
    assert runs[0].timesteps == 400_000 and runs[0].wall_s == 240.0 and runs[0].label == "ppo_residual_s0"
    assert list(seeds.group_by_config(runs)) == ["ppo_residual", "ppo"]
    chosen, stem, scores = choose_run(paths[:2], last=2)
    assert chosen == paths[0] and stem == "ppo_residual" and scores[paths[1]] == 3.5
    assert choose_run(paths[:2], last=4)[0] == paths[1]  # by the mean of the last `last` evaluations
    assert config_stem(paths[2]) == "ppo"


def test_the_ship_choice_pairs_each_seed_with_the_lqr_on_its_own_episodes(tmp_path):
    """Each seed evaluates on episodes of its own: the seed with the higher return on easier episodes (the LQR
    earns more there too) loses to the one further above the LQR."""
    easy = _fake_run(tmp_path, "ppo", 0, [14_000.0, 14_000.0], lqr_return=14_200.0)  # 200 below the LQR
    hard = _fake_run(tmp_path, "ppo", 1, [13_500.0, 13_500.0], lqr_return=13_000.0)  # 500 above it
    chosen, _, scores = choose_run([easy, hard], last=2)
    assert chosen == hard
    assert scores == {easy: pytest.approx(-200.0), hard: pytest.approx(500.0)}


def test_seed_runs_refuse_unfinished_duplicated_and_mixed_runs(tmp_path):
    root = tmp_path / "runs"
    done = _fake_run(root, "ppo", 0, [1.0])
    unfinished = [_fake_run(root, "ppo", s, [1.0]) for s in (1, 2)]
    for run in unfinished:
        (run / "model.zip").unlink()
    with pytest.raises(MissingFileError) as err:
        seeds.read_seed_runs([done, *unfinished])
    assert all(str(run) in str(err.value) for run in unfinished) and "not finished" in str(err.value)
    again = _fake_run(tmp_path / "elsewhere", "ppo", 0, [2.0])
    with pytest.raises(UserError, match="are both seed 0 of config ppo"):
        seeds.read_seed_runs([done, again])
    sac_named_ppo = _fake_run(tmp_path / "third", "ppo", 5, [2.0])
    info = json.loads((sac_named_ppo / "run.json").read_text())
    (sac_named_ppo / "config.yaml").write_text((_fake_run(tmp_path / "x", "sac", 0, [1.0]) / "config.yaml").read_text())
    (sac_named_ppo / "run.json").write_text(json.dumps({**info, "algorithm": "sac"}))
    write_manifest(sac_named_ppo)
    with pytest.raises(UserError, match=r"the runs of config ppo mix algorithms \['ppo', 'sac'\]"):
        seeds.read_seed_runs([done, sac_named_ppo])


def _rows(config: str, returns, diffs, ci_low=None):
    return [
        {
            "config": config,
            "seed": s,
            "run": f"runs/{config}_s{s}",
            "algorithm": "ppo",
            "timesteps": 3_000_000,
            "wall_s": 1200.0 + s,
            "validation_score": float(s),
            "n_episodes": 100,
            "mean_return": r,
            "mean_return_ci95": [r - 10.0, r + 10.0],
            "success_rate": 0.9,
            "paired_difference_vs_lqr": d,
            "paired_difference_vs_lqr_ci95": [d - 1.0 if ci_low is None else ci_low, d + 1.0],
        }
        for s, (r, d) in enumerate(zip(returns, diffs, strict=True))
    ]


def test_config_summary_and_the_markdown_tables():
    rows = _rows("ppo_residual", [1.0, 2.0, 3.0, 4.0, 100.0], [10.0, 20.0, 30.0, 40.0, -500.0]) + _rows(
        "sac", [7.0], [-3.0]
    )
    shipped = {
        "ppo_residual": {"seed": 3, "run": "runs/ppo_residual_s3", "validation_score": 3.0},
        "sac": {"seed": 0, "run": "runs/sac_s0", "validation_score": 0.0},
    }
    lqr = {"n_episodes": 100, "mean_return": 5.0, "mean_return_ci95": [4.0, 6.0], "success_rate": 1.0}
    curves = {
        row["run"]: {
            "wall_s": np.array([600.0, 1200.0, 1800.0, 2400.0]),
            "mean_eval_return": np.array([0.0, 0.0, 0.0, 18.0 * (row["seed"] % 2)]),  # seeds 1, 3 reach 6 at 40 min
        }
        for row in rows
    }
    summary = seeds.config_summary(rows, shipped, lqr, {"ppo_residual": 6.0, "sac": math.nan}, curves)
    s = summary["ppo_residual"]
    assert s["n_seeds"] == 5 and s["seeds"] == [0, 1, 2, 3, 4]
    assert s["iqm_mean_return"] == pytest.approx(3.0) and s["iqm_paired_difference_vs_lqr"] == pytest.approx(20.0)
    lo, hi = s["iqm_mean_return_ci95"]
    assert lo <= 3.0 <= hi < 100.0
    assert s["seeds_better_than_lqr"] == 4 and s["seeds_worse_than_lqr"] == 1
    assert s["minutes_to_lqr_training_level"] == [None, 40.0, None, 40.0, None]
    assert s["seeds_at_lqr_training_level_within_budget"] == 0  # 40 min is past the 30-minute budget
    assert s["shipped_seed"] == 3
    assert all(math.isnan(v) for v in summary["sac"]["iqm_mean_return_ci95"])  # one seed has no interval
    assert summary["sac"]["seeds_at_lqr_training_level_within_budget"] is None  # no line measured
    report = {"suite": "nominal", "last": 10, "lqr": lqr, "runs": rows, "configs": summary}
    md = seeds.seeds_markdown(report)
    assert "| ppo_residual | 5 | 3 [" in md and "| 20 [" in md and "| 4 / 1 of 5 | 6 | 0 of 5 | 3 |" in md
    assert "| sac | 1 | 7 n/a | -3 n/a | 0 / 1 of 1 | n/a | n/a | 0 |" in md
    assert "| ppo_residual | 3 | 3.00M | 20.1 | 3 | 4 [-6, 14] | 90% | 40 [39, 41] | 40.0 | yes |" in md
    assert "| ppo_residual | 2 | 3.00M | 20.0 | 2 | 3 [-7, 13] | 90% | 30 [29, 31] | not reached |  |" in md
    assert (
        sum(line.startswith("|---|") for line in md.splitlines()) == 2
    )  # two tables, a README can include them as they are
    assert "nominal suite (100 episodes" in md and "LQR mean return 5" in md


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["{run}", "--suite", "hard"], "argument --suite: invalid choice: 'hard'"),
        (["{run}", "--episodes", "0"], "--episodes 0 must be at least 1"),
        (["{run}", "--workers", "0"], "--workers 0 must be at least 1"),
        (["{run}", "--seed", "-1"], "--seed -1 must be an integer >= 0"),
        (["{run}", "--last", "0"], "--last 0 must be at least 1"),
        (["{run}", "--lqr-episodes", "-1"], "--lqr-episodes -1 must be at least 0"),
        (["{tmp}/nowhere"], "model folder .*nowhere does not exist"),
        (["{unfinished}"], "model.zip is missing .*leave out runs that are not finished"),
    ],
)
def test_seeds_mistakes_are_one_line(tmp_path, capsys, argv, message):
    import re

    run = _fake_run(tmp_path / "runs", "ppo", 0, [1.0])
    unfinished = _fake_run(tmp_path / "runs", "ppo", 1, [1.0])
    (unfinished / "model.zip").unlink()
    out = tmp_path / "out"
    argv = [a.format(tmp=tmp_path, run=run, unfinished=unfinished) for a in argv]
    assert re.search(message, cli_error(seeds_script.main, [*argv, "--out", str(out)], capsys))
    assert not out.exists()


# --- ship --as -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("stem", "extra", "message"),
    [
        (
            "ppo",
            ["--as", "lqr"],
            f"--as 'lqr' is not an agent a model can be shipped as: choose one of {', '.join(TRAINED)}",
        ),
        ("ppo", ["--as", "dqn"], "--as 'dqn' is not an agent a model can be shipped as"),
        ("ppo", ["--as", "sac"], "--as 'sac' does not fit the runs, which are ppo policies: ship them as ppo"),
        ("ppo_residual", ["--as", "ppo"], "which are residual ppo policies: ship them as ppo_residual"),
        ("sac", ["--as", "sac_residual"], "which are sac policies: ship them as sac"),
        ("ppo_lstm", [], "config stem 'ppo_lstm' is not an agent a model can be shipped as: give --as NAME"),
    ],
)
def test_ship_as_refuses_names_that_do_not_fit(tmp_path, monkeypatch, capsys, stem, extra, message):
    import agents

    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    run = _fake_run(tmp_path / "runs", stem, 0, [1.0], algorithm="ppo_lstm" if stem == "ppo_lstm" else None)
    assert message in cli_error(ship.main, [str(run), *extra], capsys)
    assert not (tmp_path / "models").exists()


def test_ship_refuses_runs_of_several_configs_naming_them(tmp_path, monkeypatch, capsys):
    import agents

    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    a = _fake_run(tmp_path / "runs", "ppo", 0, [1.0])
    b = _fake_run(tmp_path / "runs", "ppo_residual", 1, [2.0])  # the same algorithm, another config
    message = cli_error(ship.main, [str(a), str(b)], capsys)
    assert "mix algorithms or configs" in message and f"{a} (ppo, ppo)" in message
    assert f"{b} (ppo_residual, ppo)" in message
    assert not (tmp_path / "models").exists()


def test_ship_name_defaults_to_the_config_stem(tmp_path):
    assert ship_name([_fake_run(tmp_path, "ppo_residual", 0, [1.0])]) == "ppo_residual"
    assert ship_name([_fake_run(tmp_path, "sac_residual", 0, [1.0])]) == "sac_residual"
    assert ship_name([_fake_run(tmp_path, "tqc", 0, [1.0])]) == "tqc"


# --- the residual agent's command ------------------------------------------------------------------------


class _LinearCorrection:
    """A stand-in policy whose correction is ``w @ obs`` (``w = 0``: no correction)."""

    def __init__(self, w):
        self.w = np.asarray(w, dtype=np.float64)

    def predict_raw(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float64)
        return (obs @ self.w)[..., None].astype(np.float32), state


def test_a_residual_agents_command_and_gain_are_the_whole_controllers():
    import gymnasium as gym

    from agents.controllers.lqr import LQRAgent
    from agents.controllers.residual import ResidualAgent, residual_command
    from agents.workbench.policy_analysis import policy_gain

    env = gym.make(ENV)
    task = env.unwrapped.task
    lqr = LQRAgent(env)
    zero = ResidualAgent(_LinearCorrection(np.zeros(10)), env, 0.2)
    assert policy_gain(zero, task.lam_eq) == policy_gain(lqr, task.lam_eq)  # no correction: exactly the LQR
    w = np.zeros(10)
    w[0] = 0.5  # a correction on the first observation entry
    agent = ResidualAgent(_LinearCorrection(w), env, 0.2)
    obs = np.stack([env.reset(seed=s)[0] for s in range(5)])
    expected = np.clip(lqr.command(obs) + 0.2 * np.clip(obs @ w, -1, 1)[:, None], -1, 1)
    np.testing.assert_allclose(agent.command(obs), expected, atol=1e-6)
    np.testing.assert_allclose(agent.predict(obs)[0], residual_command(lqr, obs @ w, obs, 0.2), atol=1e-6)
    gain, reference = policy_gain(agent, task.lam_eq), policy_gain(lqr, task.lam_eq)
    from tether_env.envs.observation import OBSERVATION_SCALE

    assert gain["K"][0] == pytest.approx(reference["K"][0] - 0.2 * 0.5 / OBSERVATION_SCALE[0], rel=1e-3)
    assert gain["K"][1:] == pytest.approx(reference["K"][1:], rel=1e-6, abs=1e-12)


# --- end to end on tiny real runs ------------------------------------------------------------------------

TINY = {"n_envs": 4, "n_steps": 128, "batch_size": 256, "n_epochs": 2}


def _tiny_run(root: Path, stem: str, seed: int) -> Path:
    """A real 2-rollout PPO run (1024 steps, 100-s episodes) of ``configs/<stem>.yaml``, in ``root/runs``."""
    from agents.config import load_config
    from agents.workbench.settings import TrainSettings
    from agents.workbench.training import start_run

    raw = yaml.safe_load(Path(f"configs/{stem}.yaml").read_text())
    raw.pop("expert_init", None)  # tests/test_expert.py tests it
    raw[ENV].update(TINY)
    raw[ENV]["env_kwargs"]["episode_duration_s"] = 100.0
    path = root / f"{stem}.yaml"
    path.write_text(yaml.safe_dump(raw))
    run = root / "runs" / f"{stem}_s{seed}"
    settings = TrainSettings(eval_freq=512, eval_episodes=2, checkpoint_freq=512)
    start_run(load_config(path).with_timesteps(1024), run, seed, settings, "", str(path), progress=False)
    return run


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("tiny")
    return [_tiny_run(root, "ppo_residual", 0), _tiny_run(root, "ppo_residual", 1), _tiny_run(root, "ppo", 0)]


def _short_episodes(monkeypatch, duration_s: float = 200.0) -> None:
    """The suites' episodes as they are but ``duration_s`` long (their seeds, initial states and phases kept), so
    that the command runs end to end in seconds; the runner makes each episode's environment from them."""
    from dataclasses import replace

    from agents.workbench import runner, suites

    def short(*args, **kwargs):
        specs = suites.suite_episodes(*args, **kwargs)
        return [replace(spec, env_kwargs={**spec.env_kwargs, "episode_duration_s": duration_s}) for spec in specs]

    monkeypatch.setattr(runner, "suite_episodes", short)


def test_seeds_end_to_end_on_tiny_runs(tmp_path, monkeypatch, tiny_runs, capsys):
    _short_episodes(monkeypatch)
    events = record_commit_order(monkeypatch, seeds, "seeds_report")
    out = tmp_path / "seeds"
    argv = [*map(str, tiny_runs), "--out", str(out), "--suite", "nominal", "--episodes", "2", "--lqr-episodes", "4"]
    report = seeds_script.main([*argv, "--no-progress"])
    assert sorted(p.name for p in out.iterdir()) == ["episodes.csv", "seeds.json", "seeds.md", "seeds.png"]
    assert json.loads((out / "seeds.json").read_text()) == json.loads(json.dumps(report))
    assert events[:2] == ["commit", "work"] and report["git_commit"] == "commit 1"  # the code the episodes ran
    assert [(r["config"], r["seed"]) for r in report["runs"]] == [("ppo_residual", 0), ("ppo_residual", 1), ("ppo", 0)]
    assert list(report["configs"]) == ["ppo_residual", "ppo"]
    with (out / "episodes.csv").open() as fh:
        episodes = list(csv.DictReader(fh))
    assert len(episodes) == 5 * 2  # the LQR, the trim baseline and three seeds, on the same two episodes
    lqr = {e["episode"]: float(e["return"]) for e in episodes if e["agent"] == "lqr"}
    for row in report["runs"]:
        mine = [
            float(e["return"]) - lqr[e["episode"]] for e in episodes if e["agent"] == f"{row['config']}_s{row['seed']}"
        ]
        assert row["paired_difference_vs_lqr"] == pytest.approx(np.mean(mine))
        assert row["timesteps"] == 1024 and row["n_episodes"] == 2
    residual = report["configs"]["ppo_residual"]
    chosen, _, _ = choose_run(tiny_runs[:2], last=10)
    assert residual["shipped_run"] == str(chosen) and residual["n_seeds"] == 2
    assert residual["iqm_mean_return"] == pytest.approx(np.mean([r["mean_return"] for r in report["runs"][:2]]))
    assert math.isfinite(residual["lqr_training_distribution_mean_return"])
    assert report["bootstrap"]["method"] == "percentile" and report["command"].startswith("python -m scripts.seeds")
    md = (out / "seeds.md").read_text()
    assert md in capsys.readouterr().out and "| ppo_residual | 2 |" in md and "| ppo | 0 | 1,024 |" in md


def test_ship_as_and_compare_a_residual_run(tmp_path, monkeypatch, tiny_runs):
    import gymnasium as gym

    import agents
    from agents import make_agent
    from agents.controllers.registry import shipped_agents
    from agents.controllers.residual import ResidualAgent
    from scripts import compare

    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    assert shipped_agents() == []
    target = ship.main([str(tiny_runs[0]), str(tiny_runs[1]), "--last", "2"])  # ships as its config stem
    assert target == tmp_path / "models" / "ppo_residual"
    assert ship.main([str(tiny_runs[2]), "--as", "ppo"]) == tmp_path / "models" / "ppo"
    assert shipped_agents() == ["ppo", "ppo_residual"]
    env = gym.make(ENV)
    agent = make_agent("ppo_residual", env)
    assert isinstance(agent, ResidualAgent)
    obs, _ = env.reset(seed=0)
    assert agent.command(obs).shape == (1,) and env.action_space.contains(agent.predict(obs)[0])
    report = compare.main(["--out", str(tmp_path / "cmp"), "--lqr-episodes", "1"])  # the shipped ones by default
    assert set(report["gains"]) == {"lqr", "paper_continuous", "ppo", "ppo_residual"}
    assert len(report["gains"]["ppo_residual"]["K"]) == 7


# --- shipping a best checkpoint, chosen on held-out validation episodes -----------------------------------


def test_validation_episodes_are_their_own():
    """Fixed by their seed, and apart from every run's training-time evaluation episodes and from the suites'."""
    from agents.config import load_config
    from agents.workbench.suites import suite_episodes
    from agents.workbench.training_evaluation import training_episodes
    from agents.workbench.validation import validation_episodes

    cfg = load_config("configs/ppo_scratch.yaml")
    held_out = validation_episodes(cfg, 64)
    assert [s.seed for s in held_out] == [s.seed for s in validation_episodes(cfg, 64)]
    assert all(s.env_kwargs == cfg.env_kwargs and s.suite == "validation" for s in held_out)
    seen = {s.seed for run_seed in range(10) for s in training_episodes(cfg, run_seed, 32)}
    seen |= {s.seed for suite in ("nominal", "orbit", "orbit_held", "stress") for s in suite_episodes(suite, 0, 100)}
    assert not seen & {s.seed for s in held_out}
    assert {s.seed for s in validation_episodes(cfg, 8, seed=1)} != {s.seed for s in held_out[:8]}
    with pytest.raises(UserError, match="validation episodes = 1 must be an integer >= 2"):
        validation_episodes(cfg, 1)


def test_the_validation_choice_is_the_largest_paired_difference():
    from agents.workbench.training_evaluation import PairedSummary
    from agents.workbench.validation import Candidate, Validation

    def summary(diff):
        return PairedSummary(100.0 + diff, 1.0, 100.0, 1.0, diff, (diff - 1.0, diff + 1.0))

    a, b, c = Candidate(Path("r0"), "final"), Candidate(Path("r0"), "best"), Candidate(Path("r1"), "final")
    with pytest.raises(UserError, match="checkpoint = 'both' must be one of final, best"):
        Candidate(Path("r0"), "both")  # a model of a run is one or the other
    result = Validation(4, 0, {a: summary(-5.0), b: summary(3.0), c: summary(2.0)})
    assert result.chosen == b
    record = result.record()
    assert record["run"] == "r0" and record["checkpoint"] == "best" and len(record["candidates"]) == 3
    assert [row["paired_difference_vs_lqr"] for row in record["candidates"]] == [-5.0, 3.0, 2.0]
    assert sum("<- chosen" in line for line in result.lines()) == 1 and "r0/best" in result.lines()[2]


def test_a_best_checkpoint_is_not_chosen_by_the_evaluations_that_picked_it(tmp_path, monkeypatch, capsys, tiny_runs):
    import agents

    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    runs = [str(r) for r in tiny_runs[:2]]
    message = cli_error(ship.main, [*runs, "--checkpoint", "best"], capsys)
    assert "--checkpoint best needs --validation-episodes N" in message
    message = cli_error(ship.main, [*runs, "--checkpoint", "both", "--validation-episodes", "1"], capsys)
    assert "--validation-episodes 1 must be at least 2" in message
    no_best = tmp_path / "no_best"
    import shutil

    shutil.copytree(tiny_runs[0], no_best)
    shutil.rmtree(no_best / "best")
    message = cli_error(ship.main, [str(no_best), "--checkpoint", "best", "--validation-episodes", "2"], capsys)
    assert f"{no_best} has no best checkpoint" in message
    assert not (tmp_path / "models").exists()


def test_ship_both_checkpoints_on_held_out_episodes(tmp_path, monkeypatch, capsys, tiny_runs):
    """Four candidates (two runs, final and best) and the LQR on the same held-out episodes; the chosen one is
    shipped with the run's record and curve, the table in shipping.json, and a manifest that holds."""
    import agents
    from agents.controllers import manifest
    from agents.controllers.model_folder import read_model_folder
    from agents.workbench.runner import build_agent, run_labelled
    from agents.workbench.validation import validation_episodes

    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    argv = [*map(str, tiny_runs[:2]), "--checkpoint", "both", "--validation-episodes", "3", "--no-progress"]
    target = ship.main(argv)
    out = capsys.readouterr().out
    assert "held-out validation: 3 episodes" in out and out.count("<- chosen") == 1
    record = json.loads((target / "shipping.json").read_text())
    rows = {(row["run"], row["checkpoint"]): row for row in record["candidates"]}
    assert set(rows) == {(str(run), kind) for run in tiny_runs[:2] for kind in ("final", "best")}
    best = max(rows.values(), key=lambda row: row["paired_difference_vs_lqr"])
    assert (record["run"], record["checkpoint"]) == (best["run"], best["checkpoint"])
    source = Path(record["run"]) if record["checkpoint"] == "final" else Path(record["run"]) / "best"
    assert manifest.file_sha256(target / "model.zip") == manifest.file_sha256(source / "model.zip")
    assert (target / "run.json").read_text() == (Path(record["run"]) / "run.json").read_text()
    assert (target / "best.json").exists() == (record["checkpoint"] == "best")
    read_model_folder(target)  # its manifest holds
    # the table's numbers are the candidates' on those episodes, paired with the LQR's
    specs = validation_episodes(read_model_folder(tiny_runs[0]).config, 3)
    lqr = run_labelled(build_agent("lqr", specs[0].env_kwargs), "lqr", specs)
    mine = run_labelled(build_agent(f"c={tiny_runs[1] / 'best'}", specs[0].env_kwargs), "c", specs)
    expected = np.mean([m.episode_return - r.episode_return for m, r in zip(mine, lqr, strict=True)])
    assert rows[(str(tiny_runs[1]), "best")]["paired_difference_vs_lqr"] == pytest.approx(expected)
    assert record["lqr_mean_return"] == pytest.approx(np.mean([r.episode_return for r in lqr]))


def test_seeds_of_the_best_checkpoints(tmp_path, monkeypatch, tiny_runs, capsys):
    """``--checkpoint best`` plays every run's best/ (the runner is given those folders) and says so."""
    from agents.workbench import runner

    _short_episodes(monkeypatch)
    names = []
    plan = runner.plan_evaluation

    def recording(agents, *args, **kwargs):
        names.extend(agents)
        return plan(agents, *args, **kwargs)

    monkeypatch.setattr(runner, "plan_evaluation", recording)
    argv = [*map(str, tiny_runs[:2]), "--out", str(tmp_path / "s"), "--episodes", "2", "--lqr-episodes", "0"]
    report = seeds_script.main([*argv, "--checkpoint", "best", "--no-progress"])
    assert names[1:] == [f"ppo_residual_s{i}={run / 'best'}" for i, run in enumerate(tiny_runs[:2])]
    assert report["checkpoint"] == "best"
    saved = [json.loads((run / "best" / "best.json").read_text())["timesteps"] for run in tiny_runs[:2]]
    assert [row["timesteps"] for row in report["runs"]] == saved  # the checkpoints' steps, not the runs'
    assert "every seed's best checkpoint" in (tmp_path / "s" / "seeds.md").read_text()
    no_best = tmp_path / "no_best"
    import shutil

    shutil.copytree(tiny_runs[2], no_best)
    shutil.rmtree(no_best / "best")
    message = cli_error(seeds_script.main, [str(no_best), "--out", str(tmp_path / "t"), "--checkpoint", "best"], capsys)
    assert f"{no_best} has no best checkpoint" in message


def test_ship_a_best_checkpoint(tmp_path, tiny_runs):
    """The best checkpoint's model, statistics and config, with its run's record and curve and its best.json;
    the choice given is kept in shipping.json and the folder's manifest holds."""
    from agents.controllers import manifest
    from agents.controllers.model_folder import read_model_folder
    from agents.workbench.shipping import ship as ship_folder

    run, target = tiny_runs[1], tmp_path / "models" / "ppo_residual"
    assert ship_folder(run, target, 5, checkpoint="best", choice={"checkpoint": "best"}) is None
    for name in ("model.zip", "normalization.npz", "config.yaml", "best.json"):
        assert manifest.file_sha256(target / name) == manifest.file_sha256(run / "best" / name), name
    for name in ("run.json", "learning_curve.csv"):
        assert (target / name).read_bytes() == (run / name).read_bytes(), name
    assert json.loads((target / "shipping.json").read_text()) == {"checkpoint": "best"}
    assert read_model_folder(target).manifest.files.keys() >= {"model.zip", "learning_curve.csv"}
