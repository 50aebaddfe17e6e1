"""Hyperparameter studies (agents/workbench/tuning.py, ``atmotether tune``): worker processes sharing a study in a
journal
file and in a PostgreSQL server, the best trial written as a config that reproduces it, the search spaces, the
sampler's seeding, pruning, and mistakes as one line."""

import collections
import copy
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import optuna
import pytest
import yaml
from optuna.trial import TrialState

from agents.cli.common import run_cli
from agents.config import RESIDUAL, SHAPING, load_config, parse_config, parse_policy_kwargs
from agents.workbench import runs, tuning
from agents.workbench.settings import TrainSettings
from agents.workbench.training import start_run
from scripts import tune

ROOT = Path(__file__).resolve().parents[1]
ENV = "AtmoTether-v0"
#: Tiny trials: 2 environments, 10 s episodes (20 steps), 256 steps (or one rollout), 2 evaluations of 2 episodes;
#: mini-batches of at most the configs' rollout (n_steps 256 x 2 environments).
TINY = {"n_envs": 2, "n_epochs": 1, "batch_size": 256}
TRIAL = ["--trial-timesteps", "256", "--evaluations", "2", "--eval-episodes", "2", "--no-progress"]


def _tiny_config(tmp_path: Path, name: str = "ppo_residual") -> Path:
    raw = yaml.safe_load((ROOT / "configs" / f"{name}.yaml").read_text())
    raw.pop("expert_init", None)  # tests/test_expert.py tests it
    raw.pop("curriculum", None)  # tests/test_curriculum.py tests it
    params = raw[ENV]
    params.update(TINY if name.startswith("ppo") else {"n_envs": 2, "learning_starts": 50, "buffer_size": 2000})
    params["env_kwargs"] = {**params["env_kwargs"], "episode_duration_s": 10.0}
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _workers(config: Path, storage: str, tmp_path: Path, trials: int = 2, n: int = 2) -> None:
    """Run ``n`` worker processes of one study at once, ``trials`` trials each."""
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                *("-m", "scripts.tune", "--config", str(config), "--study", "shared", "--storage", storage),
                *("--trials", str(trials), "--best-config", str(tmp_path / f"best_{i}.yaml"), *TRIAL),
            ],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(n)
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err[-4000:]
        assert err.count(" trial ") >= trials, err  # a line per trial


def _check_shared(study: optuna.Study, trials: int, n: int) -> None:
    """Every worker ran its own trials: the study holds their sum, numbered once each, with distinct parameters."""
    done = study.get_trials()
    assert len(done) == trials * n
    assert sorted(t.number for t in done) == list(range(trials * n))
    assert len({tuple(sorted(t.params.items())) for t in done}) == trials * n
    assert sorted(collections.Counter(t.user_attrs["worker"] for t in done).values()) == [trials] * n
    for t in done:
        assert t.state == TrialState.COMPLETE and math.isfinite(t.value)  # fewer than --startup-trials: no pruning
        assert set(t.user_attrs) >= {
            "config",
            "git_commit",
            "wall_s",
            "timesteps",
            "worker",
            "last_training_evaluation",
        }
        assert t.intermediate_values[t.user_attrs["timesteps"]] == t.user_attrs["last_training_evaluation"]


def test_two_worker_processes_share_a_study_in_a_journal_file(tmp_path):
    config = _tiny_config(tmp_path)
    journal = tmp_path / "studies" / "shared.log"
    _workers(config, str(journal), tmp_path)
    _check_shared(optuna.load_study(study_name="shared", storage=tuning.open_storage(str(journal), "shared")), 2, 2)
    assert (tmp_path / "best_0.yaml").is_file() and (tmp_path / "best_1.yaml").is_file()


# ---------------------------------------------------------------------------------------------------------
# A PostgreSQL server of the test's own, on a Unix socket only


def _pg_tool(name: str) -> str | None:
    found = shutil.which(name)
    if found:
        return found
    candidates = sorted(Path("/usr/lib/postgresql").glob(f"*/bin/{name}"), key=lambda p: p.parts[-3])
    return str(candidates[-1]) if candidates else None


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.fixture
def postgres_url():
    """A PostgreSQL server in a temporary folder, listening on a Unix socket there only; its database's URL.
    Run as the ``postgres`` user when the tests run as root (PostgreSQL refuses root)."""
    tools = {name: _pg_tool(name) for name in ("initdb", "pg_ctl", "createdb")}
    missing = [name for name, path in tools.items() if path is None]
    if missing:
        pytest.skip(f"PostgreSQL is not installed ({', '.join(missing)} not found): .ci/run installs it")
    root = Path(tempfile.mkdtemp(prefix="pg-"))  # short: a socket's path is limited to about 100 characters
    data, sockets = root / "data", root / "sock"
    sockets.mkdir()
    as_user: list[str] = []
    user = os.environ.get("USER") or "postgres"
    if os.geteuid() == 0:
        runuser = shutil.which("runuser") or "/usr/sbin/runuser"
        try:
            shutil.chown(root, "postgres")
            shutil.chown(sockets, "postgres")
        except LookupError:
            shutil.rmtree(root)
            pytest.fail("the tests run as root and there is no 'postgres' user to run PostgreSQL as")
        as_user, user = [runuser, "-u", "postgres", "--"], "postgres"

    def pg(*argv: str) -> None:
        done = subprocess.run([*as_user, *argv], cwd=root, capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, f"{argv[0]} failed: {done.stdout[-2000:]} {done.stderr[-2000:]}"

    port = _free_port()
    started = False
    try:
        pg(tools["initdb"], "-D", str(data), "-U", user, "--auth=trust", "--locale=C", "-E", "UTF8")
        options = f"-k {sockets} -p {port} -c listen_addresses=''"
        pg(tools["pg_ctl"], "-D", str(data), "-o", options, "-l", str(root / "server.log"), "-w", "start")
        started = True
        pg(tools["createdb"], "-h", str(sockets), "-p", str(port), "-U", user, "optuna")
        yield f"postgresql://{user}@/optuna?host={sockets}&port={port}"
    finally:
        if started:
            pg(tools["pg_ctl"], "-D", str(data), "-m", "fast", "-w", "stop")
        shutil.rmtree(root, ignore_errors=True)


def test_two_worker_processes_share_a_study_in_postgresql(tmp_path, postgres_url):
    config = _tiny_config(tmp_path)
    _workers(config, postgres_url, tmp_path)
    _check_shared(optuna.load_study(study_name="shared", storage=tuning.open_storage(postgres_url, "shared")), 2, 2)


# ---------------------------------------------------------------------------------------------------------
# The best config, the search spaces


def test_the_best_trial_is_written_as_a_config_that_reproduces_it(tmp_path, monkeypatch):
    config = _tiny_config(tmp_path, "ppo_scratch")  # the config with the shaping
    monkeypatch.chdir(tmp_path)  # the defaults: tune/<study>.log and tune/<study>_best.yaml
    best_path = tune.main(["--config", str(config), "--trials", "3", "--pruner", "none", *TRIAL])
    assert best_path == Path("tune/ppo_scratch_best.yaml") and Path("tune/ppo_scratch.log").is_file()
    study = optuna.load_study(study_name="ppo_scratch", storage=tuning.open_storage(None, "ppo_scratch"))
    best = study.best_trial
    changed = best.user_attrs["config"]
    assert len({t.value for t in study.trials}) == 3  # so that only the best trial's config scores its value

    written = yaml.safe_load(best_path.read_text())
    source = yaml.safe_load(config.read_text())
    assert list(written) == [ENV] and isinstance(written[ENV]["policy_kwargs"], str)  # the zoo's string stays one
    assert {k: v for k, v in written[ENV].items() if k not in changed} == {
        k: v for k, v in source[ENV].items() if k not in changed
    }  # n_timesteps (the full budget), env_kwargs, ... as they were
    cfg = load_config(best_path)  # the file's stem tells the algorithm
    for key in ("learning_rate", "n_steps", "batch_size", "gamma", "gae_lambda", "ent_coef", "clip_range"):
        assert cfg.hyperparams[key] == changed[key]
    assert cfg.hyperparams["learning_rate"].startswith("lin_")  # the config's schedule stays a schedule
    assert cfg.policy_kwargs == {**load_config(config).policy_kwargs, **changed["policy_kwargs"]}
    assert cfg.policy_kwargs["activation_fn"] == "Tanh"
    assert dict(cfg.wrappers)[SHAPING]["gamma"] == cfg.normalize["gamma"] == cfg.gamma == changed["gamma"]

    # The config written is the one the trial trained: the same run scores the trial's value again, on the
    # fixed episodes of the objective (the same whatever the trial's evaluation schedule).
    run = tmp_path / "again"
    settings = TrainSettings(eval_freq=128, eval_episodes=2, checkpoint_freq=2**62)
    model = start_run(cfg.with_timesteps(256), run, 0, settings, progress=False)
    assert tuning.fixed_evaluation(model, cfg, 0, 2) == pytest.approx(best.value, rel=1e-6)
    assert runs.learning_curve_returns(run)[-1] == pytest.approx(
        best.user_attrs["last_training_evaluation"], rel=1e-5
    )  # the csv keeps 6 digits

    # --trials 0 only writes the best config again
    best_path.unlink()
    tune.main(["--config", str(config), "--trials", "0", *TRIAL])
    assert yaml.safe_load(best_path.read_text()) == written


def test_a_residual_sac_study_writes_a_config_that_loads(tmp_path):
    config = _tiny_config(tmp_path, "sac_residual")
    best = tmp_path / "sac_residual_best.yaml"
    storage = ["--storage", str(tmp_path / "s.log"), "--best-config", str(best)]
    tune.main(["--config", str(config), "--trials", "2", *storage, *TRIAL])
    cfg = load_config(best)
    study = optuna.load_study(study_name="sac_residual", storage=tuning.open_storage(str(tmp_path / "s.log"), ""))
    changed = study.best_trial.user_attrs["config"]
    assert set(changed) == {
        *("learning_rate", "batch_size", "gamma", "tau", "gradient_steps", "policy_kwargs", "vec_env_wrapper")
    }
    assert [cfg.hyperparams[k] for k in ("tau", "gradient_steps")] == [changed["tau"], changed["gradient_steps"]]
    assert cfg.policy_kwargs["net_arch"] == changed["policy_kwargs"]["net_arch"]
    assert cfg.residual_scale == changed["vec_env_wrapper"][RESIDUAL]["scale"] != load_config(config).residual_scale
    assert dict(cfg.wrappers)[SHAPING]["gamma"] == cfg.gamma == changed["gamma"]
    assert [path for path, _ in cfg.wrappers] == [RESIDUAL, SHAPING]  # in the config's order


@pytest.mark.parametrize("name", sorted(p.stem for p in (ROOT / "configs").glob("*.yaml")))
def test_every_config_s_search_space_makes_valid_configs(name):
    cfg = load_config(ROOT / "configs" / f"{name}.yaml")
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(20):
        overrides = tuning.sample_overrides(study.ask(), cfg)
        trial = tuning.trial_config(cfg.raw, cfg.algorithm, overrides, 1000)  # validated, or a ConfigError
        assert trial.gamma == overrides["gamma"] and trial.n_timesteps == 1000
        assert (trial.residual_scale is None) == (cfg.residual_scale is None)
        arch = trial.policy_kwargs["net_arch"]
        assert len(set(arch)) == 1 and len(arch) == len(cfg.policy_kwargs["net_arch"])  # the width, not the depth
        if cfg.algorithm.startswith("ppo"):
            assert trial.hyperparams["batch_size"] <= trial.hyperparams["n_steps"] * trial.n_envs
    assert tuning.apply_overrides(cfg.raw, {}) == cfg.raw  # nothing to change: the config as it was


def test_policy_kwargs_strings_round_trip():
    for text in (
        "dict(net_arch=[64, 64], activation_fn=nn.Tanh, log_std_init=-2.5)",
        "dict(net_arch=dict(pi=[32], vf=[64, 64]), activation_fn=nn.ReLU, ortho_init=False)",
    ):
        parsed = parse_policy_kwargs(text)
        assert parse_policy_kwargs(tuning.format_policy_kwargs(parsed)) == parsed
    assert tuning.format_policy_kwargs({"activation_fn": "tanh"}) == "dict(activation_fn=nn.Tanh)"


def test_the_objective_s_episodes_are_neither_the_suites_nor_training_ones():
    from agents.workbench.suites import SUITE_SPECS, suite_episodes
    from agents.workbench.training import EVAL_ENVS
    from agents.workbench.training_evaluation import EVAL_SEED_OFFSET

    seeds = range(100)
    objective = {seed + EVAL_SEED_OFFSET + i for seed in seeds for i in range(EVAL_ENVS)}
    suites = {spec.seed for suite in SUITE_SPECS for master in range(3) for spec in suite_episodes(suite, master)}
    training = {seed + i for seed in seeds for i in range(256)}  # seed + i for environment i
    assert not objective & suites and not objective & training


# ---------------------------------------------------------------------------------------------------------
# The sampler's seeding, pruning


def _first_x(storage: optuna.storages.BaseStorage, sampler: optuna.samplers.BaseSampler) -> float:
    study = optuna.create_study(storage=storage, study_name="s", load_if_exists=True, sampler=sampler)
    return study.ask().suggest_float("x", 0.0, 1.0)


def test_workers_with_the_same_seed_sample_distinct_trials_and_one_worker_is_reproducible():
    storage = optuna.storages.InMemoryStorage()  # two workers' first trials, on one study
    plain = [_first_x(storage, optuna.samplers.TPESampler(seed=0)) for _ in range(2)]
    assert plain[0] == plain[1]  # TPE seeded alike: the same trial twice
    storage = optuna.storages.InMemoryStorage()
    ours = [_first_x(storage, tuning.make_sampler(0, 5)) for _ in range(2)]
    assert ours[0] != ours[1]

    def study(seed: int) -> list[float]:
        one = optuna.create_study(sampler=tuning.make_sampler(seed, 2))
        one.optimize(lambda t: (t.suggest_float("x", 0.0, 1.0) - 0.3) ** 2, n_trials=6)
        return [t.params["x"] for t in one.trials]

    assert study(0) == study(0) != study(1)  # the same seed, the same study (after TPE takes over too)
    assert ours == study(0)[:2]  # trial k is sampled from (seed, k), whichever worker runs it


def test_the_median_pruner_prunes_below_the_median_after_the_warm_up_but_never_at_the_last_step():
    # evaluations at steps 1..4; pruning from step 2 on, once 2 trials have completed
    curves = {0: [1, 1, 1, 10], 1: [1, 1, 1, 10], 2: [0, 0, 0, 0], 3: [2, 2, 2, 3], 4: [5, 5, 5, 5]}
    study = optuna.create_study(
        direction="maximize",
        sampler=tuning.make_sampler(0, 2),
        pruner=tuning.make_pruner("median", startup_trials=2, warmup_steps=2),
    )
    for x in curves:
        study.enqueue_trial({"x": x})

    def objective(trial: optuna.Trial) -> float:
        values: list[float] = []
        report = tuning.reporter(trial, final_step=4, values=values)
        for step, value in enumerate(curves[trial.suggest_int("x", 0, 4)], start=1):
            report(step, value)
        return values[-1]

    study.optimize(objective, n_trials=len(curves))
    states = {t.params["x"]: t.state for t in study.trials}
    assert states == {x: TrialState.PRUNED if x == 2 else TrialState.COMPLETE for x in curves}
    assert study.trials[2].last_step == 2  # not at step 1, in the warm-up
    assert tuning.trial_line(study.trials[2]) == "trial 2 pruned at 2 steps (best evaluation 0.0): x=2"
    # trial 3 is below the median at its last step, where it is complete rather than pruned
    assert study.pruner.prune(study, study.trials[3]) and study.trials[3].value == 3
    never = optuna.create_study(direction="maximize", pruner=tuning.make_pruner("none", 2, 0))
    never.optimize(objective, n_trials=4)
    assert all(t.state == TrialState.COMPLETE for t in never.trials)


# ---------------------------------------------------------------------------------------------------------
# Mistakes


def _cli_error(argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        run_cli(tune.main, argv, prog="prog")
    assert exc.value.code == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("prog: ")]
    assert len(lines) == 1 and lines[0].startswith("prog: error: ") and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--trials", "-1"], "--trials -1 must be at least 0"),
        (["--trial-timesteps", "3"], "--trial-timesteps 3 must be at least 10: --evaluations 5 times"),
        (["--evaluations", "0"], "--evaluations 0 must be at least 1"),
        (["--eval-episodes", "0"], "--eval-episodes 0 must be at least 1"),
        (["--seed", "-2"], "--seed -2 must be an integer >= 0"),
        (["--startup-trials", "-1"], "--startup-trials -1 must be at least 0"),
        (["--pruner", "mean"], "--pruner: invalid choice: 'mean'"),
        (["--study", "a/b"], "--study 'a/b' must be"),
        (["--storage", "redis://localhost/0"], "--storage redis://localhost/0: the scheme 'redis' is not one of"),
        (
            ["--storage", "postgresql://nobody:secret@/nodb?host=/nonexistent&port=1"],
            "--storage postgresql://nobody:***@/nodb?host=/nonexistent&port=1: cannot open the database",
        ),
        (["--storage", "sqlite:////nonexistent/folder/x.db"], "--storage sqlite:////nonexistent/folder/x.db: cannot"),
        (["--storage", "."], "--storage . is a folder"),
    ],
)
def test_mistakes_are_one_line_naming_the_flag(tmp_path, monkeypatch, capsys, argv, message):
    config = _tiny_config(tmp_path)
    monkeypatch.chdir(tmp_path)
    line = _cli_error(["--config", str(config), "--trial-timesteps", "256", "--no-progress", *argv], capsys)
    assert message in line, line
    assert "secret" not in line
    assert not (tmp_path / "tune").exists() or argv[:1] == ["--storage"]  # nothing trained


def test_a_missing_config_and_a_study_joined_with_other_settings(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert "missing.yaml does not exist" in _cli_error(["--config", "missing.yaml"], capsys)
    config = _tiny_config(tmp_path)
    line = _cli_error(["--config", str(config), "--trials", "0", *TRIAL], capsys)
    assert "--trials 0 writes the best config of an existing study, and there is no study ppo_residual" in line
    assert not (tmp_path / "tune").exists()  # nothing to read: nothing created
    settings = tuning.TuneSettings(trial_timesteps=256, evaluations=2, eval_episodes=2)  # TRIAL's
    raw = yaml.safe_load(config.read_text())
    tuning.open_study("ppo_residual", tuning.open_storage(None, "ppo_residual"), raw, "ppo", settings)
    assert "has no completed trial" in _cli_error(["--config", str(config), "--trials", "0", *TRIAL], capsys)
    line = _cli_error(["--config", str(config), "--trials", "0", *TRIAL, "--seed", "1"], capsys)
    assert "--study ppo_residual was made with other settings (seed = 0; here seed = 1)" in line
    changed = yaml.safe_load(config.read_text())
    changed[ENV]["n_epochs"] = 2
    other = tmp_path / "other" / config.name
    other.parent.mkdir()
    other.write_text(yaml.safe_dump(changed))
    line = _cli_error(["--config", str(other), "--trials", "0", *TRIAL], capsys)
    assert "config_sha256" in line
    parse_config(copy.deepcopy(changed), "ppo")  # the other config itself is fine


def test_the_objective_runs_the_same_episodes_for_every_trial_whatever_its_evaluation_schedule(tmp_path):
    """The training run's evaluations continue one stream of episodes, so a trial with one evaluation fewer would
    be judged on other episodes; the objective's own evaluation starts afresh from the same seeds every time."""
    cfg = load_config(_tiny_config(tmp_path, "ppo"))
    settings = TrainSettings(eval_freq=64, eval_episodes=2, checkpoint_freq=2**62)
    model = start_run(cfg.with_timesteps(128), tmp_path / "run", 0, settings, progress=False)
    first = tuning.fixed_evaluation(model, cfg, 0, 3)
    assert tuning.fixed_evaluation(model, cfg, 0, 3) == first
    assert tuning.fixed_evaluation(model, cfg, 7, 3) != first  # another seed, other episodes
