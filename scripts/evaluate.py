"""Evaluate agents on AtmoTether-v0, paired on the same episodes.

    python -m scripts.evaluate --agents lqr --suite paper --out eval

``--suite`` is ``paper`` (the paper's Fig. 10 and 11 scenarios), ``nominal`` (100 episodes of the default
distribution), ``stress`` (offsets up to +/-20 km, bulge up to 40%, density scale +/-30%, and a plant whose
``r_cp`` and ``I_p`` differ by up to 15% from the model the controllers were designed on) or ``all``.
Writes ``results.json`` (``{suite: {agent: {metric: value}}}``), ``episodes.csv`` (one row per episode),
``results.md`` (the table), ``run.json`` (command, seed, code version, package versions), and for the paper
suite ``paper-fig10.png``, ``paper-fig11.png`` (time histories, agents overlaid) and a rendered frame per
agent. Deterministic for a given ``--seed``; episodes are spread over ``--workers`` processes.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import multiprocessing
import os
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import matplotlib
import numpy as np
from tqdm import tqdm

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from agents import AGENTS, agent_label, make_agent
from agents.evaluation import SUITES, EpisodeSpec, aggregate, paired_difference, run_episode, suite_episodes
from scripts.provenance import git_commit, package_versions
from tether_env import ENV_ID

log = logging.getLogger("evaluate")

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
)
EPISODE_COLUMNS = (
    "suite",
    "agent",
    "episode",
    "seed",
    "return",
    "steps",
    "terminated",
    "termination",
    "success",
    "rms_altitude_error_km",
    "max_altitude_error_km",
    "settling_time_s",
    "lambda_squared_integral",
    "saturation_fraction",
    "initial_altitude_error_km",
    "residual_altitude_oscillation_km",
    "scenario",
    "bulge_apex_longitude_rad",
)


def _run_group(task: tuple[str, list[EpisodeSpec]]) -> list[dict[str, Any]]:
    """Run one agent on episodes that share their environment keywords (one env and agent per group)."""
    agent_name, specs = task
    if agent_name != "lqr":
        import torch

        torch.set_num_threads(1)  # one per worker process: several would oversubscribe the cores
    env = gym.make(ENV_ID, **specs[0].env_kwargs)
    agent = make_agent(agent_name, env)
    out = []
    for spec in specs:
        result = run_episode(env, agent, spec)
        result["agent"] = agent_label(agent_name)
        out.append(result)
    env.close()
    return out


def _tasks(agents: list[str], specs: list[EpisodeSpec], workers: int) -> list[tuple[str, list[EpisodeSpec]]]:
    groups: dict[tuple[str, str], list[EpisodeSpec]] = {}
    for spec in specs:
        groups.setdefault((spec.suite, json.dumps(spec.env_kwargs, sort_keys=True)), []).append(spec)
    tasks = []
    for agent in agents:
        for group in groups.values():
            n_chunks = max(1, min(len(group), 4 * workers))
            tasks += [(agent, list(chunk)) for chunk in np.array_split(np.array(group, dtype=object), n_chunks)]
    return tasks


def _render_frame(agent_name: str, scenario: str, path: Path, at_s: float = 300.0) -> None:
    env = gym.make(ENV_ID, scenario=scenario, render_mode="rgb_array")
    agent = make_agent(agent_name, env)
    obs, info = env.reset(seed=0)
    while info["time_s"] < at_s:
        obs, _, terminated, truncated, info = env.step(agent.predict(obs)[0])
        if terminated or truncated:
            break
    plt.imsave(path, env.render())
    env.close()


def _plot_paper(results: list[dict[str, Any]], out: Path) -> list[str]:
    names = []
    for index, scenario in enumerate(("paper-fig10", "paper-fig11")):
        runs = [r for r in results if r["episode"] == index]
        fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
        for r in runs:
            s = r["series"]
            t = np.asarray(s["time_s"])
            axes[0].plot(t, s["altitude_error_km"], label=r["agent"])
            axes[1].plot(t, s["lambda"], label=r["agent"])
            axes[2].plot(t, s["theta_p_deg"], label=r["agent"])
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
        plt.close(fig)
        names.append(name)
    return names


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return "nan" if value != value else f"{value:.4g}"
    return str(value)


def _markdown(results: dict[str, dict[str, dict[str, Any]]], episodes: list[dict[str, Any]], command: str) -> str:
    lines = ["# AtmoTether-v0 evaluation", "", f"`{command}`", ""]
    for suite, per_agent in results.items():
        lines += [f"## {suite}", ""]
        if suite == "paper":
            lines += [
                "| scenario | agent | return | settling time (s) | max error (km) | RMS error (km) | termination |",
                "|---|---|---|---|---|---|---|",
            ]
            for e in (e for e in episodes if e["suite"] == "paper"):
                lines.append(
                    f"| paper-fig{10 + e['episode']} | {e['agent']} | {_fmt(e['return'])} | "
                    f"{_fmt(e['settling_time_s'])} | {_fmt(e['max_altitude_error_km'])} | "
                    f"{_fmt(e['rms_altitude_error_km'])} | {e['termination'] or 'none'} |"
                )
            lines.append("")
        lines += ["| metric | " + " | ".join(per_agent) + " |", "|---|" + "---|" * len(per_agent)]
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
        if any("paired_return_difference_vs_lqr" in m for m in per_agent.values()):
            cells = []
            for m in per_agent.values():
                d = m.get("paired_return_difference_vs_lqr")
                cells.append("-" if d is None else f"{_fmt(d['mean'])} [{_fmt(d['ci95'][0])}, {_fmt(d['ci95'][1])}]")
            lines.append(f"| return - LQR's, paired | {' | '.join(cells)} |")
        terms = [", ".join(f"{k}: {v}" for k, v in m["terminations"].items()) or "none" for m in per_agent.values()]
        lines += [f"| terminations | {' | '.join(terms)} |", ""]
        if suite == "orbit":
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


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--agents", default="lqr", help=f"comma-separated, from {','.join(AGENTS)} or LABEL=MODEL_DIR (a trained run)"
    )
    parser.add_argument("--suite", default="paper", choices=[*SUITES, "all"])
    parser.add_argument("--out", type=Path, default=Path("eval"))
    parser.add_argument("--seed", type=int, default=0, help="master seed of the suites' episodes")
    parser.add_argument("--episodes", type=int, default=None, help="episodes per random suite (default 100)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument(
        "--tether-length-km", type=float, default=None, help="tether length of the random suites (default 300)"
    )
    args = parser.parse_args(argv)
    agents = [a.strip() for a in args.agents.split(",") if a.strip()]
    if not agents:
        parser.error(f"--agents {args.agents!r}: choose from {list(AGENTS)} or LABEL=MODEL_DIR")
    try:
        labels = [agent_label(a) for a in agents]
    except ValueError as err:
        parser.error(f"--agents {args.agents!r}: {err}")
    if len(set(labels)) != len(labels):
        parser.error(f"--agents {args.agents!r}: every agent needs its own label")
    if args.workers < 1:
        parser.error(f"--workers {args.workers} must be at least 1")
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes {args.episodes} must be at least 1")
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    try:  # fail fast, before any worker starts, on a bad environment keyword or an agent that cannot be built
        probe_env = gym.make(
            ENV_ID, **({} if args.tether_length_km is None else {"tether_length_km": args.tether_length_km})
        )
        for name in agents:
            make_agent(name, probe_env)
    except ValueError as err:
        parser.error(str(err))
    probe_env.close()

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    suites = list(SUITES) if args.suite == "all" else [args.suite]
    specs = [
        spec for suite in suites for spec in suite_episodes(suite, args.seed, args.episodes, args.tether_length_km)
    ]
    tasks = _tasks(agents, specs, args.workers)
    command = "python -m scripts.evaluate " + " ".join(argv if argv is not None else sys.argv[1:])
    log.info("%d episodes x %d agents on %d workers", len(specs), len(agents), args.workers)
    start = time.time()
    episodes: list[dict[str, Any]] = []
    with tqdm(total=len(specs) * len(agents), desc="episodes", unit="ep") as bar:
        if args.workers == 1:
            for task in tasks:
                episodes += _run_group(task)
                bar.update(len(task[1]))
        else:
            with multiprocessing.get_context().Pool(args.workers) as pool:
                for group in pool.imap_unordered(_run_group, tasks):
                    episodes += group
                    bar.update(len(group))
    episodes.sort(key=lambda e: (suites.index(e["suite"]), labels.index(e["agent"]), e["episode"]))
    elapsed = time.time() - start

    results: dict[str, dict[str, dict[str, Any]]] = {}
    for suite in suites:
        results[suite] = {}
        for agent in labels:
            mine = [e for e in episodes if e["suite"] == suite and e["agent"] == agent]
            results[suite][agent] = aggregate(mine)
            if agent != "lqr" and "lqr" in labels:
                lqr = [e for e in episodes if e["suite"] == suite and e["agent"] == "lqr"]
                results[suite][agent]["paired_return_difference_vs_lqr"] = paired_difference(mine, lqr)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    with (out / "episodes.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=EPISODE_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(episodes)
    (out / "results.md").write_text(_markdown(results, episodes, command))
    figures = []
    if "paper" in suites:
        figures = _plot_paper([e for e in episodes if e["suite"] == "paper"], out)
        for agent, label in zip(agents, labels, strict=True):
            name = f"frame_paper-fig11_{label}.png"
            _render_frame(agent, "paper-fig11", out / name)
            figures.append(name)
    run = {
        "command": command,
        "seed": args.seed,
        "suites": suites,
        "agents": agents,
        "labels": labels,
        "workers": args.workers,
        "episodes_per_random_suite": args.episodes,
        "elapsed_s": elapsed,
        "git_commit": git_commit(),
        "versions": package_versions(),
        "figures": figures,
    }
    (out / "run.json").write_text(json.dumps(run, indent=1))
    print((out / "results.md").read_text())
    log.info("wrote %s in %.0f s", out, elapsed)
    return results


if __name__ == "__main__":
    main()
