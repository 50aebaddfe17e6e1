"""Speed of the simulation, against Gymnasium's CartPole-v1 measured in the same run.

:func:`run_benchmark` returns the keys ``cartpole_steps_per_s``, ``single_env_steps_per_s``,
``single_env_ratio_to_cartpole``, ``vector_env_steps_per_s`` (``{N: value}`` for N = 1, 16, 256, 1024),
``rk4_substeps_per_s`` (the batched core at N = 1024), ``ppo_fps`` and ``ppo_fps_cartpole`` (the same PPO
settings on both), ``ppo_ratio_to_cartpole``, ``ppo_fps_by_torch_threads``, ``ppo_torch_threads``,
``ppo_settings``, ``control_period_s`` and ``substeps``, ``flexible_env_steps_per_s`` and
``flexible_orbits_per_s`` (the flexible plant through ``gym.make``, ``{N: value}`` for N = 10, 20, 50 segments),
``flexible_substeps``, ``orbit_steps``, the machine, ``quick``, the code and package versions;
:func:`benchmark_table` the table of them. Each rate is the best of a few repeats, so that a busy moment of the
machine does not set it. Stable-Baselines3 and torch are imported only to measure PPO.
"""

from __future__ import annotations

import logging
import os
import platform
import time
from collections.abc import Callable
from types import MappingProxyType
from typing import Any

import gymnasium as gym
import numpy as np

from tether_env import ENV_ID
from tether_env.physics import core
from tether_env.physics.model import pack_params
from tether_env.provenance import git_commit, package_versions

log = logging.getLogger(__name__)

VECTOR_SIZES = (1, 16, 256, 1024)
FLEXIBLE_SEGMENTS = (10, 20, 50)
PPO_SETTINGS = MappingProxyType({"n_steps": 256, "batch_size": 256, "n_epochs": 4, "learning_rate": 3e-4})
PPO_ENVS = 8
QUICK_SCALE = 0.05  # the fraction of the steps that --quick measures, once each
QUICK_PPO_STEPS = 2048
#: The off-policy comparison (:func:`off_policy_rates`): SB3's SAC against SBX's JAX algorithms on 8 environments
#: of 600 s episodes, with the issue's measurement settings (a [256, 256] network, two gradient steps per step).
OFF_POLICY_SETTINGS = MappingProxyType(
    {"learning_starts": 800, "batch_size": 256, "train_freq": 1, "gradient_steps": 2, "seed": 0, "verbose": 0}
)
OFF_POLICY_NET = (256, 256)
SBX_ALGORITHMS = ("SAC", "CrossQ", "TQC")


def best_rate(run: Callable[[], tuple[int, float]], repeats: int) -> float:
    """The best of ``repeats`` runs of ``run() -> (work done, seconds)``, in work per second."""
    return max(work / seconds for work, seconds in (run() for _ in range(repeats)))


def single_env_rate(env_id: str, steps: int, action: object, **kwargs: Any) -> tuple[int, float]:
    """``steps`` steps of one ``gym.make(env_id, **kwargs)`` environment with a fixed ``action``: (steps,
    seconds)."""
    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    env.step(action)  # compile and warm up outside the clock
    start = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()
    seconds = time.perf_counter() - start
    env.close()
    return steps, seconds


def vector_env_rate(num_envs: int, steps: int) -> tuple[int, float]:
    """``steps`` steps of ``gym.make_vec`` with ``num_envs`` environments: (environment steps, seconds)."""
    venv = gym.make_vec(ENV_ID, num_envs=num_envs)
    venv.reset(seed=0)
    action = np.full((num_envs, 1), 0.5, dtype=np.float32)
    venv.step(action)
    start = time.perf_counter()
    for _ in range(steps):
        venv.step(action)
    seconds = time.perf_counter() - start
    venv.close()
    return num_envs * steps, seconds


def rk4_rate(num_envs: int, substeps: int) -> tuple[int, float]:
    """``substeps`` RK4 substeps of the batched core on ``num_envs`` states: (substeps done, seconds)."""
    env = gym.make(ENV_ID)
    eq = env.unwrapped.equilibrium
    p = pack_params(eq.model.replace(bulge_amplitude=0.25))
    X = np.tile(eq.x, (num_envs, 1))
    X[:, 0] += np.linspace(-5e3, 5e3, num_envs)
    U = np.tile(eq.u, (num_envs, 1))
    P = np.tile(p, (num_envs, 1))
    tension, work = np.empty(num_envs), np.empty((num_envs, 5, 8))
    dt = env.unwrapped.task.substep_s
    core.rk4_batch(X, U, P, dt, 1, tension, work)
    start = time.perf_counter()
    core.rk4_batch(X, U, P, dt, substeps, tension, work)
    return num_envs * substeps, time.perf_counter() - start


def ppo_rate(make_env: Callable[[], Any], timesteps: int, threads: int) -> tuple[int, float]:
    """PPO (:data:`PPO_SETTINGS`) learning ``timesteps`` steps on ``make_env()`` with torch on ``threads``
    threads, after one warm-up rollout and update: (timesteps, seconds)."""
    import torch
    from stable_baselines3 import PPO

    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        model = PPO("MlpPolicy", make_env(), seed=0, device="cpu", verbose=0, **PPO_SETTINGS)
        model.learn(PPO_SETTINGS["n_steps"] * PPO_ENVS)  # warm-up: first rollout and update
        start = time.perf_counter()
        model.learn(timesteps, reset_num_timesteps=False)
        return timesteps, time.perf_counter() - start
    finally:
        torch.set_num_threads(previous)


def off_policy_rate(algorithm: Any, timesteps: int, **kwargs: Any) -> tuple[int, float]:
    """An off-policy ``algorithm`` class (SB3's or SBX's) learning ``timesteps`` steps on 8 normalised
    environments (:data:`OFF_POLICY_SETTINGS`), after ``learning_starts`` and as many updating steps again (JAX
    compiles its update on the first): (timesteps, seconds)."""
    from stable_baselines3.common.vec_env import VecNormalize

    from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

    venv = AtmoTetherSB3VecEnv(PPO_ENVS, action_rate_limit_per_s=0.1, episode_duration_s=600.0)
    venv.seed(0)
    net = {"net_arch": list(OFF_POLICY_NET)}
    model = algorithm(
        "MlpPolicy", VecNormalize(venv, norm_reward=False), policy_kwargs=net, **OFF_POLICY_SETTINGS, **kwargs
    )
    model.learn(2 * OFF_POLICY_SETTINGS["learning_starts"])
    start = time.perf_counter()
    model.learn(timesteps, reset_num_timesteps=False)
    return timesteps, time.perf_counter() - start


def off_policy_rates(timesteps: int, repeats: int) -> dict[str, float]:
    """Steps/s of SB3's SAC (``"sb3_SAC"``, torch on one thread, the reference) and of SBX's SAC, CrossQ and
    TQC (``"sbx_SAC"``, ...) on the same task, each the best of ``repeats`` runs of ``timesteps`` steps.

    Raises
    ------
    ImportError
        Without the ``sbx-rl`` package (not a dependency of this project: docs/training.md says why).
    """
    import sbx
    import torch
    from stable_baselines3 import SAC

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        rates = {"sb3_SAC": best_rate(lambda: off_policy_rate(SAC, timesteps, device="cpu"), repeats)}
        for name in SBX_ALGORITHMS:
            rates[f"sbx_{name}"] = best_rate(lambda n=name: off_policy_rate(getattr(sbx, n), timesteps), repeats)
        return rates
    finally:
        torch.set_num_threads(previous)


def make_tether_vec_env() -> Any:
    """The batched SB3 VecEnv of :data:`PPO_ENVS` AtmoTether-v0 environments, under ``VecMonitor``."""
    from stable_baselines3.common.vec_env import VecMonitor

    from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

    return VecMonitor(AtmoTetherSB3VecEnv(PPO_ENVS))


def make_cartpole_vec_env() -> Any:
    """:data:`PPO_ENVS` CartPole-v1 environments in SB3's ``make_vec_env``."""
    from stable_baselines3.common.env_util import make_vec_env

    return make_vec_env("CartPole-v1", n_envs=PPO_ENVS, seed=0)


def run_benchmark(quick: bool = False) -> dict[str, Any]:
    """Measure everything (about a minute; ``quick``: a few seconds, for tests); the results (module docstring)."""
    scale, repeats = (QUICK_SCALE, 1) if quick else (1.0, 3)

    def n(steps: float) -> int:
        return max(1, int(steps * scale))

    log.info("measuring CartPole-v1 and AtmoTether-v0 through gym.make ...")
    cartpole = best_rate(lambda: single_env_rate("CartPole-v1", n(200_000), 0), repeats)
    single = best_rate(lambda: single_env_rate(ENV_ID, n(100_000), np.array([0.5], np.float32)), repeats)
    log.info("measuring the vector environment ...")
    vector = {
        size: best_rate(lambda s=size: vector_env_rate(s, n(max(50, 200_000 // s))), repeats) for size in VECTOR_SIZES
    }
    rk4 = best_rate(lambda: rk4_rate(1024, n(400)), repeats)
    log.info("measuring PPO (same settings on both environments) ...")
    import torch

    thread_options = sorted({1, torch.get_num_threads()})
    ppo_steps = QUICK_PPO_STEPS if quick else n(8192)
    by_threads = {t: best_rate(lambda t=t: ppo_rate(make_tether_vec_env, ppo_steps, t), 1) for t in thread_options}
    best_threads = max(by_threads, key=by_threads.__getitem__)
    ppo_cartpole = best_rate(lambda: ppo_rate(make_cartpole_vec_env, ppo_steps, best_threads), 1)
    task = gym.make(ENV_ID).unwrapped.task
    log.info("measuring the flexible plant ...")
    hold = np.array([task.lam_eq], np.float32)
    flexible = {
        k: best_rate(lambda k=k: single_env_rate(ENV_ID, n(20_000), hold, plant="flexible", tether_segments=k), repeats)
        for k in FLEXIBLE_SEGMENTS
    }
    orbit_steps = task.orbit_period_s / task.control_period_s
    return {
        "cartpole_steps_per_s": cartpole,
        "single_env_steps_per_s": single,
        "single_env_ratio_to_cartpole": single / cartpole,
        "vector_env_steps_per_s": {str(k): v for k, v in vector.items()},
        "rk4_substeps_per_s": rk4,
        "ppo_fps": by_threads[best_threads],
        "ppo_fps_cartpole": ppo_cartpole,
        "ppo_ratio_to_cartpole": by_threads[best_threads] / ppo_cartpole,
        "ppo_fps_by_torch_threads": {str(k): v for k, v in by_threads.items()},
        "ppo_torch_threads": best_threads,
        "ppo_settings": {**PPO_SETTINGS, "n_envs": PPO_ENVS, "timesteps": ppo_steps},
        "control_period_s": task.control_period_s,
        "substeps": task.substeps,
        "flexible_env_steps_per_s": {str(k): v for k, v in flexible.items()},
        "flexible_orbits_per_s": {str(k): v / orbit_steps for k, v in flexible.items()},
        "flexible_substeps": gym.make(ENV_ID, plant="flexible").unwrapped.task.tether_substeps,
        "orbit_steps": orbit_steps,
        "machine": {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine()},
        "quick": bool(quick),
        "git_commit": git_commit(),
        "versions": package_versions(),
    }


def benchmark_table(results: dict[str, Any]) -> str:
    """The results of :func:`run_benchmark` as a Markdown table (measurement, value)."""
    threads = results["ppo_torch_threads"]
    rows = [
        ("CartPole-v1 steps/s (gym.make)", f"{results['cartpole_steps_per_s']:,.0f}"),
        ("AtmoTether-v0 steps/s (gym.make)", f"{results['single_env_steps_per_s']:,.0f}"),
        ("  ratio to CartPole-v1", f"{results['single_env_ratio_to_cartpole']:.2f}"),
        *[(f"vector env steps/s, N = {k}", f"{v:,.0f}") for k, v in results["vector_env_steps_per_s"].items()],
        ("RK4 substeps/s, batched core, N = 1024", f"{results['rk4_substeps_per_s']:,.0f}"),
        *[
            (f"PPO fps on AtmoTether-v0, torch threads = {t}", f"{v:,.0f}")
            for t, v in results["ppo_fps_by_torch_threads"].items()
        ],
        (f"PPO fps on CartPole-v1, torch threads = {threads}", f"{results['ppo_fps_cartpole']:,.0f}"),
        ("  ratio AtmoTether / CartPole", f"{results['ppo_ratio_to_cartpole']:.2f}"),
        ("control period (s) / RK4 substeps per step", f"{results['control_period_s']} / {results['substeps']}"),
        (
            "  orbits/s of the rigid plant (gym.make)",
            f"{results['single_env_steps_per_s'] / results['orbit_steps']:.2f}",
        ),
        *[
            (f"flexible plant steps/s, {k} segments (gym.make)", f"{v:,.0f}")
            for k, v in results["flexible_env_steps_per_s"].items()
        ],
        *[
            (f"  orbits/s, {k} segments ({results['flexible_substeps']} substeps per step)", f"{v:.2f}")
            for k, v in results["flexible_orbits_per_s"].items()
        ],
    ]
    if "nmpc" in results:  # agents.controllers.nmpc.time_episode, added by the command's --nmpc
        t = results["nmpc"]
        rows += [
            ("NMPC solve time per step, median / p99 / max (ms)",
             f"{t['solve_time_median_ms']:.1f} / {t['solve_time_p99_ms']:.1f} / {t['solve_time_max_ms']:.1f}"),
            (f"NMPC episode of {t['steps']} steps (s), LQR's (s)",
             f"{t['episode_wall_s']:.1f}, {t['lqr_episode_wall_s']:.2f}"),
            ("  ratio NMPC / LQR", f"{t['ratio_to_lqr']:.0f}"),
        ]  # fmt: skip
    if "off_policy_steps_per_s" in results:  # off_policy_rates, added by the command's --sbx
        rates = results["off_policy_steps_per_s"]
        rows += [
            (f"{name.replace('_', ' ', 1)} steps/s (8 envs, {'x'.join(map(str, OFF_POLICY_NET))})", f"{v:,.0f}")
            for name, v in rates.items()
        ]
        rows += [(f"  ratio {name.replace('_', ' ', 1)} / sb3 SAC", f"{v / rates['sb3_SAC']:.2f}")
                 for name, v in rates.items() if name != "sb3_SAC"]  # fmt: skip
    width = max(len(r[0]) for r in rows)
    return "\n".join(["| measurement | value |", "|---|---|", *(f"| {name:<{width}} | {v} |" for name, v in rows)])
