"""The files of an evaluation (:class:`agents.workbench.runner.Evaluation`): tables, time histories and frames.

:func:`write_evaluation` writes into a folder:

* ``results.json``: ``{suite: {agent: {metric: value}}}`` (:func:`agents.workbench.evaluation.aggregate`);
* ``episodes.csv``: one row per episode, the columns of :data:`EPISODE_COLUMNS`;
* ``results.md``: the tables (:func:`results_markdown`);
* ``run.json``: the command, seed, suites, agents, workers, wall time, code and package versions, figures;
* for the paper suite, ``paper-fig10.png`` and ``paper-fig11.png`` (altitude error, lambda and attitude, the
  agents overlaid: :func:`plot_paper`) and ``frame_paper-fig11_<agent>.png`` (:func:`render_frame`).

The figures are drawn on :class:`matplotlib.figure.Figure` objects, never through pyplot's global state.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any

import gymnasium as gym
import matplotlib.image
import numpy as np
from matplotlib.figure import Figure

from agents.controllers.registry import make_agent
from agents.workbench.evaluation import EPISODE_COLUMNS, EpisodeResult
from agents.workbench.runner import Evaluation
from agents.workbench.suites import base_suite
from tether_env import ENV_ID
from tether_env.provenance import run_provenance

METRICS = (
    "success_rate",
    "mean_return",
    "rms_altitude_error_km",
    "max_altitude_error_km",
    "settling_time_s",
    "lambda_squared_integral",
    "saturation_fraction",
    "residual_altitude_oscillation_km",
    "max_residual_altitude_oscillation_km",
    "max_tension_N",
    "over_strength_fraction",
)
#: The paired differences an agent's metrics can hold, and what each is against (a row of ``results.md``).
PAIRED_DIFFERENCES = MappingProxyType(
    {"paired_return_difference_vs_lqr": "LQR's", "paired_return_difference_vs_rigid": "the rigid plant's"}
)
PAPER_SCENARIOS = ("paper-fig10", "paper-fig11")
FRAME_SCENARIO = "paper-fig11"
FRAME_AT_S = 300.0


def render_frame(agent_name: str, scenario: str, path: Path, at_s: float = FRAME_AT_S) -> None:
    """Run ``agent_name`` on ``scenario`` (reset with seed 0) to ``at_s`` seconds and save the rendered frame."""
    env = gym.make(ENV_ID, scenario=scenario, render_mode="rgb_array")
    agent = make_agent(agent_name, env)
    obs, info = env.reset(seed=0)
    while info["time_s"] < at_s:
        obs, _, terminated, truncated, info = env.step(agent.predict(obs)[0])
        if terminated or truncated:
            break
    matplotlib.image.imsave(path, env.render())
    env.close()


def plot_paper(episodes: Sequence[EpisodeResult], out: Path) -> list[str]:
    """``paper-fig10.png`` and ``paper-fig11.png`` in ``out`` from the paper suite's recorded episodes (every
    agent's, overlaid); the file names."""
    names = []
    for index, scenario in enumerate(PAPER_SCENARIOS):
        fig = Figure(figsize=(8, 8))
        axes = fig.subplots(3, 1, sharex=True)
        for r in (r for r in episodes if r.episode == index and r.series is not None):
            s = r.series
            t = np.asarray(s["time_s"])
            axes[0].plot(t, s["altitude_error_km"], label=r.agent)
            axes[1].plot(t, s["lambda"], label=r.agent)
            axes[2].plot(t, s["theta_p_deg"], label=r.agent)
        axes[0].axhspan(-1, 1, color="green", alpha=0.1)
        axes[0].set_ylabel("altitude error (km)")
        axes[1].set_ylabel("lambda applied")
        axes[2].set_ylabel("probe attitude theta_p (deg)")
        axes[2].set_xlabel("time (s)")
        axes[0].set_title(f"{scenario}: agents on the same episode")
        axes[0].legend()
        for a in axes:
            a.grid(alpha=0.3)
        fig.tight_layout()
        name = f"{scenario}.png"
        fig.savefig(out / name, dpi=110)
        names.append(name)
    return names


def _fmt(value: Any) -> str:
    """A number as every table prints it: thousands with separators and no decimals (12,345), smaller ones
    with four significant digits."""
    if isinstance(value, float):
        if value != value:
            return "nan"
        if abs(value) >= 1000 and math.isfinite(value):
            return f"{value:,.0f}"
        return f"{value:.4g}"
    return str(value)


def _paper_rows(episodes: Sequence[EpisodeResult]) -> list[str]:
    lines = [
        "| scenario | agent | return | settling time (s) | max error (km) | RMS error (km) | termination |",
        "|---|---|---|---|---|---|---|",
    ]
    for e in (e for e in episodes if e.suite == "paper"):
        lines.append(
            f"| {e.scenario} | {e.agent} | {_fmt(e.episode_return)} | "
            f"{_fmt(e.settling_time_s)} | {_fmt(e.max_altitude_error_km)} | "
            f"{_fmt(e.rms_altitude_error_km)} | {e.termination or 'none'} |"
        )
    return [*lines, ""]


def metric_rows(per_agent: dict[str, dict[str, Any]]) -> list[str]:
    lines = ["| metric | " + " | ".join(per_agent) + " |", "|---|" + "---|" * len(per_agent)]
    lines.append(f"| episodes | {' | '.join(str(m['n_episodes']) for m in per_agent.values())} |")
    for metric in METRICS:
        cells = []
        for m in per_agent.values():
            cell = _fmt(m[metric])
            if metric == "mean_return":
                lo, hi = m["mean_return_ci95"]
                cell += f" [{_fmt(lo)}, {_fmt(hi)}]"
            cells.append(cell)
        lines.append(f"| {metric} | {' | '.join(cells)} |")
    for key, against in PAIRED_DIFFERENCES.items():
        if any(key in m for m in per_agent.values()):
            cells = ["-" if (d := m.get(key)) is None else _interval(d["mean"], d["ci95"]) for m in per_agent.values()]
            lines.append(f"| return - {against}, paired | {' | '.join(cells)} |")
    if all("normalized_score" in m for m in per_agent.values()):
        cells = [_fmt(m["normalized_score"]) for m in per_agent.values()]
        lines.append(f"| normalised score (trim 0, LQR 100) | {' | '.join(cells)} |")
    if any("planner" in m for m in per_agent.values()):
        cells = []
        for m in per_agent.values():
            t = m.get("planner")
            cells.append(
                "-"
                if t is None
                else f"{t['solve_time_median_ms']:.1f} / {t['solve_time_p99_ms_worst_episode']:.1f} ms, "
                f"{t['planner_failures']} failed"
            )
        lines.append(f"| solve time per step: median / worst episode's p99 | {' | '.join(cells)} |")
    terms = [", ".join(f"{k}: {v}" for k, v in m["terminations"].items()) or "none" for m in per_agent.values()]
    return [*lines, f"| terminations | {' | '.join(terms)} |", ""]


def _interval(mean: float, ci: Sequence[float], signed: bool = False) -> str:
    sign = "+" if signed and mean > 0 else ""
    return f"{sign}{_fmt(mean)} [{_fmt(ci[0])}, {_fmt(ci[1])}]"


def _paired_cells(per_agent: dict[str, dict[str, Any]], key: str) -> list[str]:
    """Each agent's paired difference ``key`` as a signed interval, "" where it has none."""
    return [_interval(d["mean"], d["ci95"], signed=True) if (d := m.get(key)) else "" for m in per_agent.values()]


def summary_markdown(results: dict[str, dict[str, dict[str, Any]]], episodes: Sequence[EpisodeResult]) -> str:
    """One table of every suite and agent, the one the README and the docs publish: per suite the success rate,
    the mean return with its 95% t-interval, the paired difference to the LQR's with its interval, the
    normalised score (trim 0, LQR 100), and on a suite's flexible-plant twin the paired difference to the same
    agent's return on the rod; for the paper suite each scenario's outcome (on either plant)."""
    agents = list(next(iter(results.values())))
    lines = [
        "| suite | metric | " + " | ".join(agents) + " |",
        "|---|---|" + "---|" * len(agents),
    ]
    for suite, per_agent in results.items():
        n = next(iter(per_agent.values()))["n_episodes"]
        if base_suite(suite) == "paper":
            cells = []
            for agent in agents:
                mine = [e for e in episodes if e.suite == suite and e.agent == agent]
                cells.append(" / ".join("held" if e.success else (e.termination or "outside 1 km") for e in mine))
            lines.append(f"| {suite} | fig10 / fig11 | {' | '.join(cells)} |")
            scores = [_fmt(m.get("normalized_score", math.nan)) for m in per_agent.values()]
            lines.append(f"| | normalised score | {' | '.join(scores)} |")
            continue
        rows = {
            "success rate": [_fmt(m["success_rate"]) for m in per_agent.values()],
            "mean return [95% CI]": [_interval(m["mean_return"], m["mean_return_ci95"]) for m in per_agent.values()],
            "return - LQR's, paired [95% CI]": _paired_cells(per_agent, "paired_return_difference_vs_lqr"),
            "normalised score": [_fmt(m.get("normalized_score", math.nan)) for m in per_agent.values()],
        }
        if any("paired_return_difference_vs_rigid" in m for m in per_agent.values()):
            rows["return - the rigid plant's, paired [95% CI]"] = _paired_cells(
                per_agent, "paired_return_difference_vs_rigid"
            )
        for k, (metric, cells) in enumerate(rows.items()):
            head = f"{suite} ({n})" if k == 0 else ""
            lines.append(f"| {head} | {metric} | {' | '.join(cells)} |")
    return "\n".join(lines) + "\n"


def results_markdown(
    results: dict[str, dict[str, dict[str, Any]]], episodes: Sequence[EpisodeResult], command: str
) -> str:
    """``results.md``: the summary table (:func:`summary_markdown`), then per suite the metrics of every agent
    (and the paper suite's episodes, the orbit suites' phase bins)."""
    lines = [
        "# AtmoTether-v0 evaluation",
        "",
        f"`{command}`",
        "",
        "## Summary",
        "",
        summary_markdown(results, episodes),
    ]
    for suite, per_agent in results.items():
        lines += [f"## {suite}", ""]
        if suite == "paper":
            lines += _paper_rows(episodes)
        lines += metric_rows(per_agent)
        if all("phase_bins" in m for m in per_agent.values()):
            lines += _orbit_markdown(per_agent)
    lines.append(
        "Mean return with its 95% t-interval in brackets; settling time is the median over the episodes "
        "that settled within +/-1 km (see `settled_fraction` in results.json)."
    )
    return "\n".join(lines) + "\n"


def _orbit_markdown(per_agent: dict[str, dict[str, Any]]) -> list[str]:
    """The orbit suite's results by bulge apex phase, the worst bin, and paper-fig11 over a whole orbit."""
    agents = list(per_agent)
    lines = [
        "By bulge apex phase (success rate / mean residual oscillation, km):",
        "",
        "| apex phase (rad) | " + " | ".join(agents) + " |",
        "|---|" + "---|" * len(agents),
    ]
    for k, b in enumerate(next(iter(per_agent.values()))["phase_bins"]):
        bins = [m["phase_bins"][k] for m in per_agent.values()]
        cells = [f"{_fmt(c['success_rate'])} / {_fmt(c['residual_altitude_oscillation_km'])}" for c in bins]
        lines.append(f"| {b['phase_rad'][0]:.2f}-{b['phase_rad'][1]:.2f} | {' | '.join(cells)} |")
    worst = [
        f"{m['worst_phase_bin']['phase_rad'][0]:.2f}-{m['worst_phase_bin']['phase_rad'][1]:.2f} rad "
        f"(success {_fmt(m['worst_phase_bin']['success_rate'])})"
        for m in per_agent.values()
    ]
    lines += [f"| worst bin | {' | '.join(worst)} |", ""]
    fig11 = [m.get("paper-fig11") for m in per_agent.values()]
    if all(f is not None for f in fig11):
        lines += [
            "paper-fig11 over a whole orbit (thrust held, as in the paper):",
            "",
            "| agent | return | success | max error (km) | residual oscillation (km) | termination |",
            "|---|---|---|---|---|---|",
        ]
        for agent, f in zip(agents, fig11, strict=True):
            lines.append(
                f"| {agent} | {_fmt(f['return'])} | {f['success']} | {_fmt(f['max_altitude_error_km'])} | "
                f"{_fmt(f['residual_altitude_oscillation_km'])} | {f['termination'] or 'none'} |"
            )
        lines.append("")
    return lines


def write_evaluation(evaluation: Evaluation, out: Path, command: str = "", commit: str | None = None) -> list[str]:
    """Write every file of ``evaluation`` into the folder ``out`` (which must exist); the figures' names.

    Parameters
    ----------
    evaluation
        The evaluation to write.
    out
        The folder, which must exist; files of the same names are replaced.
    command
        The command line that made it, for ``results.md`` and ``run.json``.
    commit
        The code's commit when the episodes started, for ``run.json``; None reads it now.

    Returns
    -------
    list[str]
        The names of the figures written.
    """
    plan, episodes, results = evaluation.plan, evaluation.episodes, evaluation.results
    (out / "results.json").write_text(json.dumps(results, indent=1))
    with (out / "episodes.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=EPISODE_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(e.row() for e in episodes)
    (out / "results.md").write_text(results_markdown(results, episodes, command))
    figures = []
    if "paper" in plan.suites:
        figures = plot_paper([e for e in episodes if e.suite == "paper"], out)
        for agent, label in zip(plan.agents, plan.labels, strict=True):
            name = f"frame_{FRAME_SCENARIO}_{label}.png"
            render_frame(agent, FRAME_SCENARIO, out / name)
            figures.append(name)
    run = {
        **run_provenance(command, commit),
        "seed": plan.seed,
        "suites": list(plan.suites),
        "agents": list(plan.agents),
        "labels": list(plan.labels),
        "workers": plan.workers,
        "episodes_per_random_suite": plan.n_episodes,
        "stride": plan.stride,
        "plant": plan.plant,
        "elapsed_s": evaluation.elapsed_s,
        "figures": figures,
    }
    (out / "run.json").write_text(json.dumps(run, indent=1))
    return figures
