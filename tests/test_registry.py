"""The registries (agents and suites), the stable suite seeds, and policies brought from outside the project
(``--agents NAME=module:attribute`` and ``agents.evaluate_policy``) with their normalised scores."""

import json
import textwrap
from dataclasses import replace
from types import MappingProxyType

import gymnasium as gym
import numpy as np
import pytest

import agents
from agents.cli import main as cli
from agents.controllers.external import CallablePolicy, import_policy, is_reference
from agents.controllers.registry import (
    AGENT_SPECS,
    BASELINE,
    REFERENCE,
    AgentKind,
    AgentSpec,
    make_agent,
    parse_agent,
)
from agents.workbench import policy_analysis, shipping, suites
from agents.workbench.suites import SUITE_SPECS, SuiteSpec, expand_suites, suite_episodes, suite_seed


def test_every_agent_has_a_kind_and_only_trained_kinds_ship():
    assert AGENT_SPECS[REFERENCE].kind is AgentKind.REFERENCE and REFERENCE == "lqr"
    assert AGENT_SPECS[BASELINE].kind is AgentKind.BASELINE and BASELINE == "trim"
    trained = {name for name, spec in AGENT_SPECS.items() if spec.kind in (AgentKind.LEARNED, AgentKind.RESIDUAL)}
    assert set(shipping.SHIPPABLE) == trained == set(policy_analysis.LEARNED)
    assert {"lqr", "trim"}.isdisjoint(shipping.SHIPPABLE)
    planner = AgentSpec("nmpc", AgentKind.PLANNER, "a planner", factory=lambda env: None)
    assert not planner.shippable  # a new kind is not learned or shippable by default
    with pytest.raises(ValueError, match="planner agent: it has no model folder"):
        _ = planner.model_dir
    with pytest.raises(ValueError, match="trained agent has an algorithm"):
        AgentSpec("x", AgentKind.LEARNED, "no algorithm")


def test_residual_and_pure_names_come_from_the_specs():
    shipping.check_ship_name("ppo_residual", "ppo", residual=True)
    shipping.check_ship_name("sac", "sac", residual=False)
    with pytest.raises(agents.errors.UserError, match="ship them as ppo_residual"):
        shipping.check_ship_name("ppo", "ppo", residual=True)
    with pytest.raises(agents.errors.UserError, match="not an agent a model can be shipped as"):
        shipping.check_ship_name("lqr", "ppo", residual=False)


def test_suite_seeds_come_from_the_suite_s_name_not_its_place():
    before = {name: suite_episodes(name, 7, 3) for name in SUITE_SPECS}
    # A new suite inserted first, and the registry reordered: no other suite's episodes change.
    extra = SuiteSpec("extra", "an inserted suite", suites._nominal)
    reordered = MappingProxyType({"extra": extra, **dict(reversed(list(SUITE_SPECS.items())))})
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(suites, "SUITE_SPECS", reordered)
        after = {name: suite_episodes(name, 7, 3) for name in SUITE_SPECS}
        assert suite_episodes("extra", 7, 3)[0].seed not in {s.seed for s in after["nominal"]}
    assert after == before
    assert suite_seed("nominal") == int.from_bytes(__import__("hashlib").sha256(b"nominal").digest()[:4], "little")
    # Suites of the same draws but other names get other episodes.
    assert [s.seed for s in suite_episodes("orbit", 7, 3)[:3]] != [s.seed for s in suite_episodes("orbit_held", 7, 3)]


def test_all_is_what_the_specs_say():
    assert expand_suites("all") == tuple(n for n, s in SUITE_SPECS.items() if s.in_all)
    assert "orbit_held" in expand_suites("all")
    held = suite_episodes("orbit_held", 0, 4)
    assert all(s.env_kwargs["thrust_law"] == "held" for s in held)
    phases = [s.options["bulge_apex_longitude_rad"] for s in held]
    assert all(k * np.pi / 2 <= p < (k + 1) * np.pi / 2 for k, p in enumerate(phases))  # one per bin
    with pytest.raises(ValueError, match="suite = 'hard' is not one of"):
        expand_suites("hard")


def test_agent_references():
    assert is_reference("pkg.module:policy") and is_reference("m:Class.attr")
    assert not is_reference("runs/ppo_s0") and not is_reference("m:") and not is_reference(":x")
    assert parse_agent("mine=pkg.mod:fn").kind is AgentKind.EXTERNAL
    assert parse_agent("mine=runs/ppo_s0").is_folder
    with pytest.raises(ValueError, match="label other than"):
        parse_agent("lqr=pkg.mod:fn")
    with pytest.raises(ImportError, match="module 'no_such_module_xyz' does not import"):
        import_policy("no_such_module_xyz:policy")
    with pytest.raises(ImportError, match="has no attribute 'nope'"):
        import_policy("json:nope")
    with pytest.raises(ImportError, match="neither callable nor a predictor"):
        import_policy("json.decoder:NaN")


def test_a_callable_policy_batches_and_falls_back_row_by_row():
    obs = np.zeros((3, 10), dtype=np.float32)
    vectorised = CallablePolicy(lambda o: o[:, 0] + 0.5)
    assert vectorised.predict(obs)[0].shape == (3, 1)
    calls = []
    single = CallablePolicy(lambda o: calls.append(o.shape) or 0.25)  # one action whatever it is given
    action, _ = single.predict(obs)
    assert action.shape == (3, 1) and np.all(action == 0.25) and calls == [(3, 10), (10,), (10,), (10,)]
    assert single.predict(obs[0])[0].shape == (1,)
    with pytest.raises(ValueError, match="non-finite action"):
        CallablePolicy(lambda o: np.full(len(o), np.nan)).predict(obs)


POLICY_MODULE = """
import gymnasium as gym
import numpy as np

import tether_env
from agents.controllers.lqr import LQRAgent

_env = gym.make("AtmoTether-v0")
LAM_EQ = float(_env.unwrapped.task.lam_eq)
expert = LQRAgent(_env)  # an object with predict: evaluated as it is


def trim(observations):
    return np.full(len(observations), LAM_EQ)
"""


@pytest.fixture
def policy_module(tmp_path, monkeypatch):
    (tmp_path / "my_policies.py").write_text(textwrap.dedent(POLICY_MODULE))
    monkeypatch.syspath_prepend(str(tmp_path))
    return "my_policies"


def _short(monkeypatch, duration_s: float = 300.0) -> None:
    """The suites' episodes, ``duration_s`` long, so that the tests run in seconds."""
    original = suites.suite_episodes

    def short(*args, **kwargs):
        return [
            replace(s, env_kwargs={**s.env_kwargs, "episode_duration_s": duration_s}) for s in original(*args, **kwargs)
        ]

    from agents.workbench import runner, scores

    monkeypatch.setattr(runner, "suite_episodes", short)
    monkeypatch.setattr(scores, "suite_episodes", short)


def test_evaluate_policy_from_python_scores_against_the_anchors(policy_module, monkeypatch):
    _short(monkeypatch)
    import my_policies

    expert = agents.evaluate_policy(my_policies.expert, suite="nominal", episodes=3, label="mine")
    assert expert.normalized_score == pytest.approx(100.0, abs=1e-9)
    assert expert.paired_difference["mean"] == pytest.approx(0.0, abs=1e-9)
    trim = agents.evaluate_policy(my_policies.trim, suite="nominal", episodes=3, label="mine")
    assert trim.normalized_score == pytest.approx(0.0, abs=1e-9)
    assert set(trim.metrics) == {"mine", "lqr", "trim"}
    assert "normalised score (trim 0, LQR 100)" in trim.table()
    with pytest.raises(ValueError, match="registered agent's name"):
        agents.evaluate_policy(my_policies.trim, label="lqr")


def test_evaluate_a_module_attribute_from_the_command_line(policy_module, monkeypatch, tmp_path, capsys):
    _short(monkeypatch)
    out = tmp_path / "eval"
    cli.main(
        [
            "evaluate",
            "--agents",
            f"mine={policy_module}:trim,theirs={policy_module}:expert",
            "--suite",
            "nominal",
            "--episodes",
            "3",
            "--workers",
            "1",
            "--out",
            str(out),
        ]
    )
    results = json.loads((out / "results.json").read_text())["nominal"]
    assert list(results) == ["mine", "theirs", "lqr", "trim"]  # the anchors are added
    assert results["mine"]["normalized_score"] == pytest.approx(0.0, abs=1e-9)
    assert results["theirs"]["normalized_score"] == pytest.approx(100.0, abs=1e-9)
    assert "paired_return_difference_vs_lqr" in results["mine"]
    assert "normalised score" in capsys.readouterr().out


def test_an_unknown_agent_is_one_line(capsys):
    from tests.helpers import cli_error

    err = cli_error(cli._dispatch, ["evaluate", "--agents", "mine=no_such_module_xyz:policy"], capsys)
    assert "does not import" in err


def test_the_trim_agent_holds_lambda_eq():
    env = gym.make("AtmoTether-v0")
    agent = make_agent("trim", env)
    obs, _ = env.reset(seed=0)
    assert agent.predict(obs)[0] == pytest.approx([env.unwrapped.task.lam_eq])
