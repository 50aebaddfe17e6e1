"""The edges of the command line (issue 15): nothing lost on a kill, bounds on the flags that could run forever,
files that are not what a flag expects, and ``--help`` texts in plain text with every default shown."""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from agents.cli import main as cli
from agents.cli.common import command_parser, has_shown_default, max_workers, plain_text
from agents.cli.main import COMMANDS, build_parser
from agents.config import ConfigError, load_config, parse_config
from agents.errors import RunFolderError
from agents.workbench import runs, tuning
from agents.workbench.settings import TrainSettings
from agents.workbench.training import start_run
from scripts import train
from tests.helpers import cli_error

REPO = Path(__file__).resolve().parent.parent
ENV = "AtmoTether-v0"
#: Tiny PPO: rollouts of 32 steps x 2 environments = 64 steps, 150 s episodes.
TINY = {"n_envs": 2, "n_steps": 32, "batch_size": 64, "n_epochs": 1, "env_kwargs": {"episode_duration_s": 150.0}}
ROLLOUT = 64
#: Evaluations every two rollouts, no checkpoint but the last (and an interruption's).
QUIET = ["--eval-freq", "128", "--eval-episodes", "1", "--checkpoint-freq", "1000000", "--no-progress"]
BINARY = b"\xff\xfe\x00\x01binary\x80"


def _tiny_config(folder: Path, name: str = "ppo") -> Path:
    raw = yaml.safe_load((REPO / "configs" / f"{name}.yaml").read_text())
    raw.pop("expert_init", None)  # tests/test_expert.py tests it
    raw[ENV].update(TINY)
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def _train_process(config: Path, out: Path, timesteps: int) -> subprocess.Popen:
    """``python -m scripts.train`` in a process of its own, as a user or a scheduler starts it."""
    argv = [sys.executable, "-m", "scripts.train", "--config", str(config), "--out", str(out)]
    return subprocess.Popen(
        [*argv, "--timesteps", str(timesteps), *QUIET],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for(condition, proc: subprocess.Popen, what: str, timeout: float = 120.0) -> None:
    start = time.monotonic()
    while not condition():
        if proc.poll() is not None:
            pytest.fail(f"training ended (status {proc.returncode}) before {what}: {proc.stderr.read()[-3000:]}")
        if time.monotonic() - start > timeout:
            proc.kill()
            pytest.fail(f"no {what} within {timeout:.0f} s")
        time.sleep(0.02)


def _events_size(run: Path) -> int:
    files = list((run / runs.TENSORBOARD).rglob("events.out.tfevents.*"))
    return files[0].stat().st_size if files else -1


def _info(run: Path) -> dict:
    return json.loads((run / "run.json").read_text())


def _returns(run: Path) -> list[tuple[str, str]]:
    """The timesteps and mean returns of ``run``'s learning curve, as written."""
    rows = (run / "learning_curve.csv").read_text().splitlines()[1:]
    return [(row.split(",")[0], row.split(",")[2]) for row in rows]


def _one_line(argv: list[str], capsys) -> str:
    """Run ``atmotether ARGV`` in this process; the one error line (asserting exit status 2)."""
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("atmotether: error: ") and "Traceback" not in err, err
    return err.strip()


# ---------------------------------------------------------------------------------------------------------
# 1. Nothing lost on a kill


def test_sigterm_saves_a_checkpoint_that_resume_continues(tmp_path):
    """A scheduler's stop (SIGTERM) once training has started: the process checkpoints and exits 130, as on
    Ctrl-C, and --resume continues from that checkpoint."""
    proc = _train_process(_tiny_config(tmp_path), tmp_path / "runs", 10_000_000)
    run = tmp_path / "runs" / "ppo_s0"
    _wait_for(lambda: (run / "learning_curve.csv").is_file(), proc, "the evaluation at step 0")
    header = _events_size(run)
    _wait_for(lambda: _events_size(run) > header, proc, "first rollout logged")  # steps have been trained
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-3000:]
    assert err.strip().splitlines()[-1] == "train: interrupted" and "Traceback" not in err, err[-3000:]
    saved = runs.checkpoints(run)
    assert saved and saved[0].timesteps >= ROLLOUT, err[-3000:]  # only the interruption's: checkpoint-freq is 1e6
    done = saved[0].timesteps
    assert f"saving a checkpoint at {done} timesteps" in err and _info(run)["timesteps_done"] == done
    assert not (run / "model.zip").exists()

    train.main(["--resume", str(run), "--timesteps", str(done + 2 * ROLLOUT), "--no-progress"])
    info = _info(run)
    assert info["resumes"][0]["from_timesteps"] == done and info["timesteps_done"] == done + 2 * ROLLOUT
    assert (run / "model.zip").exists()


def test_a_signal_while_the_interruption_s_checkpoint_is_written_waits_for_it(tmp_path, monkeypatch, caplog):
    """Ctrl-C twice (or SIGTERM after Ctrl-C): the second comes while the first one's checkpoint is written. It
    waits for the checkpoint to be complete instead of breaking it off, which left a run without a checkpoint
    (and so deleted it)."""
    cfg = load_config(_tiny_config(tmp_path)).with_timesteps(100 * ROLLOUT)
    original = runs.save_checkpoint

    def interrupted_save(model, run, wall_s):
        os.kill(os.getpid(), signal.SIGINT)  # the second Ctrl-C, in the middle of the save
        time.sleep(0.2)  # where Python would raise KeyboardInterrupt
        return original(model, run, wall_s)

    def first_ctrl_c(steps, mean):
        if steps == 0:  # the evaluation where the curve starts: nothing trained yet
            return
        monkeypatch.setattr(runs, "save_checkpoint", interrupted_save)
        raise KeyboardInterrupt

    settings = TrainSettings(eval_freq=ROLLOUT, eval_episodes=1, checkpoint_freq=10**9)
    run = tmp_path / "run"
    handler = signal.getsignal(signal.SIGINT)  # Python's default_int_handler, or SIG_IGN under nohup
    with caplog.at_level("WARNING"), pytest.raises(KeyboardInterrupt):
        start_run(cfg, run, 0, settings, progress=False, on_evaluation=first_ctrl_c)
    assert [c.timesteps for c in runs.checkpoints(run)] == [ROLLOUT]
    assert "SIGINT came while a checkpoint was written: it is complete" in caplog.text
    assert signal.getsignal(signal.SIGINT) is handler  # restored


def test_a_run_killed_before_its_first_checkpoint_restarts_with_resume(tmp_path, capsys):
    """SIGKILL (out of memory, a power cut) before the first checkpoint: --config says the folder exists and
    how to restart it, and --resume restarts it from step 0 with its own config and seed, learning exactly what
    an uninterrupted run learns."""
    config = _tiny_config(tmp_path)
    proc = _train_process(config, tmp_path / "runs", 10_000_000)
    run = tmp_path / "runs" / "ppo_s0"
    _wait_for(lambda: (run / "run.json").exists(), proc, "run.json")
    proc.kill()
    proc.wait(timeout=60)
    assert not runs.checkpoints(run)

    again = ["--config", str(config), "--out", str(tmp_path / "runs"), "--timesteps", "256"]
    message = cli_error(train.main, again, capsys)
    assert f"{run} exists, stopped before its first checkpoint: restart it with --resume {run}" in message

    train.main(["--resume", str(run), "--timesteps", "256", "--no-progress"])
    info = _info(run)
    assert info["timesteps_done"] == 256 and info["seed"] == 0
    assert info["resumes"] == [{**info["resumes"][0], "from_timesteps": 0, "restarted": "no checkpoint"}]
    fresh = train.main(["--config", str(config), "--out", str(tmp_path / "fresh"), "--timesteps", "256", *QUIET])
    assert (
        _returns(run) == _returns(fresh) and len(_returns(run)) == 3
    )  # the start, 128, 256; the wall-clock column differs

    # A finished run (or a model folder) without checkpoints is never restarted over its model.
    shutil.rmtree(run / "checkpoints")
    model = (run / "model.zip").read_bytes()
    message = cli_error(train.main, ["--resume", str(run), "--timesteps", "512", "--no-progress"], capsys)
    assert "no checkpoint to resume from" in message and (run / "model.zip").read_bytes() == model


# ---------------------------------------------------------------------------------------------------------
# 2. Bounds


@pytest.mark.parametrize(
    "argv",
    [
        ["evaluate", "--out", "{out}"],
        ["seeds", "agents/models/ppo", "--out", "{out}"],
        ["feasibility", "--out", "{out}"],
    ],
    ids=["evaluate", "seeds", "feasibility"],
)
def test_workers_are_at_most_four_per_core(tmp_path, monkeypatch, capsys, argv):
    monkeypatch.chdir(REPO)
    out = tmp_path / "out"
    argv = [a.format(out=out) for a in argv]
    line = _one_line([*argv, "--workers", "10000"], capsys)
    bound = max_workers()
    assert f"--workers 10000 must be at most {bound}" in line and f"the allowed range is [1, {bound}]" in line
    assert not out.exists()


def test_orbits_are_bounded(tmp_path, capsys):
    out = tmp_path / "out"
    line = _one_line(["reproduce", "--orbits", "1e9", "--out", str(out)], capsys)
    assert "--orbits = 1e+09 must be at most 100" in line and "[3, 100]" in line
    assert not out.exists()


@pytest.mark.parametrize("algorithm", ["ppo", "ppo_lstm"])
def test_a_mini_batch_larger_than_the_rollout_is_refused(algorithm):
    raw = {ENV: {"n_timesteps": 1000, "n_envs": 2, "n_steps": 32, "batch_size": 128}}
    with pytest.raises(ConfigError, match=r"batch_size = 128 must be at most the rollout, n_steps \* n_envs = 32 \* 2"):
        parse_config(raw, algorithm)
    raw[ENV]["batch_size"] = 64  # the whole rollout is fine
    assert parse_config(raw, algorithm).hyperparams["batch_size"] == 64


def test_timesteps_below_one_rollout_are_refused_naming_the_rollout(tmp_path, capsys):
    out = tmp_path / "runs"
    line = cli_error(train.main, ["--config", "configs/ppo.yaml", "--timesteps", "100", "--out", str(out)], capsys)
    assert "--timesteps 100 is less than one rollout (n_steps 256 x n_envs 32 = 8192 steps)" in line
    assert "it would train 8192 steps" in line
    assert not out.exists()


def test_resume_refuses_an_extension_below_one_rollout(tmp_path, capsys):
    run = train.main(["--config", str(_tiny_config(tmp_path)), "--out", str(tmp_path), "--timesteps", "128", *QUIET])
    line = cli_error(train.main, ["--resume", str(run), "--timesteps", "150", "--no-progress"], capsys)
    assert "--timesteps 150 adds 22 steps to the 128" in line and "give --timesteps 192 or more" in line
    assert _info(run)["timesteps_done"] == 128


def test_tune_says_how_many_steps_a_trial_trains():
    cfg = load_config(REPO / "configs" / "ppo.yaml")  # 32 environments, n_steps sampled from 64 to 1024
    line, more = tuning.check_trial_timesteps(cfg, 8192)
    assert more and "a trial trains 8192 to 32768 steps" in line
    assert "less than one rollout for n_steps 512, 1024, whose trials train one whole rollout (16384, 32768" in line
    assert tuning.check_trial_timesteps(cfg, 300_000)[1] is False
    with pytest.raises(tuning.UserError, match="--trial-timesteps 1000 is less than the smallest rollout a trial"):
        tuning.check_trial_timesteps(cfg, 1000)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--trial-timesteps", "1000"], "less than the smallest rollout a trial can have"),
        (["--best-config", "{tmp}"], "--best-config {tmp} is a folder, not a file"),
        (["--best-config", "{tmp}/afile/best.yaml"], "{tmp}/afile is a file, not a folder"),
        (["--storage", "{tmp}/afile/s.log"], "--storage {tmp}/afile/s.log: {tmp}/afile is a file, not a folder"),
        (["--trials", "0"], "--trials 0 writes the best config of an existing study, and there is no study ppo"),
    ],
    ids=["trial-timesteps", "best-config-folder", "best-config-under-a-file", "storage-under-a-file", "trials-0"],
)
def test_tune_creates_no_storage_before_its_arguments_are_valid(tmp_path, monkeypatch, capsys, argv, message):
    (tmp_path / "afile").write_text("mine")
    monkeypatch.chdir(tmp_path)
    argv = [a.format(tmp=tmp_path) for a in argv]
    line = _one_line(["tune", "--config", str(REPO / "configs" / "ppo.yaml"), *argv], capsys)
    assert message.format(tmp=tmp_path) in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]  # no tune/


def test_a_failed_resume_leaves_a_folder_that_is_not_a_run_as_it_was(tmp_path, capsys):
    folder = tmp_path / "notes"
    folder.mkdir()
    (folder / "notes.txt").write_text("mine")
    assert "run.json is missing" in cli_error(train.main, ["--resume", str(folder)], capsys)
    with pytest.raises(RunFolderError, match=r"is not a run folder: it holds no run\.json"):
        with runs.locked(folder):
            pass
    assert [p.name for p in folder.iterdir()] == ["notes.txt"]  # no .lock
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "run.json is missing" in cli_error(train.main, ["--resume", str(empty)], capsys)
    assert not list(empty.iterdir())


# ---------------------------------------------------------------------------------------------------------
# 3. Files that are not what the flag expects


@pytest.fixture
def files(tmp_path) -> dict[str, Path]:
    """A plain file, a binary config, and copies of a model folder with each of its text files binary."""
    paths = {"file": tmp_path / "afile", "binary": tmp_path / "binary.yaml"}
    paths["file"].write_text("mine")
    paths["binary"].write_bytes(BINARY)
    for key, name in (("bad_run", "run.json"), ("bad_config", "config.yaml"), ("bad_curve", "learning_curve.csv")):
        paths[key] = shutil.copytree(REPO / "agents" / "models" / "ppo", tmp_path / key)
        (paths[key] / name).write_bytes(BINARY)
    return paths


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "--config", "{binary}", "--algo", "ppo"], "config file {binary} is not UTF-8 text (byte 0xff at"),
        (["train", "--config", "{tmp}", "--algo", "ppo"], "config file {tmp} is a folder, not a file"),
        (["tune", "--config", "{binary}", "--algo", "ppo"], "config file {binary} is not UTF-8 text"),
        (["train", "--resume", "{file}"], "{file} is a file, not a run folder"),
        (["train", "--resume", "{bad_run}"], "{bad_run}/run.json is not UTF-8 text"),
        (["train", "--resume", "{bad_config}"], "config file {bad_config}/config.yaml is not UTF-8 text"),
        (["seeds", "{bad_run}", "--out", "{tmp}/o"], "runs: {bad_run}/run.json is not UTF-8 text"),
        (["seeds", "{bad_config}", "--out", "{tmp}/o"], "runs: {bad_config}/config.yaml is not UTF-8 text"),
        (["seeds", "{bad_curve}", "--out", "{tmp}/o"], "learning_curve.csv is not UTF-8 text"),
        (["seeds", "{file}", "--out", "{tmp}/o"], "runs: {file} is a file, not a run folder"),
        (["compare", "--agents", "m={bad_run}", "--out", "{tmp}/o"], "--agents m={bad_run}: {bad_run}/run.json"),
        (["compare", "--agents", "m={bad_curve}", "--out", "{tmp}/o"], "learning_curve.csv is not UTF-8"),
        (["compare", "--agents", "m={file}", "--out", "{tmp}/o"], "{file} is a file, not a run folder"),
        (["evaluate", "--agents", "lqr,m={bad_config}", "--out", "{tmp}/o"], "config.yaml is not UTF-8 text"),
        (["evaluate", "--agents", "lqr,m={file}", "--out", "{tmp}/o"], "--agents m={file}: {file} is a file"),
    ],
    ids=lambda value: "-".join(value[:3]).replace("{", "").replace("}", "") if isinstance(value, list) else "",
)
def test_a_file_that_is_not_what_the_flag_names_is_one_line(tmp_path, monkeypatch, capsys, files, argv, message):
    monkeypatch.chdir(REPO)
    names = {"tmp": tmp_path, **files}
    argv = [a.format(**names) for a in argv]
    assert message.format(**names) in _one_line(argv, capsys)
    assert not (tmp_path / "o").exists()
    assert files["file"].read_text() == "mine"


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "--config", "configs/ppo.yaml", "--out", "{out}"],
        ["evaluate", "--out", "{out}"],
        ["reproduce", "--out", "{out}"],
        ["seeds", "agents/models/ppo", "--out", "{out}"],
        ["compare", "--agents", "ppo", "--out", "{out}"],
        ["feasibility", "--out", "{out}"],
        ["benchmark", "--quick", "--json", "{out}/bench.json"],
        ["tune", "--config", "configs/ppo.yaml", "--storage", "{tmp}/s.log", "--best-config", "{out}/best.yaml"],
    ],
    ids=lambda argv: argv[0],
)
@pytest.mark.parametrize("under", [False, True], ids=["file", "under-a-file"])
def test_an_output_path_on_or_under_a_file_is_one_line(tmp_path, monkeypatch, capsys, argv, under):
    monkeypatch.chdir(REPO)
    blocker = tmp_path / "afile"
    blocker.write_text("mine")
    out = blocker / "sub" if under else blocker
    argv = [a.format(out=out, tmp=tmp_path) for a in argv]
    line = _one_line(argv, capsys)
    assert f"{blocker} is a file, not a folder" in line, line
    assert blocker.read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


# ---------------------------------------------------------------------------------------------------------
# 4. --help


def _parsers():
    """Every parser a user sees: atmotether's, each subcommand's, and each script's."""
    main = build_parser()
    yield "atmotether", main
    subparsers = next(a for a in main._actions if a.dest == "_command").choices
    for name, module in COMMANDS.items():
        yield f"atmotether {name}", subparsers[name]
        yield f"scripts {name}", command_parser(module, prog=name)


@pytest.mark.parametrize(
    ("name", "parser"), list(_parsers()), ids=lambda x: x.replace(" ", "-") if isinstance(x, str) else ""
)
def test_help_is_plain_text_and_shows_every_default(name, parser):
    """No reStructuredText in --help; every flag whose default is a value shows it, once, as (default: X)."""
    text = parser.format_help()
    for markup in ("``", ":mod:", ":func:", ":class:", ":meth:", ":data:", ":attr:"):
        assert markup not in text, f"{name} --help shows {markup}"
    # Any other Sphinx role, interpreted text in single backticks, a literal block's closing "::".
    markup = re.search(r":(?:py:)?[a-z]+:`|`|::$", text, re.MULTILINE)
    assert markup is None, f"{name} --help shows {markup.group()!r}"
    formatter = parser._get_formatter()
    for action in parser._actions:
        if not action.help:
            assert not action.option_strings or action.option_strings == ["--help"], f"{name} {action.dest}"
            continue
        shown = " ".join(formatter._expand_help(action).split())
        if has_shown_default(action):
            assert f"(default: {action.default}" in shown, f"{name} {action.option_strings}: {shown}"
        assert shown.count("(default") <= 1, f"{name} {action.option_strings}: {shown}"
        assert not re.search(r"\(default [^:]", shown), f"{name} {action.option_strings}: not (default: X): {shown}"


def test_every_flag_has_help(capsys):
    for name, parser in _parsers():
        for action in parser._actions:
            if action.option_strings:
                assert action.help, f"{name} {action.option_strings} has no help"


def test_plain_text_drops_roles_and_literals():
    text = "see :mod:`agents.workbench.runs`, :func:`~agents.files.atomic_write`, ``--out`` and :class:`X <a.B>`::"
    assert plain_text(text) == "see agents.workbench.runs, atomic_write, --out and X:"
    assert plain_text("a `single` one and 0 :: 1") == "a `single` one and 0 :: 1"


def test_an_interrupt_inside_the_optimizers_first_step_leaves_a_checkpoint_that_resumes():
    """Ctrl-C or SIGTERM can land inside Adam's first step, between its state's entries; the interruption's
    checkpoint forgets such a partial state, so that the resumed run's optimizer initialises it again."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    from agents.workbench.training import drop_partial_optimizer_state

    model = PPO("MlpPolicy", gym.make("AtmoTether-v0", episode_duration_s=5.0), n_steps=16, batch_size=16, n_epochs=1)
    model.learn(16)
    state = model.policy.optimizer.state
    parameter = next(iter(state))
    del state[parameter]["exp_avg_sq"]  # the interrupt came before this entry was made
    assert drop_partial_optimizer_state(model) == 1 and parameter not in state
    assert drop_partial_optimizer_state(model) == 0
    model.learn(16, reset_num_timesteps=False)  # would raise KeyError: 'exp_avg_sq' with the partial state
    assert set(state[parameter]) == set(state[next(p for p in state if p is not parameter)])
