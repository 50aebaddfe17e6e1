"""Compare the learned policies with the LQR: learning curves, and gains on the linear model.

    python -m scripts.compare --out comparison [--agents ppo,sac]

For each shipped agent (``agents/models/<name>``):

* ``learning_curves.png``: mean evaluation return against timesteps and against wall-clock time, from the
  training run's ``learning_curve.csv``, with the LQR's mean return on the same (nominal) distribution as a
  line;
* the policy's Jacobian at the equilibrium, by central differences of its command (before the agents'
  slew limit, which no linear law has) through its observation normalisation,
  written as an equivalent gain ``K`` (``delta_lambda = -K dx``, SI state of Eq. 13) beside the LQR agent's
  and the paper's continuous one, plus its sensitivity to the previous lambda (the observation's last
  entry) and its offset from trim at the equilibrium;
* the closed-loop eigenvalues that gain implies on the linear model sampled at the control period (the
  previous lambda is a state of that loop), as continuous-time equivalents ``log(z) / T``.

Writes ``comparison.json``, ``comparison.md`` and the figure.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import agents
from agents import make_agent
from agents.evaluation import aggregate, run_episode, suite_episodes
from tether_env import ENV_ID
from tether_env.analysis.linearize import linearize
from tether_env.analysis.lqr import design_lqr, zoh
from tether_env.envs.atmotether import N_OBS, OBSERVATION_SCALE
from tether_env.physics.state import LAMBDA, N_LINEAR_STATE, STATE_NAMES

_STEP = 1e-3  # finite-difference step, in observation units (the observation is of order one)


def policy_gain(agent: Any, lam_eq: float) -> dict[str, Any]:
    """``K`` (7,), SI, the sensitivity to the previous lambda, and the offset from trim at the equilibrium."""
    base = np.zeros(N_OBS)
    base[N_LINEAR_STATE + 1] = 1.0  # bulge phase 0: cos = 1
    base[N_OBS - 1] = lam_eq

    def act(obs: np.ndarray) -> float:
        # The command before the agent's slew limit: the limit is not part of a linear law, and a command
        # more than one step's slew away from trim would hide every gain behind it.
        return float(agent.command(obs.astype(np.float32)).reshape(-1)[0])

    grad = np.empty(N_OBS)
    for i in range(N_OBS):
        up, down = base.copy(), base.copy()
        up[i] += _STEP
        down[i] -= _STEP
        grad[i] = (act(up) - act(down)) / (2 * _STEP)
    return {
        "K": (-grad[:N_LINEAR_STATE] / OBSERVATION_SCALE).tolist(),
        "previous_lambda_gain": float(grad[N_OBS - 1]),
        "offset_from_trim": act(base) - lam_eq,
    }


def closed_loop_eigenvalues(lm: Any, K: np.ndarray, a: float, period_s: float) -> np.ndarray:
    """Continuous equivalents of the sampled loop ``lambda_k = -K dx_k + a lambda_(k-1)`` on the linear model
    (poles at z = 0, which have none, are left out)."""
    phi, gamma = zoh(lm.A, lm.B[:, [LAMBDA]], period_s)
    J = -np.asarray(K)[None, :]
    top = np.hstack([phi + gamma @ J, gamma * a])
    bottom = np.hstack([J, [[a]]])
    z = np.linalg.eigvals(np.vstack([top, bottom])).astype(complex)
    z = z[np.abs(z) > 1e-12]  # a policy blind to the previous lambda leaves that state a pole at z = 0
    return np.log(z) / period_s


def _curve(path: Path) -> dict[str, np.ndarray]:
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    return {key: np.array([float(r[key]) for r in rows]) for key in ("timesteps", "wall_s", "mean_eval_return")}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("comparison"))
    parser.add_argument("--agents", default="ppo,sac")
    parser.add_argument("--lqr-episodes", type=int, default=100, help="episodes for the LQR's reference line")
    args = parser.parse_args(argv)
    names = [a.strip() for a in args.agents.split(",") if a.strip()]
    args.out.mkdir(parents=True, exist_ok=True)

    env = gym.make(ENV_ID)
    task = env.unwrapped.task
    lm = linearize(task.equilibrium)
    lqr = make_agent("lqr", env)
    lqr_line = aggregate([run_episode(env, lqr, spec) for spec in suite_episodes("nominal", 0, args.lqr_episodes)])[
        "mean_return"
    ]
    gains = {"lqr": policy_gain(lqr, task.lam_eq), "paper_continuous": {"K": design_lqr(lm).K.tolist()}}
    curves = {}
    for name in names:
        agent = make_agent(name, env)
        gains[name] = policy_gain(agent, task.lam_eq)
        curves[name] = _curve(agents.MODELS_DIR / name / "learning_curve.csv")
    for g in gains.values():
        if "previous_lambda_gain" in g:
            ev = closed_loop_eigenvalues(lm, np.array(g["K"]), g["previous_lambda_gain"], task.control_period_s)
            g["closed_loop_eigenvalues"] = [[float(e.real), float(e.imag)] for e in ev]
            g["closed_loop_stable"] = bool(np.all(ev.real < 0))
            g["slowest_pole_real"] = float(np.max(ev.real))

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for name, c in curves.items():
        a1.plot(c["timesteps"], c["mean_eval_return"], label=name)
        a2.plot(c["wall_s"] / 60.0, c["mean_eval_return"], label=name)
    for a in (a1, a2):
        a.axhline(lqr_line, color="k", ls="--", label=f"LQR ({lqr_line:.0f})")
        a.grid(alpha=0.3)
        a.legend()
    a1.set_xlabel("environment steps")
    a2.set_xlabel("wall-clock (min, 2-core machine)")
    a1.set_ylabel("mean evaluation return (nominal distribution)")
    fig.suptitle("Learning curves of the shipped agents")
    fig.tight_layout()
    fig.savefig(args.out / "learning_curves.png", dpi=110)
    plt.close(fig)

    report = {"lqr_nominal_mean_return": lqr_line, "gains": gains, "state": list(STATE_NAMES[:N_LINEAR_STATE])}
    (args.out / "comparison.json").write_text(json.dumps(report, indent=1))
    cols = ["lqr", *names, "paper_continuous"]
    lines = [
        "# Learned policies against the LQR",
        "",
        "Gains for delta_lambda = -K dx (SI state of Eq. 13), "
        "from central differences of each policy at the equilibrium (bulge phase 0, previous lambda at trim).",
        "",
        "| state | " + " | ".join(cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for i, state in enumerate(STATE_NAMES[:N_LINEAR_STATE]):
        lines.append(f"| {state} | " + " | ".join(f"{gains[c]['K'][i]:.3g}" for c in cols) + " |")
    lines.append(
        "| previous lambda | "
        + " | ".join(f"{gains[c].get('previous_lambda_gain', float('nan')):.3g}" for c in cols)
        + " |"
    )
    lines.append(
        "| offset from trim | "
        + " | ".join(f"{gains[c].get('offset_from_trim', float('nan')):.3g}" for c in cols)
        + " |"
    )
    lines += [
        "",
        "Closed loop on the linear model, sampled at the control period:",
        "",
        "| agent | stable | slowest pole real part (1/s) |",
        "|---|---|---|",
    ]
    for c in cols[:-1]:
        lines.append(f"| {c} | {gains[c]['closed_loop_stable']} | {gains[c]['slowest_pole_real']:.3g} |")
    (args.out / "comparison.md").write_text("\n".join(lines) + "\n")
    print((args.out / "comparison.md").read_text())
    return report


if __name__ == "__main__":
    main()
