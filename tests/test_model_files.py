"""Model folders are data, never code, and are what they say (issue 15): a crafted ``model.zip`` runs nothing when
loaded, the manifest refuses files mixed up or edited, the normalisation statistics are validated, and ``ship``
replaces a shipped model only when asked, after comparing the two."""

import base64
import contextlib
import io
import json
import os
import re
import shutil
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

import agents
from agents.controllers import manifest, model_folder
from agents.controllers.model_folder import NormalizationStats, read_model_folder, write_manifest
from agents.controllers.registry import shipped_agents
from agents.controllers.sb3 import SB3Agent, load_policy_agent
from agents.errors import MissingFileError, RunFolderError, UserError
from scripts import ship
from tests.helpers import cli_error

ENV = "AtmoTether-v0"
SHIPPED = shipped_agents()


def _shipped_copy(tmp_path: Path, name: str = "ppo", as_name: str | None = None) -> Path:
    """A copy of the shipped model folder ``name`` in ``tmp_path``."""
    return Path(shutil.copytree(agents.MODELS_DIR / name, tmp_path / (as_name or name)))


def _observations() -> np.ndarray:
    return np.random.default_rng(0).normal(0.0, 2.0, (16, 10)).astype(np.float32)


# --- 1. a model file runs no code ------------------------------------------------------------------------


class _Payload:
    """What a hostile ``model.zip`` would pickle: unpickling it calls ``open(marker, "w")``, creating the file."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _rewrite_zip(path: Path, change) -> None:
    """Rewrite the archive at ``path`` with ``change(entries)`` applied to its ``{name: bytes}``."""
    with zipfile.ZipFile(path) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    change(entries)
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in entries.items():
            archive.writestr(name, data)


def _plant_payload(folder: Path, key: str, marker: Path) -> None:
    """Replace (or add) the entry ``key`` of ``model.zip``'s ``data`` with a cloudpickled payload, as SB3 stores
    the entries it pickles, and trust the folder as it is (a rewritten manifest: the loader alone must hold)."""
    import cloudpickle

    def change(entries):
        data = json.loads(entries["data"])
        data[key] = {
            ":type:": "<class 'abc.ABCMeta'>",
            ":serialized:": base64.b64encode(cloudpickle.dumps(_Payload(marker))).decode(),
        }
        entries["data"] = json.dumps(data).encode()

    _rewrite_zip(folder / "model.zip", change)
    write_manifest(folder)


def test_the_planted_payload_is_real_sb3s_own_load_runs_it(tmp_path):
    """The control: the crafted file runs its payload through ``PPO.load``, the call the agent used to make."""
    from stable_baselines3 import PPO

    folder = _shipped_copy(tmp_path)
    marker = tmp_path / "ran"
    _plant_payload(folder, "policy_class", marker)
    with contextlib.suppress(Exception):
        PPO.load(folder / "model.zip", device="cpu")
    assert marker.exists()


@pytest.mark.parametrize(
    "key",
    [
        "policy_class",
        "policy_kwargs",
        "observation_space",
        "action_space",
        "learning_rate",
        "lr_schedule",
        "clip_range",
        "clip_range_vf",
        "rollout_buffer_class",
        "_last_obs",
        "_last_episode_starts",
        "_last_original_obs",
        "ep_info_buffer",
        "ep_success_buffer",
    ],
)
def test_a_pickled_payload_in_any_known_entry_never_runs_and_the_model_loads_as_it_was(tmp_path, key):
    folder = _shipped_copy(tmp_path)
    marker = tmp_path / "ran"
    _plant_payload(folder, key, marker)
    if key in ("observation_space", "action_space", "policy_kwargs"):  # their descriptions are checked: gone, refused
        with pytest.raises(RunFolderError, match=rf"model\.zip: (data\.{key} does not say|the model was built)"):
            SB3Agent(folder)
    else:
        agent = SB3Agent(folder)
        original = SB3Agent(agents.MODELS_DIR / "ppo")
        obs = _observations()
        assert np.array_equal(agent.predict(obs)[0], original.predict(obs)[0])
    assert not marker.exists()


@pytest.mark.parametrize(
    ("name", "key"),
    [("ppo", "evil"), ("sac", "train_freq"), ("sac", "replay_buffer_class"), ("sac", "target_entropy")],
)
def test_an_unknown_pickled_entry_is_refused_naming_it_and_known_off_policy_ones_are_supplied(tmp_path, name, key):
    folder = _shipped_copy(tmp_path, name)
    marker = tmp_path / "ran"
    _plant_payload(folder, key, marker)
    if key == "evil":
        with pytest.raises(RunFolderError, match=r"model\.zip: data entries \['evil'\] are pickled objects"):
            SB3Agent(folder)
    else:
        SB3Agent(folder)
    assert not marker.exists()


def test_the_evaluation_path_runs_no_payload(tmp_path):
    """What ``atmotether evaluate --agents x=DIR`` does first: build every agent (plan_evaluation, make_agent)."""
    from agents.workbench.runner import plan_evaluation

    folder = _shipped_copy(tmp_path)
    marker = tmp_path / "ran"
    _plant_payload(folder, "policy_class", marker)
    plan = plan_evaluation([f"x={folder}"], ["paper"], anchors=False)
    assert plan.labels == ("x",)
    assert not marker.exists()


def test_weights_that_are_not_plain_tensors_are_refused_naming_the_entry(tmp_path):
    import torch

    folder = _shipped_copy(tmp_path)
    marker = tmp_path / "ran"

    def change(entries):
        buffer = io.BytesIO()
        torch.save({"weights": _Payload(marker)}, buffer)
        entries["policy.pth"] = buffer.getvalue()

    _rewrite_zip(folder / "model.zip", change)
    write_manifest(folder)
    with pytest.raises(RunFolderError, match=r"model\.zip: entry policy\.pth is not plain tensors"):
        SB3Agent(folder)
    assert not marker.exists()


def test_a_model_built_with_other_policy_kwargs_than_its_config_is_refused(tmp_path):
    """A ppo_residual model.zip in a ppo folder, manifest and all rewritten: its log_std_init is not the config's."""
    folder = _shipped_copy(tmp_path)
    shutil.copy(agents.MODELS_DIR / "ppo_residual" / "model.zip", folder / "model.zip")
    write_manifest(folder)
    with pytest.raises(RunFolderError, match=r"model\.zip: the model was built with policy_kwargs .*log_std_init"):
        SB3Agent(folder)


def test_not_a_zip_is_an_error_naming_the_file(tmp_path):
    folder = _shipped_copy(tmp_path)
    (folder / "model.zip").write_bytes(b"not a model")
    write_manifest(folder)
    with pytest.raises(RunFolderError, match=r"model\.zip is not a readable zip archive"):
        SB3Agent(folder)


@pytest.mark.parametrize("name", SHIPPED)
def test_the_safe_load_is_the_model_sb3_loads(name):
    """The same weights and the same actions as SB3's own ``load`` of the (trusted) shipped file."""
    import torch

    from agents.config import algorithm_class

    agent = SB3Agent(agents.MODELS_DIR / name)
    reference = algorithm_class(agent.algorithm).load(agents.MODELS_DIR / name / "model.zip", device="cpu")
    mine, theirs = agent.model.policy.state_dict(), reference.policy.state_dict()
    assert mine.keys() == theirs.keys() and all(torch.equal(mine[k], theirs[k]) for k in theirs)
    obs = agent.normalize(_observations())
    assert np.array_equal(
        agent.model.predict(obs, deterministic=True)[0], reference.predict(obs, deterministic=True)[0]
    )
    assert agent.model.num_timesteps == reference.num_timesteps


# --- 2. a model folder is what its manifest says ---------------------------------------------------------


@pytest.mark.parametrize("name", SHIPPED)
def test_every_shipped_folder_has_a_manifest_that_holds(name):
    folder = agents.MODELS_DIR / name
    data = json.loads((folder / "manifest.json").read_text())
    assert data["format"] == 1 and data["algorithm"] == name.split("_")[0]
    assert data["observation_contract"] == manifest.observation_contract()
    assert set(data["files"]) == {"model.zip", "config.yaml", "normalization.npz", "learning_curve.csv"}
    for file, digest in data["files"].items():
        assert manifest.file_sha256(folder / file) == digest
    assert read_model_folder(folder).manifest.config_sha256 == manifest.config_sha256(
        yaml.safe_load((folder / "config.yaml").read_text())
    )


def test_the_config_hash_does_not_depend_on_how_the_yaml_is_written():
    raw = yaml.safe_load(Path("configs/ppo.yaml").read_text())
    reordered = {key: dict(reversed(list(raw[key].items()))) for key in reversed(list(raw))}
    assert manifest.config_sha256(raw) == manifest.config_sha256(reordered)
    changed = {**raw, ENV: {**raw[ENV], "n_steps": raw[ENV]["n_steps"] + 1}}
    assert manifest.config_sha256(raw) != manifest.config_sha256(changed)
    expert = {**raw, "expert_init": {**raw["expert_init"], "dagger_rounds": 0}}  # the expert section counts too
    assert manifest.config_sha256(raw) != manifest.config_sha256(expert)


def _edit_stats(folder: Path, **changes) -> None:
    path = folder / "normalization.npz"
    with np.load(path, allow_pickle=False) as npz:
        data = {key: npz[key] for key in npz.files}
    data.update({key: np.asarray(value) for key, value in changes.items()})
    with path.open("wb") as fh:
        np.savez(fh, **data)


def _drop_slew_limit(folder: Path) -> None:
    raw = yaml.safe_load((folder / "config.yaml").read_text())
    del raw[ENV]["env_kwargs"]["action_rate_limit_per_s"]
    (folder / "config.yaml").write_text(yaml.safe_dump(raw, sort_keys=False))


@pytest.mark.parametrize(
    ("change", "file"),
    [
        (lambda f: shutil.copy(agents.MODELS_DIR / "ppo_residual" / "model.zip", f / "model.zip"), "model.zip"),
        (_drop_slew_limit, "config.yaml"),
        (lambda f: _edit_stats(f, obs_mean=np.full(10, 0.25)), "normalization.npz"),
        (
            lambda f: (f / "learning_curve.csv").write_text("timesteps,wall_s,mean_eval_return,std_eval_return\n"),
            "learning_curve.csv",
        ),
    ],
)
def test_a_folder_whose_files_changed_is_refused_naming_the_file(tmp_path, change, file):
    from agents import make_agent

    folder = _shipped_copy(tmp_path)
    change(folder)
    pattern = rf"{re.escape(str(folder / file))} has SHA-256 [0-9a-f]{{64}}, not the [0-9a-f]{{64}} of its manifest"
    with pytest.raises(RunFolderError, match=pattern):
        read_model_folder(folder)
    with pytest.raises(RunFolderError, match=re.escape(file)):
        make_agent(f"x={folder}", None)
    write_manifest(folder)  # trusted as it is now: it loads (a valid folder, only not the shipped one)
    if file != "model.zip":  # the residual model is refused by its own policy_kwargs (above)
        SB3Agent(folder)


def test_the_command_line_refuses_a_changed_folder_in_one_line(tmp_path, capsys):
    from scripts import evaluate

    folder = _shipped_copy(tmp_path)
    shutil.copy(agents.MODELS_DIR / "ppo_residual" / "model.zip", folder / "model.zip")
    argv = ["--agents", f"x={folder}", "--suite", "nominal", "--episodes", "2", "--out", str(tmp_path / "eval")]
    assert f"{folder / 'model.zip'} has SHA-256" in cli_error(evaluate.main, argv, capsys)
    assert not (tmp_path / "eval").exists()


def test_a_folder_without_a_manifest_is_refused_saying_how_to_write_one(tmp_path, capsys):
    folder = _shipped_copy(tmp_path)
    (folder / "manifest.json").unlink()
    with pytest.raises(
        MissingFileError,
        match=rf"manifest\.json is missing .* `python -m agents\.controllers\.manifest {re.escape(str(folder))}",
    ):
        SB3Agent(folder)
    assert manifest.main([str(folder)]) == 0
    assert f"wrote {folder / 'manifest.json'}" in capsys.readouterr().out
    SB3Agent(folder)
    assert manifest.main([str(tmp_path / "nowhere")]) == 2
    assert "model folder" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda m: {**m, "algorithm": "sac"}, r"algorithm = 'sac', but the folder is read as a 'ppo' model"),
        (lambda m: {**m, "observation_contract": {"version": 0, "sha256": "x"}}, "trained on observation contract"),
        (lambda m: {**m, "config_sha256": "0" * 64}, r"config\.yaml: the config's SHA-256"),
        (lambda m: {**m, "files": {**m["files"], "../run.json": "0" * 64}}, r"names files \['\.\./run\.json'\]"),
        (lambda m: {**m, "files": {"model.zip": m["files"]["model.zip"]}}, r"does not vouch for config\.yaml"),
        (lambda m: {**m, "format": 2}, "format = 2 is not a manifest of format 1"),
        (lambda m: [], "format = 'list' is not a manifest"),
    ],
)
def test_a_manifest_that_does_not_fit_the_folder_is_refused(tmp_path, edit, message):
    folder = _shipped_copy(tmp_path)
    path = folder / "manifest.json"
    path.write_text(json.dumps(edit(json.loads(path.read_text()))))
    with pytest.raises(RunFolderError, match=message):
        read_model_folder(folder)


def test_a_change_of_the_observation_contract_is_seen_without_a_version_bump(monkeypatch):
    from tether_env.envs import observation

    before = manifest.observation_contract()
    monkeypatch.setattr(observation, "OBSERVATION_SCALE", observation.OBSERVATION_SCALE * 2)
    after = manifest.observation_contract()
    assert after["version"] == before["version"] and after["sha256"] != before["sha256"]
    with pytest.raises(RunFolderError, match="trained on observation contract"):
        read_model_folder(agents.MODELS_DIR / "ppo")


def test_the_final_save_writes_the_manifest(tmp_path):
    """runs.save_final: the finished run folder is a model folder that loads."""
    from agents.config import load_config
    from agents.workbench import runs
    from agents.workbench.training import build_model, make_env

    cfg = load_config("configs/ppo_residual.yaml")
    model = build_model(cfg, make_env(cfg, 8, seed=0, training=True), seed=0)  # 8 x 256 steps: one batch
    run = tmp_path / "run"
    run.mkdir()
    runs.write_config(run, cfg)
    runs.write_info(run, {"algorithm": "ppo", "seed": 0})
    runs.save_final(model, run)
    data = json.loads((run / "manifest.json").read_text())
    assert data["algorithm"] == "ppo" and set(data["files"]) == {"model.zip", "config.yaml", "normalization.npz"}
    runs.write_info(run, {"algorithm": "ppo", "seed": 0, "wall_s": 1.0})  # the journal, rewritten after the save
    agent = load_policy_agent(run, gym.make(ENV))
    assert agent.scale == pytest.approx(0.2)


# --- 3. the normalisation statistics are validated -------------------------------------------------------


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"obs_var": np.r_[-1.0, np.ones(9)]}, r"obs_var\[0\] = -1\.0 must be a finite number in \(0, 1e\+12\]"),
        ({"obs_var": np.zeros(10)}, r"obs_var\[0\] = 0\.0 must be"),
        ({"obs_mean": np.r_[np.zeros(3), np.nan, np.zeros(6)]}, r"obs_mean\[3\] = nan must be a finite number"),
        ({"obs_mean": np.full(10, 1e30)}, r"obs_mean\[0\] = 1e\+30 must be a finite number in \[-1e\+06, 1e\+06\]"),
        ({"ret_var": np.asarray(np.inf)}, "ret_var = inf must be a finite number > 0"),
        ({"obs_count": 0.0}, r"obs_count = 0\.0 must be a finite number > 0"),
        ({"clip_obs": -10.0}, r"clip_obs = -10\.0 must be a finite number > 0"),
        ({"epsilon": 0.0}, r"epsilon = 0\.0 must be a finite number > 0"),
        ({"gamma": 1.5}, r"gamma = 1\.5 must be a number in \(0, 1\]"),
        ({"obs_var": np.ones(9)}, r"the statistics' shapes do not fit together: obs_mean \(10,\), obs_var \(9,\)"),
        ({"clip_obs": np.ones(2)}, r"clip_obs is an array of dtype float64 and shape \(2,\), not a number"),
        ({"norm_obs": np.asarray(1.0)}, r"norm_obs is an array of dtype float64 and shape \(\), not a boolean"),
    ],
)
def test_invalid_statistics_are_refused_naming_the_file_and_the_field(tmp_path, changes, message):
    folder = _shipped_copy(tmp_path)
    _edit_stats(folder, **changes)
    path = folder / "normalization.npz"
    with pytest.raises(RunFolderError, match=rf"{re.escape(str(path))}: {message}"):
        NormalizationStats.load(path)
    with pytest.raises(RunFolderError, match=re.escape(str(path))):
        write_manifest(folder)  # a folder with such statistics is not trusted either
    with pytest.raises(RunFolderError, match=message):
        SB3Agent(folder)


def test_statistics_that_disagree_with_the_config_are_refused(tmp_path):
    folder = _shipped_copy(tmp_path)
    _edit_stats(folder, norm_obs=False)
    manifest.Manifest.build(
        folder, "ppo", yaml.safe_load((folder / "config.yaml").read_text()), list(model_folder.MANIFEST_FILES)
    ).write(folder)
    with pytest.raises(
        RunFolderError,
        match=r"normalization\.npz: norm_obs = False, but .*config\.yaml trains with normalize\.norm_obs = True",
    ):
        SB3Agent(folder)
    folder = _shipped_copy(tmp_path / "b")
    _edit_stats(folder, clip_obs=5.0)
    with pytest.raises(
        RunFolderError, match=r"clip_obs = 5\.0, but .* normalize\.clip_obs = 10\.0 \(VecNormalize's default\)"
    ):
        write_manifest(folder)


def test_valid_statistics_round_trip_and_construction_checks_too():
    stats = NormalizationStats.load(agents.MODELS_DIR / "ppo" / "normalization.npz")
    from dataclasses import replace

    with pytest.raises(RunFolderError, match=r"obs_var\[2\] = -1\.0"):
        replace(stats, obs_var=np.r_[1.0, 1.0, -1.0, np.ones(7)])
    assert replace(stats, norm_obs=False).norm_obs is False


# --- 4. ship over a shipped model ------------------------------------------------------------------------


def _tiny_ppo_run(root: Path) -> Path:
    """A real 2-rollout PPO run (1024 steps, 100-s episodes) of configs/ppo.yaml."""
    from agents.config import load_config
    from agents.workbench.settings import TrainSettings
    from agents.workbench.training import start_run

    raw = yaml.safe_load(Path("configs/ppo.yaml").read_text())
    raw.pop("expert_init")  # tests/test_expert.py tests it
    raw[ENV].update({"n_envs": 4, "n_steps": 128, "batch_size": 256, "n_epochs": 2})
    raw[ENV]["env_kwargs"]["episode_duration_s"] = 100.0
    path = root / "ppo.yaml"
    path.write_text(yaml.safe_dump(raw))
    run = root / "runs" / "ppo_s0"
    settings = TrainSettings(eval_freq=512, eval_episodes=2, checkpoint_freq=512)
    start_run(load_config(path).with_timesteps(1024), run, 0, settings, "", str(path), progress=False)
    return run


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    return _tiny_ppo_run(tmp_path_factory.mktemp("tiny"))


def _short_episodes(monkeypatch, duration_s: float = 200.0) -> None:
    """The suites' episodes, ``duration_s`` long (as tests/test_seeds.py does)."""
    from dataclasses import replace

    from agents.workbench import runner, suites

    def short(*args, **kwargs):
        specs = suites.suite_episodes(*args, **kwargs)
        return [replace(spec, env_kwargs={**spec.env_kwargs, "episode_duration_s": duration_s}) for spec in specs]

    monkeypatch.setattr(runner, "suite_episodes", short)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_ship_refuses_to_replace_a_shipped_model_without_force(tmp_path, monkeypatch, capsys, tiny_run):
    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    shipped = _shipped_copy(tmp_path / "models")
    before = _files(shipped)
    message = cli_error(ship.main, [str(tiny_run)], capsys)
    assert f"{shipped} holds a shipped model already: give --force to replace it" in message
    assert _files(shipped) == before
    assert "--compare-episodes 1 must be at least 2" in cli_error(
        ship.main, [str(tiny_run), "--compare-episodes", "1"], capsys
    )
    assert sorted(p.name for p in shipped.parent.iterdir()) == ["ppo"]  # no staging folder left


def test_ship_force_prints_the_paired_comparison_then_replaces(tmp_path, monkeypatch, capsys, tiny_run):
    from agents.workbench.evaluation import paired_difference
    from agents.workbench.runner import plan_evaluation, run_evaluation

    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    shipped = _shipped_copy(tmp_path / "models")
    old = _shipped_copy(tmp_path / "old")
    _short_episodes(monkeypatch)
    capsys.readouterr()
    target = ship.main([str(tiny_run), "--force", "--compare-episodes", "3"])
    out = capsys.readouterr().out
    assert target == shipped and (shipped / "model.zip").read_bytes() == (tiny_run / "model.zip").read_bytes()
    read_model_folder(shipped)  # its manifest holds
    # the same numbers, computed here on the same episodes
    played, means = {}, {}
    for label, folder in (("a", tiny_run), ("b", old)):
        result = run_evaluation(plan_evaluation([f"{label}={folder}"], ["nominal"], 0, 3, anchors=False), False)
        played[label], means[label] = result.episodes, result.results["nominal"][label]["mean_return"]
    paired = paired_difference(played["a"], played["b"])
    lo, hi = paired["ci95"]
    assert "paired on 3 episodes of the nominal suite (seed 0)" in out
    assert f"mean return: new {means['a']:.1f}, shipped {means['b']:.1f}" in out
    assert f"paired difference new - shipped: {paired['mean']:+.1f} (95% CI [{lo:+.1f}, {hi:+.1f}])" in out
    assert paired["mean"] != 0.0
    assert f"replaced {shipped} with {tiny_run}" in out


def test_ship_force_over_a_model_that_does_not_load_says_so_and_replaces_it(tmp_path, monkeypatch, capsys, tiny_run):
    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    shipped = _shipped_copy(tmp_path / "models")
    (shipped / "manifest.json").unlink()  # a folder of an earlier version
    capsys.readouterr()
    ship.main([str(tiny_run), "--force"])
    out = capsys.readouterr().out
    assert f"no comparison with the model in {shipped}: it does not load" in out and "manifest.json is missing" in out
    assert (shipped / "model.zip").read_bytes() == (tiny_run / "model.zip").read_bytes()


def test_ship_refuses_a_run_that_is_not_what_its_manifest_says(tmp_path, monkeypatch, capsys, tiny_run):
    monkeypatch.setattr(agents.controllers.registry, "MODELS_DIR", tmp_path / "models")
    run = Path(shutil.copytree(tiny_run, tmp_path / "ppo_s0"))
    _drop_slew_limit(run)
    assert "config.yaml has SHA-256" in cli_error(ship.main, [str(run)], capsys)
    assert not (tmp_path / "models").exists()


def test_ship_library_call_refuses_too(tmp_path, tiny_run):
    from agents.workbench.shipping import ship as ship_folder

    target = _shipped_copy(tmp_path)
    with pytest.raises(UserError, match="give --force"):
        ship_folder(tiny_run, target, 5)
    assert os.listdir(tmp_path) == ["ppo"]
