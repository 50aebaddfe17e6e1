"""The installed ``atmotether`` command: every subcommand's help (plain text, every default shown), an evaluation
from outside the repository, one-line errors with exit status 2, output folders that are not overwritten unless
asked, and provenance outside a git checkout."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from agents.cli import main as cli
from agents.cli.common import command_parser, has_shown_default, prepare_output_folder
from agents.cli.main import COMMANDS, build_parser
from agents.errors import UserError
from tether_env import provenance

REPO = Path(__file__).resolve().parent.parent
ATMOTETHER = Path(sys.executable).parent / "atmotether"  # the entry point of the environment running the tests
#: reStructuredText that --help must not show: literals, Sphinx roles, interpreted text, a literal block's ``::``.
RST_MARKUP = re.compile(r"``|:(?:py:)?[a-z]+:`|`|::$", re.MULTILINE)


def _atmotether(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    if not ATMOTETHER.exists():
        pytest.fail(f"{ATMOTETHER} is not installed: reinstall the project (pip install -c constraints.txt -e .)")
    return subprocess.run([str(ATMOTETHER), *args], cwd=cwd, capture_output=True, text=True, timeout=300)


def _one_line_error(argv: list[str], capsys) -> str:
    """Run ``atmotether ARGV`` in this process; the one error line it printed (asserting exit status 2)."""
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("atmotether: error: ") and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("command", [None, *COMMANDS])
def test_every_subcommand_has_help_from_any_folder(tmp_path, command):
    result = _atmotether(*([command] if command else []), "--help", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith(f"usage: atmotether{' ' + command if command else ''}")
    flags = {  # a command missing here is still checked for its usage line
        None: ["--version", *COMMANDS],
        "evaluate": [
            "--agents",
            "--suite",
            "--out",
            "--overwrite",
            "--seed",
            "--episodes",
            "--stride",
            "--workers",
            "--no-progress",
        ],
        "reproduce": ["--out", "--overwrite", "--orbits", "--orbit-phases"],
        "train": ["--config", "--resume", "--seed", "--timesteps", "--eval-freq", "--no-progress"],
        "ship": ["runs", "--last", "--check-steps", "--checkpoint", "--validation-episodes"],
        "compare": ["--out", "--overwrite", "--agents", "--lqr-episodes"],
        "benchmark": ["--json", "--quick", "--overwrite", "--nmpc"],
        "oracle": [
            "--suite",
            "--stride",
            "--lost",
            "--method",
            "--knot-steps",
            "--max-iterations",
            "--knots",
            "--population",
            "--generations",
            "--patience",
            "--workers",
            "--out",
        ],
    }.get(command, [])
    for flag in flags:
        assert flag in result.stdout, flag
    assert not list(tmp_path.iterdir())  # help writes nothing
    markup = RST_MARKUP.search(result.stdout)
    assert markup is None, f"atmotether {command or ''} --help shows {markup.group()!r}"
    main = build_parser()
    parser = main if command is None else next(a for a in main._actions if a.dest == "_command").choices[command]
    shown = " ".join(result.stdout.split())  # the terminal's width wraps a help text anywhere
    for action in parser._actions:
        if has_shown_default(action):
            assert f"(default: {action.default}" in shown, f"atmotether {command} {action.option_strings}: no default"


def test_the_subcommands_and_the_scripts_share_their_flags():
    subparsers = next(a for a in build_parser()._actions if a.dest == "_command").choices
    for name in COMMANDS:
        script = command_parser(COMMANDS[name])
        assert [a.option_strings or [a.dest] for a in subparsers[name]._actions] == [
            a.option_strings or [a.dest] for a in script._actions
        ]


def test_evaluate_the_lqr_from_outside_the_repository(tmp_path):
    """The README's main job through the installed command, with the working directory outside the checkout."""
    out = tmp_path / "eval"
    result = _atmotether("evaluate", "--agents", "lqr", "--suite", "paper", "--out", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    results = json.loads((out / "results.json").read_text())
    assert results["paper"]["lqr"]["success_rate"] == 1.0
    run = json.loads((out / "run.json").read_text())
    assert run["command"] == f"atmotether evaluate --agents lqr --suite paper --out {out}"
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["results.json", "episodes.csv", "results.md", "run.json", *run["figures"]]
    )
    assert "| success_rate | 1 |" in result.stdout
    again = _atmotether("evaluate", "--agents", "lqr", "--out", str(out), cwd=tmp_path)
    assert again.returncode == 2 and "Traceback" not in again.stderr
    assert again.stderr.strip().splitlines() == [
        f"atmotether: error: --out {out} is not empty: choose another folder, or give --overwrite to write into it"
    ]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        ([], "the following arguments are required: COMMAND"),
        (["fly"], "argument COMMAND: invalid choice: 'fly'"),
        (["evaluate", "--agents", "lqr,dqn"], "agent = 'dqn' is not one of"),
        (["evaluate", "--agents", " , "], "--agents ' , ' names nothing"),
        (["evaluate", "--agents", "lqr,lqr"], "every agent needs its own label"),
        (["evaluate", "--agents", "ppo=runs/x"], "a label other than"),
        (["evaluate", "--agents", "lqr,mine={tmp}/nowhere"], "model folder .*nowhere does not exist"),
        (["evaluate", "--suite", "hard"], "argument --suite: invalid choice: 'hard'"),
        (["evaluate", "--seed", "-1"], "--seed -1 must be an integer >= 0"),
        (["evaluate", "--seed", "x"], "argument --seed: invalid int value: 'x'"),
        (["evaluate", "--episodes", "0"], "--episodes 0 must be at least 1"),
        (["evaluate", "--workers", "0"], "--workers 0 must be at least 1"),
        (["evaluate", "--tether-length-km", "10"], r"tether_length_km = 10.0 is outside the allowed range"),
        (["evaluate", "--tether-length-km", "nan"], "tether_length_km = nan"),
        (["reproduce", "--orbits", "1"], "--orbits = 1.0 must be at least 3"),
        (["reproduce", "--orbit-phases", "0"], r"--orbit-phases = 0 is outside the allowed range \[1, 64\]"),
        (["compare", "--agents", "lqr"], "list learned agents, each once"),
        (["compare", "--agents", "mine={tmp}/nowhere"], "model folder .*nowhere does not exist"),
        (["compare", "--lqr-episodes", "0"], "--lqr-episodes 0 must be at least 1"),
        (["train", "--config", "configs/ppo.yaml", "--seed", "-1"], "--seed -1 must be an integer >= 0"),
        (["train", "--config", "{tmp}/nowhere.yaml"], "config file .*nowhere.yaml does not exist"),
        (["ship", "{tmp}/nowhere"], "model folder .*nowhere does not exist"),
        (["ship", "{tmp}/nowhere", "--last", "0"], "--last 0 must be at least 1"),
        (["benchmark", "--json", "{tmp}"], "--json .* is a folder"),
    ],
)
def test_mistakes_are_one_line_and_exit_2(tmp_path, monkeypatch, capsys, argv, message):
    import re

    monkeypatch.chdir(REPO)  # train's config path is relative to the repository
    out = tmp_path / "out"
    argv = [a.format(tmp=tmp_path) for a in argv]
    if argv and argv[0] in ("evaluate", "reproduce", "compare"):
        argv += ["--out", str(out)]
    assert re.search(message, _one_line_error(argv, capsys))
    assert not out.exists()  # a mistake leaves nothing behind


def test_a_mistake_through_the_installed_command(tmp_path):
    result = _atmotether("evaluate", "--seed", "-1", "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == ["atmotether: error: --seed -1 must be an integer >= 0"]


@pytest.mark.parametrize("command", ["evaluate", "reproduce", "compare"])
def test_a_non_empty_out_is_refused_unless_overwrite(tmp_path, capsys, command):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    message = _one_line_error([command, "--out", str(out)], capsys)
    assert f"--out {out} is not empty" in message and "--overwrite" in message
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_overwrite_writes_into_a_non_empty_out(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    argv = ["evaluate", "--suite", "nominal", "--episodes", "1", "--workers", "1", "--out", str(out), "--overwrite"]
    cli.main(argv)
    assert json.loads((out / "results.json").read_text())["nominal"]["lqr"]["n_episodes"] == 1
    assert (out / "notes.txt").read_text() == "mine"  # files of other names are left alone
    assert json.loads((out / "run.json").read_text())["command"] == "atmotether " + " ".join(argv)


def test_output_folder_rules(tmp_path):
    prepare_output_folder(tmp_path / "new" / "deep", overwrite=False)
    assert (tmp_path / "new" / "deep").is_dir()
    prepare_output_folder(tmp_path / "new", overwrite=True)
    with pytest.raises(UserError, match="is not empty"):
        prepare_output_folder(tmp_path / "new", overwrite=False)
    (tmp_path / "file").write_text("")
    with pytest.raises(UserError, match="is a file, not a folder"):
        prepare_output_folder(tmp_path / "file", overwrite=True)


def test_benchmark_refuses_an_existing_json_unless_overwrite(tmp_path, capsys):
    path = tmp_path / "bench.json"
    path.write_text("{}")
    assert "exists: give --overwrite" in _one_line_error(["benchmark", "--json", str(path)], capsys)
    assert path.read_text() == "{}"


def test_a_run_record_keeps_the_commit_taken_at_the_start(monkeypatch):
    monkeypatch.setattr(provenance, "git_commit", lambda: "now")
    record = provenance.run_provenance("atmotether x", "at the start")
    assert record == {
        "command": "atmotether x",
        "git_commit": "at the start",
        "versions": provenance.package_versions(),
    }
    assert provenance.run_provenance("atmotether x")["git_commit"] == "now"


def test_provenance_outside_a_checkout(monkeypatch):
    assert provenance.checkout_root() == REPO
    commit = provenance.git_commit()
    assert len(commit.split("+")[0]) == 40 and provenance.short_commit(commit).startswith(commit[:12])
    monkeypatch.setattr(provenance, "checkout_root", lambda: None)
    outside = provenance.git_commit()
    assert outside == f"{provenance.installed_version()}, not a git checkout" and outside.startswith("atmotether ")
    assert provenance.short_commit(outside) == outside
