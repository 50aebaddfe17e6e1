"""Speed of the simulation, against Gymnasium's CartPole-v1 measured in the same run.

    python -m scripts.benchmark [--json PATH] [--quick]

Prints a table and writes, with ``--json``, the keys ``cartpole_steps_per_s``, ``single_env_steps_per_s``,
``single_env_ratio_to_cartpole``, ``vector_env_steps_per_s`` (``{N: value}`` for N = 1, 16, 256, 1024),
``rk4_substeps_per_s`` (the batched core at N = 1024), ``ppo_fps`` and ``ppo_fps_cartpole`` (the same PPO
settings on both), ``ppo_fps_by_torch_threads``, ``control_period_s`` and ``substeps``, plus the machine.
Each rate is the best of a few repeats, so that a busy moment of the machine does not set it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import numpy as np

import tether_env  # noqa: F401  (registers AtmoTether-v0)
from scripts.provenance import git_commit, package_versions
from tether_env.physics import core
from tether_env.physics.model import pack_params

VECTOR_SIZES = (1, 16, 256, 1024)
PPO_SETTINGS = {"n_steps": 256, "batch_size": 256, "n_epochs": 4, "learning_rate": 3e-4}
PPO_ENVS = 8


def best_rate(run: Callable[[], tuple[int, float]], repeats: int) -> float:
    """The best of ``repeats`` runs of ``run() -> (work done, seconds)``, in work per second."""
    return max(work / seconds for work, seconds in (run() for _ in range(repeats)))


def single_env_rate(env_id: str, steps: int, action: object) -> tuple[int, float]:
    env = gym.make(env_id)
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
    venv = gym.make_vec("AtmoTether-v0", num_envs=num_envs)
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
    env = gym.make("AtmoTether-v0")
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


def ppo_rate(make_env: Callable[[], object], timesteps: int, threads: int) -> tuple[int, float]:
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


def make_tether_vec_env() -> object:
    from stable_baselines3.common.vec_env import VecMonitor

    from tether_env.envs.sb3 import AtmoTetherSB3VecEnv

    return VecMonitor(AtmoTetherSB3VecEnv(PPO_ENVS))


def make_cartpole_vec_env() -> object:
    from stable_baselines3.common.env_util import make_vec_env

    return make_vec_env("CartPole-v1", n_envs=PPO_ENVS, seed=0)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    parser.add_argument("--quick", action="store_true", help="fewer steps and repeats (for tests)")
    args = parser.parse_args(argv)
    scale, repeats = (0.05, 1) if args.quick else (1.0, 3)

    def n(steps: float) -> int:
        return max(1, int(steps * scale))

    print("measuring CartPole-v1 and AtmoTether-v0 through gym.make ...", flush=True)
    cartpole = best_rate(lambda: single_env_rate("CartPole-v1", n(200_000), 0), repeats)
    single = best_rate(lambda: single_env_rate("AtmoTether-v0", n(100_000), np.array([0.5], np.float32)), repeats)
    print("measuring the vector environment ...", flush=True)
    vector = {
        size: best_rate(lambda s=size: vector_env_rate(s, n(max(50, 200_000 // s))), repeats) for size in VECTOR_SIZES
    }
    rk4 = best_rate(lambda: rk4_rate(1024, n(400)), repeats)
    print("measuring PPO (same settings on both environments) ...", flush=True)
    import torch

    thread_options = sorted({1, torch.get_num_threads()})
    ppo_steps = n(8192) if not args.quick else 2048
    by_threads = {t: best_rate(lambda t=t: ppo_rate(make_tether_vec_env, ppo_steps, t), 1) for t in thread_options}
    best_threads = max(by_threads, key=by_threads.get)
    ppo_cartpole = best_rate(lambda: ppo_rate(make_cartpole_vec_env, ppo_steps, best_threads), 1)
    task = gym.make("AtmoTether-v0").unwrapped.task
    results = {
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
        "machine": {"cpus": os.cpu_count(), "processor": platform.processor() or platform.machine()},
        "quick": bool(args.quick),
        "git_commit": git_commit(),
        "versions": package_versions(),
    }
    rows = [
        ("CartPole-v1 steps/s (gym.make)", f"{cartpole:,.0f}"),
        ("AtmoTether-v0 steps/s (gym.make)", f"{single:,.0f}"),
        ("  ratio to CartPole-v1", f"{single / cartpole:.2f}"),
        *[(f"vector env steps/s, N = {k}", f"{v:,.0f}") for k, v in vector.items()],
        ("RK4 substeps/s, batched core, N = 1024", f"{rk4:,.0f}"),
        *[(f"PPO fps on AtmoTether-v0, torch threads = {t}", f"{v:,.0f}") for t, v in by_threads.items()],
        (f"PPO fps on CartPole-v1, torch threads = {best_threads}", f"{ppo_cartpole:,.0f}"),
        ("  ratio AtmoTether / CartPole", f"{by_threads[best_threads] / ppo_cartpole:.2f}"),
        ("control period (s) / RK4 substeps per step", f"{task.control_period_s} / {task.substeps}"),
    ]
    width = max(len(r[0]) for r in rows)
    print("\n| measurement | value |\n|---|---|")
    for name, value in rows:
        print(f"| {name:<{width}} | {value} |")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=1))
        print(f"\nwritten to {args.json}")
    return results


if __name__ == "__main__":
    main()
