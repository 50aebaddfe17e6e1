"""The benchmark runs and reports every key it documents (speeds are measured, never asserted)."""

import json
import sys

import pytest

from scripts import benchmark
from tests.helpers import cli_error
from tether_env.benchmark import benchmark_table, off_policy_rate

# One test process runs the whole module (pytest-xdist): the quick benchmark's report, built once.
pytestmark = pytest.mark.xdist_group("benchmark")

KEYS = (
    "cartpole_steps_per_s",
    "single_env_steps_per_s",
    "single_env_ratio_to_cartpole",
    "vector_env_steps_per_s",
    "rk4_substeps_per_s",
    "ppo_fps",
    "ppo_fps_cartpole",
    "control_period_s",
    "substeps",
)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    """One ``--quick`` run: its returned results and the ``--json`` file's."""
    path = tmp_path_factory.mktemp("bench") / "bench.json"
    results = benchmark.main(["--quick", "--json", str(path)])
    return results, json.loads(path.read_text())


def test_benchmark_quick_run_writes_every_key(quick_run):
    results, saved = quick_run
    for key in KEYS:
        assert key in results and key in saved
    assert set(saved["vector_env_steps_per_s"]) == {"1", "16", "256", "1024"}
    assert all(v > 0 for v in saved["vector_env_steps_per_s"].values())
    assert saved["single_env_ratio_to_cartpole"] == results["single_env_steps_per_s"] / results["cartpole_steps_per_s"]


def test_sbx_needs_the_package_and_says_so(monkeypatch, capsys):
    """sbx-rl is not a dependency: without it --sbx is one clear error before anything is measured."""
    monkeypatch.setitem(sys.modules, "sbx", None)  # what an environment without the package gives
    assert "--sbx needs the sbx-rl package" in cli_error(benchmark.main, ["--quick", "--sbx"], capsys)


def test_off_policy_rate_times_sb3_sac_on_the_task():
    from stable_baselines3 import SAC

    steps, seconds = off_policy_rate(SAC, 64, device="cpu")
    assert steps == 64 and seconds > 0


def test_the_table_shows_the_off_policy_ratios(quick_run):
    results = dict(quick_run[0])
    results["off_policy_steps_per_s"] = {"sb3_SAC": 200.0, "sbx_SAC": 300.0, "sbx_CrossQ": 250.0}
    table = benchmark_table(results)
    assert "| sb3 SAC steps/s (8 envs, 256x256)" in table and "ratio sbx SAC / sb3 SAC" in table
    assert table.split("ratio sbx SAC / sb3 SAC")[1].split("|")[1].strip() == "1.50"
