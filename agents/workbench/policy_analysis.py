"""Learned policies against the LQR: their gains at the equilibrium, the linear loops they imply, their
learning curves.

* :func:`policy_gain`: a policy's Jacobian at the equilibrium by central differences of its command (before
  the agents' slew limit, which no linear law has) through its observation normalisation (any agent with
  ``command(obs)``: :class:`agents.controllers.sb3.SB3Agent`, and :class:`agents.controllers.residual.ResidualAgent`,
  whose command
  is the whole residual controller's, LQR plus scaled correction), written as an
  equivalent gain ``K`` (``delta_lambda = -K dx``, SI state of Eq. 13), plus its sensitivity to the previous
  lambda (the observation's last entry) and its offset from trim at the equilibrium;
* :func:`closed_loop_eigenvalues`: the closed loop that gain implies on the linear model sampled at the
  control period (the previous lambda is a state of that loop), as continuous-time equivalents ``log(z) / T``;
* :func:`compare_policies`: both for the LQR agent and each learned agent, with the paper's continuous gain
  and the LQR's mean return on the nominal suite; :func:`write_comparison` writes ``comparison.json``,
  ``comparison.md`` and ``learning_curves.png`` (:func:`plot_learning_curves`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from agents.controllers.model_folder import read_model_folder
from agents.controllers.registry import (
    REFERENCE,
    TRAINED,
    agent_label,
    agent_spec,
    make_agent,
    parse_agent,
)
from agents.workbench.evaluation import aggregate, run_episode
from agents.workbench.runs import read_learning_curve
from agents.workbench.suites import suite_episodes
from tether_env import ENV_ID
from tether_env.analysis.linearize import LinearModel, linearize
from tether_env.analysis.lqr import design_lqr, zoh
from tether_env.envs.observation import COS_PSI, N_OBS, OBSERVATION_SCALE, PREVIOUS_LAMBDA
from tether_env.physics.state import LAMBDA, N_LINEAR_STATE, STATE_NAMES

FD_STEP = 1e-3  # finite-difference step, in observation units (the observation is of order one)
#: The registered agents a model folder can hold (the trained kinds: learned and residual).
LEARNED = TRAINED


def policy_gain(agent: Any, lam_eq: float) -> dict[str, Any]:
    """``K`` (7,), SI, the sensitivity to the previous lambda, and the offset from trim at the equilibrium.

    Parameters
    ----------
    agent
        Anything with ``command(obs)``, the agent's whole command before its slew limit (for a residual agent
        the LQR's command plus the scaled correction).
    lam_eq
        The equilibrium's lambda (the previous lambda of the observation).

    Returns
    -------
    dict[str, Any]
        ``{"K": list of 7 floats, "previous_lambda_gain": float, "offset_from_trim": float}``, by central
        differences of step :data:`FD_STEP` about the equilibrium's observation (bulge phase 0).
    """
    base = np.zeros(N_OBS)
    base[COS_PSI] = 1.0  # bulge phase 0
    base[PREVIOUS_LAMBDA] = lam_eq

    def act(obs: np.ndarray) -> float:
        # The command before the agent's slew limit: the limit is not part of a linear law, and a command
        # more than one step's slew away from trim would hide every gain behind it.
        return float(agent.command(obs.astype(np.float32)).reshape(-1)[0])

    grad = np.empty(N_OBS)
    for i in range(N_OBS):
        up, down = base.copy(), base.copy()
        up[i] += FD_STEP
        down[i] -= FD_STEP
        grad[i] = (act(up) - act(down)) / (2 * FD_STEP)
    return {
        "K": (-grad[:N_LINEAR_STATE] / OBSERVATION_SCALE).tolist(),
        "previous_lambda_gain": float(grad[PREVIOUS_LAMBDA]),
        "offset_from_trim": act(base) - lam_eq,
    }


def closed_loop_eigenvalues(lm: LinearModel, K: NDArray[np.float64], a: float, period_s: float) -> NDArray:
    """Continuous equivalents of the sampled loop ``lambda_k = -K dx_k + a lambda_(k-1)`` on the linear model
    (poles at z = 0, which have none, are left out)."""
    phi, gamma = zoh(lm.A, lm.B[:, [LAMBDA]], period_s)
    J = -np.asarray(K)[None, :]
    top = np.hstack([phi + gamma @ J, gamma * a])
    bottom = np.hstack([J, [[a]]])
    z = np.linalg.eigvals(np.vstack([top, bottom])).astype(complex)
    z = z[np.abs(z) > 1e-12]  # a policy blind to the previous lambda leaves that state a pole at z = 0
    return np.log(z) / period_s


def model_folder(name: str) -> Path:
    """The model folder of a learned agent: ``agents.MODELS_DIR / name`` for a shipped one, ``MODEL_DIR`` for
    ``LABEL=MODEL_DIR``."""
    ref = parse_agent(name)
    if ref.is_folder:
        return Path(ref.source)
    if ref.source or not agent_spec(name).shippable:
        raise ValueError(f"agent = {name!r} is not a trained agent: choose from {LEARNED} or LABEL=MODEL_DIR")
    return agent_spec(name).model_dir


def check_policies(names: Sequence[str]) -> list[Path]:
    """The model folders of the learned agents ``names``, each checked complete (:func:`read_model_folder`).

    Raises
    ------
    ValueError
        For the LQR, an unknown name, or two agents with one label.
    MissingFileError
        For an incomplete folder (:class:`agents.errors.MissingFileError`, naming the file).
    """
    labels = [agent_label(name) for name in names]
    if not labels or len(set(labels)) != len(labels) or REFERENCE in labels:
        raise ValueError(f"agents = {list(names)}: list learned agents, each once (the LQR is always compared)")
    folders = [model_folder(name) for name in names]
    for folder in folders:
        read_model_folder(folder)
    return folders


def compare_policies(names: Sequence[str], lqr_episodes: int = 100) -> dict[str, Any]:
    """The gains of the LQR agent, of each learned agent in ``names`` and of the paper's continuous LQR, the
    linear closed loops, and the LQR's mean return on ``lqr_episodes`` nominal episodes.

    Parameters
    ----------
    names
        Learned agents: those of :data:`LEARNED` or ``LABEL=MODEL_DIR``, each with its own label.
    lqr_episodes
        Nominal episodes of the LQR's mean return.

    Returns
    -------
    dict[str, Any]
        ``{"lqr_nominal_mean_return", "gains": {label: ...}, "state", "learning_curves": {label: ...}}``; the
        learning curves are arrays (:func:`agents.workbench.runs.read_learning_curve`), left out of the JSON.

    Raises
    ------
    ValueError
        As :func:`check_policies` (and MissingFileError for an incomplete folder).
    """
    folders = check_policies(names)
    labels = [agent_label(name) for name in names]
    env = gym.make(ENV_ID)
    task = env.unwrapped.task
    lm = linearize(task.equilibrium)
    lqr = make_agent("lqr", env)
    specs = suite_episodes("nominal", 0, lqr_episodes)
    lqr_line = aggregate([run_episode(env, lqr, spec) for spec in specs])["mean_return"]
    gains = {"lqr": policy_gain(lqr, task.lam_eq), "paper_continuous": {"K": design_lqr(lm).K.tolist()}}
    curves = {}
    for name, label, folder in zip(names, labels, folders, strict=True):
        gains[label] = policy_gain(make_agent(name, env), task.lam_eq)
        curves[label] = read_learning_curve(folder)
    env.close()
    for g in gains.values():
        if "previous_lambda_gain" in g:
            ev = closed_loop_eigenvalues(lm, np.array(g["K"]), g["previous_lambda_gain"], task.control_period_s)
            g["closed_loop_eigenvalues"] = [[float(e.real), float(e.imag)] for e in ev]
            g["closed_loop_stable"] = bool(np.all(ev.real < 0))
            g["slowest_pole_real"] = float(np.max(ev.real))
    return {
        "lqr_nominal_mean_return": lqr_line,
        "gains": gains,
        "state": list(STATE_NAMES[:N_LINEAR_STATE]),
        "learning_curves": curves,
    }


def plot_learning_curves(curves: Mapping[str, Mapping[str, NDArray]], lqr_line: float, path: Path) -> None:
    """Mean evaluation return against steps and against wall-clock minutes, the LQR's as a line, into ``path``."""
    fig = Figure(figsize=(11, 4))
    a1, a2 = fig.subplots(1, 2, sharey=True)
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
    fig.savefig(path, dpi=110)


def comparison_markdown(report: Mapping[str, Any]) -> str:
    """``comparison.md``: the gains side by side and the linear closed loops."""
    gains = report["gains"]
    cols = ["lqr", *(c for c in gains if c not in ("lqr", "paper_continuous")), "paper_continuous"]
    lines = [
        "# Learned policies against the LQR",
        "",
        "Gains for delta_lambda = -K dx (SI state of Eq. 13), "
        "from central differences of each policy at the equilibrium (bulge phase 0, previous lambda at trim).",
        "",
        "| state | " + " | ".join(cols) + " |",
        "|---|" + "---|" * len(cols),
    ]
    for i, state in enumerate(report["state"]):
        lines.append(f"| {state} | " + " | ".join(f"{gains[c]['K'][i]:.3g}" for c in cols) + " |")
    for key, name in (("previous_lambda_gain", "previous lambda"), ("offset_from_trim", "offset from trim")):
        lines.append(f"| {name} | " + " | ".join(f"{gains[c].get(key, float('nan')):.3g}" for c in cols) + " |")
    lines += [
        "",
        "Closed loop on the linear model, sampled at the control period:",
        "",
        "| agent | stable | slowest pole real part (1/s) |",
        "|---|---|---|",
    ]
    for c in cols[:-1]:
        lines.append(f"| {c} | {gains[c]['closed_loop_stable']} | {gains[c]['slowest_pole_real']:.3g} |")
    return "\n".join(lines) + "\n"


def write_comparison(report: Mapping[str, Any], out: Path) -> dict[str, Any]:
    """Write ``learning_curves.png``, ``comparison.json`` and ``comparison.md`` into the folder ``out``; the
    report as written to JSON (without the learning curves' arrays)."""
    plot_learning_curves(report["learning_curves"], report["lqr_nominal_mean_return"], out / "learning_curves.png")
    saved = {key: value for key, value in report.items() if key != "learning_curves"}
    (out / "comparison.json").write_text(json.dumps(saved, indent=1))
    (out / "comparison.md").write_text(comparison_markdown(saved))
    return saved
