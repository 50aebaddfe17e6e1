"""Many training seeds of several configs, evaluated and summarised honestly (``atmotether seeds``).

::

    from agents.workbench.seeds import read_seed_runs, seeds_report, write_seeds

    runs = read_seed_runs(sorted(Path("runs").glob("ppo_residual_s*")))   # finished run folders
    report = seeds_report(runs, suite="nominal", n_episodes=100, workers=2)
    write_seeds(report, Path("seeds"))                                      # seeds.json, seeds.md, seeds.png

Every seed's final model runs on the same episodes of one evaluation suite as the LQR agent, through the
paired runner (:mod:`agents.workbench.runner`; the suites' seeds are disjoint from the training ones), so each seed
has its mean return, success rate and paired return difference against the LQR on the same episodes. Per
config, the seeds' mean returns and paired differences are summarised by their interquartile mean
(:func:`iqm`, ``scipy.stats.trim_mean(x, 0.25)``: robust to one diverged seed, as Agarwal et al. 2021
recommend for few runs) with a 95% bootstrap confidence interval across seeds (:func:`iqm_interval`).

The interval is the bootstrap's *percentile* interval, not BCa: with 3 to 5 seeds the BCa acceleration is a
jackknife over 3 to 5 values, itself too noisy to correct anything, and BCa is undefined (NaN, with a
warning) whenever the resampled statistic is degenerate (seeds with one value); the percentile interval is
always defined and stays within the seeds' range. It is still a small-sample interval: with n seeds it
cannot be wider than the seeds' own spread, so read it as a description of the seeds at hand, not as a
guarantee. With 3 seeds ``trim_mean(x, 0.25)`` trims nothing (it cuts ``int(0.25 n)`` from each end), so the
IQM is the mean; with 4 it is the mean of the middle two, with 5 of the middle three.

The seed a config would ship is :func:`agents.workbench.shipping.choose_run`'s, by the training-time evaluations
only (``learning_curve.csv``), never by the suite evaluated here. The learning curves are drawn against
training wall-clock minutes with the LQR's mean return on each config's own training distribution
(:func:`lqr_training_return`: the same environment keywords and evaluation seeds as training's evaluations)
as a line, and per seed the first wall-clock minute at which a training-time evaluation reached that line.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray
from scipy.stats import bootstrap, trim_mean

from agents.config import TrainConfig
from agents.controllers.model_folder import read_info, read_model_folder
from agents.errors import MissingFileError, UserError
from agents.workbench.runs import best_timesteps, read_learning_curve
from agents.workbench.shipping import choose_run, config_stem, validation_score
from agents.workbench.validation import CHECKPOINTS, Candidate, candidates

CONFIDENCE = 0.95
#: The bootstrap's method and its fixed generator seed (the intervals are reproducible).
BOOTSTRAP_METHOD = "percentile"
BOOTSTRAP_SEED = 0
N_RESAMPLES = 9999
#: The wall-clock budget the figure marks, minutes: does an agent reach the LQR's level within it?
BUDGET_MINUTES = 30.0
#: Training-distribution episodes of the LQR's line, by default.
LQR_LINE_EPISODES = 64
#: Training-time evaluations averaged before a seed counts as having reached the LQR's level: one evaluation
#: is a mean of a few episodes (8 by default) of a wide distribution, and a single lucky one is not a level.
REACH_WINDOW = 3
IQM_PROPORTION = 0.25


@dataclass(frozen=True)
class SeedRun:
    """One finished training run (a complete model folder, :mod:`agents.workbench.runs`) of a config.

    Attributes
    ----------
    path
        The run folder.
    config
        The config's stem (``ppo_residual``), the group it belongs to.
    algorithm
        The SB3 algorithm.
    seed
        The training seed.
    timesteps
        Environment steps trained (for the best checkpoint: the steps at which it was saved).
    wall_s
        Training wall-clock seconds.
    validation_score
        Mean of the last ``last`` training-time evaluations (:func:`agents.workbench.shipping.validation_score`).
    train_config
        The run's validated config.
    checkpoint
        The model evaluated: ``"final"`` (the run folder's) or ``"best"`` (its ``best/``, the best
        training-time evaluation's).
    """

    path: Path
    config: str
    algorithm: str
    seed: int
    timesteps: int
    wall_s: float
    validation_score: float
    train_config: TrainConfig
    checkpoint: str = "final"

    @property
    def label(self) -> str:
        """The run's agent label in the evaluation: ``<config>_s<seed>``."""
        return f"{self.config}_s{self.seed}"

    @property
    def agent(self) -> str:
        """The runner's agent name, ``LABEL=RUN_DIR`` (``LABEL=RUN_DIR/best`` for the best checkpoint)."""
        return f"{self.label}={Candidate(self.path, self.checkpoint).folder}"


def read_seed_runs(paths: Sequence[str | Path], last: int = 10, checkpoint: str = "final") -> list[SeedRun]:
    """The finished runs ``paths``, checked: each complete (an unfinished one, without ``model.zip``, is refused
    with every incomplete folder named), each (config, seed) once, each config of one algorithm.

    Parameters
    ----------
    paths
        The run folders, at least one.
    last
        Training-time evaluations averaged into the validation score.
    checkpoint
        ``"final"`` or ``"best"``: the model of each run to evaluate (each ``best/`` checked as a model folder).

    Returns
    -------
    list[SeedRun]
        The runs, in the order of ``paths``.

    Raises
    ------
    UserError
        Naming the folders at fault.
    """
    if not paths:
        raise UserError("name at least one run folder")
    missing, folders = [], {}
    for path in map(Path, paths):
        try:
            folders[path] = read_model_folder(path)
        except MissingFileError as err:
            missing.append(str(err))
    if missing:
        raise MissingFileError(f"{'; '.join(missing)}: leave out runs that are not finished")
    if checkpoint not in CHECKPOINTS:
        raise UserError(f"checkpoint = {checkpoint!r} must be one of {', '.join(CHECKPOINTS)}")
    candidates(list(folders), checkpoint)  # each best/ a model folder, or an error naming it
    out: list[SeedRun] = []
    for path, folder in folders.items():
        info = read_info(path)
        curve = read_learning_curve(path)
        timesteps = info.get("timesteps_done", int(curve["timesteps"][-1]) if len(curve["timesteps"]) else 0)
        if checkpoint == "best":  # the model's own steps; the wall-clock stays the run's
            timesteps = best_timesteps(path)
        wall_s = info.get("wall_s", float(curve["wall_s"][-1]) if len(curve["wall_s"]) else math.nan)
        out.append(
            SeedRun(
                path=path,
                config=config_stem(path),
                algorithm=folder.algorithm,
                seed=int(info.get("seed", -1)),
                timesteps=int(timesteps),
                wall_s=float(wall_s),
                validation_score=validation_score(path, last),
                train_config=folder.config,
                checkpoint=checkpoint,
            )
        )
    seen: dict[str, Path] = {}
    for run in out:
        if run.label in seen:
            raise UserError(f"{seen[run.label]} and {run.path} are both seed {run.seed} of config {run.config}")
        seen[run.label] = run.path
    for config, group in group_by_config(out).items():
        algorithms = sorted({run.algorithm for run in group})
        if len(algorithms) > 1:
            named = ", ".join(f"{run.path} ({run.algorithm})" for run in group)
            raise UserError(f"the runs of config {config} mix algorithms {algorithms}: {named}")
    return out


def group_by_config(runs: Sequence[SeedRun]) -> dict[str, list[SeedRun]]:
    """The runs by config stem, configs in the order they first appear, each config's runs by seed."""
    groups: dict[str, list[SeedRun]] = {}
    for run in runs:
        groups.setdefault(run.config, []).append(run)
    return {config: sorted(group, key=lambda run: run.seed) for config, group in groups.items()}


# ---------------------------------------------------------------------------------------------------------
# Statistics across seeds


def iqm(values: Sequence[float] | NDArray) -> float:
    """The interquartile mean, ``scipy.stats.trim_mean(values, 0.25)`` (NaN for no values)."""
    x = np.asarray(values, dtype=np.float64)
    return float(trim_mean(x, IQM_PROPORTION)) if x.size else math.nan


def iqm_interval(
    values: Sequence[float] | NDArray, confidence: float = CONFIDENCE, seed: int = BOOTSTRAP_SEED
) -> tuple[float, float]:
    """The ``confidence`` percentile-bootstrap interval of :func:`iqm` across ``values`` (see the module's notes
    for why percentile), with a fixed generator; ``(nan, nan)`` for fewer than two values, the value itself when
    they are all equal."""
    x = np.asarray(values, dtype=np.float64)
    if x.size < 2 or not np.all(np.isfinite(x)):
        return math.nan, math.nan
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    result = bootstrap(
        (x,),
        lambda sample, axis: trim_mean(sample, IQM_PROPORTION, axis=axis),
        n_resamples=N_RESAMPLES,
        vectorized=True,
        confidence_level=confidence,
        method=BOOTSTRAP_METHOD,
        rng=np.random.default_rng(seed),
    )
    return float(result.confidence_interval.low), float(result.confidence_interval.high)


def minutes_to_reach(curve: Mapping[str, NDArray], level: float, window: int = REACH_WINDOW) -> float | None:
    """The first training wall-clock minute at which the mean of the last ``window`` training-time evaluations
    reached ``level``; ``None`` if it never did, the curve has fewer than ``window`` evaluations, or ``level``
    is NaN."""
    returns = np.asarray(curve["mean_eval_return"], dtype=np.float64)
    if not math.isfinite(level) or returns.size < window:
        return None
    rolling = np.convolve(returns, np.ones(window) / window, mode="valid")  # rolling[i] ends at evaluation i+window-1
    reached = np.flatnonzero(rolling >= level)
    return float(curve["wall_s"][reached[0] + window - 1] / 60.0) if reached.size else None


# ---------------------------------------------------------------------------------------------------------
# The LQR's level on a config's training distribution


def lqr_training_return(cfg: TrainConfig, n_episodes: int = LQR_LINE_EPISODES) -> float:
    """The LQR agent's mean return on ``cfg``'s training distribution: the first ``n_episodes`` evaluation
    episodes of a run of training seed 0 (:func:`agents.workbench.training_evaluation.training_episodes`), the
    task's own reward, on the batched harness, as training-time evaluations play them."""
    from agents.workbench.training_evaluation import PairedEvaluator

    return float(PairedEvaluator(cfg, 0, n_episodes).reference_record()["lqr_mean_return"])


# ---------------------------------------------------------------------------------------------------------
# The report


def seed_rows(runs: Sequence[SeedRun], results: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per run: its training (steps, wall-clock, validation score) and its suite results.

    Parameters
    ----------
    runs
        The runs (:func:`read_seed_runs`).
    results
        ``{label: metrics}`` of one suite (:attr:`agents.workbench.runner.Evaluation.results`), with the LQR among
        them so that every run has ``paired_return_difference_vs_lqr``.
    """
    rows = []
    for run in runs:
        mine = results[run.label]
        paired = mine["paired_return_difference_vs_lqr"]
        rows.append(
            {
                "config": run.config,
                "seed": run.seed,
                "run": str(run.path),
                "algorithm": run.algorithm,
                "timesteps": run.timesteps,
                "wall_s": run.wall_s,
                "validation_score": run.validation_score,
                "n_episodes": mine["n_episodes"],
                "mean_return": mine["mean_return"],
                "mean_return_ci95": list(mine["mean_return_ci95"]),
                "success_rate": mine["success_rate"],
                "paired_difference_vs_lqr": paired["mean"],
                "paired_difference_vs_lqr_ci95": list(paired["ci95"]),
            }
        )
    return rows


def config_summary(
    rows: Sequence[Mapping[str, Any]],
    shipped: Mapping[str, Mapping[str, Any]],
    lqr: Mapping[str, Any],
    lqr_training: Mapping[str, float],
    curves: Mapping[str, Mapping[str, NDArray]] | None = None,
) -> dict[str, dict[str, Any]]:
    """Per config: the seeds, the IQM of their mean returns and of their paired differences vs the LQR, each
    with its bootstrap interval across seeds, the seed :func:`agents.workbench.shipping.choose_run` ships, and the LQR's
    levels.

    Parameters
    ----------
    rows
        :func:`seed_rows`.
    shipped
        ``{config: {"seed", "run", "validation_score"}}``, the runs :func:`choose_run` picks.
    lqr
        The LQR's metrics on the suite.
    lqr_training
        ``{config: the LQR's mean return on its training distribution}`` (NaN: not measured).
    curves
        ``{run folder: learning curve}``, for the minutes each seed took to reach the LQR's level.
    """
    out: dict[str, dict[str, Any]] = {}
    for config in dict.fromkeys(row["config"] for row in rows):
        mine = [row for row in rows if row["config"] == config]
        returns = [row["mean_return"] for row in mine]
        diffs = [row["paired_difference_vs_lqr"] for row in mine]
        level = lqr_training.get(config, math.nan)
        reach = [minutes_to_reach(curves[row["run"]], level) for row in mine] if curves else [None] * len(mine)
        within = sum(m is not None and m <= BUDGET_MINUTES for m in reach) if math.isfinite(level) else None
        out[config] = {
            "n_seeds": len(mine),
            "seeds": [row["seed"] for row in mine],
            "iqm_mean_return": iqm(returns),
            "iqm_mean_return_ci95": list(iqm_interval(returns)),
            "iqm_paired_difference_vs_lqr": iqm(diffs),
            "iqm_paired_difference_vs_lqr_ci95": list(iqm_interval(diffs)),
            "iqm_success_rate": iqm([row["success_rate"] for row in mine]),
            "seeds_better_than_lqr": sum(row["paired_difference_vs_lqr_ci95"][0] > 0 for row in mine),
            "seeds_worse_than_lqr": sum(row["paired_difference_vs_lqr_ci95"][1] < 0 for row in mine),
            "shipped_seed": shipped[config]["seed"],
            "shipped_run": shipped[config]["run"],
            "shipped_validation_score": shipped[config]["validation_score"],
            "lqr_mean_return": lqr["mean_return"],
            "lqr_training_distribution_mean_return": level,
            "minutes_to_lqr_training_level": reach,
            "budget_minutes": BUDGET_MINUTES,
            "seeds_at_lqr_training_level_within_budget": within,
        }
    return out


def seeds_report(
    runs: Sequence[SeedRun],
    suite: str = "nominal",
    n_episodes: int | None = None,
    seed: int = 0,
    workers: int = 2,
    last: int = 10,
    lqr_episodes: int = LQR_LINE_EPISODES,
    progress: bool = True,
) -> dict[str, Any]:
    """Evaluate every run beside the LQR on ``suite`` and summarise per config.

    Parameters
    ----------
    runs
        :func:`read_seed_runs`.
    suite
        The suite (a name of :data:`agents.workbench.suites.SUITE_SPECS`).
    n_episodes
        Episodes of the suite (default: its own).
    seed
        The suite's master seed.
    workers
        Processes of the runner.
    last
        Training-time evaluations :func:`choose_run` averages.
    lqr_episodes
        Episodes of the LQR's line on each config's training distribution; 0 leaves it out (the figure then
        draws the LQR's suite mean).
    progress
        Show a progress bar of the episodes.

    Returns
    -------
    dict[str, Any]
        ``{"suite", "seed", "n_episodes", "runs": rows, "configs": summaries, "lqr": metrics, "elapsed_s",
        "episodes": per-episode results, "learning_curves": {run folder: arrays}}``; the last two are left out
        of ``seeds.json`` (:func:`write_seeds`).
    """
    from agents.workbench.runner import plan_evaluation, run_evaluation

    plan = plan_evaluation(["lqr", *(run.agent for run in runs)], [suite], seed, n_episodes, workers=workers)
    evaluation = run_evaluation(plan, progress=progress)
    results = evaluation.results[suite]
    rows = seed_rows(runs, results)
    groups = group_by_config(runs)
    shipped = {}
    for config, group in groups.items():
        chosen, _, scores = choose_run([run.path for run in group], last)
        winner = next(run for run in group if run.path == chosen)
        shipped[config] = {"seed": winner.seed, "run": str(chosen), "validation_score": scores[chosen]}
    lqr_training: dict[str, float] = {}
    cache: dict[str, float] = {}
    for config, group in groups.items():
        cfg = group[0].train_config
        key = json.dumps(cfg.env_kwargs, sort_keys=True)
        if lqr_episodes > 0 and key not in cache:
            cache[key] = lqr_training_return(cfg, lqr_episodes)
        lqr_training[config] = cache.get(key, math.nan)
    curves = {str(run.path): read_learning_curve(run.path) for run in runs}
    lqr = {k: results["lqr"][k] for k in ("n_episodes", "mean_return", "mean_return_ci95", "success_rate")}
    return {
        "suite": suite,
        "seed": seed,
        "checkpoint": runs[0].checkpoint if runs else "final",
        "n_episodes": plan.n_episodes,
        "last": last,
        "lqr_episodes": lqr_episodes,
        "bootstrap": {
            "statistic": f"scipy.stats.trim_mean(x, {IQM_PROPORTION}) across seeds",
            "method": BOOTSTRAP_METHOD,
            "confidence_level": CONFIDENCE,
            "n_resamples": N_RESAMPLES,
            "rng_seed": BOOTSTRAP_SEED,
        },
        "runs": rows,
        "configs": config_summary(rows, shipped, lqr, lqr_training, curves),
        "lqr": lqr,
        "elapsed_s": evaluation.elapsed_s,
        "episodes": evaluation.episodes,
        "learning_curves": curves,
    }


# ---------------------------------------------------------------------------------------------------------
# Files


def _models(report: Mapping[str, Any]) -> str:
    """Which model of each seed the tables are of."""
    if report.get("checkpoint", "final") == "best":
        return "every seed's best checkpoint (`best/`, its best training-time evaluation's model)"
    return "every seed's final model"


def _num(value: float | None, digits: int = 0) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{value:,.{digits}f}"


def _steps(n: int) -> str:
    return f"{n / 1e6:.2f}M" if n >= 100_000 else f"{n:,}"


def _count(k: int | None, n: int) -> str:
    return "n/a" if k is None else f"{k} of {n}"


def _interval(ci: Sequence[float], digits: int = 0) -> str:
    if not all(math.isfinite(v) for v in ci):
        return "n/a"
    return f"[{_num(ci[0], digits)}, {_num(ci[1], digits)}]"


def seeds_markdown(report: Mapping[str, Any]) -> str:
    """``seeds.md``: the per-config and per-seed tables (markdown a README can include verbatim)."""
    suite, configs = report["suite"], report["configs"]
    n = report["runs"][0]["n_episodes"] if report["runs"] else 0
    budget = f"{BUDGET_MINUTES:g}"
    lines = [
        f"Per config, {_models(report)} on the {suite} suite ({n} episodes, paired with the LQR on the same "
        "episodes; LQR mean "
        f"return {_num(report['lqr']['mean_return'])}, success rate {report['lqr']['success_rate']:.0%}). "
        f"IQM: interquartile mean across seeds, with its 95% percentile-bootstrap interval across seeds. "
        "Better / worse: seeds whose paired difference's 95% t-interval over episodes is above / below 0. "
        "The LQR's training level: its mean return on the config's training distribution; a seed reaches it when "
        f"the mean of {REACH_WINDOW} consecutive training-time evaluations does. Shipped: the seed "
        "`atmotether ship` chooses by default (its final model, by the training-time evaluations only; "
        "`--checkpoint both --validation-episodes N` chooses on held-out episodes instead).",
        "",
        f"| config | seeds | IQM mean return [95% CI] | IQM paired difference vs LQR [95% CI] | seeds better / worse "
        f"than LQR | LQR's training level | seeds at it within {budget} min | shipped seed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for config, s in configs.items():
        lines.append(
            f"| {config} | {s['n_seeds']} | {_num(s['iqm_mean_return'])} {_interval(s['iqm_mean_return_ci95'])} | "
            f"{_num(s['iqm_paired_difference_vs_lqr'])} {_interval(s['iqm_paired_difference_vs_lqr_ci95'])} | "
            f"{s['seeds_better_than_lqr']} / {s['seeds_worse_than_lqr']} of {s['n_seeds']} | "
            f"{_num(s['lqr_training_distribution_mean_return'])} | "
            f"{_count(s['seeds_at_lqr_training_level_within_budget'], s['n_seeds'])} | {s['shipped_seed']} |"
        )
    lines += [
        "",
        "Per seed: training steps and wall-clock, the training-time validation score (mean of the last "
        f"{report['last']} evaluations on the training distribution, minus the LQR's mean on the same episodes "
        f"where the run recorded it), and the {suite} suite's results (mean "
        "return and paired difference vs the LQR with their 95% t-intervals over episodes).",
        "",
        "| config | seed | steps | wall-clock (min) | validation score | mean return [95% CI] | success rate | "
        "paired difference vs LQR [95% CI] | at the LQR's training level (min) | shipped |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in report["runs"]:
        summary = configs[row["config"]]
        chosen = "yes" if summary["shipped_seed"] == row["seed"] else ""
        reach = summary["minutes_to_lqr_training_level"][summary["seeds"].index(row["seed"])]
        if not math.isfinite(summary["lqr_training_distribution_mean_return"]):
            reached = "n/a"
        else:
            reached = "not reached" if reach is None else _num(reach, 1)
        lines.append(
            f"| {row['config']} | {row['seed']} | {_steps(row['timesteps'])} | {_num(row['wall_s'] / 60.0, 1)} | "
            f"{_num(row['validation_score'])} | {_num(row['mean_return'])} {_interval(row['mean_return_ci95'])} | "
            f"{row['success_rate']:.0%} | {_num(row['paired_difference_vs_lqr'])} "
            f"{_interval(row['paired_difference_vs_lqr_ci95'])} | {reached} | {chosen} |"
        )
    return "\n".join(lines) + "\n"


def plot_seeds(report: Mapping[str, Any], path: Path) -> None:
    """Per config, every seed's learning curve against training wall-clock minutes (thin lines), the LQR's mean
    return on the config's training distribution (its suite mean where that was not measured) and the
    :data:`BUDGET_MINUTES` mark, into ``path``."""
    configs = report["configs"]
    curves = report["learning_curves"]
    fig = Figure(figsize=(5.0 * max(1, len(configs)), 4.0))
    axes = np.atleast_1d(fig.subplots(1, max(1, len(configs)), sharey=True, squeeze=False)[0])
    for ax, (config, s) in zip(axes, configs.items(), strict=False):
        rows = [row for row in report["runs"] if row["config"] == config]
        for row in rows:
            c = curves[row["run"]]
            shipped = row["seed"] == s["shipped_seed"]
            label = f"seed {row['seed']}{' (shipped)' if shipped else ''}"
            ax.plot(c["wall_s"] / 60.0, c["mean_eval_return"], lw=1.6 if shipped else 0.8, alpha=0.9, label=label)
        level = s["lqr_training_distribution_mean_return"]
        if math.isfinite(level):
            ax.axhline(level, color="k", ls="--", lw=1.2, label=f"LQR, training distribution ({level:,.0f})")
        else:
            level = s["lqr_mean_return"]
            ax.axhline(level, color="k", ls="--", lw=1.2, label=f"LQR, {report['suite']} suite ({level:,.0f})")
        ax.axvline(BUDGET_MINUTES, color="0.5", ls=":", lw=1.0)
        ax.set_title(f"{config} ({s['n_seeds']} seed{'s' if s['n_seeds'] != 1 else ''})")
        ax.set_xlabel("training wall-clock (min)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("mean training-time evaluation return")
    fig.suptitle(f"Learning curves of every seed (dotted: {BUDGET_MINUTES:g} min)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def write_seeds(report: Mapping[str, Any], out: Path, command: str = "", commit: str | None = None) -> dict[str, Any]:
    """Write ``seeds.json``, ``seeds.md``, ``seeds.png`` and ``episodes.csv`` into the folder ``out`` (which must
    exist); the report as written to JSON (without the episodes and the learning curves' arrays). ``commit``: the
    code's when the episodes started (None reads it now)."""
    from agents.workbench.evaluation import EPISODE_COLUMNS
    from tether_env.provenance import run_provenance

    plot_seeds(report, out / "seeds.png")
    with (out / "episodes.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=EPISODE_COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(e.row() for e in report["episodes"])
    saved = {key: value for key, value in report.items() if key not in ("episodes", "learning_curves")}
    saved.update(run_provenance(command, commit))
    (out / "seeds.json").write_text(json.dumps(saved, indent=1))
    (out / "seeds.md").write_text(seeds_markdown(saved))
    return saved
