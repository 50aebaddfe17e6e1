"""The benchmark runs and reports every key it documents (speeds are measured, never asserted)."""

import json

from scripts import benchmark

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


def test_benchmark_quick_run_writes_every_key(tmp_path):
    path = tmp_path / "bench.json"
    results = benchmark.main(["--quick", "--json", str(path)])
    saved = json.loads(path.read_text())
    for key in KEYS:
        assert key in results and key in saved
    assert set(saved["vector_env_steps_per_s"]) == {"1", "16", "256", "1024"}
    assert all(v > 0 for v in saved["vector_env_steps_per_s"].values())
    assert saved["single_env_ratio_to_cartpole"] == results["single_env_steps_per_s"] / results["cartpole_steps_per_s"]
